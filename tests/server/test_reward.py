"""Reward (Algorithm 1) against hand-computed depth maps.

At the default settings (cap 10 m, alpha 1/3) scale(d) = d / 10 / (4/3) = 0.075 * d.
"""

import dataclasses

import numpy as np
import pydantic
import pytest

from protocol.messages import Action
from server.rl.reward import (
    DepthWindows,
    Reward,
    RewardSettings,
    compute_reward,
    depth_values,
    global_depth,
    scale,
    window_distance,
    windows,
)

S = RewardSettings()
H, W = 12, 20


def const(v: float, shape=(H, W)) -> np.ndarray:
    return np.full(shape, v, dtype=np.float64)


def lcr(a: float, c: float, b: float) -> np.ndarray:
    """12x20 map: cols 0-4 = a, cols 5-14 = c, cols 15-19 = b."""
    d = const(c)
    d[:, :5], d[:, 15:] = a, b
    return d


# lcr(1, 2, 3): g = (5*1 + 10*2 + 5*3) / 20 = 2.0 -> k = 0.75*2 + 0.5 = 2.0
# x0 = round((20 - 10)/2) = 5, y0 = round((12 - 6)/2) = 3:
# rows [3, 9), left cols [0, 5), centre [5, 15), right [15, 20) -- exactly the regions.
S_LCR = lcr(1.0, 2.0, 3.0)  # d_l = 1 m (0.075), d_c = 2 m (0.15), d_r = 3 m (0.225)
ROWS = slice(3, 9)


def approx(x):
    return pytest.approx(x, rel=1e-12, abs=1e-15)


# ---------------------------------------------------------------- Algorithm 1 formulas


def test_depth_values_of_lcr_map():
    dv = depth_values(S_LCR, S)
    assert isinstance(dv, DepthWindows)
    assert dv.global_depth == 2.0
    assert (dv.left, dv.centre, dv.right) == (
        (ROWS, slice(0, 5)), (ROWS, slice(5, 15)), (ROWS, slice(15, 20)))
    assert (dv.d_l, dv.d_c, dv.d_r) == (1.0, 2.0, 3.0)
    assert dv.scaled == approx((0.075, 0.15, 0.225))


def test_forward_is_centre_of_next_state():
    # s' = 4 m everywhere: d_c(s') = 4 m -> 0.075 * 4 = 0.3; s does not matter.
    r = compute_reward(S_LCR, Action.forward, const(4.0))
    assert isinstance(r, Reward)
    assert r.value == approx(0.3) and not r.crashed
    assert (r.d_l, r.d_c, r.d_r) == approx((0.3, 0.3, 0.3))
    assert r.d_m == (4.0, 4.0, 4.0)


def test_left_adds_alpha_times_left_minus_right_of_s():
    # 0.3 + (1/3) * (0.075 - 0.225) = 0.3 - 0.05 = 0.25
    assert compute_reward(S_LCR, Action.left, const(4.0)).value == approx(0.25)
    assert compute_reward(S_LCR, "left", const(4.0)).value == approx(0.25)  # by name


def test_right_adds_alpha_times_right_minus_left_of_s():
    # 0.3 + (1/3) * (0.225 - 0.075) = 0.3 + 0.05 = 0.35
    assert compute_reward(S_LCR, Action.right, const(4.0)).value == approx(0.35)


def test_turn_uses_s_sides_and_s_next_centre_only():
    # s' = lcr(1, 2, 3): d_c(s') = 2 m -> 0.15; s = 4 m everywhere -> turn term 0.
    assert compute_reward(const(4.0), Action.left, S_LCR).value == approx(0.15)
    assert compute_reward(const(4.0), Action.right, S_LCR).value == approx(0.15)


@pytest.mark.parametrize("a", [Action.backward, Action.hover, Action.observe, "land"])
def test_other_actions_use_the_forward_formula(a):
    assert compute_reward(S_LCR, a, const(4.0)).value == approx(0.3)


