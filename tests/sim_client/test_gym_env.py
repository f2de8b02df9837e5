"""The Gymnasium env: registration, spaces, termination, truncation, seeding."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from sim_client.gym_env import ACTIONS, ENV_ID, NavrenArenaEnv

FORWARD, LEFT, RIGHT = (ACTIONS.index(a) for a in ("forward", "left", "right"))


@pytest.fixture
def envs():
    made = []

    def make(**kwargs):
        env = gym.make("sim_client:" + ENV_ID, **kwargs)
        made.append(env)
        return env

    yield make
    for env in made:
        env.close()


def test_registered_on_import():
    import sim_client  # noqa: F401

    assert ENV_ID == "navren/Arena-v0"
    assert ENV_ID in gym.registry


def test_check_env_passes(envs):
    env = envs(arena="hallway")
    assert isinstance(env.unwrapped, NavrenArenaEnv)
    check_env(env.unwrapped, skip_render_check=False)


def test_spaces_and_observation(envs):
    env = envs(arena="hallway")
    assert env.action_space == gym.spaces.Discrete(3)
    assert env.observation_space.shape == (90, 160, 3)
    assert env.observation_space.dtype == np.uint8
    obs, info = env.reset(seed=0)
    assert obs.shape == (90, 160, 3) and obs.dtype == np.uint8
    assert env.observation_space.contains(obs)
    depth = info["depth"]
    assert depth.shape == (90, 160) and depth.dtype == np.float32
    assert np.all(depth > 0)
    assert info["collided"] is False
    x, y, z, yaw = info["pose"]
    assert z == pytest.approx(0.8)  # the hallway's flight height
    assert info["steps"] == 0 and info["distance_m"] == 0.0
    obs, reward, terminated, truncated, info = env.step(LEFT)
    assert reward == 0.0  # clients never compute rewards
    assert obs.shape == (90, 160, 3) and obs.dtype == np.uint8
    assert info["steps"] == 1
    assert set(info) >= {"depth", "collided", "pose", "distance_m", "steps"}
    assert env.render().shape == (90, 160, 3)


def test_reset_options_pick_start_and_pose(envs):
    env = envs(arena="hallway")
    starts = env.unwrapped.world.arena.starts
    _, info = env.reset(options={"start": 2})
    assert info["pose"][:2] == pytest.approx(tuple(starts[2].xy))
    _, info = env.reset(options={"pose": (3.0, 1.0, 45.0)})
    assert info["pose"] == pytest.approx((3.0, 1.0, 0.8, 45.0))


def test_terminated_on_collision(envs):
    env = envs(arena="hallway")
    # Start 0 of the hallway faces along the corridor; turn to face the wall at y = 0 instead.
    env.reset(seed=1, options={"pose": (6.5, 1.06, -90.0)})
    for n in range(1, 40):  # noqa: B007 - the step it ends at is read below
        _, _, terminated, truncated, info = env.step(FORWARD)
        assert not truncated
        if terminated:
            break
        assert not info["collided"]
    else:
        pytest.fail("flew 10 m into a wall 1 m away without colliding")
    assert info["collided"] is True
    assert 2 <= n <= 6  # ~0.8 m of free flight, 0.25 m a step with noise
    nose_y = info["pose"][1] - 0.26
    assert 0.06 - 1e-6 <= nose_y < 0.06 + 0.01  # stopped at the wall surface (y = 0.06), not past it


def test_truncated_at_max_steps(envs):
    env = envs(arena="hallway", max_steps=3)
    env.reset(seed=0)
    flags = [env.step(LEFT)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    env.reset(seed=0)  # reset starts the count again
    assert env.step(LEFT)[3] is False


def test_settings_dict_is_accepted(envs):
    env = envs(arena="hallway", settings={"width": 64, "height": 48})
    obs, info = env.reset(seed=0)
    assert obs.shape == (48, 64, 3) and info["depth"].shape == (48, 64)
    assert env.observation_space.shape == (48, 64, 3)


@pytest.mark.parametrize("settings", [None, {"randomize_colors": True}])
def test_seeded_reset_is_reproducible(envs, settings):
    env = envs(arena="sc_room", settings=settings)
    obs1, info1 = env.reset(seed=42)
    seq1 = [env.step(a) for a in (FORWARD, LEFT, FORWARD, RIGHT)]
    obs2, info2 = env.reset(seed=42)
    seq2 = [env.step(a) for a in (FORWARD, LEFT, FORWARD, RIGHT)]
    assert np.array_equal(obs1, obs2)
    assert np.array_equal(info1["depth"], info2["depth"])
    assert info1["pose"] == info2["pose"]
    for a, b in zip(seq1, seq2):
        assert np.array_equal(a[0], b[0])
        assert a[4]["pose"] == b[4]["pose"]
    # a second env with the same seed agrees too
    other = envs(arena="sc_room", settings=settings)
    obs3, info3 = other.reset(seed=42)
    assert np.array_equal(obs1, obs3) and info1["pose"] == info3["pose"]


def test_different_seeds_differ(envs):
    env = envs(arena="sc_room")
    poses = set()
    for seed in range(8):
        _, info = env.reset(seed=seed)
        env_pose = info["pose"]
        for _ in range(3):
            env_pose = env.step(FORWARD)[4]["pose"]
        poses.add(tuple(round(v, 9) for v in env_pose))
    assert len(poses) > 1


@pytest.mark.parametrize("action", [3, -1, 1.5, "forward", None])
def test_invalid_action_raises(action):
    env = NavrenArenaEnv(arena="hallway")
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError):
            env.step(action)
    finally:
        env.close()


def test_invalid_action_raises_through_make(envs):
    env = envs(arena="hallway")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(3)


def test_arena_from_json_path(tmp_path, envs):
    arena = {
        "name": "box_room", "flight_height": 1.0,
        "walls": [{"from": [0, 0], "to": [4, 0], "height": 2.5}, {"from": [4, 0], "to": [4, 4], "height": 2.5},
                  {"from": [4, 4], "to": [0, 4], "height": 2.5}, {"from": [0, 4], "to": [0, 0], "height": 2.5}],
        "starts": [{"xy": [2, 2], "yaw_deg": 0}],
    }
    path = tmp_path / "box_room.json"
    path.write_text(json.dumps(arena))
    env = envs(arena=str(path), settings={"noise_dist_m": 0, "noise_yaw_deg": 0, "noise_drift_m": 0})
    _, info = env.reset(seed=0)
    assert info["pose"] == pytest.approx((2.0, 2.0, 1.0, 0.0))
    h, w = info["depth"].shape
    # facing the wall at x = 4 (surface 3.94) from a lens at x = 2.18
    assert float(np.median(info["depth"][h // 2 - 3:h // 2 + 3, w // 2 - 3:w // 2 + 3])) == pytest.approx(1.76, abs=0.02)
    for n in range(1, 20):  # noqa: B007 - the step it ends at is read below
        _, _, terminated, _, info = env.step(FORWARD)
        if terminated:
            break
    assert n == 7 and info["pose"][0] + 0.26 == pytest.approx(3.94, abs=0.01)
    assert info["distance_m"] == pytest.approx(3.94 - 0.26 - 2.0, abs=0.01)
    assert math.isclose(info["pose"][1], 2.0)


def test_side_cameras_look_left_and_right(envs, tmp_path):
    # One long wall 1 m to the left (+y) of a drone facing +x: the centre camera sees it only at
    # its left edge, the left camera (yawed +60°) straight ahead at 1 / sin 60° m.
    arena = {"name": "wall", "flight_height": 1.0, "starts": [{"xy": [0, 0], "yaw_deg": 0}],
             "walls": [{"from": [-20, 1.06], "to": [20, 1.06], "height": 3.0}]}
    path = tmp_path / "wall.json"
    path.write_text(json.dumps(arena))
    env = envs(arena=str(path), side_cameras_deg=60.0)
    _, info = env.reset(seed=0)
    left, right = info["side_frames"]
    assert left.shape == right.shape == (90, 160, 3)
    w = env.unwrapped.world
    cam = w.camera_pose()[0]
    d_left = w.render(60.0)[1][45, 80]
    assert d_left == pytest.approx((1.0 - cam[1]) / math.sin(math.radians(60)), rel=0.02)
    assert w.render(-60.0)[1][45, 80] > 10 and info["depth"][45, 80] > 10  # nothing ahead or to the right
    assert np.array_equal(left, w.render(60.0)[0]) and not np.array_equal(left, right)


def test_preview_shows_the_step_without_taking_it(envs):
    env = envs(arena="hallway")
    _, info0 = env.reset(seed=3, options={"pose": (6.5, 1.06, -90.0)})  # 0.8 m from a wall
    seen = {a: env.unwrapped.preview(a) for a in (FORWARD, LEFT, FORWARD)}
    assert env.unwrapped.world.pose() == info0["pose"] and env.unwrapped.world.distance_m == 0.0
    frame, depth, collided = seen[FORWARD]
    obs, _, terminated, _, info = env.step(FORWARD)  # the same noise draw as the preview's
    assert np.array_equal(obs, frame) and np.array_equal(info["depth"], depth) and collided is terminated
    assert not np.array_equal(seen[LEFT][0], frame)
    for _ in range(4):  # walk to the wall: the preview says so before the step does
        _, _, hit = env.unwrapped.preview(FORWARD)
        assert hit is env.step(FORWARD)[2]
    assert hit is True
    with pytest.raises(ValueError):
        env.unwrapped.preview(5)
