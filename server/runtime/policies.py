"""Flight policies: `sl` (always forward), a scripted depth `expert`, `navren` (greedy Q) and
`reward-greedy` (the paper's reward maximised by trying every action in the sim).

A policy maps (RGB frame, metric depth, masked actions) to an action. The scripted ones
use the depth map only; the learned one chooses from the camera frame, its flight guard
(the `flight_guard` departure, server/rl/method.py) masks from the depth it estimates.
"""

import math

import numpy as np

from protocol import Action
from protocol.messages import FORWARD_STEP_M, LEARNED_ACTIONS, axis_step_m
from server.rl.frame_stack import FrameHistory
from server.rl.reward import DepthWindows, RewardSettings, depth_values, reward_from_windows


class StraightLine:
    """The SL baseline: always forward (the next allowed action when forward is masked)."""

    name = "sl"

    def act(self, frame: np.ndarray | None, depth: np.ndarray, mask: frozenset = frozenset()) -> Action:
        for a in (Action.forward, Action.left, Action.right):
            if a not in mask:
                return a
        return Action.forward


class ScriptedExpert:
    """Steers away from the nearest obstacle in the hull's path, seen in the depth map.

    Each pixel is back-projected with the camera's field of view; the ones inside a tube
    as wide and tall as the hull plus a margin are "in the path". If the nearest of them
    is beyond `clearance_m` the expert flies forward; otherwise it turns toward the side
    with more free space and keeps turning that way until the path is clear (hysteresis,
    so that it does not dither left-right in front of a wall).
    """

    name = "expert"

    # Defaults from a sweep over both arenas (5 starts each): a tube wider than the hull
    # (0.225 m half-width) keeps side walls far enough for the hull's corners to turn.
    def __init__(self, hfov_deg: float, vfov_deg: float, clearance_m: float = 0.6,
                 half_width_m: float = 0.42, half_height_m: float = 0.14, cap_m: float = 10.0):
        self.tan_h = math.tan(math.radians(hfov_deg) / 2)
        self.tan_v = math.tan(math.radians(vfov_deg) / 2)
        self.clearance, self.half_w, self.half_h, self.cap = clearance_m, half_width_m, half_height_m, cap_m
        self.turning: Action | None = None
        self._grid: tuple | None = None

    def _rays(self, shape):
        if self._grid is None or self._grid[0] != shape:
            h, w = shape
            u = ((np.arange(w) + 0.5) / w * 2 - 1) * self.tan_h
            v = ((np.arange(h) + 0.5) / h * 2 - 1) * self.tan_v
            self._grid = (shape, np.abs(u)[None, :], np.abs(v)[:, None])
        return self._grid[1], self._grid[2]

    def path_distance(self, depth: np.ndarray) -> float:
        au, av = self._rays(depth.shape)
        in_tube = (au * depth < self.half_w) & (av * depth < self.half_h)
        return float(depth[in_tube].min()) if in_tube.any() else math.inf

    def act(self, frame: np.ndarray | None, depth: np.ndarray, mask: frozenset = frozenset()) -> Action:
        if self.path_distance(depth) > self.clearance and Action.forward not in mask:
            self.turning = None
            return Action.forward
        if self.turning is None:
            d = np.clip(depth, 0.0, self.cap)
            half = d.shape[1] // 2
            self.turning = Action.left if d[:, :half].mean() >= d[:, -half:].mean() else Action.right
        if self.turning in mask:
            self.turning = Action.right if self.turning == Action.left else Action.left
        return self.turning


class GreedyQ:
    """NAVREN-RL's learned policy flown greedily: argmax over unmasked Q(s, a)."""

    name = "navren"

    def __init__(self, learner):
        self.learner = learner
        self.last: int | None = None  # the previous action (the learner may mask its reversal)
        k = getattr(learner.cfg, "frame_stack", 1)  # a learner-like policy without stacks reads one frame
        self.history = FrameHistory(k) if k > 1 else None  # one per flight: a flight is one path
        self._newest = None

    def seen(self, frame: np.ndarray, fresh: bool = False) -> None:
        """A view on the path it did not act on (a recovery's), or where a new path starts (`fresh`: the
        vehicle restarted): a frame stack holds it, as the store holds a session's."""
        if self.history is not None and (fresh or frame is not self._newest):
            self.history.push(frame, fresh)
            self._newest = frame

    def act(self, frame: np.ndarray, depth: np.ndarray | None, mask: frozenset = frozenset()) -> Action:
        masked = {LEARNED_ACTIONS.index(a) for a in mask if a in LEARNED_ACTIONS} | self.learner.reversal(self.last)
        if len(masked) == len(LEARNED_ACTIONS):  # boxed in (a guard, say): turning is the way out, forward is not
            masked -= {1, 2}
        if self.history is not None:
            self.seen(frame)
            frame = self.history.state()
        self.last = self.learner.greedy(frame, masked)
        return LEARNED_ACTIONS[self.last]


