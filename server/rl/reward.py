"""Reward from depth maps: the paper's Algorithm 1 (§IV-A) with ranges restricted (§IV-E.1).

Where the paper is silent we document our reading next to the code that makes it.
"""

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from protocol.messages import Action

Window = tuple[slice, slice]  # (rows, cols), usable as depth[rows, cols]
# §IV-C: recovery undoes the crash action until d_c >= d_recover (scaled: 0.67 m at the 10 m cap).
D_RECOVER = 0.05


class RewardSettings(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
    alpha: float = Field(default=1 / 3, ge=0.0, le=1.0)
    n_pct: float = Field(default=10.0, gt=0.0, le=100.0)  # window distance: smallest n %
    # Metres mapped to the top of the scaled range. Our reading: the paper's depth net
    # (FCRN, [16]) was trained on NYU, whose range is 0-10 m.
    depth_cap_m: float = Field(default=10.0, gt=0.0)
    # In SCALED units. Table I's 0.02 would be 0.27 m here (0.02 * cap * (1 + alpha)), but a
    # forward step is 0.25 m and the lens sits 8 cm behind the nose: from d_c = 0.3 m the next
    # step touches the wall before any virtual crash, and half of all head-on approaches ended
    # in a collision the agent never saw. 0.03 (0.40 m) fires one step earlier, with a margin
    # for the step's noise (σ 2 cm).
    d_thresh: float = Field(default=0.03, ge=0.0)
    r_crash: float = Field(default=-1.0, ge=-1.0, le=0.0)
    # Clamp on the window divisor so the side windows never vanish (the paper's divisor
    # 0.75 g + 0.5 is < 1 for g < 2/3 m, which would make the centre wider than the frame).
    min_divisor: float = Field(default=1.5, ge=1.0)
    # Not in the paper (0 there): scaled reward charged per 45° turn, as D3QN's -beta|omega|
    # (Xie et al. 2017). Algorithm 1 pays d_c(s') for a turn that closes in on nothing, and
    # alpha(d_l - d_r) at both ends of a left-right dither, so its maximiser dithers.
    turn_cost: float = Field(default=0.0, ge=0.0, le=1.0)
    # Not in the paper ("centre" there): which windows of s' a virtual crash reads. The centre
    # window covers less than the hull's width at close range, so a wall met at an angle hit the
    # hull while d_c still read 0.5-1 m; "all" also crashes on the nearest side window.
    crash_windows: Literal["centre", "all"] = "centre"


@dataclass(frozen=True)
class DepthWindows:
    d_l: float  # metres
    d_c: float
    d_r: float
    scaled: tuple[float, float, float]  # (l, c, r) in [0, 1/(1+alpha)]
    global_depth: float  # metres
    left: Window
    centre: Window
    right: Window


@dataclass(frozen=True)
class Reward:
    value: float
    crashed: bool
    d_l: float  # SCALED window distances of s'
    d_c: float
    d_r: float
    d_m: tuple[float, float, float]  # the same in metres
    windows_next: DepthWindows
    clearance: float  # SCALED: what the virtual crash compares with d_thresh (clearance() of s')


def _sanitize(depth: np.ndarray, cap: float) -> np.ndarray:
    # Depth <= 0 means "no return" (nothing within range), i.e. as far as the cap.
    return np.where(depth <= 0.0, cap, np.minimum(depth, cap))


def _check(name: str, depth: object) -> np.ndarray:  # -> float64 H x W, all finite
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"{name} must be a 2-D HxW depth map in metres, got shape {d.shape}")
    bad = int(np.count_nonzero(~np.isfinite(d)))
    if bad:
        # Our decision: NaN/inf is an estimator fault, not "far"; fail loudly rather than
        # guess. A source that means "no return" must send 0 (treated as the cap).
        raise ValueError(f"{name} has {bad} non-finite pixel(s) (NaN/inf); send 0 for 'no return'")
    return d


def global_depth(depth: np.ndarray, settings: RewardSettings) -> float:
    """Our reading of "global depth": the mean of the map clipped to [0, cap] metres.

    Non-finite pixels are ignored (none reach here from compute_reward, which rejects
    them); a map with no finite pixel is as far as the cap. The mean is taken over
    d + fliplr(d), which is the same array for a map and its mirror image (a + b == b + a
    exactly), so mirror symmetry holds to the bit without sorting.
    """
    d = np.asarray(depth, dtype=np.float64)
    finite = np.isfinite(d)
    if not finite.any():
        return settings.depth_cap_m
    d = np.where(finite, _sanitize(d, settings.depth_cap_m), 0.0)
    n = finite.sum()
    if d.ndim == 2:
        d, n = d + d[:, ::-1], 2 * n
    return float(d.sum() / n)