def test_pixels_outside_window_rows_are_ignored():
    # rows 0-2 and 9-11 at 1 m, rows 3-8 at 3 m: g = (120*1 + 120*3)/240 = 2 -> rows [3, 9)
    # so the near rows are outside every window: d_c = 3 m -> 0.225.
    d = const(1.0)
    d[3:9] = 3.0
    r = compute_reward(d, Action.forward, d)
    assert r.windows_next.global_depth == 2.0
    assert r.d_m == (3.0, 3.0, 3.0) and r.value == approx(0.225)


def test_window_moves_with_global_depth_sides_near_centre_far():
    # cols 0-4 and 15-19 at 0.1 m, cols 5-14 at 5 m: g = (0.5 + 50 + 0.5)/20 = 2.55,
    # k = 0.75*2.55 + 0.5 = 2.4125; x0 = round((20 - 8.29)/2 = 5.855) = 6,
    # y0 = round((12 - 4.974)/2 = 3.513) = 4 -> rows [4, 8), centre cols [6, 14): all 5 m.
    # Left window cols [0, 6) x 4 rows = 24 px, 20 of them 0.1 m; n = ceil(2.4) = 3 -> 0.1 m.
    d = lcr(0.1, 5.0, 0.1)
    r = compute_reward(d, Action.forward, d)
    w = r.windows_next
    assert w.global_depth == approx(2.55)
    assert (w.left, w.centre, w.right) == (
        (slice(4, 8), slice(0, 6)), (slice(4, 8), slice(6, 14)), (slice(4, 8), slice(14, 20)))
    assert r.d_m == approx((0.1, 5.0, 0.1))
    assert r.value == approx(0.375) and not r.crashed  # 0.075 * 5; the sides don't crash


# ---------------------------------------------------------------- crash rule


def test_crash_just_below_threshold():
    # d_thresh 0.03 scaled = 0.40 m. s' = 0.39 m -> 0.075 * 0.39 = 0.02925 < 0.03.
    r = compute_reward(S_LCR, Action.forward, const(0.39))
    assert r.crashed and r.value == -1.0
    assert r.d_c == approx(0.02925)


def test_no_crash_just_above_threshold():
    # s' = 0.41 m -> 0.075 * 0.41 = 0.03075 >= 0.03: no crash, r = d_c.
    r = compute_reward(S_LCR, Action.forward, const(0.41))
    assert not r.crashed and r.value == approx(0.03075)


def test_table_one_threshold_is_a_setting():
    # Table I's 0.02 scaled = 0.2667 m: 0.26 m crashes, 0.27 m does not.
    s = RewardSettings(d_thresh=0.02)
    assert compute_reward(S_LCR, Action.forward, const(0.26), s).crashed
    assert not compute_reward(S_LCR, Action.forward, const(0.27), s).crashed


def test_threshold_is_strict():
    # alpha = 0: scale(d) = d / 10, and 0.2 / 10 == 0.02 exactly in floats: not < 0.02.
    s = RewardSettings(alpha=0.0, d_thresh=0.02)
    assert scale(0.2, s) == s.d_thresh
    assert not compute_reward(const(1.0), "forward", const(0.2), s).crashed


def test_crash_overrides_turn_term():
    # s = lcr(3, 2, 1): left term = (1/3)(0.225 - 0.075) = +0.05, so without the rule
    # r = 0.02925 + 0.05 = 0.07925 > d_thresh; but d_c(s') = 0.02925 < 0.03 -> r_crash.
    s_mirror = lcr(3.0, 2.0, 1.0)
    r = compute_reward(s_mirror, Action.left, const(0.39))
    assert r.crashed and r.value == -1.0
    s = RewardSettings(r_crash=-0.5)
    assert compute_reward(s_mirror, Action.left, const(0.39), s).value == -0.5


# ---------------------------------------------------------------- dynamic windows

