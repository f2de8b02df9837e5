"""The depth dataset: procedural scenes, randomised rendering, deterministic shards, the CLI."""

import json
import math

import numpy as np
import pytest

from protocol.depth_shards import read_shards
from sim_client import depth_dataset as dd
from sim_client.arena import Arena, load_arena
from sim_client.materials import TILE_M
from sim_client.world import SimSettings, World


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    dd.generate(out, n=30, seed=7, shard_size=20, scenes_every=10)
    return out


def manifest(d):
    return json.loads((d / "manifest.json").read_text())


def test_random_arena_is_valid_and_varied():
    sizes, kinds = set(), set()
    for seed in range(12):
        a = dd.random_arena(np.random.default_rng(seed))
        assert isinstance(a, Arena)
        Arena.model_validate(a.model_dump(by_alias=True))  # survives a JSON round trip
        pts = np.array([w.from_ for w in a.walls] + [w.to for w in a.walls])
        sizes.add(tuple(np.round(np.ptp(pts, axis=0), 1)))
        kinds.add(a.name)
        assert all(2.2 <= w.height <= 3.5 for w in a.walls)
        assert all(w.color is not None for w in a.walls) and a.floor_color is not None
        assert len(dd.free_cells(a)) > 50
    assert len(sizes) == 12 and len(kinds) >= 3
    assert dd.random_arena(np.random.default_rng(3)) == dd.random_arena(np.random.default_rng(3))


def test_free_cells_stay_inside_the_hallway_loop():
    cells = dd.free_cells(load_arena("hallway"))
    inside_block = (cells[:, 0] > 2) & (cells[:, 0] < 21) & (cells[:, 1] > 3) & (cells[:, 1] < 13)
    outside = (cells[:, 0] < 0) | (cells[:, 0] > 24) | (cells[:, 1] < 0) | (cells[:, 1] > 16)
    assert len(cells) > 1000 and not inside_block.any() and not outside.any()


def test_generate_writes_manifest_and_shards(dataset):
    m = manifest(dataset)
    assert (m["format"], m["version"], m["seed"], m["n"], m["width"], m["height"]) == (
        "navren-depth-dataset", 1, 7, 30, 160, 90)
    assert [s["n"] for s in m["shards"]] == [20, 10]
    assert [s["file"] for s in m["shards"]] == ["shard-00000.npz", "shard-00001.npz"]
    assert m["settings"]["jpeg_quality"] == [40, 95] and m["settings"]["scenes_every"] == 10
    with np.load(dataset / "shard-00000.npz") as z:
        assert z["rgb"].dtype == np.uint8 and z["rgb"].shape == (20, 90, 160, 3)
        assert z["depth_mm"].dtype == np.uint16 and z["depth_mm"].shape == (20, 90, 160)
        cam = z["camera"]
    assert cam.shape == (20, 6)
    r = dd.RANGES
    assert np.all((cam[:, 2] >= r["camera_height_m"][0]) & (cam[:, 2] <= r["camera_height_m"][1]))
    assert np.all(np.abs(cam[:, 4]) <= r["pitch_deg"][1])
    assert np.all((cam[:, 5] >= r["diag_fov_deg"][0]) & (cam[:, 5] <= r["diag_fov_deg"][1]))
    assert np.ptp(cam[:, 2]) > 0 and np.ptp(cam[:, 4]) > 0  # the camera really is jittered


def test_load_shards_round_trip(dataset):
    rgb, depth = read_shards(dataset)
    assert rgb.shape == (30, 90, 160, 3) and rgb.dtype == np.uint8
    assert depth.shape == (30, 90, 160) and depth.dtype == np.float32
    with np.load(dataset / "shard-00001.npz") as z:
        assert np.array_equal(rgb[20:], z["rgb"]) and np.allclose(depth[20:], z["depth_mm"] / 1000.0)
    assert np.isfinite(depth).all() and depth.max() <= 20.0
    assert ((depth > 0) & (depth <= 20)).mean() > 0.99
    assert np.median(depth) > 0.3 and rgb.std() > 10  # real scenes, not blank frames
    assert all(depth[i, 45, 80] >= 0.145 for i in range(30))  # the centre-depth rejection


