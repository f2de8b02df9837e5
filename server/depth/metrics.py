"""Depth error metrics (Eigen et al. 2014; BTS compute_errors), docs/architecture.md, Depth.

Over the valid ground-truth pixels, min_depth < gt < max_depth (0 = no return, and pixels at or
beyond the far range are dropped), with the prediction clamped to [min_depth, max_depth] as BTS
does before scoring:
  AbsRel = mean(|p - g| / g),  RMSE = sqrt(mean((p - g)^2)),  delta1 = mean(max(p/g, g/p) < 1.25).
`MetricAccumulator` sums the per-pixel terms in float64, so metrics over a data set are those of
all its valid pixels pooled (not a mean of per-frame numbers).
"""

from __future__ import annotations

import math

import numpy as np

DELTA = 1.25


def _as_np(a) -> np.ndarray:
    if hasattr(a, "detach"):  # a torch tensor
        a = a.detach().cpu().numpy()
    return np.asarray(a, dtype=np.float64)


class MetricAccumulator:
    def __init__(self, min_depth: float = 0.1, max_depth: float = 20.0, clamp_pred: bool = True):
        if not 0 <= min_depth < max_depth:
            raise ValueError(f"need 0 <= min_depth < max_depth, got {min_depth}, {max_depth}")
        self.min_depth, self.max_depth, self.clamp_pred = float(min_depth), float(max_depth), clamp_pred
        self.n = 0
        self.abs_rel_sum = 0.0
        self.sq_err_sum = 0.0
        self.delta1_count = 0

    def update(self, pred, gt) -> MetricAccumulator:
        p, g = _as_np(pred), _as_np(gt)
        if p.shape != g.shape:
            raise ValueError(f"pred {p.shape} and gt {g.shape} differ in shape")
        valid = np.isfinite(g) & (g > self.min_depth) & (g < self.max_depth) & np.isfinite(p)
        p, g = p[valid], g[valid]
        if self.clamp_pred:
            p = np.clip(p, self.min_depth, self.max_depth)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.maximum(p / g, g / p)  # p may be 0 only when clamp_pred is off -> inf, not < 1.25
        self.n += int(p.size)
        self.abs_rel_sum += float(np.sum(np.abs(p - g) / g))
        self.sq_err_sum += float(np.sum((p - g) ** 2))
        self.delta1_count += int(np.count_nonzero(ratio < DELTA))
        return self

    def result(self) -> dict:
        """{abs_rel, rmse, delta1, n}; the three metrics are NaN when no pixel was valid."""
        if self.n == 0:
            return {"abs_rel": math.nan, "rmse": math.nan, "delta1": math.nan, "n": 0}
        return {"abs_rel": self.abs_rel_sum / self.n, "rmse": math.sqrt(self.sq_err_sum / self.n),
                "delta1": self.delta1_count / self.n, "n": self.n}

