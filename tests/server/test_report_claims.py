"""REPORT.md checks the paper's claims on the numbers, hand-computed here."""

from server.evaluation.report import LABELS
from server.evaluation.report_figures import claims


def _ms(**sf):
    return {m.replace("_", "-"): {"safe_flight_mean": v} for m, v in sf.items()}


def test_the_ordering_and_ratios_when_the_claims_hold():
    lines = claims(_ms(sl=10.0, lrs=20.0, ss=30.0, navren=60.0, sb3_dqn=20.0), LABELS)
    assert lines[0] == "- SL < LRS < SS < NAVREN-RL: holds (found SL < LRS < SS < NAVREN-RL)"
    assert "NAVREN-RL / SS = 2.00 (claim ≥ 1.5: met)" in lines[1]
    assert "NAVREN-RL / SB3 DQN = 3.00 (claim ≥ 2.0: met)" in lines[2]


def test_the_oracle_and_paper_ratios():
    lines = claims(_ms(ss=20.0, navren=30.0, paper=12.0, navren_oracle=31.0, paper_oracle=10.0,
                       sb3_dqn_oracle=15.0), LABELS)
    assert lines[0] == "- NAVREN-RL (oracle depth) / SS = 1.55 (claim ≥ 1.5: met)"
    assert lines[1] == "- NAVREN-RL (oracle depth) / SB3 DQN (oracle depth) = 2.07 (claim ≥ 2.0: met)"
    assert lines[2] == "- NAVREN-RL / NAVREN-RL as written (`paper`) = 2.50 (claim ≥ 3.0: not met)"
    assert lines[3].endswith("= 3.10 (claim ≥ 3.0: met)")


def test_the_ablation_table_gives_each_departures_share():
    from server.evaluation.report_figures import ablation_table

    ms = {"navren": {"safe_flight_mean": 30.0, "safe_flight_std": 1.0, "seeds": 5},
          "paper": {"safe_flight_mean": 10.0, "safe_flight_std": 2.0, "seeds": 5}}
    abl = {"turn_cost": {"safe_flight_mean": 15.0, "safe_flight_std": 3.0, "seeds": 3}}
    rows = ablation_table("hallway", ms, abl)
    assert "| without `turn_cost` (0.1 → the paper's 0.0) | 15.0 ± 3.0 | 3 | 75% |" in rows
    assert "| `paper` (none) | 10.0 ± 2.0 | 5 | 100% |" in rows
    assert ablation_table("hallway", ms, {}) == []


def test_the_ordering_and_ratios_when_they_fail():
    lines = claims(_ms(sl=11.0, lrs=18.0, ss=37.5, navren=3.0, sb3_dqn=1.5), LABELS)
    assert lines[0] == "- SL < LRS < SS < NAVREN-RL: does not hold (found NAVREN-RL < SL < LRS < SS)"
    assert "NAVREN-RL / SS = 0.08 (claim ≥ 1.5: not met)" in lines[1]
    assert "NAVREN-RL / SB3 DQN = 2.00 (claim ≥ 2.0: met)" in lines[2]
    assert claims(_ms(sl=1.0), LABELS) == []


def test_the_reward_greedy_line_compares_the_rewards_maximiser_with_ss():
    lines = claims(_ms(sl=11.0, lrs=18.0, ss=40.0, navren=3.0, reward_greedy=5.0), LABELS)
    assert lines[-2].startswith("- reward-greedy / SS = 0.12: ")
    assert not any("reward-greedy" in x for x in claims(_ms(sl=11.0, lrs=18.0, ss=40.0, navren=3.0), LABELS))
