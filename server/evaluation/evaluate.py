"""Greedy flights from each arena start (docs/architecture.md, "Evaluation"), in process or over the bus.

A flight ends at a collision, at the stuck rule (10 consecutive actions without a forward
move) or at the step cap: it has no virtual crash and no recovery, so the stepper
(server/runtime/stepper.py) flies it without a reward. Its distance is the ground covered by forward
moves (from the sim's pose). Safe flight is the mean distance over all flights (starts × seeds);
total distance is the sum over the starts, averaged over the seeds.

Two links fly the same flights: `eval_link` (the Gymnasium env in this process) and a bus
VehicleLink to a sim run with `--encoding rgb8 --stay-on-collision`; both give the same numbers
for the same seed, as every observation goes through the wire codec.
"""

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from protocol import Action
from server.depth.estimator import make_estimator
from server.runtime.sim_link import ENV_ID, SimLink  # noqa: F401 - ENV_ID: the baselines' env id, re-exported
from server.runtime.stepper import Stepper


@dataclass
class FlightResult:
    start: int
    seed: int
    distance_m: float
    steps: int
    end: str  # collision | stuck | cap
    trajectory: list[tuple[float, float]] = field(repr=False)


def eval_link(arena: str, sim: dict | None = None) -> SimLink:
    """The in-process sim as evaluation flies it: raw frames, the vehicle stays where it hit."""
    return SimLink(arena, frame_encoding="rgb8", stay_on_collision=True, sim=sim)


def fly(link, policy, start: int, seed: int, max_steps: int = 1000, stuck_after: int = 10) -> FlightResult:
    sp = Stepper(link, make_estimator("oracle"), reward=None)  # the policies read the sim's depth
    obs = sp.reset(start, seed)
    pose = (obs.pose.x, obs.pose.y)
    traj = [pose]
    dist, no_forward, end, step = 0.0, 0, "cap", 0
    for step in range(1, max_steps + 1):  # noqa: B007 - the step it ends at is the result
        a = policy.act(sp.obs.frame, sp.obs.depth)
        nxt = sp.step(a).obs
        new = (nxt.pose.x, nxt.pose.y)
        if a == Action.forward:
            dist += math.hypot(new[0] - pose[0], new[1] - pose[1])
        pose = new
        traj.append(pose)
        no_forward = 0 if a == Action.forward else no_forward + 1
        if nxt.collided:
            end = "collision"
            break
        if no_forward >= stuck_after:
            end = "stuck"
            break
    return FlightResult(start, seed, round(dist, 3), step, end, [(round(x, 3), round(y, 3)) for x, y in traj])


def summarize(flights: list[FlightResult], n_starts: int) -> dict:
    d = np.array([f.distance_m for f in flights])
    totals = d.reshape(-1, n_starts).sum(axis=1)  # one row per seed
    return {"safe_flight_mean": round(float(d.mean()), 3), "safe_flight_std": round(float(d.std()), 3),
            "total_mean": round(float(totals.mean()), 3), "flights": len(flights), "seeds": len(totals),
            "per_start": [asdict(f) for f in flights]}


def evaluate_link(link, make_policy: Callable, seeds: int = 1, seed: int = 0, max_steps: int = 1000,
                  stuck_after: int = 10, progress=None) -> dict:
    """Flies every start once per seed; `make_policy(link)` gives a fresh policy per flight
    (scripted ones keep hysteresis state). Flight k of start i uses seed + 1000 k + i."""
    flights, n_starts = [], link.info.starts
    for k in range(seeds):
        for i in range(n_starts):
            flights.append(fly(link, make_policy(link), i, seed + 1000 * k + i, max_steps, stuck_after))
            if progress is not None:
                progress(flights[-1])
    return summarize(flights, n_starts)


def evaluate(arena: str, make_policy: Callable, seed: int = 0, max_steps: int = 1000, seeds: int = 1) -> dict:
    """In process on the Gymnasium env."""
    link = eval_link(arena)
    try:
        return evaluate_link(link, make_policy, seeds, seed, max_steps)
    finally:
        link.close()
