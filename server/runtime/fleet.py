"""A session's vehicles (docs/architecture.md, "A fleet"): each one's own stepper, episode, crash mask
and recovery, and the depth of the vehicles that are waiting estimated in one batch.

Every vehicle feeds the session's one replay and one learner (server/runtime/session.py). A tick sends
each flying vehicle its move before waiting for any answer, so that N vehicles move at once; the
answers are then taken in the vehicles' fixed order, which is what makes a lock-step fleet one
session for a seed. One vehicle is today's session: the same calls in the same order.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from protocol import Observation
from server.rl.frame_stack import FrameHistory
from server.runtime.link import Link, VehicleLost
from server.runtime.stepper import Stepper


@dataclass(eq=False)
class VehicleRun:
    """One vehicle of a session: what its stepper does not keep (the store's id of its observation,
    its episode and that episode's running totals, and whether it is away)."""
    link: Link
    stepper: Stepper
    episode: int
    s_id: int | None = None  # the store's id of the stepper's current observation
    last: int | None = None  # the previous learned action (no_reversal masks its opposite turn)
    ret: float = 0.0
    length: int = 0
    dist: float = 0.0
    away: VehicleLost | None = None  # why it stopped answering (None: flying)
    seen: int = 0  # the link's arrivals when it last answered: it is back once they grow past them
    path_id: int | None = None  # the last view stored on its path (the next one's prev; None: a reset)
    history: FrameHistory | None = None  # its last k views, with a frame stack (server/rl/frame_stack.py)

    @property
    def vid(self) -> str:
        return self.link.vid

    def left(self, why: VehicleLost) -> None:
        """It stopped answering: skipped until it arrives anew (its liveliness token declared again), so
        that the others never wait on a vehicle that is still gone."""
        self.away = why

    def back(self) -> Observation | None:
        """Its view if it has come back (a new episode starts there), else None."""
        if self.link.arrivals <= self.seen or not self.link.present.is_set():
            return None
        try:
            obs = self.stepper.observe()
        except VehicleLost:
            return None
        self.away, self.seen = None, self.link.arrivals
        return obs

    def receive(self) -> Observation:
        """The answer to the move sent (the stepper's), noting that the vehicle answered."""
        obs = self.stepper.receive()
        self.seen = self.link.arrivals
        return obs


def estimators(n: int, given, make: Callable[[], object]) -> list:
    """One estimator per vehicle: a stateless one (no `moved`) is shared, so that a tick can batch it;
    one that keeps the last frame (the motion cue, two frames) is each vehicle's own."""
    if getattr(given, "moved", None) is None:
        return [given] * n
    return [given, *(make() for _ in range(n - 1))]


def batched_depth(runs: Sequence[VehicleRun], raws: Sequence[Observation]) -> list[np.ndarray | None]:
    """The depth of each answer, those of one shared estimator in one call (`estimate_many`); None where
    the vehicle's own estimator reads it as the stepper completes the step (it keeps state)."""
    out: list[np.ndarray | None] = [None] * len(raws)
    groups: dict[int, list[int]] = {}
    for i, run in enumerate(runs):
        if getattr(run.stepper.depth, "estimate_many", None) is not None \
                and getattr(run.stepper.depth, "moved", None) is None:
            groups.setdefault(id(run.stepper.depth), []).append(i)
    for idx in groups.values():
        if len(idx) < 2:
            continue
        depth = runs[idx[0]].stepper.depth
        for i, d in zip(idx, depth.estimate_many([raws[i].frame for i in idx], [raws[i].depth for i in idx])):
            out[i] = d
    return out
