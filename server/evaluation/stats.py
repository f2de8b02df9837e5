"""How sure the report is (docs/architecture.md, "Evaluation"): the interquartile mean, stratified-
bootstrap confidence intervals and the probability of improvement, as Agarwal et al. (2021,
"Deep RL at the edge of the statistical precipice") define them and their `rliable` computes them.

Hand-written on numpy: scipy is not installed, and rliable brings scipy, arch and their
dependencies for four short functions. The definitions follow rliable's exactly:

- IQM is rliable's `scipy.stats.trim_mean(x, 0.25)`: it cuts int(n/4) runs from each end and
  averages the rest. For n not divisible by 4 that cuts less than a quarter (5 runs: 1 from
  each end, the middle 3 averaged); it gives no fractional weight to the runs at the cut.
- Intervals are percentile intervals of a bootstrap that resamples runs with replacement within
  each task (stratum), each method's runs independently of the other's.
- P(X > Y) is the Mann-Whitney statistic of one task (ties count 1/2), averaged over the tasks.

A "task" here is an arena; a "run" a training seed, scored by its checkpoint's mean distance
over its flights. Every interval is seeded: the same runs give the same report.
"""

import math
from collections.abc import Callable, Sequence

import numpy as np

REPS = 2000  # bootstrap resamples: the 95 % bounds move by about 1 % of the interval's width between seeds
LEVEL = 0.95
SEED = 0

Tasks = Sequence[Sequence[float]]  # one sequence of run scores per task


def _runs(x, what: str = "scores") -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1 or not len(a):
        raise ValueError(f"{what}: need a flat, non-empty list of run scores (got shape {a.shape})")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what}: every run score must be finite (got {a.tolist()})")
    return a


def _tasks(tasks: Tasks, what: str) -> list[np.ndarray]:
    if isinstance(tasks, np.ndarray) or not len(tasks):
        raise ValueError(f"{what}: need a list of tasks, each a list of run scores")
    return [_runs(t, f"{what}, task {i}") for i, t in enumerate(tasks)]


def iqm(x) -> float:
    """Interquartile mean: rliable's scipy.stats.trim_mean(x, 0.25) (see the module's docstring)."""
    a = np.sort(_runs(x))
    cut = int(0.25 * len(a))
    return float(a[cut:len(a) - cut].mean())


def iqm_of_tasks(tasks: Tasks) -> float:
    """IQM over the runs of every task pooled, as rliable's aggregate_iqm."""
    return iqm(np.concatenate(_tasks(tasks, "IQM")))


def p_improvement(x_tasks: Tasks, y_tasks: Tasks) -> float:
    """P(X > Y): the chance that a run of X scores above a run of Y (ties count 1/2), averaged over tasks."""
    xs, ys = _tasks(x_tasks, "X"), _tasks(y_tasks, "Y")
    if len(xs) != len(ys):
        raise ValueError(f"P(X > Y): X has {len(xs)} tasks, Y {len(ys)}")
    per_task = [np.mean((x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])) for x, y in zip(xs, ys)]
    return float(np.mean(per_task))


def iqm_ratio(x_tasks: Tasks, y_tasks: Tasks) -> float:
    """IQM(X) / IQM(Y); ±inf when only Y's IQM is 0, nan when both are."""
    num, den = iqm_of_tasks(x_tasks), iqm_of_tasks(y_tasks)
    if den == 0:
        return float("nan") if num == 0 else math.copysign(math.inf, num)
    return num / den


def bootstrap_ci(statistic: Callable[..., float], *samples: Tasks, reps: int = REPS, seed: int = SEED,
                 level: float = LEVEL) -> tuple[float, float]:
    """Percentile interval of `statistic(*samples)` under the stratified bootstrap: every sample's runs
    are resampled with replacement within each of its tasks, each sample on its own.

    Resamples where the statistic is undefined (nan, a ratio of two zero IQMs) are left out; an
    interval end may be inf (a ratio over an IQM that resamples to 0)."""
    if reps < 1 or not 0.0 < level < 1.0:
        raise ValueError(f"bootstrap: reps must be ≥ 1 and the level in (0, 1) (got {reps}, {level})")
    if not samples:
        raise ValueError("bootstrap: no sample to resample")
    checked = [_tasks(s, f"sample {i}") for i, s in enumerate(samples)]
    rng = np.random.default_rng(seed)
    values = np.empty(reps)
    for r in range(reps):
        values[r] = statistic(*[[t[rng.integers(0, len(t), len(t))] for t in s] for s in checked])
    values = values[~np.isnan(values)]
    if not len(values):
        return float("nan"), float("nan")
    tail = 100.0 * (1.0 - level) / 2.0
    # The resamples at or just outside each bound, not interpolated: a hair wider, and exact among inf.
    return (float(np.percentile(values, tail, method="lower")),
            float(np.percentile(values, 100.0 - tail, method="higher")))


def iqm_ci(tasks: Tasks, **kw) -> tuple[float, float]:
    """95 % interval of the IQM over runs."""
    return bootstrap_ci(iqm_of_tasks, tasks, **kw)


def p_improvement_ci(x_tasks: Tasks, y_tasks: Tasks, **kw) -> tuple[float, float]:
    return bootstrap_ci(p_improvement, x_tasks, y_tasks, **kw)


def iqm_ratio_ci(x_tasks: Tasks, y_tasks: Tasks, **kw) -> tuple[float, float]:
    return bootstrap_ci(iqm_ratio, x_tasks, y_tasks, **kw)
