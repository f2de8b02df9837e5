import math

import numpy as np
import pytest

from protocol import Action
from server.runtime.policies import ScriptedExpert, StraightLine, make_policy

H, W, HFOV, VFOV = 90, 160, 84.1, 53.8


def expert():
    return ScriptedExpert(HFOV, VFOV, clearance_m=0.75, half_width_m=0.32, half_height_m=0.14)


def column_of(x_m: float, z_m: float) -> int:
    """Image column where a point x metres right of the axis at depth z appears."""
    u = x_m / z_m / math.tan(math.radians(HFOV) / 2)
    return int((u + 1) / 2 * W)


def test_straight_line_always_forward_unless_masked():
    sl = StraightLine()
    d = np.full((H, W), 0.1, np.float32)  # even right at a wall
    assert sl.act(None, d) == Action.forward
    assert sl.act(None, d, frozenset({Action.forward})) == Action.left
    assert sl.act(None, d, frozenset({Action.forward, Action.left})) == Action.right


def test_open_space_goes_forward_and_path_distance_is_the_nearest_point_in_the_tube():
    e = expert()
    d = np.full((H, W), 6.0, np.float32)
    assert e.path_distance(d) == pytest.approx(6.0)
    assert e.act(None, d) == Action.forward
    d[40:50, 75:85] = 2.0  # a post straight ahead, 2 m away
    assert e.path_distance(d) == pytest.approx(2.0)


def test_obstacle_outside_the_hull_tube_does_not_block():
    e = expert()
    d = np.full((H, W), 6.0, np.float32)
    c = column_of(0.9, 0.5)  # 0.9 m to the right at 0.5 m: far outside a 0.32 m half-width
    d[:, c:] = 0.5
    assert e.act(None, d) == Action.forward
    c_in = column_of(0.2, 0.5)  # 0.2 m to the right: the hull would hit it
    d[:, c_in:] = 0.5
    assert e.path_distance(d) == pytest.approx(0.5)
    assert e.act(None, d) == Action.left  # away from the obstacle, toward the open side


def test_turns_toward_more_space_with_hysteresis_until_clear():
    e = expert()
    blocked = np.full((H, W), 0.5, np.float32)
    blocked[:, :40] = 5.0  # more room on the left
    assert e.act(None, blocked) == Action.left
    other = np.full((H, W), 0.5, np.float32)
    other[:, -40:] = 5.0  # now the right looks better, but it keeps turning left
    assert e.act(None, other) == Action.left
    assert e.act(None, np.full((H, W), 5.0, np.float32)) == Action.forward  # clear: hysteresis resets
    assert e.act(None, other) == Action.right


def test_mask_is_respected():
    e = expert()
    clear = np.full((H, W), 5.0, np.float32)
    assert e.act(None, clear, frozenset({Action.forward})) in (Action.left, Action.right)
    blocked = np.full((H, W), 0.5, np.float32)
    blocked[:, :40] = 5.0
    assert e.act(None, blocked, frozenset({Action.left})) == Action.right


def test_make_policy():
    assert make_policy("sl", HFOV, VFOV).name == "sl"
    assert make_policy("expert", HFOV, VFOV).name == "expert"
    with pytest.raises(ValueError, match="needs --checkpoint"):
        make_policy("navren", HFOV, VFOV)
    with pytest.raises(ValueError, match="unknown policy 'dqn'"):
        make_policy("dqn", HFOV, VFOV)


class PreviewLink:
    """Depth maps each action would show (a link's `preview`), hand-made for the test."""

    def __init__(self, after: dict, collide=()):
        self.after, self.collide = after, set(collide)

    def preview(self, action):
        return None, np.full((H, W), self.after[action], np.float32), action in self.collide


def test_reward_greedy_takes_the_best_one_step_reward():
    from server.runtime.policies import RewardGreedy
    from server.rl.reward import RewardSettings

    rs = RewardSettings()
    s = np.full((H, W), 3.0, np.float32)
    s[:, : W // 2] = 6.0  # the left half is farther away: turning left earns the α bonus
    p = RewardGreedy(PreviewLink({Action.forward: 4.0, Action.left: 3.0, Action.right: 3.0}), method="paper")
    v = p.values(s)  # Algorithm 1 as written (no turn cost)
    # F: d_c(s') = 4 m scaled by 0.75/10; L: 3 m + α(d_l - d_r) with d_l 6 m, d_r 3 m
    assert v[Action.forward] == pytest.approx(0.3)
    assert v[Action.left] == pytest.approx(0.225 + (0.45 - 0.225) / 3)
    assert v[Action.right] == pytest.approx(0.225 - (0.45 - 0.225) / 3)
    p.link.after[Action.forward] = 3.6  # 0.27 < 0.30: left now pays more
    assert p.act(None, s) == Action.left
    assert p.act(None, s, frozenset({Action.left})) == Action.forward  # masked actions are not tried
    p.link.collide = {Action.left}  # a physical collision scores r_crash, whatever the depth says
    assert p.values(s)[Action.left] == rs.r_crash and p.act(None, s) == Action.forward
    p.link.after = dict.fromkeys(p.link.after, 0.2)  # every view under d_thresh: all crash
    assert set(p.values(s).values()) == {rs.r_crash} and p.act(None, s) == Action.forward  # ties: forward


def test_reward_greedy_needs_a_link_that_can_preview():
    from server.runtime.policies import RewardGreedy

    with pytest.raises(ValueError, match="in-process env"):
        RewardGreedy(object())


class ScriptedQ:
    """A learner whose Q values come from a list, one row per call (the mask applied as Learner does)."""

    def __init__(self, rows, no_reversal):
        from types import SimpleNamespace

        self.rows, self.cfg = iter(rows), SimpleNamespace(no_reversal=no_reversal, frame_stack=1)

    def reversal(self, last):
        from server.rl.learner import Learner

        return Learner.reversal(self, last)

    def greedy(self, frame, mask=()):
        from server.rl.learner import Learner

        return Learner._argmax(np.asarray(next(self.rows)), mask)


@pytest.mark.parametrize("no_reversal, second", [(False, Action.right), (True, Action.left)])
def test_greedy_q_masks_the_turn_straight_back(no_reversal, second):
    from server.runtime.policies import GreedyQ

    rows = [[0.0, 1.0, 0.9], [0.0, 0.5, 0.9], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # L, then R is best, F, R
    p = GreedyQ(ScriptedQ(rows, no_reversal))
    assert p.act(None, None) == Action.left
    assert p.act(None, None) == second
    assert p.act(None, None) == Action.forward
    assert p.act(None, None) == Action.right  # after a forward move every turn is allowed again
