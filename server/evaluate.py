"""Greedy flights from each arena start (DESIGN §7), in process on the Gymnasium env.

A flight ends at a collision, at the stuck rule (10 consecutive actions without a forward
move) or at the step cap. Safe flight is the mean distance over the starts.
"""

from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np

from protocol import Action
from protocol.messages import LEARNED_ACTIONS

ENV_ID = "sim_client:navren/Arena-v0"


@dataclass
class FlightResult:
    start: int
    distance_m: float
    steps: int
    end: str  # collision | stuck | cap
    trajectory: list[tuple[float, float]]


def fly(env, policy, start: int, seed: int, max_steps: int = 1000, stuck_after: int = 10) -> FlightResult:
    frame, info = env.reset(seed=seed, options={"start": start})
    traj = [info["pose"][:2]]
    no_forward, end = 0, "cap"
    for step in range(1, max_steps + 1):
        a = policy.act(frame, info["depth"])
        frame, _, terminated, _, info = env.step(LEARNED_ACTIONS.index(a))
        traj.append(info["pose"][:2])
        no_forward = 0 if a == Action.forward else no_forward + 1
        if terminated:
            end = "collision"
            break
        if no_forward >= stuck_after:
            end = "stuck"
            break
    return FlightResult(start, round(float(info["distance_m"]), 3), step, end, [tuple(map(float, p)) for p in traj])


def evaluate(arena: str, make_policy, seed: int = 0, max_steps: int = 1000) -> dict:
    """`make_policy(env)` gives a fresh policy per flight (scripted ones keep hysteresis state)."""
    env = gym.make(ENV_ID, arena=arena, max_steps=10**9)
    try:
        flights = [fly(env, make_policy(env), i, seed + i, max_steps) for i in range(len(env.unwrapped.world.arena.starts))]
    finally:
        env.close()
    d = np.array([f.distance_m for f in flights])
    return {"safe_flight_mean": round(float(d.mean()), 3), "safe_flight_std": round(float(d.std()), 3),
            "total_m": round(float(d.sum()), 3), "per_start": [asdict(f) for f in flights]}
