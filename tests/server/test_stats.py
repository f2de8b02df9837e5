"""server/evaluation/stats.py on hand-computed cases: IQM, P(X > Y), ratios, bootstrap intervals."""

import math

import numpy as np
import pytest

from server.evaluation.stats import (bootstrap_ci, iqm, iqm_ci, iqm_of_tasks, iqm_ratio, iqm_ratio_ci,
                                     p_improvement, p_improvement_ci)


def test_iqm_of_four_and_of_one_to_ten():
    assert iqm([1, 2, 3, 4]) == 2.5  # the middle two
    assert iqm([4, 1, 3, 2]) == 2.5  # order does not matter
    assert iqm(range(1, 11)) == pytest.approx(5.5)  # 3..8: int(2.5) = 2 cut from each end
    assert iqm([1, 2, 3, 4, 5, 6, 7, 100]) == pytest.approx(4.5)  # the outlier is cut


def test_iqm_of_five_is_trim_mean_which_cuts_whole_runs_only():
    # scipy.stats.trim_mean(x, 0.25), as rliable computes the IQM: int(1.25) = 1 run cut from each end
    # and the middle 3 averaged. A fractional-weight IQM would give (0.75·2 + 4 + 0.75·8) / 2.5 = 4.6.
    assert iqm([16, 1, 8, 2, 4]) == pytest.approx((2 + 4 + 8) / 3)
    assert iqm([5]) == 5.0 and iqm([1, 3]) == 2.0 and iqm([1, 2, 9]) == 4.0  # under 4 runs: the mean
    assert iqm(range(1, 8)) == pytest.approx(4.0)  # n = 7: 1 cut from each end, 2..6


def test_iqm_refuses_what_is_not_run_scores():
    with pytest.raises(ValueError, match="non-empty"):
        iqm([])
    with pytest.raises(ValueError, match="finite"):
        iqm([1.0, math.nan])
    with pytest.raises(ValueError, match="flat"):
        iqm([[1, 2], [3, 4]])


def test_iqm_of_tasks_pools_the_runs_of_every_task():
    assert iqm_of_tasks([[1, 2], [3, 4]]) == 2.5


def test_probability_of_improvement_by_hand():
    # X = {1, 3}, Y = {2, 3}: 1 < 2, 1 < 3, 3 > 2, 3 = 3 -> (0 + 0 + 1 + 0.5) / 4
    assert p_improvement([[1, 3]], [[2, 3]]) == pytest.approx(0.375)
    assert p_improvement([[2, 3]], [[1, 3]]) == pytest.approx(0.625)  # P(X > Y) + P(Y > X) = 1
    assert p_improvement([[5]], [[5]]) == 0.5
    # Averaged over tasks: 1 in the first, 0 in the second.
    assert p_improvement([[9, 9], [0]], [[1], [5, 6]]) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="X has 1 tasks, Y 2"):
        p_improvement([[1]], [[1], [2]])


def test_ratio_of_iqms():
    assert iqm_ratio([[2, 4, 6, 8]], [[1, 2, 3, 4]]) == pytest.approx(2.0)
    assert iqm_ratio([[1]], [[0]]) == math.inf and math.isnan(iqm_ratio([[0]], [[0]]))


def test_an_interval_holds_its_estimate_and_shrinks_with_more_runs():
    rng = np.random.default_rng(3)
    few, many = rng.normal(10, 2, 5), rng.normal(10, 2, 80)
    lo, hi = iqm_ci([few])
    assert lo <= iqm(few) <= hi
    lo2, hi2 = iqm_ci([many])
    assert lo2 <= iqm(many) <= hi2 and hi2 - lo2 < (hi - lo) / 2
    assert iqm_ci([few]) == (lo, hi)  # seeded: the same runs, the same interval
    assert iqm_ci([[4.0, 4.0, 4.0]]) == (4.0, 4.0)  # runs that agree leave nothing to resample


def test_the_bootstrap_resamples_within_each_task():
    # Two tasks on different scales: a resample that mixed them would give a task a run of the other.
    seen = []
    bootstrap_ci(lambda tasks: seen.append([set(t) for t in tasks]) or 0.0, [[1, 2, 3], [100, 200]], reps=50)
    assert all(a <= {1, 2, 3} and b <= {100, 200} for a, b in seen)
    with pytest.raises(ValueError, match="reps must be ≥ 1"):
        bootstrap_ci(iqm_of_tasks, [[1, 2]], reps=0)


def test_intervals_of_the_paired_statistics():
    x, y = [[10, 11, 12, 13, 14]], [[1, 2, 3, 4, 5]]
    assert p_improvement_ci(x, y) == (1.0, 1.0)  # every run of X above every run of Y in every resample
    lo, hi = iqm_ratio_ci(x, y)
    assert lo <= iqm_ratio(x, y) <= hi and lo > 2.0
    lo, hi = p_improvement_ci([[1, 3, 5]], [[2, 4, 6]])
    assert 0.0 <= lo <= p_improvement([[1, 3, 5]], [[2, 4, 6]]) <= hi <= 1.0
