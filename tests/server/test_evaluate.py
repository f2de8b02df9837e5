"""The evaluation harness on hand-made cases: end rules, distances, random free poses, aggregation."""

import numpy as np
import pytest

from protocol import Action
from server.evaluation.greedy_flights import FlightResult, eval_link, evaluate_link, flight_plan, fly, summarize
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
    # Exact kinematics: every step but the last covers 0.25 m; the last stops at the contact and is not
    # distance flown (Step.forward_m: the flight before the crash, as the paper's safe flight).
    assert f.distance_m == pytest.approx((f.steps - 1) * 0.25, abs=0.05)
    (x0, y0), (x1, y1) = f.trajectory[0], f.trajectory[-2]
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
    assert (r["flights"], r["seeds"], r["random_poses"]) == (6, 2, 0)


def test_random_poses_count_in_safe_flight_and_not_in_the_total():
    fixed = [FlightResult(i, i, x, 1, "collision", []) for i, x in enumerate([1.0, 2.0, 3.0])]
    free = [FlightResult(None, 3 + j, x, 1, "stuck", [], pose_seed=3 + j) for j, x in enumerate([10.0, 14.0])]
    r = summarize(fixed + free, n_starts=3)
    assert r["safe_flight_mean"] == pytest.approx(30.0 / 5)
    assert r["total_mean"] == pytest.approx(6.0)  # the paper's Table II total: the fixed starts alone
    assert (r["flights"], r["seeds"], r["random_poses"]) == (5, 1, 2)
    with pytest.raises(ValueError, match="not whole repeats of the 3 starts"):
        summarize(fixed[:2] + free, n_starts=3)


def test_the_flight_plan_is_the_starts_then_the_random_poses_from_the_seed():
    plan = flight_plan(n_starts=2, random_poses=3, seeds=2, seed=100)
    assert plan == [(0, None, 100), (1, None, 101), (None, 102, 102), (None, 103, 103), (None, 104, 104),
                    (0, None, 1100), (1, None, 1101), (None, 1102, 1102), (None, 1103, 1103), (None, 1104, 1104)]
    assert flight_plan(2, 3, 2, 100) == plan  # a pure function of the seed: every method flies the same poses
    with pytest.raises(ValueError, match="random poses must be ≥ 0"):
        flight_plan(5, -1, 1, 0)
    with pytest.raises(ValueError, match="at most 995 random poses"):
        flight_plan(5, 996, 1, 0)


def test_every_start_once_per_seed_with_distinct_seeds(link):
    r = evaluate_link(link, lambda lk: Turner(), seeds=2, seed=100, max_steps=5)
    assert [(f["start"], f["seed"]) for f in r["per_start"]] == \
        [(i, 100 + i) for i in range(5)] + [(i, 1100 + i) for i in range(5)]
    assert all(f["end"] == "cap" for f in r["per_start"])


def test_random_free_poses_are_flown_from_where_the_sim_draws_them(link):
    r = evaluate_link(link, lambda lk: Turner(), seed=100, max_steps=3, random_poses=3)
    free = [f for f in r["per_start"] if f["start"] is None]
    assert [f["pose_seed"] for f in free] == [105, 106, 107] and r["flights"] == 8
    starts = {tuple(s.xy) for s in link.world.arena.starts}
    begins = [tuple(f["trajectory"][0]) for f in free]
    assert len(set(begins)) == 3 and not set(begins) & starts
    again = evaluate_link(link, lambda lk: Turner(), seed=100, max_steps=3, random_poses=3)
    assert again["per_start"] == r["per_start"]  # the same poses and noise for every method


def test_a_flight_starts_at_a_start_or_a_free_pose(link):
    with pytest.raises(ValueError, match="give one of start and pose_seed"):
        fly(link, Turner(), start=0, seed=0, pose_seed=3)


def test_eval_link_flies_the_wire_frames_and_refuses_an_unknown_encoding():
    lk = eval_link("sc_room")
    try:
        assert (lk.frame_encoding, lk.jpeg_quality) == ("jpeg", 90)  # the frames training acts on
    finally:
        lk.close()
    with pytest.raises(ValueError, match="frame encoding 'png'"):
        eval_link("sc_room", frame_encoding="png")
