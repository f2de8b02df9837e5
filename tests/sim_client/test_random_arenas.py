"""Procedural arena files (sim_client/random_arenas.py): the flight-pose set's held-out arenas
come back byte for byte from their seed, and every start is free of furniture."""

import math
from pathlib import Path

from sim_client.arena import load_arena
from sim_client.random_arenas import write_random_arenas
from sim_client.world import World

SHIPPED_SET = "server/depth/flight_set/arenas"


def test_the_flight_sets_arenas_reproduce_from_their_seed(tmp_path):
    root = Path(__file__).resolve().parents[2]
    (path,) = write_random_arenas(tmp_path, 1, 9001)
    assert path.name == "unseen-9001-0.json"
    assert path.read_bytes() == (root / SHIPPED_SET / path.name).read_bytes()
    arena = load_arena(path)
    world = World(arena)
    try:
        assert all(not world.in_contact(s.xy[0], s.xy[1], math.radians(s.yaw_deg)) for s in arena.starts)
    finally:
        world.close()
