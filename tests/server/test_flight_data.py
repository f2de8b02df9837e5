"""Depth training data from flights (server/evaluation/flight_data.py): the views a flight meets,
labelled with the sim's depth at that pose, near views at least the share asked for."""

import json

import numpy as np
import pytest

from protocol.depth_shards import read_manifest, read_previous, read_shards
from server.cli.main import main
from server.evaluation.flight_data import pick_near_share, record_flight_data
from server.rl.method import reward_settings
from server.rl.reward import clearance, depth_values
from server.runtime.sim_link import SimLink


def test_pick_keeps_every_near_view_and_enough_far_ones():
    rng = np.random.default_rng(0)
    near = np.array([1, 0, 0, 0, 0, 0, 0, 1, 0, 0], bool)
    keep = pick_near_share(near, 1 / 3, rng)
    assert set(np.flatnonzero(near)) <= set(keep.tolist()) and len(keep) == 6  # 2 near + 4 far: a third near
    assert list(keep) == sorted(keep)
    assert len(pick_near_share(near, 0.0, rng)) == 10  # share 0: everything
    assert len(pick_near_share(np.ones(5, bool), 0.5, rng)) == 5


@pytest.mark.process  # `python -m sim_client.random_arenas` writes the arenas
def test_flight_data_is_the_views_flown_labelled_with_true_depth(tmp_path):
    s = record_flight_data(tmp_path, arenas=1, seed=77, navren=[], flights=1, steps=12, free_poses=1,
                           depth="oracle", log=lambda _: None)
    m = read_manifest(tmp_path)
    rgb, depth = read_shards(tmp_path)
    assert m["n"] == len(rgb) == s["arenas"][0]["kept"] > 0 and (m["width"], m["height"]) == (160, 90)
    rs = reward_settings("navren")
    near = [clearance(depth_values(d, rs), rs) < 2 * rs.d_thresh for d in depth]
    assert s["near_share"] == pytest.approx(np.mean(near), abs=1e-4) and (np.mean(near) >= 1 / 3 or all(
        a["kept"] == a["views"] for a in s["arenas"]))
    with np.load(tmp_path / m["shards"][0]["file"]) as z:
        pose = z["pose"][0]
    arena = json.loads((tmp_path / "arenas.json").read_text())[0]
    link = SimLink(arena, frame_encoding="jpeg")
    try:  # the first view is the sim's frame and depth at its pose, as the wire carries them
        v = link.at(*map(float, pose))
    finally:
        link.close()
    assert np.array_equal(v.frame, rgb[0]) and np.abs(v.depth - depth[0]).max() <= 6e-4  # depth_mm rounds
    # The view before each move: another view after an axial step of ±0.25 m, the view itself after a turn.
    prev, step = read_previous(tmp_path)
    assert set(np.round(np.abs(step), 4).tolist()) <= {0.0, 0.25} and (step != 0).any()
    same = np.array([np.array_equal(p, r) for p, r in zip(prev, rgb)])
    assert np.array_equal(same, step == 0)


def test_the_flight_pose_sets_seed_is_refused(tmp_path, capsys):
    assert main(["depth", "flight-data", "--out", str(tmp_path), "--seed", "9001"]) == 2
    assert "9001" in capsys.readouterr().err and not any(tmp_path.iterdir())