def guard_mask(w: DepthWindows, rs: RewardSettings) -> frozenset:
    """The actions the flight guard masks in a state whose windows are `w`.

    d_thresh in metres is where training's virtual crash fires. Forward is masked where any window
    would read one after the step (< d_thresh + FORWARD_STEP_M: the hull is wider than the centre
    window); a turn where the side it turns to already reads one. If that masks all three, the turn
    toward the more open side stays allowed.
    """
    thr = rs.d_thresh * rs.depth_cap_m * (1 + rs.alpha)
    masked = set()
    if min(w.d_l, w.d_c, w.d_r) < thr + FORWARD_STEP_M:
        masked.add(Action.forward)
    if w.d_l < thr:
        masked.add(Action.left)
    if w.d_r < thr:
        masked.add(Action.right)
    if len(masked) == 3:
        masked.discard(Action.left if w.d_l >= w.d_r else Action.right)
    return frozenset(masked)


class Guarded:
    """Any policy behind the flight guard (docs/architecture.md, "Flight guard"): opt-in, off in both methods.

    A greedy flight has no virtual crash to recover from, so the guard masks what training would have
    called one (guard_mask). `estimator` gives the guard's depth from the frame (server/depth/estimator.py);
    None reads the depth `act` is given (a flight's own estimate, or the sim's in evaluation).
    """

    def __init__(self, policy, rs: RewardSettings, estimator=None):
        self.policy, self.rs, self.estimator = policy, rs, estimator
        self.name = f"{policy.name}+guard"
        self.last: Action | None = None

    def _depth(self, frame: np.ndarray, depth: np.ndarray | None) -> np.ndarray:
        if self.estimator is None:
            if depth is None:
                raise ValueError("the flight guard needs a depth map: give it an estimator")
            return depth
        moved = getattr(self.estimator, "moved", None)
        if moved is not None:  # a motion-cue estimator: the camera's step since the last frame
            moved(axis_step_m(self.last))
        return self.estimator.estimate(frame)

    def act(self, frame: np.ndarray, depth: np.ndarray | None, mask: frozenset = frozenset()) -> Action:
        masked = frozenset(mask) | guard_mask(depth_values(self._depth(frame, depth), self.rs), self.rs)
        if masked >= set(LEARNED_ACTIONS):  # boxed in with the flight's own mask: turning is the way out
            masked = frozenset({Action.forward})
        self.last = self.policy.act(frame, depth, masked)
        return self.last

    def seen(self, frame: np.ndarray, fresh: bool = False) -> None:
        if (seen := getattr(self.policy, "seen", None)) is not None:
            seen(frame, fresh)


class RewardGreedy:
    """Greedy on Algorithm 1's one-step reward, each action tried in the sim first.

    No drone can fly this (it sees every action's outcome, with true depth): it measures
    what maximising the reward itself flies in an arena, i.e. a perfect learner of the
    immediate reward (γ = 0). A physical collision scores r_crash, as virtual crashes do,
    so it knows of glass that the reward alone cannot see. Ties go to forward.
    """

    name = "reward-greedy"

    def __init__(self, link, settings: RewardSettings | None = None, method: str | None = None):
        from server.rl.method import DEFAULT_METHOD, reward_settings

        if not hasattr(link, "preview"):
            raise ValueError("reward-greedy tries each action in the sim first: it needs the in-process env, not --bus")
        # The method's reward, as training's (NAVREN_REWARD__* applied): the MDP the learner is given.
        self.link, self.settings = link, settings or reward_settings(method or DEFAULT_METHOD)

    def values(self, depth: np.ndarray, mask: frozenset = frozenset()) -> dict[Action, float]:
        rs = self.settings
        w0 = depth_values(depth, rs)
        out = {}
        for a in LEARNED_ACTIONS:
            if a in mask:
                continue
            _, depth1, collided = self.link.preview(a)
            r = reward_from_windows(w0, a, depth_values(depth1, rs), rs)
            out[a] = rs.r_crash if collided or r.crashed else r.value
        return out

    def act(self, frame: np.ndarray | None, depth: np.ndarray, mask: frozenset = frozenset()) -> Action:
        v = self.values(depth, mask)
        return max(v, key=v.get) if v else Action.forward  # max keeps the first of equals: forward


def make_policy(name: str, hfov_deg: float, vfov_deg: float, cap_m: float = 10.0, checkpoint: str | None = None,
                guard: RewardSettings | None = None):
    """`guard`: the reward settings of a flight guard (None: none); it reads the flight's own depth."""
    if name == "sl":
        policy = StraightLine()
    elif name == "expert":
        policy = ScriptedExpert(hfov_deg, vfov_deg, cap_m=cap_m)
    elif name == "navren":
        if not checkpoint:
            raise ValueError("the navren policy needs --checkpoint (a trained learner checkpoint)")
        from server.rl.learner import Learner
        from server.rl.checkpoint_files import resolve_learner

        policy = GreedyQ(Learner.load(resolve_learner(checkpoint)))
    else:
        raise ValueError(f"unknown policy {name!r}; choose sl, expert or navren")
    return policy if guard is None else Guarded(policy, guard)
