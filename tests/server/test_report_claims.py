"""The claims REPORT.md states (server/evaluation/claims.py), hand-computed, and their lines rendered from them."""

import pytest

from server.evaluation.claims import ablation_rows, aggregate, arena_claims
from server.evaluation.report import LABELS
from server.evaluation.report_figures import ablation_table, claim_line, claims_block


def runs(*safe_flights, seeds=None):
    return [{"safe_flight_mean": v, "total_mean": 5 * v, "flights": 20, "train_seed": s}
            for v, s in zip(safe_flights, seeds or range(len(safe_flights)))]


def by_claim(cs):
    return {c["claim"]: c for c in cs}


def test_aggregate_keeps_the_old_keys_and_adds_the_iqm():
    a = aggregate(runs(1.0, 2.0, 3.0, 4.0))
    assert a["safe_flight_mean"] == 2.5 and a["safe_flight_std"] == pytest.approx(1.118, abs=1e-3)
    assert (a["total_mean"], a["seeds"], a["flights"], a["iqm"]) == (12.5, 4, 80, 2.5)
    assert a["iqm_ci95"][0] <= 2.5 <= a["iqm_ci95"][1]


def test_the_ordering_is_pairwise_claims():
    cs = by_claim(arena_claims("hallway", {"sl": runs(10, 10), "lrs": runs(20, 22), "ss": runs(30, 33),
                                           "navren": runs(25, 40)}, LABELS))
    assert set(cs) == {"LRS > SL", "SS > LRS", "NAVREN-RL > SS", "NAVREN-RL ≥ 1.5× SS"}
    c = cs["LRS > SL"]
    assert (c["ratio"], c["ci95"], c["p_improvement"], c["met"], c["verdict"]) == (2.1, [2.0, 2.2], 1.0, True, "met")
    c = cs["NAVREN-RL > SS"]  # IQM 32.5 over 31.5, but a run of each way: not shown
    assert c["ratio"] == pytest.approx(32.5 / 31.5, abs=1e-3) and c["p_improvement"] == 0.5
    assert (c["met"], c["verdict"]) == (False, "not shown") and c["ci95"][0] < 1.0 < c["ci95"][1]


def test_a_ratio_claim_is_met_only_when_its_whole_interval_clears_the_goal():
    cs = by_claim(arena_claims("sc_room", {"navren": runs(30, 30, 30), "paper": runs(9, 10, 11),
                                           "navren-oracle": runs(20, 20), "paper-oracle": runs(10, 10)}, LABELS))
    c = cs["NAVREN-RL ≥ 3× NAVREN-RL as written (`paper`)"]
    assert c["ratio"] == 3.0 and c["ci95"][0] < 3.0 < c["ci95"][1] and c["verdict"] == "not shown" and not c["met"]
    c = cs["NAVREN-RL (oracle depth) ≥ 3× NAVREN-RL as written (`paper`, oracle depth)"]
    assert (c["ratio"], c["verdict"], c["arena"], c["seeds"]) == (2.0, "not met", "sc_room", [2, 2])
    assert arena_claims("sc_room", {"navren": runs(1)}, LABELS) == []  # no pair run: no claim


def test_a_claim_line_is_its_entry():
    c = by_claim(arena_claims("hallway", {"sl": runs(10, 10), "lrs": runs(20, 22)}, LABELS))["LRS > SL"]
    assert claim_line(c) == ("- LRS > SL: IQM ratio 2.10 [2.00, 2.20], P(improvement) 1.00 [1.00, 1.00] "
                             "over 2 and 2 runs: met")
    c = dict(c, ratio=None, ci95=[None, None], verdict="not met")  # their IQM 0 and ours too: undefined
    assert "IQM ratio – [–, –]" in claim_line(c)
    c = dict(c, ci95=[0.77, None])  # some resamples of theirs 0: no upper bound
    assert "IQM ratio – [0.77, ∞]" in claim_line(c)
    c = dict(c, verdict="not shown")
    assert claim_line(c).endswith(": not shown (the ratio clears the goal, its interval does not)")


def test_a_ratio_over_an_iqm_of_zero_is_unbounded():
    c = arena_claims("hallway", {"sl": runs(0.0, 0.0), "lrs": runs(2.0, 3.0)}, LABELS)[0]
    assert (c["ratio"], c["ci95"], c["unbounded"], c["met"]) == (None, [None, None], True, True)
    assert "IQM ratio ∞ [∞, ∞]" in claim_line(c) and claim_line(c).endswith(": met")


def test_the_reward_greedy_line_compares_the_rewards_maximiser_with_ss():
    ms = {"ss": aggregate(runs(40.0)), "reward-greedy": aggregate(runs(5.0))}
    assert claims_block([], ms)[0].startswith("- reward-greedy / SS = 0.12 (IQMs): ")
    assert claims_block([], {"ss": ms["ss"]}) == []


def test_ablations_compare_with_navren_on_their_own_seeds():
    ms = {"navren": runs(30.0, 30.0, 30.0, 90.0, 90.0), "paper": runs(10.0, 10.0, 10.0, 0.0, 0.0)}
    rows = ablation_rows(ms, {"turn_cost": runs(15.0, 15.0, 15.0), "gamma": runs(50.0, seeds=[4])})
    turn, gamma = rows
    # Seeds 0-2 only: navren's IQM there is 30 (not its 5-seed mean 54), paper's 10, so 15 costs 75 % of the gain.
    assert turn["seeds"] == [0, 1, 2] and turn["navren"]["iqm"] == 30.0 and turn["share"] == pytest.approx(0.75)
    assert turn["p_improvement"] == 1.0
    assert gamma["seeds"] == [4] and gamma["navren"]["iqm"] == 90.0 and gamma["share"] == pytest.approx(40 / 90)
    table = ablation_table("hallway", rows)
    assert "| without `turn_cost` (0.1 → the paper's 0.0) | 0, 1, 2 | 15.0 ± 0.0 | 15.0 [15.0, 15.0] " \
           "| 30.0 [30.0, 30.0] | 75% | 1.00 |" in table
    assert "| `paper` (none) | 0, 1, 2 | 10.0 ± 0.0 | 10.0 [10.0, 10.0] | | 100% | |" in table
    assert ablation_table("hallway", []) == []
    assert ablation_rows(ms, {"turn_cost": runs(1.0, seeds=[7])}) == []  # no seed in common: nothing to compare
