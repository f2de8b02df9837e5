"""Which procedural arenas a session may learn in and which ones only judge it (DESIGN.md's evaluation
protocol; docs/architecture.md, "Places"). An arena seed names one arena of `sim_client.random_arenas`
(`procedural_arena(seed)`); the two ranges never meet, and seeds used for depth data and depth
scoring lie in neither, so that a score on a held-out arena is a score on a place nothing has seen:
no training, no choice of settings, no checkpoint pick.
"""

import re

TRAIN_ARENA_SEEDS = range(100_000, 1_000_000)
EVAL_ARENA_SEEDS = range(1_000_000, 1_100_000)
PLACES = r"^procedural(:\d+)?$"  # training across places: "procedural", or "procedural:SEED" (the first arena)


def is_places(spec: str | None) -> bool:
    return spec is not None and re.fullmatch(PLACES, str(spec)) is not None


def first_training_seed(spec: str) -> int:
    """The first arena seed of a `procedural[:SEED]` spec, a training seed or a ValueError."""
    if not is_places(spec):
        raise ValueError(f"{spec!r} is not procedural or procedural:SEED")
    return training_arena_seed(int(spec.split(":")[1])) if ":" in spec else TRAIN_ARENA_SEEDS.start


def training_arena_seed(seed: int) -> int:
    """`seed` if a session may train in its arena; a ValueError that says why not otherwise."""
    seed = int(seed)
    if seed in EVAL_ARENA_SEEDS:
        raise ValueError(f"arena seed {seed} is held out for evaluation ({_span(EVAL_ARENA_SEEDS)}); "
                         f"train on {_span(TRAIN_ARENA_SEEDS)}")
    if seed not in TRAIN_ARENA_SEEDS:
        raise ValueError(f"arena seed {seed} is outside the training range {_span(TRAIN_ARENA_SEEDS)}")
    return seed


def evaluation_arena_seed(seed: int) -> int:
    """`seed` if its arena is held out; a ValueError if a session could have trained there."""
    seed = int(seed)
    if seed not in EVAL_ARENA_SEEDS:
        raise ValueError(f"arena seed {seed} is not held out: evaluation flies {_span(EVAL_ARENA_SEEDS)} only"
                         + (" (that seed is a training arena)" if seed in TRAIN_ARENA_SEEDS else ""))
    return seed


def _span(r: range) -> str:
    return f"{r.start}-{r.stop - 1}"
