"""The env a baseline collects its data in (docs/architecture.md, "Places"): one arena, or, across
places (`--arena procedural[:SEED]`), the next procedural training arena at every reset, from a
random free pose in it, as a NAVREN-RL session trained across places moves its sim."""

import gymnasium as gym

from protocol.arena_seeds import first_training_seed, is_places, training_arena_seed
from server.evaluation.greedy_flights import ENV_ID


class Places(gym.Wrapper):
    """Every reset moves to the next training arena (whatever start the caller asked for)."""

    def __init__(self, env, first: int):
        super().__init__(env)
        self.next = first

    def reset(self, *, seed=None, options=None):
        place, self.next = training_arena_seed(self.next), self.next + 1
        return self.env.reset(seed=seed, options={"arena_seed": place, "free_pose_seed": place})


def baseline_env(arena: str, **kw) -> gym.Env:
    if is_places(arena):
        return Places(gym.make(ENV_ID, arena="hallway", **kw), first_training_seed(arena))
    return gym.make(ENV_ID, arena=arena, **kw)
