import pytest

from server.rl.aggregation import FORWARD, LEFT, RIGHT, aggregated_transitions


def test_forward_crash_adds_only_forward_from_the_crash_state():
    # s_t --F--> s'_t=10 (crash); recovery goes backward through 11, 12: nothing more.
    assert aggregated_transitions(FORWARD, 10, [11, 12]) == [(10, FORWARD, 10, -1.0)]


def test_left_crash_trace_gives_the_papers_tuples():
    # s_t --L--> 20 (crash), recovery by R: 20 -> 21 -> 22 (d_c >= d_recover at 22)
    assert aggregated_transitions(LEFT, 20, [21, 22]) == [
        (20, FORWARD, 20, -1.0),
        (21, LEFT, 20, -1.0), (21, FORWARD, 21, -1.0),
        (22, LEFT, 21, -1.0), (22, FORWARD, 22, -1.0),
    ]


def test_right_crash_with_the_literal_label_and_a_custom_crash_reward():
    assert aggregated_transitions(RIGHT, 5, [6], r_crash=-0.5, turn_label="opposite") == [
        (5, FORWARD, 5, -0.5), (6, LEFT, 5, -0.5), (6, FORWARD, 6, -0.5)]


def test_turn_crash_without_recovery_steps_and_a_bad_action():
    assert aggregated_transitions(RIGHT, 1, []) == [(1, FORWARD, 1, -1.0)]
    with pytest.raises(ValueError, match="not in the learned action space"):
        aggregated_transitions(3, 1, [])


def test_crashing_flags_keep_forward_labels_off_recovered_states():
    # s_t --L--> 20 (crash); recovery by R through 21 (still under d_thresh) and 22 (recovered):
    # forward from 22 is safe, so only 21 gets (r_i, F, r_i, r_crash).
    assert aggregated_transitions(LEFT, 20, [21, 22], crashing=[True, False]) == [
        (20, FORWARD, 20, -1.0),
        (21, LEFT, 20, -1.0), (21, FORWARD, 21, -1.0),
        (22, LEFT, 21, -1.0),
    ]
    assert aggregated_transitions(FORWARD, 10, [11], crashing=[False]) == [(10, FORWARD, 10, -1.0)]
    with pytest.raises(ValueError, match="2 flags for 1 recovery states"):
        aggregated_transitions(RIGHT, 1, [2], crashing=[True, True])
