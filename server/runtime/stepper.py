"""The one loop of Algorithm 2 for one vehicle (docs/architecture.md, "One training step").

Training (server/runtime/session.py), `navren server` flights (server/runtime/policy_flight.py) and evaluation
(server/evaluation/greedy_flights.py) all fly through a Stepper, over any Link (server/runtime/link.py):

    s ──a──▶ s′, its depth estimated ──▶ r = f_r(s, a, s′)                       (Algorithm 1)
    a virtual crash (clearance of s′ < d_thresh) ──▶ recover: the opposite action until the
        clearance is ≥ d_recover; the next episode starts there, the crash action masked (§IV-C)

A contact the sim reports (glass the camera cannot see) restarts the vehicle elsewhere: the
episode ends, with no recovery. What a caller does with each step (store, log, count) is its own.
"""

import json
import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

from protocol import Action, Observation
from protocol.messages import axis_step_m
from server.defaults import MAX_RECOVER_STEPS
from server.runtime.link import Link, VehicleLost, VehicleNotExecuting
from server.rl.reward import D_RECOVER, DepthWindows, Reward, RewardSettings, clearance, depth_values, reward_from_windows

log = logging.getLogger("navren.stepper")

OPPOSITE = {Action.forward: Action.backward, Action.left: Action.right, Action.right: Action.left}


@dataclass
class Step:
    s: Observation
    action: Action
    obs: Observation  # s′, its depth the estimator's
    windows: DepthWindows | None  # of s′ (None without a reward)
    reward: Reward | None  # f_r(s, a, s′) (None without reward settings: evaluation scores distance)

    @property
    def collided(self) -> bool:
        return bool(self.obs.collided)

    @property
    def forward_m(self) -> float:
        """Distance flown, the one definition every count uses (evaluation, a session's episodes, `navren
        server`): the ground a forward move covered without contact, from the sim's evaluation-only pose.
        Turns, recovery moves, a move that hit something and a vehicle without a pose add nothing."""
        if self.action != Action.forward or self.collided or self.s is None or self.s.pose is None \
                or self.obs.pose is None:
            return 0.0
        return math.hypot(self.obs.pose.x - self.s.pose.x, self.obs.pose.y - self.s.pose.y)


@dataclass
class Recovery:
    steps: list[Step]  # the opposite moves flown, each state s_i of the §IV-D.b aggregation
    gave_up: bool = False  # max_recover_steps flown and the clearance still short of d_recover
    collision: Step | None = None  # a recovery move hit something: the vehicle restarted elsewhere
    cut: bool = False  # stopped, or out of step budget, before it finished


class Stepper:
    """`depth`: an estimator (server/depth/estimator.py); `reward`: None flies without scoring."""

    def __init__(self, link: Link, depth, reward: RewardSettings | None, d_recover: float = D_RECOVER,
                 max_recover_steps: int = MAX_RECOVER_STEPS):
        self.link, self.depth, self.rs = link, depth, reward
        self.d_recover, self.max_recover_steps = d_recover, max_recover_steps
        self.obs: Observation | None = None  # s: the newest observation
        self.windows: DepthWindows | None = None
        self.mask: frozenset = frozenset()  # actions the next choice may not take

    def observe(self) -> Observation:
        """s: the vehicle's view where it is (an episode starts here, nothing masked)."""
        obs = self._request(Action.observe)
        self._here(obs, frozenset())
        return obs

    def reset(self, start: int | None = None, seed: int | None = None, **where) -> Observation:
        """A sim vehicle at an arena start (evaluation), or where `where` says (the link's reset)."""
        obs = self._estimated(self.link.reset(start, seed, **where))
        self._here(obs, frozenset())
        return obs

    def step(self, action: Action) -> Step:
        self.send(action)
        return self.complete(self.receive())

    # A step in three parts, so that a fleet (server/runtime/fleet.py) can send every vehicle its move
    # before waiting for any answer, and estimate the depth of all the answers in one batch.
    def send(self, action: Action) -> None:
        """Sends the move and returns while the vehicle executes it (a link without `publish` moves on
        `receive`)."""
        publish = getattr(self.link, "publish", None)
        self._sent = (self.obs, action, publish is not None)
        if publish is not None:
            publish(action, self.obs)

    def receive(self) -> Observation:
        """The vehicle's answer to the move sent, its depth not yet estimated."""
        s, action, published = self._sent
        return self.link.reply() if published else self.link.request(action, s)

    def complete(self, raw: Observation, depth=None) -> Step:
        """The step the answer makes: its depth (`depth` if estimated already, in a batch), the reward."""
        s, action, _ = self._sent
        nxt = self._estimated(raw, action, depth)
        if self.rs is None:
            step = Step(s, action, nxt, None, None)
        else:
            w = depth_values(nxt.depth, self.rs)
            step = Step(s, action, nxt, w, reward_from_windows(self.windows, action, w, self.rs))
        self._here(nxt, frozenset(), step.windows)
        return step

    def recover(self, crash_action: Action, on_step: Callable[[Step], None] | None = None,
                stop: threading.Event | None = None, budget: int | None = None) -> Recovery:
        """The opposite of `crash_action` until the clearance is ≥ d_recover (at most
        max_recover_steps); then the crash action is masked at the first choice."""
        back, steps = OPPOSITE[crash_action], []
        while len(steps) < self.max_recover_steps and clearance(self.windows, self.rs) < self.d_recover:
            if (stop is not None and stop.is_set()) or (budget is not None and len(steps) >= budget):
                return Recovery(steps, cut=True)
            step = self.step(back)
            if step.collided:
                return Recovery(steps, collision=step)
            steps.append(step)
            if on_step is not None:
                on_step(step)
        self.mask = frozenset({crash_action})
        return Recovery(steps, gave_up=clearance(self.windows, self.rs) < self.d_recover)

    def wait_back(self, why: VehicleLost, stop: threading.Event, tick: Callable[[], None],
                  who: str) -> Observation | None:
        """After VehicleLost: until the vehicle answers again (a new episode starts where it is).
        `tick()` runs about once a second meanwhile (a `waiting` status). None if stopped."""
        log.warning(json.dumps({"event": "waiting", "who": who, "vehicle": self.link.vid, "why": str(why)}))
        # A vehicle that does not execute answers all the same: wait for it to come back anew.
        arrivals = self.link.arrivals if isinstance(why, VehicleNotExecuting) else -1
        while not stop.is_set():
            tick()
            if self.link.arrivals > arrivals and self.link.present.wait(1.0):
                try:
                    obs = self.observe()
                except VehicleLost as e:
                    log.info("%s: still waiting for %s: %s", who, self.link.vid, e)
                    continue
                log.info(json.dumps({"event": "vehicle back", "who": who, "vehicle": self.link.vid}))
                return obs
            stop.wait(1.0)
        return None

    def _here(self, obs: Observation, mask: frozenset, windows: DepthWindows | None = None) -> None:
        self.obs, self.mask = obs, mask
        self.windows = windows if windows is not None or self.rs is None else depth_values(obs.depth, self.rs)

    def _request(self, action: Action, last: Observation | None = None) -> Observation:
        return self._estimated(self.link.request(action, last), action)

    def _estimated(self, obs: Observation, action: Action | None = None, depth=None) -> Observation:
        moved = getattr(self.depth, "moved", None)
        if moved is not None:  # a motion-cue estimator: the camera's known step since its last frame
            moved(axis_step_m(action))
        # From here on `obs.depth` is the selected estimator's output (for oracle, the sim's).
        obs.depth = self.depth.estimate(obs.frame, obs.depth) if depth is None else depth
        return obs
