"""Greedy flights from each arena start (DESIGN §7), in process or over the bus.

A flight ends at a collision, at the stuck rule (10 consecutive actions without a forward
move) or at the step cap. Its distance is the ground covered by forward moves (from the
sim's pose). Safe flight is the mean distance over all flights (starts × seeds); total
distance is the sum over the starts, averaged over the seeds.

Two links fly the same flights: `EnvLink` steps the Gymnasium env in this process, `BusLink`
commands a sim vehicle over Zenoh. The sim then sends frames as rgb8 and depth as u16 mm;
`EnvLink` rounds depth to mm too, so that both give the same numbers for the same seed.
"""

import math
import uuid
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import gymnasium as gym
import numpy as np

from protocol import Action
from protocol.messages import LEARNED_ACTIONS

ENV_ID = "sim_client:navren/Arena-v0"
FlightView = tuple[np.ndarray, np.ndarray, bool, tuple[float, float, float]]  # frame, depth, collided, (x, y, yaw)


@dataclass
class FlightResult:
    start: int
    seed: int
    distance_m: float
    steps: int
    end: str  # collision | stuck | cap
    trajectory: list[tuple[float, float]] = field(repr=False)


def _mm(depth: np.ndarray) -> np.ndarray:
    return (np.round(np.clip(depth, 0, 65.535) * 1000) / 1000).astype(np.float32)


class EnvLink:
    """The Gymnasium env in this process (the sim world, no bus)."""

    def __init__(self, arena: str, sim: dict | None = None):
        self.env = gym.make(ENV_ID, arena=arena, settings=sim, max_steps=10**9)
        w = self.env.unwrapped.world
        self.n_starts, self.hfov_deg, self.vfov_deg = len(w.arena.starts), w.hfov_deg, w.vfov_deg

    def _view(self, frame, info, collided=False) -> FlightView:
        x, y, _, yaw = info["pose"]
        return frame, _mm(info["depth"]), collided, (x, y, yaw)

    def reset(self, start: int, seed: int) -> FlightView:
        return self._view(*self.env.reset(seed=seed, options={"start": start}))

    def step(self, action: Action) -> FlightView:
        frame, _, terminated, _, info = self.env.step(LEARNED_ACTIONS.index(action))
        return self._view(frame, info, bool(terminated))

    def preview(self, action: Action) -> tuple[np.ndarray, np.ndarray, bool]:
        """(frame, depth, collided) after `action`, without taking it (the env restores its state)."""
        frame, depth, collided = self.env.unwrapped.preview(LEARNED_ACTIONS.index(action))
        return frame, _mm(depth), collided

    def close(self) -> None:
        self.env.close()


class BusLink:
    """A sim vehicle over Zenoh (it must run with `--encoding rgb8 --stay-on-collision`)."""

    def __init__(self, zsession, bus, vehicle: str):
        from server.link import VehicleLink, query_info

        self.zs, self.bus, self.vid = zsession, bus, vehicle
        info = query_info(zsession, bus, vehicle)
        if info.kind != "sim":
            raise ValueError(f"vehicle {vehicle} is a {info.kind}; evaluation resets need a sim vehicle")
        self.n_starts, self.hfov_deg, self.vfov_deg = info.starts, info.hfov_deg, info.vfov_deg
        self.link = VehicleLink(zsession, bus, vehicle, f"eval-{uuid.uuid4().hex[:8]}",
                                camera=(info.camera_width, info.camera_height))
        self.last = None

    def _view(self, obs) -> FlightView:
        p = obs.pose
        return obs.frame, obs.depth, bool(obs.collided), (p.x, p.y, p.yaw_deg)

    def reset(self, start: int, seed: int) -> FlightView:
        from server.link import reset_vehicle

        reset_vehicle(self.zs, self.bus, self.vid, start=start, seed=seed)
        self.last = self.link.request(Action.observe, self.last)
        return self._view(self.last)

    def step(self, action: Action) -> FlightView:
        self.last = self.link.request(action, self.last)
        return self._view(self.last)

    def close(self) -> None:
        self.link.close()


def fly(link, policy, start: int, seed: int, max_steps: int = 1000, stuck_after: int = 10) -> FlightResult:
    frame, depth, _, pose = link.reset(start, seed)
    traj = [pose[:2]]
    dist, no_forward, end, step = 0.0, 0, "cap", 0
    for step in range(1, max_steps + 1):
        a = policy.act(frame, depth)
        frame, depth, collided, new = link.step(a)
        if a == Action.forward:
            dist += math.hypot(new[0] - pose[0], new[1] - pose[1])
        pose = new
        traj.append(pose[:2])
        no_forward = 0 if a == Action.forward else no_forward + 1
        if collided:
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
    flights = []
    for k in range(seeds):
        for i in range(link.n_starts):
            flights.append(fly(link, make_policy(link), i, seed + 1000 * k + i, max_steps, stuck_after))
            if progress is not None:
                progress(flights[-1])
    return summarize(flights, link.n_starts)


def evaluate(arena: str, make_policy: Callable, seed: int = 0, max_steps: int = 1000, seeds: int = 1) -> dict:
    """In process on the Gymnasium env."""
    link = EnvLink(arena)
    try:
        return evaluate_link(link, make_policy, seeds, seed, max_steps)
    finally:
        link.close()
