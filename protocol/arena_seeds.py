"""Which procedural arenas a session may learn in and which ones only judge it (DESIGN.md's evaluation
protocol; docs/architecture.md, "Places"). An arena seed names one arena of `sim_client.random_arenas`
(`procedural_arena(seed)`); the two ranges never meet, and seeds used for depth data and depth
scoring lie in neither, so that a score on a held-out arena is a score on a place nothing has seen:
no training, no choice of settings, no checkpoint pick.
"""

TRAIN_ARENA_SEEDS = range(100_000, 1_000_000)
EVAL_ARENA_SEEDS = range(1_000_000, 1_100_000)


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
