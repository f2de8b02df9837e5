"""Glass walls are drawn as real ones are seen (docs/architecture.md, Arenas): frame, mullions, rails and the
marking band; the pane stays see-through, and `glass_frames: false` keeps a fully invisible pane."""

import math

import numpy as np
import pytest

from server.rl.reward import RewardSettings, depth_values
from sim_client.arena import Arena
from sim_client.glass import BAND_M, MULLION_WIDTH_M, RAIL_HEIGHT_M, frame_parts
from sim_client.world import CAMERA_X, SimSettings, World

EXACT = dict(noise_dist_m=0.0, noise_yaw_deg=0.0, noise_drift_m=0.0)
T = 0.12


def test_frame_parts_of_a_three_metre_wall():
    parts = frame_parts((0.0, 0.0), (3.0, 0.0), 2.6, T)
    mullions = [p for p in parts if p[0][0] == MULLION_WIDTH_M / 2]
    # 3 panels of a metre: 4 uprights, the two at the ends kept inside the wall
    assert [round(p[1][0], 3) for p in mullions] == [0.025, 1.0, 2.0, 2.975]
    assert all(p[0][2] == pytest.approx(1.3) and p[1][2] == pytest.approx(1.3) for p in mullions)
    long = sorted((p for p in parts if p[0][0] == 1.5), key=lambda p: p[1][2])
    # bottom rail, marking band, top rail: (bottom, top) heights above the floor
    spans = [(round(c[2] - h[2], 3), round(c[2] + h[2], 3)) for h, c, _, _ in long]
    assert spans == [(0.0, RAIL_HEIGHT_M), BAND_M, (2.6 - RAIL_HEIGHT_M, 2.6)]
    assert all(p[0][1] == pytest.approx(T / 2 + 0.005) for p in parts)  # both faces of the pane


def test_frame_parts_follow_the_wall_direction():
    parts = frame_parts((1.0, 1.0), (1.0, -1.0), 2.0, T)  # 2 m along -y
    assert all(p[2] == pytest.approx(-math.pi / 2) for p in parts)
    assert {round(p[1][1], 3) for p in parts if p[0][0] == MULLION_WIDTH_M / 2} == {0.975, 0.0, -0.975}
    assert frame_parts((0.0, 0.0), (0.0, 0.0), 2.0, T) == []


def world(glass_frames: bool | None):
    pane = {"from": [2.0, -2.5], "to": [2.0, 2.5], "height": 2.5, "thickness": T, "glass": True}
    if glass_frames is not None:
        pane["glass_frames"] = glass_frames
    far = {"from": [6.0, -4.0], "to": [6.0, 4.0], "height": 2.5, "thickness": T}
    a = Arena.model_validate({"name": "t", "flight_height": 1.0, "walls": [pane, far], "starts": [{"xy": [0, 0]}]})
    w = World(a, SimSettings(**EXACT), seed=0)
    w.reset(pose=(0.0, 0.0, 0.0))
    return w


@pytest.mark.parametrize("frames", [None, True])
def test_a_framed_pane_is_seen_by_the_reward(frames):
    w = world(frames)
    try:
        _, depth = w.render()
        glass_m = 2.0 - T / 2 - 0.005 - CAMERA_X
        at_glass = np.abs(depth - glass_m) < 0.05
        assert 0.1 < at_glass.mean() < 0.6  # the frame covers part of the view, not all of it
        assert (np.abs(depth - (6.0 - T / 2 - CAMERA_X)) < 0.05).mean() > 0.2  # the pane is still see-through
        # The marking band crosses the centre window: the reward's d_c is the glass, not the room behind.
        assert depth_values(depth, RewardSettings()).d_c == pytest.approx(glass_m, abs=0.05)
        for _ in range(10):  # and the pane still stops the hull
            if w.move("forward").collided:
                break
        assert w.x < 2.0 - T / 2
    finally:
        w.close()


def test_glass_frames_false_is_a_fully_invisible_pane():
    w = world(False)
    try:
        _, depth = w.render()
        assert not (np.abs(depth - (2.0 - T / 2 - 0.005 - CAMERA_X)) < 0.05).any()
        assert depth_values(depth, RewardSettings()).d_c > 5.0  # the reward sees the room behind
    finally:
        w.close()
