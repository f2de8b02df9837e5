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
