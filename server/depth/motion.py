"""The `motion` depth estimator: the single-frame network, its scale fixed by the image expansion
of a known move (docs/architecture.md, "Depth").

A frame filled by a plain wall holds no metric cue but its texture's scale, so one image is
ambiguous by the spread of tile sizes. Between two frames of a move of t metres along the
optical axis, a surface at depth Z′ (after the move) grows about the principal point by
s = (Z′ + t) / Z′, so Z′ = t / (s − 1): the expansion gives metric depth, texture or not.

Here s is found by warping the previous frame's centre by each candidate and keeping the one
whose zero-mean normalised cross-correlation with the new centre is best (a few pixels of
drift are searched too). Where the match is sharp, the network's map is scaled so that its
centre lies at the geometric mean of its own distance and Z′; after a turn, a reset, or a weak
match, it is the network's map alone.
The inputs are a real drone's: its frames and the commanded step (protocol FORWARD_STEP_M).
"""

import math

import cv2
import numpy as np

from server.depth.frame_depth import WEIGHTS, LearnedDepth, check_frame


class MotionDepth:
    name, camera_only = "motion", True

    # The thresholds and the weight: the best of a sweep on the flight-pose set's forward pairs
    # (docs/architecture.md, "Depth"); the step's own noise (σ 2 cm of 25) keeps the cue from
    # replacing the network outright.
    def __init__(self, checkpoint=WEIGHTS, min_ncc: float = 0.8, min_gain: float = 0.1, weight: float = 0.5,
                 scale_clip: tuple[float, float] = (0.5, 2.0), near_m: float = 0.15, far_m: float = 4.0):
        self.net = LearnedDepth(checkpoint)
        self.checkpoint = self.net.checkpoint
        self.min_ncc, self.min_gain, self.weight, self.scale_clip = min_ncc, min_gain, weight, scale_clip
        self.near_m, self.far_m = near_m, far_m
        self._prev: np.ndarray | None = None  # grey float32 of the last frame estimated
        self._step: float | None = None
        self.last: dict = {}  # the last estimate's cue: depth_m, ncc, gain, scale applied (for tests and benches)

    def moved(self, step_m: float | None) -> None:
        """The camera moved `step_m` metres along its axis since the last frame (None: a turn or a
        restart, no cue). The stepper calls it before each estimate."""
        self._step = step_m

    def estimate(self, frame, oracle_depth=None) -> np.ndarray:
        f = check_frame(frame)
        d = self.net.estimate(f)
        grey = cv2.GaussianBlur(cv2.cvtColor(f, cv2.COLOR_RGB2GRAY).astype(np.float32), (3, 3), 0)
        prev, step, self._prev, self._step = self._prev, self._step, grey, None
        self.last = {}
        if prev is None or step is None or prev.shape != grey.shape:
            return d
        cue = expansion_depth(prev, grey, step, self.near_m, self.far_m)
        if cue is None:
            return d
        z, ncc, gain = cue
        self.last = {"depth_m": z, "ncc": ncc, "gain": gain}
        if ncc < self.min_ncc or gain < self.min_gain:
            return d
        h, w = d.shape
        net_z = float(np.median(d[h // 3:h - h // 3, 3 * w // 8:w - 3 * w // 8]))
        # The geometric blend of the two centre distances, as a scale on the network's map.
        k = float(np.clip((z / max(net_z, 1e-3)) ** self.weight, *self.scale_clip))
        self.last["scale"] = k
        return (d * k).astype(np.float32)

    def resolution(self, frame_shape) -> tuple[int, int]:
        return tuple(frame_shape[:2])


def expansion_depth(prev: np.ndarray, cur: np.ndarray, step_m: float, near_m: float = 0.15, far_m: float = 4.0,
                    n: int = 16, drift_px: int = 2) -> tuple[float, float, float] | None:
    """(Z′ metres, best ZNCC, its gain over no expansion) of the centre of `cur` (the centre third
    of rows, a quarter of columns) seen in `prev` before a move of `step_m` along the axis, or
    None for a patch without texture. `n` depths log-spaced in [near_m, far_m], then a finer
    grid around the best; each is matched over ± `drift_px` of shift (the move's drift)."""
    h, w = cur.shape
    ph, pw, m = h // 3, w // 4, drift_px
    y0, x0 = (h - ph) // 2, (w - pw) // 2
    patch = np.ascontiguousarray(cur[y0:y0 + ph, x0:x0 + pw])
    if patch.std() < 2.0:
        return None
    cy, cx = (h - 1) / 2, (w - 1) / 2
    ox, oy = x0 - m, y0 - m  # the searched region's origin in cur

    def score(z: float) -> float:
        s = (z + step_m) / z  # the expansion from prev to cur: cur(x) = prev(c + (x - c) / s)
        if s < 0.2:  # backward from nearer than the step: no such view
            return -1.0
        a = np.array([[1 / s, 0, cx + (ox - cx) / s], [0, 1 / s, cy + (oy - cy) / s]], np.float32)
        region = cv2.warpAffine(prev, a, (pw + 2 * m, ph + 2 * m), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                borderMode=cv2.BORDER_REPLICATE)
        return float(cv2.matchTemplate(region, patch, cv2.TM_CCOEFF_NORMED).max())

    zs = np.exp(np.linspace(math.log(near_m), math.log(far_m), n))
    ncc, z = max((score(float(z)), float(z)) for z in zs)
    r = math.log(far_m / near_m) / (n - 1)  # one coarse step each way, in eighths
    for zz in np.exp(math.log(z) + np.linspace(-r, r, 17)):
        c = score(float(zz))
        if c > ncc:
            ncc, z = c, float(zz)
    flat = score(1e9)  # no expansion: a far surface, or no cue in the patch
    return z, ncc, ncc - flat