# 90 x 160 frame, centre rows x cols by hand:
# g=1: k = max(1.25, 1.5) = 1.5: x0 = round(26.67) = 27 -> 106 cols; y0 = round(15) = 15 -> 60
# g=2: k = 2.0: x0 = 40 -> 80 cols;  y0 = round(22.5) = 23 (half up) -> 44 rows
# g=4: k = 3.5: x0 = round(57.14) = 57 -> 46 cols;  y0 = round(32.14) = 32 -> 26 rows
# g=8: k = 6.5: x0 = round(67.69) = 68 -> 24 cols;  y0 = round(38.08) = 38 -> 14 rows
AREAS = {1.0: 106 * 60, 2.0: 80 * 44, 4.0: 46 * 26, 8.0: 24 * 14}


def area(win):
    rows, cols = win
    return (rows.stop - rows.start) * (cols.stop - cols.start)


def test_centre_window_shrinks_as_global_depth_grows():
    got = {g: area(windows((90, 160), g, S)[1]) for g in AREAS}
    assert got == AREAS
    assert got[1.0] > got[2.0] > got[4.0] > got[8.0]


def test_exact_windows_for_g_2():
    rows = slice(23, 67)
    assert windows((90, 160), 2.0, S) == (
        (rows, slice(0, 40)), (rows, slice(40, 120)), (rows, slice(120, 160)))


@pytest.mark.parametrize("g", list(AREAS))
def test_constant_map_gives_its_value_as_global_depth(g):
    dv = depth_values(const(g, (90, 160)), S)
    assert dv.global_depth == g
    assert (dv.left, dv.centre, dv.right) == windows((90, 160), g, S)


def test_divisor_clamped_for_near_scenes():
    # 0.75*g + 0.5 < 1.5 for g < 4/3: all use k = 1.5 (the side windows never vanish).
    assert windows((90, 160), 0.0, S) == windows((90, 160), 1.0, S) == windows((90, 160), 4 / 3, S)


@pytest.mark.parametrize("shape", [(1, 3), (2, 4), (3, 5), (9, 16), (9, 17), (227, 227)])
@pytest.mark.parametrize("g", [0.0, 0.5, 2.0, 10.0, 1e6])
def test_windows_non_empty_symmetric_and_tiling(shape, g):
    h, w = shape
    left, centre, right = windows(shape, g, S)
    assert left[0] == centre[0] == right[0]
    assert left[1].start == 0 and left[1].stop == centre[1].start
    assert centre[1].stop == right[1].start and right[1].stop == w
    assert left[1].stop == w - right[1].start  # mirror symmetric columns
    assert centre[0].start == h - centre[0].stop  # and rows
    assert all(area(x) >= 1 for x in (left, centre, right))


def test_tiny_windows_by_hand():
    # 1x3: x0 = round(0.5) = 1 -> cols [0,1), [1,2), [2,3); y0 = round(0.17) = 0.
    assert windows((1, 3), 0.0, S) == (
        (slice(0, 1), slice(0, 1)), (slice(0, 1), slice(1, 2)), (slice(0, 1), slice(2, 3)))
    # 2x4 at g=10 (k=8): x0 = round(1.75) = 2 clamped to 1 so the centre keeps cols [1,3).
    assert windows((2, 4), 10.0, S)[1] == (slice(0, 2), slice(1, 3))


def test_too_narrow_for_three_windows():
    with pytest.raises(ValueError, match="at least 1x3"):
        windows((5, 2), 1.0, S)


# ---------------------------------------------------------------- n % and global depth


