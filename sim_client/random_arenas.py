"""Procedural arenas as arena files (DESIGN.md's arena format): held-out scenes for the depth
flight-pose set (server/depth/flight_set.py), drawn as the depth dataset draws its scenes.

    python -m sim_client.random_arenas --out server/depth/flight_set/arenas --n 3 --seed 9001

A start inside furniture is dropped (the hull would touch it before any move).
"""

import argparse
import json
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_client.random_arenas", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder for the arena JSON files")
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--seed", type=int, default=9001)
    a = ap.parse_args(argv)
    for path in write_random_arenas(Path(a.out), a.n, a.seed):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
