"""Held out means held out (protocol/arena_seeds.py): training and evaluation arena seeds never meet,
the seeds behind the depth data and the depth scoring lie in neither, and each side refuses the other's."""

import pytest

from protocol.arena_seeds import EVAL_ARENA_SEEDS, TRAIN_ARENA_SEEDS, evaluation_arena_seed, training_arena_seed


def test_the_ranges_are_disjoint_and_clear_of_the_depth_seeds():
    assert not set(range(max(TRAIN_ARENA_SEEDS.start, EVAL_ARENA_SEEDS.start),
                         min(TRAIN_ARENA_SEEDS.stop, EVAL_ARENA_SEEDS.stop)))
    for depth_seed in (0, 1, 2, 3, 9001):  # sim_client.depth_dataset's scenes, the depth flight-pose set
        assert depth_seed not in TRAIN_ARENA_SEEDS and depth_seed not in EVAL_ARENA_SEEDS


def test_each_side_takes_its_own_seeds_and_refuses_the_others():
    assert training_arena_seed(TRAIN_ARENA_SEEDS.start) == TRAIN_ARENA_SEEDS.start
    assert evaluation_arena_seed(EVAL_ARENA_SEEDS.stop - 1) == EVAL_ARENA_SEEDS.stop - 1
    with pytest.raises(ValueError, match="held out for evaluation"):
        training_arena_seed(EVAL_ARENA_SEEDS.start)
    with pytest.raises(ValueError, match="outside the training range"):
        training_arena_seed(9001)
    with pytest.raises(ValueError, match="that seed is a training arena"):
        evaluation_arena_seed(TRAIN_ARENA_SEEDS.start + 5)
    with pytest.raises(ValueError, match="not held out"):
        evaluation_arena_seed(3)


def test_a_place_list_takes_its_entries_in_turn_and_one_procedural_stream():
    from protocol.arena_seeds import place_of, places_of

    assert [place_of("procedural:100010,hallway", i) for i in range(5)] == [
        (100_010, None), (None, "hallway"), (100_011, None), (None, "hallway"), (100_012, None)]
    assert [place_of("hallway,procedural,procedural", i) for i in range(6)] == [
        (None, "hallway"), (100_000, None), (100_001, None), (None, "hallway"), (100_002, None), (100_003, None)]
    assert [place_of("hallway,sc_room", i) for i in range(3)] == [(None, "hallway"), (None, "sc_room"),
                                                                    (None, "hallway")]
    assert places_of("sc_room") == (["sc_room"], None)
    with pytest.raises(ValueError, match="held out for evaluation"):
        places_of("hallway,procedural:1000000")
    with pytest.raises(ValueError, match="one procedural stream"):
        places_of("procedural:100000,procedural:200000")
    for bad in ("", "hallway,", "../etc", "Hallway", "procedural:x"):
        with pytest.raises(ValueError, match="not a list of places"):
            places_of(bad)


def test_a_reset_names_one_place():
    from protocol.messages import ResetRequest

    assert ResetRequest(arena="sc_room", free_pose_seed=3).arena == "sc_room"
    with pytest.raises(ValueError, match="one of arena and arena_seed"):
        ResetRequest(arena="sc_room", arena_seed=100_000)
    with pytest.raises(ValueError, match="pattern"):
        ResetRequest(arena="../hallway")