def _margin(n: int, k: float, lo: int) -> int:
    m = math.floor((n - n / k) / 2 + 0.5)  # round half up
    return min(max(m, lo), (n - 1) // 2)  # the centre keeps >= 1 pixel


def windows(shape: tuple[int, int], g: float,
            settings: RewardSettings) -> tuple[Window, Window, Window]:
    """(left, centre, right) windows for an H x W map whose global depth is g metres.

    The centre is [H, W] / k with k = max(0.75 g + 0.5, min_divisor), centred with equal
    margins so it is exactly mirror symmetric. The paper does not say where the side
    windows sit; like the authors' DRLwithTL_real code they share the centre's rows and
    span from the image edge to the centre window.
    """
    h, w = shape
    if h < 1 or w < 3:
        raise ValueError(f"depth map must be at least 1x3 to hold three windows, got {h}x{w}")
    k = max(0.75 * g + 0.5, settings.min_divisor)
    x0, y0 = _margin(w, k, 1), _margin(h, k, 0)  # x0 >= 1: side windows are non-empty
    rows = slice(y0, h - y0)
    return (rows, slice(0, x0)), (rows, slice(x0, w - x0)), (rows, slice(w - x0, w))


def window_distance(values: np.ndarray, settings: RewardSettings) -> float:
    """Mean of the smallest ceil(n % of count) values (at least 1), in metres."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        raise ValueError("window is empty")
    # round() guards against 10 / 100 * 30 = 3.0000000000000004 -> 4.
    n = max(1, math.ceil(round(settings.n_pct * v.size / 100.0, 9)))
    # Sorted before the mean so the sum does not depend on pixel order.
    return float(np.sort(np.partition(v, n - 1)[:n]).mean())


def scale(d_m: float, settings: RewardSettings) -> float:
    """Metres -> [0, 1/(1+alpha)] (§IV-E.1): min(d, cap) / cap / (1 + alpha)."""
    if not d_m >= 0.0:
        raise ValueError(f"distance must be >= 0 metres, got {d_m}")
    return min(d_m, settings.depth_cap_m) / settings.depth_cap_m / (1.0 + settings.alpha)


def depth_values(depth: np.ndarray, settings: RewardSettings) -> DepthWindows:
    """DepthValues() of Algorithm 1: distances to the closest obstacle left/centre/right."""
    d = _sanitize(_check("depth", depth), settings.depth_cap_m)
    g = global_depth(d, settings)
    left, centre, right = windows(d.shape, g, settings)
    dl, dc, dr = (window_distance(d[win], settings) for win in (left, centre, right))
    scaled = (scale(dl, settings), scale(dc, settings), scale(dr, settings))
    return DepthWindows(dl, dc, dr, scaled, g, left, centre, right)


def compute_reward(depth_s: np.ndarray, action: Action | str, depth_s_next: np.ndarray,
                   settings: RewardSettings | None = None) -> Reward:
    """r = f_r(s, a, s') of Algorithm 1 on metric depth maps of s and s'; r in [-1, 1]."""
    s = settings or RewardSettings()
    try:
        a = Action(action)
    except ValueError:
        names = [x.value for x in Action]
        raise ValueError(f"unknown action {action!r}; expected one of {names}") from None
    d0, d1 = _check("depth_s", depth_s), _check("depth_s_next", depth_s_next)
    if d0.shape != d1.shape:
        raise ValueError(f"depth_s and depth_s_next differ in shape: {d0.shape} vs {d1.shape}")
    return reward_from_windows(depth_values(d0, s), a, depth_values(d1, s), s)


def clearance(w: DepthWindows, settings: RewardSettings) -> float:
    """The scaled distance a virtual crash (and recovery) reads: d_c, or the nearest window."""
    return min(w.scaled) if settings.crash_windows == "all" else w.scaled[1]


def reward_from_windows(w0: DepthWindows, action: Action, w1: DepthWindows,
                        settings: RewardSettings | None = None) -> Reward:
    """Algorithm 1 from the DepthValues of s and s' (a flight loop computes each once)."""
    s, a = settings or RewardSettings(), Action(action)
    (l0, _, r0), (l1, c1, r1) = w0.scaled, w1.scaled
    # Only F/L/R are in the learned action space; any other action (backward, hover,
    # observe, ...) is scored like forward: the reward is just the centre clearance at s'.
    if a is Action.left:
        value = c1 + s.alpha * (l0 - r0) - s.turn_cost
    elif a is Action.right:
        value = c1 + s.alpha * (r0 - l0) - s.turn_cost
    else:
        value = c1
    clear = clearance(w1, s)
    crashed = clear < s.d_thresh
    if crashed:
        value = s.r_crash
    return Reward(value, crashed, l1, c1, r1, (w1.d_l, w1.d_c, w1.d_r), w1, clear)