def test_same_seed_same_bytes_other_seed_differs(dataset, tmp_path):
    dd.generate(tmp_path / "a", n=30, seed=7, shard_size=20, scenes_every=10)
    dd.generate(tmp_path / "b", n=12, seed=8, shard_size=20, scenes_every=10)
    assert [s["sha256"] for s in manifest(tmp_path / "a")["shards"]] == [s["sha256"] for s in manifest(dataset)["shards"]]
    assert manifest(tmp_path / "b")["shards"][0]["sha256"] != manifest(dataset)["shards"][0]["sha256"]


def test_load_shards_rejects_corruption(dataset, tmp_path):
    import shutil
    bad = tmp_path / "bad"
    shutil.copytree(dataset, bad)
    data = bytearray((bad / "shard-00001.npz").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (bad / "shard-00001.npz").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="sha256"):
        read_shards(bad)
    m = manifest(dataset)
    m["format"] = "something-else"
    (bad / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ValueError, match="manifest"):
        read_shards(bad)
    m = manifest(dataset)
    m["height"] = 120
    (bad / "manifest.json").write_text(json.dumps(m))
    shutil.copy(dataset / "shard-00001.npz", bad / "shard-00001.npz")
    with pytest.raises(ValueError, match="expected"):
        read_shards(bad)
    with pytest.raises(ValueError, match="manifest.json"):
        read_shards(tmp_path / "nowhere")


def test_render_view_without_jitter_equals_world_render():
    w = World(load_arena("hallway"))
    try:
        w.reset(start=0)
        rgb, depth = dd.render_view(w)
        rgb2, depth2 = w.render()
        assert np.array_equal(rgb, rgb2) and np.array_equal(depth, depth2)
    finally:
        w.close()


def test_pitch_looks_up_and_down():
    # Open floor: the floor and ceiling slabs reach 2 m past the far wall at x = 30 (ceiling at z = 3).
    arena = Arena.model_validate({"name": "open", "flight_height": 1.0, "starts": [{"xy": [0, 0]}],
                                  "walls": [{"from": [30, -5], "to": [30, 5], "height": 3.0}]})
    w = World(arena, SimSettings(width=64, height=36))
    try:
        w.reset(pose=(0, 0, 0))
        # TinyRenderer samples row v half a pixel low (at v + 1 from the top edge), so row 17 of 36
        # is the optical axis; on a level floor the planar depth does not depend on the column.
        down = dd.render_view(w, pitch_deg=-6.0)[1][17, 32]  # the axis hits the floor
        up = dd.render_view(w, pitch_deg=6.0)[1][17, 32]  # ... and the ceiling
        s6 = math.sin(math.radians(6.0))
        assert down == pytest.approx(1.0 / s6, rel=0.01) and up == pytest.approx(2.0 / s6, rel=0.01)
        wide = dd.render_view(w, diag_fov_deg=120.0)[1]
        assert wide[0, 32] < dd.render_view(w)[1][0, 32]  # a wider FOV sees the ceiling nearer at the top
    finally:
        w.close()


def test_random_arenas_carry_world_scale_textures():
    arenas = [dd.random_arena(np.random.default_rng(k)) for k in range(12)]
    tex = [w.texture for a in arenas for w in a.walls if w.texture] + [a.floor_texture for a in arenas if a.floor_texture]
    assert len(tex) > 20 and len({t.pattern for t in tex}) >= 4
    # Each pattern keeps its material's scale (rounded to mm), so texture scale tells distance.
    assert all(TILE_M[t.pattern][0] - 5e-4 <= t.tile_m <= TILE_M[t.pattern][1] + 5e-4 for t in tex)


def test_shipped_arenas_use_materials_of_the_trained_scales():
    for name in ("hallway", "sc_room"):
        a = load_arena(name)
        tex = [s.texture for s in [*a.walls, *a.objects] if s.texture] + [a.floor_texture]
        assert tex and all(TILE_M[t.pattern][0] <= t.tile_m <= TILE_M[t.pattern][1] for t in tex), name


