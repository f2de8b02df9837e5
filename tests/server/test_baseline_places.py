"""The baselines across places (server/evaluation/baselines/places.py): every reset of their env is the
next procedural training arena, from a free pose in it; a held-out seed is refused."""

import numpy as np
import pytest

from server.evaluation.baselines.places import baseline_env
from server.evaluation.baselines.ss import collect_ss


def test_every_reset_is_the_next_training_arena():
    env = baseline_env("procedural:100020", max_steps=50)
    try:
        names = []
        for _ in range(3):
            env.reset(options={"start": 0})  # the caller's start is a place's free pose instead
            names.append(env.unwrapped.world.arena.name)
        assert names == ["office-100020", "lounge-100021", "corridor-100022"]
    finally:
        env.close()
    one = baseline_env("hallway", max_steps=50)
    one.reset(options={"start": 0})
    assert one.unwrapped.world.arena.name == "hallway"
    one.close()
    with pytest.raises(ValueError, match="held out"):
        baseline_env("procedural:1000000").reset()


def test_ss_flies_into_a_new_place_after_each_crash():
    frames, labels = collect_ss("procedural:100030", 300, seed=0, progress=False)
    assert len(frames) == len(labels) > 50 and set(np.unique(labels)) == {0, 1}  # crashes and safe frames
