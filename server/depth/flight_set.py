"""The depth flight-pose set (docs/architecture.md, "Depth"): views along real flights, fixed and
versioned, so that depth checkpoints are scored on the frames a flight meets. This module is the set's
format; flying and rendering it is server/evaluation/flight_poses.py's (it may reach the sim).

Flights of the scripted expert and of trained NAVREN-RL policies, on oracle depth, with the
virtual crashes and recoveries of Algorithm 2, are recorded as pose pairs (the pose before a
move, the move, the pose after it). A set is `poses.json` (the pairs, per arena) beside the
arena files of the procedural arenas it uses. Frames are rendered by the sim from the poses
at scoring time, through the Gymnasium registry and the wire codec, as a flight sees them.

    navren depth poses --out server/depth/flight_set [--navren hallway=CKPT ...]
"""

import json
from dataclasses import dataclass
from pathlib import Path

from protocol import Action

SET_DIR = Path(__file__).parent / "flight_set"  # the shipped set
VERSION = 1
SHIPPED_ARENAS = ("hallway", "sc_room")  # the depth checkpoints were chosen on these: scored apart from the unseen ones
FIELDS = ("source", "x0", "y0", "yaw0_deg", "action", "x", "y", "yaw_deg", "near")  # a pair in poses.json
UNSEEN_SEED = 9001  # sim_client/random_arenas.py's seed for the procedural arenas (the depth data used 1-3)


@dataclass(frozen=True)
class PosePair:
    source: str  # the policy that flew it
    prev: tuple[float, float, float]  # x, y, yaw_deg before the move
    action: Action
    pose: tuple[float, float, float]  # after it: the frame that is scored
    near: bool = False  # its oracle clearance was within 2 d_thresh: the views a virtual crash is called on
    crash: bool = False  # below d_thresh when flown; only for choosing pairs (the bench renders the truth)


@dataclass
class ArenaPoses:
    name: str
    arena: str  # a shipped arena's name or a file relative to the set's folder
    unseen: bool
    pairs: list[PosePair]


def _pair(p, i: int) -> PosePair:
    if not isinstance(p, list) or len(p) != len(FIELDS):
        raise ValueError(f"pair {i} is {p!r}, expected [{', '.join(FIELDS)}]")
    s, x0, y0, w0, act, x, y, w, near = p
    return PosePair(str(s), (float(x0), float(y0), float(w0)), Action(act), (float(x), float(y), float(w)), bool(near))


def load_set(folder: str | Path = SET_DIR) -> list[ArenaPoses]:
    """The set's arenas and pairs; a malformed file is refused with what is wrong in it."""
    path = Path(folder) / "poses.json"
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"flight-pose set {path}: {e}") from None
    got = doc.get("version") if isinstance(doc, dict) else type(doc).__name__
    if got != VERSION:
        raise ValueError(f"flight-pose set {path}: expected version {VERSION}, got {got!r}")
    out = []
    for a in doc.get("arenas", []):
        name = a.get("name", "?") if isinstance(a, dict) else a
        try:
            pairs = [_pair(p, i) for i, p in enumerate(a["pairs"])]
            arena = a["arena"] if a["arena"] in SHIPPED_ARENAS else str(Path(folder) / a["arena"])
            out.append(ArenaPoses(str(a["name"]), arena, bool(a["unseen"]), pairs))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"flight-pose set {path}: arena entry {name!r} is malformed: {e}") from None
    if not out:
        raise ValueError(f"flight-pose set {path} lists no arenas")
    return out