def test_mean_of_smallest_n_percent():
    # 20 values, n = 10 % -> 2 smallest: (1 + 2)/2 = 1.5
    assert window_distance(np.array([5.0] * 17 + [3.0, 1.0, 2.0]), S) == 1.5
    # 30 values: 10 % = 3 exactly (not 4 from 0.1*30 = 3.0000000000000004): (1+2+3)/3 = 2
    assert window_distance(np.array([5.0] * 27 + [3.0, 1.0, 2.0]), S) == 2.0
    # 5 values at 50 %: ceil(2.5) = 3 -> (1 + 2 + 3)/3 = 2; 100 % is the plain mean.
    v = np.array([9.0, 3.0, 1.0, 2.0, 5.0])
    assert window_distance(v, RewardSettings(n_pct=50)) == 2.0
    assert window_distance(v, RewardSettings(n_pct=100)) == 4.0
    assert window_distance(np.array([7.0]), S) == 7.0  # at least one value


def test_few_near_pixels_in_centre():
    # 12x20 at 2 m with three 0.4 m pixels in the centre: g = (237*2 + 3*0.4)/240 = 1.98,
    # k = 1.985: x0 = round(4.96) = 5, y0 = round(2.98) = 3 -> the same windows as above.
    # Centre 6x10 = 60 px, n = 6: (3*0.4 + 3*2)/6 = 1.2 m -> 0.075 * 1.2 = 0.09.
    d = const(2.0)
    d[4, 7] = d[5, 10] = d[6, 12] = 0.4
    r = compute_reward(d, Action.left, d)
    assert r.windows_next.global_depth == approx(1.98)
    assert r.windows_next.centre == (ROWS, slice(5, 15))
    assert r.d_m == approx((2.0, 1.2, 2.0))
    assert r.value == approx(0.09)  # left == right sides: no turn term


def test_global_depth_reading():
    # 0 -> cap (no return), 20 -> clipped to 10, NaN ignored: (10 + 5 + 10)/3
    assert global_depth(np.array([[0.0, 5.0], [20.0, np.nan]]), S) == approx(25 / 3)
    assert global_depth(np.array([[-1.0, 3.0]]), S) == 6.5
    assert global_depth(np.full((2, 3), np.nan), S) == 10.0


def test_zero_depth_is_far_and_huge_is_capped():
    r = compute_reward(const(0.0), Action.forward, const(0.0))
    assert r.d_m == (10.0, 10.0, 10.0) and r.value == approx(0.75) and not r.crashed
    r = compute_reward(const(1e30), Action.forward, const(1e30))
    assert r.d_m == (10.0, 10.0, 10.0) and r.value == approx(0.75)


def test_scale():
    assert scale(4.0, S) == approx(0.3)
    assert scale(10.0, S) == scale(1e9, S) == approx(0.75)  # 1 / (1 + 1/3)
    assert scale(0.0, S) == 0.0
    with pytest.raises(ValueError):
        scale(-1.0, S)


# ---------------------------------------------------------------- range and symmetry


def test_reward_range_random_and_extreme():
    rng = np.random.default_rng(1234)
    maps = [const(0.0), const(10.0), const(1e30), const(1e-30), const(30.0)]
    for _ in range(300):
        h, w = rng.integers(3, 40, size=2)
        d = rng.uniform(0.0, 30.0, size=(h, w))
        d[rng.random((h, w)) < rng.random() * 0.3] = 0.0
        maps.append(d)
    settings = [S, RewardSettings(alpha=0.0), RewardSettings(alpha=1.0, n_pct=1.0),
                RewardSettings(d_thresh=0.0), RewardSettings(depth_cap_m=30.0)]
    values = []
    for i, s_next in enumerate(maps):
        s_map = maps[rng.integers(len(maps))]
        if s_map.shape != s_next.shape:
            s_map = rng.uniform(0.0, 30.0, size=s_next.shape)
        for a in (Action.forward, Action.left, Action.right):
            r = compute_reward(s_map, a, s_next, settings[i % len(settings)])
            assert -1.0 <= r.value <= 1.0
            values.append(r.value)
    assert min(values) < 0.0 < max(values)  # the cases do reach both signs


