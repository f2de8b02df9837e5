"""The evaluation harness on hand-made cases: end rules, distances, aggregation."""

import numpy as np
import pytest

from protocol import Action
from server.evaluation.evaluate import FlightResult, eval_link, evaluate_link, fly, summarize
from server.runtime.policies import StraightLine


class Turner:
    def act(self, frame, depth, mask=frozenset()):
        return Action.left


@pytest.fixture(scope="module")
def link():
    lk = eval_link("hallway", sim={"noise_dist_m": 0.0, "noise_yaw_deg": 0.0, "noise_drift_m": 0.0})
    yield lk
    lk.close()


def test_turning_on_the_spot_is_stuck_after_ten_actions(link):
    f = fly(link, Turner(), start=0, seed=0)
    assert (f.end, f.steps, f.distance_m) == ("stuck", 10, 0.0)
    assert len(f.trajectory) == 11


def test_straight_line_hits_the_wall_and_counts_forward_distance(link):
    f = fly(link, StraightLine(), start=0, seed=0)
    assert f.end == "collision"
    # Exact kinematics: every step but the last covers 0.25 m; the last stops at the contact.
    assert (f.steps - 1) * 0.25 <= f.distance_m <= f.steps * 0.25
    (x0, y0), (x1, y1) = f.trajectory[0], f.trajectory[-1]
    assert f.distance_m == pytest.approx(np.hypot(x1 - x0, y1 - y0), abs=1e-2)


def test_step_cap(link):
    f = fly(link, StraightLine(), start=0, seed=0, max_steps=3)
    assert (f.end, f.steps, f.distance_m) == ("cap", 3, 0.75)


def test_summarize_over_seeds_by_hand():
    d = [1.0, 2.0, 3.0, 5.0, 5.0, 8.0]  # 2 seeds x 3 starts
    flights = [FlightResult(i % 3, i, x, 1, "collision", []) for i, x in enumerate(d)]
    r = summarize(flights, n_starts=3)
    assert r["safe_flight_mean"] == pytest.approx(4.0)
    assert r["safe_flight_std"] == pytest.approx(np.std(d), abs=1e-3)
    assert r["total_mean"] == pytest.approx((6.0 + 18.0) / 2)
    assert (r["flights"], r["seeds"]) == (6, 2)


def test_every_start_once_per_seed_with_distinct_seeds(link):
    r = evaluate_link(link, lambda lk: Turner(), seeds=2, seed=100, max_steps=5)
    assert [(f["start"], f["seed"]) for f in r["per_start"]] == \
        [(i, 100 + i) for i in range(5)] + [(i, 1100 + i) for i in range(5)]
    assert all(f["end"] == "cap" for f in r["per_start"])
