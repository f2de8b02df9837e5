"""Depth training data from the flight distribution (docs/architecture.md, "Depth").

Random views (sim_client/depth_dataset.py) rarely face a wall from 0.3 m at the angle a flight
meets it, yet those are the views a virtual crash is called on. This renders the views that flights
visit: the scripted expert's and trained NAVREN-RL policies', with virtual crashes, recoveries and
turns beside obstacles, flown on the estimator a deployed policy reads (so that its misses lead
where they lead), in procedural arenas drawn from a seed the flight-pose set does not use. Each
view is labelled with the sim's true depth and written as a depth dataset (protocol/depth_shards.py),
near views (true clearance within 2 d_thresh) at least `near_share` of it. Beside each view the
shards hold the view before its move (`prev_rgb`) and the move's commanded step along the camera
axis (`step_m`, ±0.25 m); after a turn there is no axial step, and both are the view itself and 0,
as the two-frame estimator reads them (server/depth/frame_depth.py).

    navren depth flight-data --out data/flight-1 --arenas 12 --seed 101 [--navren CKPT ...]

DAgger: a policy trained on depth from this data flies new poses; `--navren` with its checkpoint
and a new seed gives the next round.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from protocol.codec import WIRE_JPEG_QUALITY
from protocol.depth_shards import write_manifest, write_shard
from protocol.messages import axis_step_m
from server.depth.flight_set import UNSEEN_SEED
from server.evaluation.flight_poses import fly_pairs
from server.rl.method import reward_settings
from server.rl.reward import clearance, depth_values
from server.runtime.sim_link import SimLink

SHARD = 500


def _arenas(out: Path, n: int, seed: int) -> list[str]:
    made = subprocess.run([sys.executable, "-m", "sim_client.random_arenas", "--out", str(out), "--n", str(n),
                           "--seed", str(seed)], capture_output=True, text=True)
    if made.returncode:
        raise ValueError(f"writing the procedural arenas failed: {made.stderr.strip()[-500:]}")
    return made.stdout.split()


def pick_near_share(near: np.ndarray, share: float, rng: np.random.Generator) -> np.ndarray:
    """Indices that keep every near view and as many far ones, drawn at random, as leave near ≥ share."""
    near = np.asarray(near, bool)
    n_near = int(near.sum())
    far = np.flatnonzero(~near)
    keep_far = len(far) if share <= 0 else min(len(far), int(n_near * (1 - share) / share))
    return np.sort(np.concatenate([np.flatnonzero(near), rng.choice(far, keep_far, replace=False)]))


def record_flight_data(out: Path, arenas: int, seed: int, navren: list[str], flights: int = 2, steps: int = 150,
                       free_poses: int = 4, near_share: float = 1 / 3, depth: str = "learned",
                       log=print) -> dict:
    """Flies, renders and writes the set; returns its manifest's settings."""
    from server.evaluation.methods import policy_factory

    if seed == UNSEEN_SEED:
        raise ValueError(f"seed {UNSEEN_SEED} draws the flight-pose set's unseen arenas, which score depth: "
                         "choose another seed for training data")
    if arenas < 1 or flights < 1 or steps < 1 or not 0 <= near_share < 1:
        raise ValueError("need arenas, flights and steps >= 1 and 0 <= near_share < 1")
    out.mkdir(parents=True, exist_ok=True)
    files = _arenas(out / "arenas", arenas, seed)
    rs, rng = reward_settings("navren"), np.random.default_rng(seed)
    policies = [("expert", policy_factory("expert"))] + [(f"navren:{c}", policy_factory("navren", c)) for c in navren]
    shards, per_arena, index, hw = [], [], 0, None
    buf = {"rgb": [], "depth": [], "pose": [], "prev_rgb": [], "step_m": []}

    def flush() -> None:
        nonlocal index
        if buf["rgb"]:
            shards.append(write_shard(out, index, np.stack(buf["rgb"]), np.stack(buf["depth"]),
                                      pose=np.asarray(buf["pose"], np.float32), prev_rgb=np.stack(buf["prev_rgb"]),
                                      step_m=np.asarray(buf["step_m"], np.float32)))
            index += 1
            for v in buf.values():
                v.clear()

    for f in files:
        pairs = []
        for source, make in policies:
            pairs += fly_pairs(f, make, source, flights, steps, seed, depth=depth, free_poses=free_poses)
        first = {}
        for p in pairs:  # a recovery revisits poses: each view once, with the move that first reached it
            first.setdefault(p.pose, p)
        poses = sorted(first)
        link = SimLink(f, frame_encoding="jpeg", jpeg_quality=WIRE_JPEG_QUALITY)
        try:
            views = [link.at(*pose) for pose in poses]
            steps_m = [axis_step_m(first[pose].action) or 0.0 for pose in poses]
            prevs = [link.at(*first[pose].prev).frame if st else None for pose, st in zip(poses, steps_m)]
        finally:
            link.close()
        near = np.array([clearance(depth_values(v.depth, rs), rs) < 2 * rs.d_thresh for v in views], bool)
        keep = pick_near_share(near, near_share, rng) if len(views) else np.zeros(0, int)
        for i in keep:
            hw = views[i].frame.shape[:2]
            buf["rgb"].append(views[i].frame)
            buf["depth"].append(np.asarray(views[i].depth, np.float32))
            buf["pose"].append(poses[i])
            buf["prev_rgb"].append(views[i].frame if prevs[i] is None else prevs[i])
            buf["step_m"].append(steps_m[i])
            if len(buf["rgb"]) == SHARD:
                flush()
        per_arena.append({"arena": Path(f).name, "views": len(views), "near": int(near.sum()), "kept": len(keep),
                          "kept_near": int(near[keep].sum())})
        log(f"{Path(f).stem}: {len(pairs)} pairs, {len(views)} views, {int(near.sum())} near, kept {len(keep)}")
    flush()
    if hw is None:
        raise ValueError("the flights visited no views")
    h, w = hw
    n, n_near = sum(a["kept"] for a in per_arena), sum(a["kept_near"] for a in per_arena)
    settings = {"source": "flights", "arena_seed": seed, "arenas": per_arena, "policies": [s for s, _ in policies],
                "stepper_depth": depth, "flights": flights, "steps": steps, "free_poses": free_poses,
                "near": f"true clearance < 2 d_thresh ({2 * rs.d_thresh:g} scaled, navren)",
                "near_share": round(n_near / n, 4), "frame": f"wire JPEG q{WIRE_JPEG_QUALITY}",
                "command": "navren " + " ".join(sys.argv[1:])}
    write_manifest(out, shards, seed, w, h, settings)
    (out / "arenas.json").write_text(json.dumps(files, indent=1) + "\n")
    return settings