def test_extreme_left_reaches_one_but_not_beyond():
    # s: cols 0-14 at 0 (-> cap), cols 15-19 at 1e-30 m: g = 15*10/20 = 7.5, k = 6.125,
    # x0 = round(8.37) = 8, rows [5, 7): left cols [0, 8) all cap -> 0.75; right [12, 20)
    # holds 10 px of 1e-30 m among 16, n = 2 -> ~0. s' all cap: d_c = 0.75.
    # r = 0.75 + (1/3)(0.75 - 0) = 1.0
    s = lcr(0.0, 0.0, 1e-30)
    assert depth_values(s, S).scaled == approx((0.75, 0.75, 7.5e-32))
    r = compute_reward(s, Action.left, const(10.0))
    assert r.value == approx(1.0) and r.value <= 1.0
    r = compute_reward(s, Action.right, const(0.41))
    assert r.value == approx(0.03075 - 0.25) and r.value >= -1.0


@pytest.mark.parametrize("shape", [(9, 16), (9, 17), (12, 20), (13, 21), (48, 64), (47, 63)])
def test_mirror_symmetry(shape):
    rng = np.random.default_rng(shape[0] * 100 + shape[1])
    for _ in range(25):
        s, s2 = (rng.uniform(0.0, 30.0, size=shape) * (rng.random(shape) < 0.9) for _ in range(2))
        s[:, : shape[1] // 3] *= rng.random()  # make the sides differ
        f, f2 = np.fliplr(s), np.fliplr(s2)
        left, right = compute_reward(s, "left", s2), compute_reward(s, "right", s2)
        assert compute_reward(f, "left", f2).value == right.value
        assert compute_reward(f, "right", f2).value == left.value
        fwd, ffwd = compute_reward(s, "forward", s2), compute_reward(f, "forward", f2)
        assert ffwd.value == fwd.value
        assert (ffwd.d_l, ffwd.d_c, ffwd.d_r) == (fwd.d_r, fwd.d_c, fwd.d_l)


# ---------------------------------------------------------------- bad inputs


def test_shape_mismatch():
    with pytest.raises(ValueError, match=r"differ in shape: \(12, 20\) vs \(12, 21\)"):
        compute_reward(const(1.0), Action.forward, const(1.0, (12, 21)))


def test_not_two_d():
    with pytest.raises(ValueError, match=r"depth_s must be a 2-D.*\(12, 20, 3\)"):
        compute_reward(np.ones((12, 20, 3)), Action.forward, const(1.0))
    with pytest.raises(ValueError, match="depth_s_next must be a 2-D"):
        compute_reward(const(1.0), Action.forward, np.ones(20))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_rejected(bad):
    d = const(1.0)
    d[2, 3] = d[4, 5] = bad
    with pytest.raises(ValueError, match=r"depth_s_next has 2 non-finite pixel"):
        compute_reward(const(1.0), Action.forward, d)
    with pytest.raises(ValueError, match="non-finite"):
        depth_values(d, S)


def test_unknown_action():
    with pytest.raises(ValueError, match=r"unknown action 'up'.*forward"):
        compute_reward(const(1.0), "up", const(1.0))


@pytest.mark.parametrize("kw", [dict(alpha=1.5), dict(alpha=-0.1), dict(n_pct=0.0),
                                dict(n_pct=101.0), dict(depth_cap_m=0.0), dict(d_thresh=-0.1),
                                dict(r_crash=-2.0), dict(r_crash=0.5), dict(min_divisor=0.5),
                                dict(alpha=float("nan")), dict(gamma=0.9)])
def test_settings_validation(kw):
    with pytest.raises(pydantic.ValidationError):
        RewardSettings(**kw)


def test_settings_and_results_are_frozen():
    with pytest.raises(pydantic.ValidationError):
        S.alpha = 0.5
    r = compute_reward(const(1.0), Action.forward, const(1.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.value = 0.0
    assert S.d_thresh * S.depth_cap_m * (1 + S.alpha) == approx(0.40)  # one step (0.25 m) + lens offset + margin
