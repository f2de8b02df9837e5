"""Procedural arenas as arena files (DESIGN.md's arena format): held-out scenes for the depth
flight-pose set (server/depth/flight_set.py), drawn as the depth dataset draws its scenes, and the
places sessions train in and are judged in, one arena a seed, by family (sim_client/arena_families.py;
protocol/arena_seeds.py holds the seed ranges).

    python -m sim_client.random_arenas --out server/depth/flight_set/arenas --n 3 --seed 9001
    python -m sim_client.random_arenas --out data/arenas --procedural --seed 1000000 --n 10

A start inside furniture is dropped (the hull would touch it before any move).
"""

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from sim_client.arena import Arena


def arena_json(arena: Arena) -> dict:
    return arena.model_dump(by_alias=True, exclude_none=True, mode="json")


def write_random_arenas(out: Path, n: int, seed: int) -> list[Path]:
    from sim_client.depth_dataset import random_arena
    from sim_client.world import World

    rng, paths = np.random.default_rng(seed), []
    out.mkdir(parents=True, exist_ok=True)
    while len(paths) < n:
        arena = random_arena(rng)
        world = World(arena)
        try:
            starts = [s for s in arena.starts if not world.in_contact(s.xy[0], s.xy[1], np.radians(s.yaw_deg))]
        finally:
            world.close()
        if not starts:
            continue
        name = f"unseen-{seed}-{len(paths)}"
        data = {**arena_json(arena), "name": name, "starts": [s.model_dump(mode="json") for s in starts]}
        path = out / f"{name}.json"
        path.write_text(json.dumps(data, indent=1) + "\n")
        paths.append(path)
    return paths


def procedural_arena(seed: int, family: str | None = None) -> Arena:
    """Arena `seed` (protocol/arena_seeds.py says which seeds train and which judge), of `family` or,
    by default, of the family the seed picks. Furniture a start would touch is taken out around it."""
    from sim_client.arena_families import FAMILIES, family_arena
    from sim_client.world import World

    arena = family_arena(family or FAMILIES[int(seed) % len(FAMILIES)], seed)
    for reach in (1.0, 1.5, 2.5, 4.0, math.inf):  # wider until every start is clear
        world = World(arena)
        try:
            touching = [s for s in arena.starts if world.in_contact(s.xy[0], s.xy[1], np.radians(s.yaw_deg))]
        finally:
            world.close()
        if not touching:
            return arena
        data = arena_json(arena)
        data["objects"] = [d for d, o in zip(data["objects"], arena.objects)
                           if all(math.dist(o.center[:2], s.xy) >= reach for s in touching)]
        arena = Arena.model_validate(data)
    raise ValueError(f"arena seed {seed}: a start touches a wall")  # a family's starts are inside its rooms


def world_in_arena(world, seed: int):
    """A new world in procedural arena `seed`, with `world`'s settings and noise stream, lit and seen
    through a camera drawn from the seed as the depth data's are; `world` is closed."""
    from sim_client.depth_dataset import RANGES, _random_light
    from sim_client.world import Look, World

    new = World(procedural_arena(seed), world.s)
    new.rng = world.rng
    rng = np.random.default_rng([int(seed), 0x100C])
    new.look = Look(light=_random_light(rng), gain=rng.uniform(*RANGES["gain"]) * rng.uniform(*RANGES["channel_gain"], 3),
                    offset=float(rng.uniform(*RANGES["offset"])),
                    blur_sigma=float(rng.uniform(0.5, 1.3)) if rng.random() < RANGES["blur_p"] else None,
                    noise_sigma=float(rng.uniform(*RANGES["noise_sigma"])),
                    jpeg_quality=int(rng.integers(RANGES["jpeg_quality"][0], RANGES["jpeg_quality"][1] + 1)), rng=rng)
    world.close()
    return new


def world_in_shipped(world, name: str):
    """A new world in the shipped arena `name`, with `world`'s settings and noise stream and the shipped
    look (a session that mixes its home arena into its places flies it as at home); `world` is closed."""
    from sim_client.arena import ARENA_DIR, ArenaError, arena_names, load_arena
    from sim_client.world import World

    path = ARENA_DIR / f"{name}.json"  # by name only: a place list never names a file on the sim's disk
    if not path.is_file():
        raise ArenaError(f"unknown arena {name!r}: not one of the sim's shipped arenas {arena_names()}")
    new = World(load_arena(path), world.s)
    new.rng = world.rng
    world.close()
    return new


def write_procedural_arenas(out: Path, seeds, family: str | None = None) -> list[Path]:
    """One file per arena seed, named `<family>-<seed>.json`."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in seeds:
        arena = procedural_arena(seed, family)
        paths.append(out / f"{arena.name}.json")
        paths[-1].write_text(json.dumps(arena_json(arena), indent=1) + "\n")
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_client.random_arenas", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder for the arena JSON files")
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--seed", type=int, default=9001)
    ap.add_argument("--procedural", action="store_true",
                    help="arenas SEED..SEED+N-1 of the families (sim_client/arena_families.py), one per seed")
    ap.add_argument("--family", help="with --procedural: every arena of this family")
    a = ap.parse_args(argv)
    try:
        paths = (write_procedural_arenas(Path(a.out), range(a.seed, a.seed + a.n), a.family) if a.procedural
                 else write_random_arenas(Path(a.out), a.n, a.seed))
    except ValueError as e:
        print(f"python -m sim_client.random_arenas: {e}", file=sys.stderr)
        return 2
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
