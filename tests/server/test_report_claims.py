"""REPORT.md checks the paper's claims on the numbers, hand-computed here."""

from server.report import LABELS
from server.report_figures import claims


def _ms(**sf):
    return {m.replace("_", "-"): {"safe_flight_mean": v} for m, v in sf.items()}


def test_the_ordering_and_ratios_when_the_claims_hold():
    lines = claims(_ms(sl=10.0, lrs=20.0, ss=30.0, navren=60.0, sb3_dqn=20.0), LABELS)
    assert lines[0] == "- SL < LRS < SS < NAVREN-RL: holds (found SL < LRS < SS < NAVREN-RL)"
    assert "NAVREN-RL / SS = 2.00 (claim ≥ 1.5: met)" in lines[1]
    assert "NAVREN-RL / SB3 DQN = 3.00 (claim ≥ 2.0: met)" in lines[2]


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
