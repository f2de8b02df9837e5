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
ARENA_NAME = r"^[a-z][a-z0-9_]{0,39}$"  # a shipped arena of the sim, by name
_ENTRY = r"(procedural(:\d+)?|[a-z][a-z0-9_]{0,39})"
PLACE_LIST = rf"^{_ENTRY}(,{_ENTRY})*$"  # a session's places: procedural and shipped arenas, episode by episode


def is_places(spec: str | None) -> bool:
    return spec is not None and re.fullmatch(PLACES, str(spec)) is not None


def first_training_seed(spec: str) -> int:
    """The first arena seed of a `procedural[:SEED]` spec, a training seed or a ValueError."""
    if not is_places(spec):
        raise ValueError(f"{spec!r} is not procedural or procedural:SEED")
    return training_arena_seed(int(spec.split(":")[1])) if ":" in spec else TRAIN_ARENA_SEEDS.start


def places_of(spec: str) -> tuple[list[str], int | None]:
    """A place list's entries and the first seed of its procedural stream (None: no procedural entry);
    a ValueError that names the entry it cannot take."""
    if re.fullmatch(PLACE_LIST, str(spec)) is None:
        raise ValueError(f"{spec!r} is not a list of places: procedural, procedural:SEED or shipped arena names, "
                         "comma-separated")
    entries = str(spec).split(",")
    procedural = [e for e in entries if is_places(e)]
    if len({e for e in procedural if ":" in e}) > 1:
        raise ValueError(f"{spec!r}: one procedural stream a session; give its first seed once")
    seeded = [e for e in procedural if ":" in e]
    return entries, first_training_seed(seeded[0] if seeded else procedural[0]) if procedural else None


def place_of(spec: str, i: int) -> tuple[int | None, str | None]:
    """The i-th episode's place (from 0): (the procedural arena seed, None) or (None, a shipped arena's
    name). Episodes take the entries in turn; the procedural ones take the stream's next seeds."""
    entries, first = places_of(spec)
    entry = entries[i % len(entries)]
    if not is_places(entry):
        return None, entry
    per_round = sum(is_places(e) for e in entries)
    before = (i // len(entries)) * per_round + sum(is_places(e) for e in entries[:i % len(entries)])
    return training_arena_seed(first + before), None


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
