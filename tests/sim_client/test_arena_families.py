"""Procedural arenas by family (sim_client/arena_families.py, sim_client/random_arenas.py): every family
builds, a seed gives the same arena every time, every start is free, and the files load as arenas."""

import json
import math

import pytest

from sim_client.arena import load_arena
from sim_client.arena_families import FAMILIES, family_arena
from sim_client.random_arenas import arena_json, main, procedural_arena, write_procedural_arenas
from sim_client.world import World


def free(arena) -> bool:
    world = World(arena)
    try:
        return all(not world.in_contact(s.xy[0], s.xy[1], math.radians(s.yaw_deg)) for s in arena.starts)
    finally:
        world.close()


@pytest.mark.parametrize("family", FAMILIES)
def test_each_family_builds_the_same_arena_from_a_seed_with_free_starts(family):
    for seed in (100_000, 100_001, 1_000_003):
        a, b = procedural_arena(seed, family), procedural_arena(seed, family)
        assert arena_json(a) == arena_json(b) and a.name == f"{family}-{seed}"
        assert a.starts and a.walls and free(a)
    assert arena_json(procedural_arena(100_000, family)) != arena_json(procedural_arena(100_001, family))


def test_the_families_differ_in_kind():
    office, corridor = family_arena("office", 100_000), family_arena("corridor", 100_000)
    cluttered, open_room = family_arena("cluttered", 100_000), family_arena("open", 100_000)
    area = {a.name: _area(a) for a in (cluttered, open_room)}
    density = {a.name: len(a.objects) / area[a.name] for a in (cluttered, open_room)}
    assert density["cluttered-100000"] > 3 * density["open-100000"]
    assert len(office.walls) > 4 and len(corridor.walls) > 4  # partitions, side rooms: more than a box
    assert family_arena("office", 1).starts[0].yaw_deg == 0.0  # down the corridor first


def _area(arena) -> float:
    xs = [p for w in arena.walls for p in (w.from_[0], w.to[0])]
    ys = [p for w in arena.walls for p in (w.from_[1], w.to[1])]
    return (max(xs) - min(xs)) * (max(ys) - min(ys))


def test_a_seed_picks_its_family_and_the_files_load(tmp_path):
    paths = write_procedural_arenas(tmp_path, range(1_000_000, 1_000_005))
    assert [p.name for p in paths] == [f"{FAMILIES[s % 5]}-{s}.json" for s in range(1_000_000, 1_000_005)]
    for p in paths:
        assert json.loads(p.read_text())["name"] == p.stem
        assert load_arena(p).name == p.stem


def test_the_command_writes_files_and_refuses_an_unknown_family(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--procedural", "--seed", "1000000", "--n", "2", "--family", "lounge"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lounge-1000000.json", "lounge-1000001.json"]
    assert main(["--out", str(tmp_path), "--procedural", "--seed", "5", "--family", "castle"]) == 2
    assert "unknown arena family 'castle'" in capsys.readouterr().err


def test_the_env_moves_to_another_place_on_reset():
    import gymnasium as gym

    env = gym.make("sim_client:navren/Arena-v0", arena="hallway").unwrapped
    env.reset(seed=3)
    rng = env.world.rng
    _, info = env.reset(options={"arena_seed": 100_004, "free_pose_seed": 100_004})
    assert env.world.arena.name == "cluttered-100004" and env.world.rng is rng  # the noise stream goes on
    frame, *_ = env.step(0)
    assert frame.shape == (env.world.s.height, env.world.s.width, 3)
    env.close()


def test_a_place_has_its_own_light_and_camera_drawn_from_its_seed():
    from sim_client.random_arenas import world_in_arena
    from sim_client.world import World

    looks = []
    for _ in range(2):
        w = world_in_arena(World(load_arena("hallway")), 100_003)
        w.reset(start=0)
        looks.append((w.look.light, w.render()[0]))
        w.close()
    assert looks[0][0] == looks[1][0] and (looks[0][1] == looks[1][1]).all()  # the same place, the same look
    other = world_in_arena(World(load_arena("hallway")), 100_008)  # another open room, another light
    assert other.look.light != looks[0][0]
    plain = World(procedural_arena(100_003))
    plain.reset(start=0)
    assert plain.look is None and not (plain.render()[0] == looks[0][1]).all()  # lit and seen otherwise
    plain.close()
    other.close()