@pytest.mark.parametrize("approach_m", [None, (1.5, 2.5)])
def test_approach_poses_face_a_body_from_the_approach_range(approach_m):
    room = [[0, 0], [12, 0], [12, 12], [0, 12], [0, 0]]  # open: every direction has room to approach
    w = World(Arena.model_validate({"name": "room", "flight_height": 0.8, "starts": [{"xy": [6, 6], "yaw_deg": 0}], "walls": [
        {"from": p0, "to": p1, "height": 2.6, "thickness": 0.12} for p0, p1 in zip(room, room[1:])]}))
    try:
        rng = np.random.default_rng(0)
        cells = dd.free_cells(w.arena)
        old = dict(dd.RANGES)
        dd.RANGES.update(flight_yaw_p=0.0, approach_p=1.0)
        try:
            kw = {} if approach_m is None else {"approach_m": approach_m}
            ahead = [dd._ahead_m(w, *dd._pose(w, cells, rng, **kw)) for _ in range(30)]
        finally:
            dd.RANGES.clear(), dd.RANGES.update(old)
        lo, hi = approach_m or dd.RANGES["approach_m"]
        assert np.mean([lo - 0.01 <= d <= hi + 0.01 for d in ahead]) > 0.8  # the rest had no room to move
    finally:
        w.close()


def test_approach_range_is_recorded_and_checked(tmp_path, capsys):
    dd.generate(tmp_path / "a", n=2, seed=1, scenes_every=2, approach_m=(0.2, 2.0))
    assert manifest(tmp_path / "a")["settings"]["approach_m"] == [0.2, 2.0]
    dd.generate(tmp_path / "d", n=2, seed=1, scenes_every=2)
    assert manifest(tmp_path / "d")["settings"]["approach_m"] == dd.RANGES["approach_m"]
    for bad in ((0.9, 0.2), (0.0, 1.0), (0.5, 30.0)):
        with pytest.raises(ValueError, match="approach_m"):
            dd.generate(tmp_path / "x", n=1, seed=1, approach_m=bad)
        assert dd.main(["--out", str(tmp_path / "x"), "--n", "1", "--approach-m", *map(str, bad)]) == 2
        assert "--approach-m needs 0 < LO < HI" in capsys.readouterr().err
    assert dd.main(["--out", str(tmp_path / "x"), "--n", "1", "--arena", "hallway", "--eval",
                    "--approach-m", "0.2", "2"]) == 2
    assert not (tmp_path / "x").exists()


def test_sensor_effects_rgb_only_and_deterministic():
    rgb = np.random.default_rng(0).integers(0, 256, (90, 160, 3), dtype=np.uint8)
    a = dd.sensor_effects(rgb, np.random.default_rng(1))
    b = dd.sensor_effects(rgb, np.random.default_rng(1))
    assert a.dtype == np.uint8 and a.shape == rgb.shape and np.array_equal(a, b) and not np.array_equal(a, rgb)


def test_render_arena_samples_match_a_fresh_world():
    arena = load_arena("hallway")
    rgb, depth = dd.render_arena_samples(arena, 4, seed=3, width=96, height=54)
    assert rgb.shape == (4, 54, 96, 3) and rgb.dtype == np.uint8 and depth.shape == (4, 54, 96)
    assert np.isfinite(depth).all() and (depth > 0).all() and depth.max() <= 20
    (_, d_first, cam), *_ = dd._iter_arena(arena, 1, 3, 96, 54)
    assert np.array_equal(d_first, depth[0])
    w = World(arena, SimSettings(width=96, height=54))
    try:
        w.reset(pose=(float(cam[0]), float(cam[1]), float(cam[3])))
        assert cam[2] == arena.flight_height and w.z == arena.flight_height
        _, ref = w.render()
        assert np.median(np.abs(np.clip(ref, 0, 20) - depth[0])) < 0.01
    finally:
        w.close()


def test_cli(tmp_path, capsys):
    assert dd.main(["--out", str(tmp_path / "e"), "--n", "3", "--seed", "1", "--arena", "sc_room", "--eval"]) == 0
    rgb, _ = read_shards(tmp_path / "e")
    assert rgb.shape == (3, 90, 160, 3) and manifest(tmp_path / "e")["settings"]["arena"] == "sc_room"
    for bad in (["--n", "3"], ["--out", "x", "--n", "0"], ["--out", "x", "--n", "3", "--eval"],
                ["--out", "x", "--n", "3", "--arena", "hallway"], ["--out", "x", "--n", "3", "--width", "4"],
                ["--out", str(tmp_path), "--n", "1", "--arena", "no-such-arena", "--eval"]):
        assert dd.main(bad) == 2
    assert "unknown arena" in capsys.readouterr().err
