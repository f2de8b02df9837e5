"""Greedy flights from each arena start and from seeded random free poses (docs/architecture.md,
"Evaluation"), in process or over the bus.

A flight ends at a collision, at the stuck rule (10 consecutive actions without a forward move)
or at the step cap: it has no virtual crash and no recovery, so the stepper
(server/runtime/stepper.py) flies it without a reward. Its distance is Step.forward_m: the ground covered by
forward moves that ended without contact (from the sim's pose). Safe flight is the mean distance over all flights (the
starts and the random poses, times the repeats); total distance is the sum over the arena's fixed
starts alone (the paper's Table II), averaged over the repeats.

Two links fly the same flights: `eval_link` (the Gymnasium env in this process) and a bus
VehicleLink to a sim run with `--stay-on-collision`; both give the same numbers for the same
seed, as every observation goes through the wire codec. The frames are the ones training acts
on: JPEG at the wire's quality unless `frame_encoding="rgb8"`.
"""

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from protocol import Action
from protocol.codec import FRAME_ENCODINGS, WIRE_JPEG_QUALITY
from server.defaults import EVAL_SEED, MAX_STEPS, RANDOM_POSES, STUCK_AFTER  # noqa: F401 - RANDOM_POSES re-exported
from server.depth.estimator import make_estimator
from server.runtime.sim_link import ENV_ID, SimLink  # noqa: F401 - ENV_ID: the baselines' env id, re-exported
from server.runtime.stepper import Stepper

SEED_STRIDE = 1000  # flight j of repeat k uses seed + SEED_STRIDE k + j


@dataclass
class FlightResult:
    start: int | None  # the arena start, or None at a random free pose
    seed: int  # the flight's noise seed
    distance_m: float
    steps: int
    end: str  # collision | stuck | cap
    trajectory: list[tuple[float, float]] = field(repr=False)
    pose_seed: int | None = None  # the seed the sim drew the random free pose from


def flight_plan(n_starts: int, random_poses: int, seeds: int, seed: int) -> list[tuple[int | None, int | None, int]]:
    """(start, pose seed, noise seed) of every flight: each repeat flies the fixed starts, then the
    random free poses. A pure function of the evaluation seed, so every method flies the same
    poses (the sim draws a pose from its seed and the arena alone: sim_client/free_pose.py)."""
    if random_poses < 0 or seeds < 1 or seed < 0:
        raise ValueError(f"random poses must be ≥ 0, seeds ≥ 1 and the seed ≥ 0 (got {random_poses}, {seeds}, {seed})")
    if n_starts + random_poses > SEED_STRIDE:
        raise ValueError(f"at most {SEED_STRIDE - n_starts} random poses per repeat (asked for {random_poses})")
    plan = []
    for k in range(seeds):
        base = seed + SEED_STRIDE * k
        plan += [(i, None, base + i) for i in range(n_starts)]
        plan += [(None, base + j, base + j) for j in range(n_starts, n_starts + random_poses)]
    return plan


def eval_link(arena: str, sim: dict | None = None, frame_encoding: str = "jpeg") -> SimLink:
    """The in-process sim as evaluation flies it: the wire's frames, the vehicle stays where it hit."""
    if frame_encoding not in FRAME_ENCODINGS:
        raise ValueError(f"frame encoding {frame_encoding!r}: choose one of {', '.join(FRAME_ENCODINGS)}")
    return SimLink(arena, frame_encoding=frame_encoding, jpeg_quality=WIRE_JPEG_QUALITY, stay_on_collision=True, sim=sim)


def fly(link, policy, start: int | None, seed: int, max_steps: int = MAX_STEPS, stuck_after: int = STUCK_AFTER,
        pose_seed: int | None = None) -> FlightResult:
    """One greedy flight from arena start `start`, or from the free pose the sim draws from `pose_seed`."""
    if (start is None) == (pose_seed is None):
        raise ValueError("a flight starts at an arena start or at a random free pose: give one of start and pose_seed")
    sp = Stepper(link, make_estimator("oracle"), reward=None)  # the policies read the sim's depth
    if pose_seed is None:
        obs = sp.reset(start, seed)
    else:  # the sim draws the pose: it knows the arena's geometry
        link.reset(seed=seed, free_pose_seed=pose_seed)
        obs = sp.observe()
    traj = [(obs.pose.x, obs.pose.y)]
    dist, no_forward, end, step = 0.0, 0, "cap", 0
    for step in range(1, max_steps + 1):  # noqa: B007 - the step it ends at is the result
        a = policy.act(sp.obs.frame, sp.obs.depth)
        st = sp.step(a)
        nxt = st.obs
        dist += st.forward_m  # distance flown, as every count measures it (server/runtime/stepper.py)
        traj.append((nxt.pose.x, nxt.pose.y))
        no_forward = 0 if a == Action.forward else no_forward + 1
        if nxt.collided:
            end = "collision"
            break
        if no_forward >= stuck_after:
            end = "stuck"
            break
    return FlightResult(start, seed, round(dist, 3), step, end, [(round(x, 3), round(y, 3)) for x, y in traj],
                        pose_seed)


def summarize(flights: list[FlightResult], n_starts: int) -> dict:
    """Safe flight over every flight; total over the fixed starts (one sum per repeat, averaged)."""
    d = np.array([f.distance_m for f in flights])
    fixed = np.array([f.distance_m for f in flights if f.pose_seed is None])
    if not len(fixed) or len(fixed) % n_starts:
        raise ValueError(f"{len(fixed)} flights from fixed starts are not whole repeats of the {n_starts} starts")
    totals = fixed.reshape(-1, n_starts).sum(axis=1)  # one row per repeat
    return {"safe_flight_mean": round(float(d.mean()), 3), "safe_flight_std": round(float(d.std()), 3),
            "total_mean": round(float(totals.mean()), 3), "flights": len(flights), "seeds": len(totals),
            "random_poses": (len(d) - len(fixed)) // len(totals), "per_start": [asdict(f) for f in flights]}


def evaluate_link(link, make_policy: Callable, seeds: int = 1, seed: int = EVAL_SEED, max_steps: int = MAX_STEPS,
                  stuck_after: int = STUCK_AFTER, progress=None, random_poses: int = 0) -> dict:
    """Flies `flight_plan`; `make_policy(link)` gives a fresh policy per flight (scripted ones keep
    hysteresis state)."""
    flights, n_starts = [], link.info.starts
    for start, pose_seed, s in flight_plan(n_starts, random_poses, seeds, seed):
        flights.append(fly(link, make_policy(link), start, s, max_steps, stuck_after, pose_seed))
        if progress is not None:
            progress(flights[-1])
    return summarize(flights, n_starts)


def evaluate(arena: str, make_policy: Callable, seed: int = EVAL_SEED, max_steps: int = MAX_STEPS, seeds: int = 1,
             random_poses: int = 0) -> dict:
    """In process on the Gymnasium env."""
    link = eval_link(arena)
    try:
        return evaluate_link(link, make_policy, seeds, seed, max_steps, random_poses=random_poses)
    finally:
        link.close()
