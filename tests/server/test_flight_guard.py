"""The flight guard (server/runtime/policies.py Guarded): what it masks, on hand-computed windows and in the sim."""

from types import SimpleNamespace

import numpy as np
import pytest

from protocol import Action
from server.rl.reward import RewardSettings
from server.runtime.policies import Guarded, GreedyQ, StraightLine, guard_mask, make_policy

F, L, R = Action.forward, Action.left, Action.right


def windows(d_l, d_c, d_r):
    return SimpleNamespace(d_l=d_l, d_c=d_c, d_r=d_r)


@pytest.mark.parametrize("w, masked", [
    ((2.0, 0.70, 2.0), set()),  # d_thresh 0.03 scaled = 0.03 * 10 m * 4/3 = 0.40 m; 0.40 + 0.25 step = 0.65
    ((2.0, 0.64, 2.0), {F}),  # forward would put the centre inside d_thresh
    ((0.60, 2.0, 2.0), {F}),  # a side window counts for forward too: the hull is wider than the centre
    ((0.39, 2.0, 2.0), {F, L}),  # the left side already reads a virtual crash
    ((2.0, 2.0, 0.39), {F, R}),
    ((0.30, 0.50, 0.35), {F, L}),  # all three: the turn toward the more open side (right) stays
    ((0.35, 0.50, 0.30), {F, R}),
])
def test_guard_mask_on_hand_computed_windows(w, masked):
    assert guard_mask(windows(*w), RewardSettings()) == masked


def test_guard_reads_d_thresh_of_its_settings():
    rs = RewardSettings(d_thresh=0.06)  # 0.80 m, so forward needs 1.05 m
    assert guard_mask(windows(2.0, 1.0, 2.0), rs) == {F}
    assert guard_mask(windows(0.79, 2.0, 2.0), rs) == {F, L}
    assert guard_mask(windows(2.0, 1.1, 2.0), rs) == set()


def test_guarded_straight_line_turns_in_front_of_a_wall_and_flies_on_in_the_open():
    p = Guarded(StraightLine(), RewardSettings())
    assert p.act(None, np.full((90, 160), 0.5, np.float32)) == L  # 0.5 m: forward masked, both sides open
    assert p.act(None, np.full((90, 160), 3.0, np.float32)) == F
    near_left = np.full((90, 160), 3.0, np.float32)
    near_left[:, :20] = 0.3
    assert p.act(None, near_left) == R  # forward and left masked
    assert p.act(None, near_left, frozenset({R})) == L  # with the flight's own mask, boxed in: the turns are freed


class ScriptedQ:
    """A learner whose Q values are fixed (the mask applied as Learner does)."""

    def __init__(self, q):
        self.q, self.cfg = np.asarray(q, np.float32), SimpleNamespace(no_reversal=True)

    def reversal(self, last):
        from server.rl.learner import Learner

        return Learner.reversal(self, last)

    def greedy(self, frame, mask=()):
        from server.rl.learner import Learner

        return Learner._argmax(self.q, mask)


def test_greedy_q_boxed_in_by_guard_and_reversal_turns_instead_of_raising():
    p = Guarded(GreedyQ(ScriptedQ([1.0, 0.2, 0.5])), RewardSettings())
    near_left = np.full((90, 160), 3.0, np.float32)
    near_left[:, :20] = 0.3
    assert p.act(None, np.full((90, 160), 0.5, np.float32)) == R  # forward masked: the best turn
    # After a right turn no_reversal masks left, the guard masks forward and right: all three.
    # Forward stays masked and the turns are freed, so the best of them (right) is taken.
    near_right = np.fliplr(near_left).copy()
    assert p.act(None, near_right) == R


class RecordingEstimator:
    """Records what the guard asks of an estimator with a motion cue, in order."""

    def __init__(self):
        self.calls = []

    def moved(self, step_m):
        self.calls.append(("moved", step_m))

    def estimate(self, frame):
        self.calls.append(("estimate",))
        return np.full((90, 160), 3.0, np.float32)


def test_guard_tells_a_motion_estimator_each_step_before_it_estimates():
    est = RecordingEstimator()
    p = Guarded(GreedyQ(ScriptedQ([1.0, 0.0, 0.0])), RewardSettings(), est)
    frame = np.zeros((90, 160, 3), np.uint8)
    assert p.act(frame, None) == F
    assert p.act(frame, None) == F
    assert est.calls == [("moved", None), ("estimate",), ("moved", 0.25), ("estimate",)]


def test_guard_without_depth_or_estimator_names_the_problem():
    with pytest.raises(ValueError, match="flight guard needs a depth map"):
        Guarded(StraightLine(), RewardSettings()).act(None, None)


def test_policies_that_ignore_masks_are_refused_behind_the_guard():
    from server.evaluation.methods import policy_factory

    with pytest.raises(ValueError, match="reward-greedy cannot fly behind the flight guard"):
        policy_factory("reward-greedy", guard=True)
    assert make_policy("sl", 84.1, 53.8, guard=RewardSettings()).name == "sl+guard"
    assert isinstance(make_policy("sl", 84.1, 53.8), StraightLine)


def test_flight_settings_guard_is_off_unless_asked(monkeypatch):
    from server.cli.main import build_parser
    from server.runtime.settings import FlightSettings

    assert FlightSettings().flight_guard is False
    monkeypatch.setenv("NAVREN_FLIGHT_GUARD", "1")
    assert FlightSettings().flight_guard is True
    p = build_parser()
    assert p.parse_args(["server", "--guard"]).guard is True and p.parse_args(["server"]).guard is None
    ev = p.parse_args(["eval", "--method", "sl", "--guard", "--depth", "oracle"])
    assert (ev.guard, ev.depth) == (True, "oracle") and p.parse_args(["eval", "--method", "sl"]).guard is False


@pytest.mark.slow  # ten 120-step pybullet flights: ~5 s on 2 cores
def test_in_the_sim_straight_line_behind_the_guard_never_collides_where_alone_it_always_does():
    """Real pybullet, sc_room, every start, the sim's depth (oracle): the guard turns SL into a wall follower."""
    from server.evaluation.eval_runs import run_eval

    alone = run_eval("sc_room", "sl", max_steps=120, progress=False)
    guarded = run_eval("sc_room", "sl", max_steps=120, progress=False, guard=True, depth="oracle")
    assert [f["end"] for f in alone["per_start"]] == ["collision"] * 5
    assert "collision" not in [f["end"] for f in guarded["per_start"]]
    assert guarded["safe_flight_mean"] > alone["safe_flight_mean"]
    assert guarded["guard"] == "oracle" and "guard" not in alone
