"""Flying and rendering the depth flight-pose set (its format: server/depth/flight_set.py).

Flights of the scripted expert and of trained NAVREN-RL policies, on oracle depth, with the virtual
crashes and recoveries of Algorithm 2, are recorded as pose pairs; at scoring time the sim renders each
pair's views through the Gymnasium registry and the wire codec, as a flight sees them.

    navren depth poses --out server/depth/flight_set [--navren hallway=CKPT ...]
"""

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from protocol import Action, Observation
from protocol.codec import WIRE_JPEG_QUALITY
from server.depth.flight_set import FIELDS, SHIPPED_ARENAS, UNSEEN_SEED, VERSION, ArenaPoses, PosePair
from server.rl.method import reward_settings
from server.runtime.sim_link import SimLink
from server.runtime.stepper import Stepper


def _xyyaw(obs: Observation) -> tuple[float, float, float]:
    return round(obs.pose.x, 4), round(obs.pose.y, 4), round(obs.pose.yaw_deg, 3)


def fly_pairs(arena: str, make_policy, source: str, flights: int, steps: int, seed: int,
              depth: str = "oracle", depth_model: str | None = None, free_poses: int = 0) -> list[PosePair]:
    """Flights from every start (and from `free_poses` random free poses per round) as training flies
    them (virtual crash → recovery), with `depth` the estimator the stepper's reward reads (the
    flight-pose set: oracle; depth training data: the estimator a policy flies on, so that its
    misses lead where they lead). A flight ends at a contact, after 10 moves without a forward one,
    or after `steps` moves. `near` is the stepper's clearance within 2 d_thresh."""
    from server.depth.estimator import make_estimator

    link = SimLink(arena, frame_encoding="rgb8", stay_on_collision=True)
    pairs: list[PosePair] = []
    rs = reward_settings("navren")
    shared = None if depth in ("oracle", "motion") else make_estimator(depth, depth_model)

    def keep(st) -> None:
        if not st.collided:
            near = st.reward.clearance < 2 * rs.d_thresh
            pairs.append(PosePair(source, _xyyaw(st.s), st.action, _xyyaw(st.obs), near, st.reward.crashed))

    try:
        for k in range(flights):
            origins = [(start, None) for start in range(link.info.starts)]
            origins += [(None, seed + 1000 * k + j) for j in range(free_poses)]
            for i, (start, pose_seed) in enumerate(origins):
                policy = make_policy(link)
                sp = Stepper(link, shared or make_estimator(depth, depth_model), rs)
                if pose_seed is None:
                    sp.reset(start, seed + 1000 * k + i)
                else:  # the sim draws the pose: it knows the arena's geometry
                    link.reset(seed=seed + 1000 * k + i, free_pose_seed=pose_seed)
                    sp.observe()
                idle = 0
                for _ in range(steps):
                    st = sp.step(policy.act(sp.obs.frame, sp.obs.depth, sp.mask))
                    keep(st)
                    idle = 0 if st.action == Action.forward else idle + 1
                    if st.collided or idle >= 10:
                        break
                    if st.reward.crashed and sp.recover(st.action, on_step=keep).collision is not None:
                        break
    finally:
        link.close()
    return pairs


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).parent).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _pick(pairs: list[PosePair], per_arena: int, crash_share: float, rng) -> list[int]:
    """Indices of `per_arena` pairs: `crash_share` of them crash states (clearance below d_thresh),
    at least half near views (crash states are near), the rest any; each where the flights had as many."""
    pick: list[int] = []
    crash = [i for i, p in enumerate(pairs) if p.crash]
    if k := min(round(crash_share * per_arena), len(crash)):
        pick += rng.choice(crash, k, replace=False).tolist()
    taken = set(pick)
    near = [i for i, p in enumerate(pairs) if p.near and i not in taken]
    if near:
        pick += rng.choice(near, min(max(0, per_arena // 2 - len(pick)), len(near)), replace=False).tolist()
    taken = set(pick)
    rest = [i for i in range(len(pairs)) if i not in taken]
    return sorted(pick + rng.choice(rest, min(per_arena - len(pick), len(rest)), replace=False).tolist())


def record_set(out: Path, navren: dict[str, str], per_arena: int = 300, flights: int = 2, steps: int = 150,
               unseen: int = 3, seed: int = 0, crash_share: float = 0.0, free_poses: int = 0) -> dict:
    """Writes `out/poses.json` and `out/arenas/*.json`: per arena, `per_arena` pairs drawn at random
    from the expert's flights and, where `navren` names a checkpoint for the arena (or `*`), its flights
    (from every start and `free_poses` random free poses a round); at least `crash_share` of them crash
    states and half near views (where the flights had as many), so that crash calls are many."""
    from server.evaluation.methods import policy_factory

    out.mkdir(parents=True, exist_ok=True)
    made = subprocess.run([sys.executable, "-m", "sim_client.random_arenas", "--out", str(out / "arenas"),
                           "--n", str(unseen), "--seed", str(UNSEEN_SEED)], capture_output=True, text=True)
    if made.returncode:
        raise ValueError(f"writing the procedural arenas failed: {made.stderr.strip()[-500:]}")
    files = [Path(line).relative_to(out).as_posix() for line in made.stdout.split()]
    rng, arenas = np.random.default_rng(seed), []
    for arena in [*SHIPPED_ARENAS, *files]:
        where = arena if arena in SHIPPED_ARENAS else str(out / arena)
        name = Path(arena).stem
        pairs = fly_pairs(where, policy_factory("expert"), "expert", flights, steps, seed, free_poses=free_poses)
        ckpt = navren.get(name) or navren.get("*")
        if ckpt:
            pairs += fly_pairs(where, policy_factory("navren", ckpt), "navren", flights, steps, seed,
                               free_poses=free_poses)
        pick = _pick(pairs, per_arena, crash_share, rng)
        arenas.append({"name": name, "arena": arena, "unseen": arena not in SHIPPED_ARENAS, "flown": len(pairs),
                       "near_flown": sum(p.near for p in pairs), "crash_flown": sum(p.crash for p in pairs),
                       "pairs": [[p.source, *p.prev, p.action.value, *p.pose, p.near] for p in (pairs[i] for i in pick)]})
    doc = {"version": VERSION, "commit": _commit(), "command": "navren " + " ".join(sys.argv[1:]),
           "navren_checkpoints": navren, "per_arena": per_arena, "flights": flights, "steps": steps, "seed": seed,
           "crash_share": crash_share, "free_poses": free_poses,
           "pair": list(FIELDS), "arenas": arenas}
    (out / "poses.json").write_text(json.dumps(doc, indent=1) + "\n")
    return doc


def render_pairs(arena: ArenaPoses) -> Iterator[tuple[PosePair, Observation, Observation]]:
    """(pair, view before the move, view after it), each as a bus server decodes it (the wire's JPEG)."""
    link = SimLink(arena.arena, frame_encoding="jpeg", jpeg_quality=WIRE_JPEG_QUALITY)
    try:
        for p in arena.pairs:
            yield p, link.at(*p.prev), link.at(*p.pose)
    finally:
        link.close()
