"""Seeded random free poses (sim_client/free_pose.py): clear of everything, inside the arena, one per seed."""

import math

import gymnasium as gym
import numpy as np
import pytest
from pydantic import ValidationError

from protocol import Pose, ResetRequest
from sim_client.arena import load_arena
from sim_client.free_pose import CLEARANCE_M, free_pose
from sim_client.world import World


@pytest.fixture(scope="module", params=["hallway", "sc_room"])
def world(request):
    w = World(load_arena(request.param))
    w.reset(start=0)
    yield w
    w.close()


def enclosed(world: World, x: float, y: float) -> bool:
    """Every level ray from (x, y) meets a wall or an object: the point is inside the arena, not beside it."""
    z, far = world.z, 100.0
    rays = [(math.cos(a), math.sin(a)) for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)]
    hits = world.pb.rayTestBatch([[x, y, z]] * len(rays), [[x + c * far, y + s * far, z] for c, s in rays])
    return all(h[0] in world.obstacles for h in hits)


def test_poses_are_clear_of_everything_and_inside_the_arena(world):
    for seed in range(20):
        x, y, yaw = free_pose(world, seed)
        world.reset(pose=(x, y, yaw))
        world.pb.performCollisionDetection()
        near = [p for body in world.obstacles
                for p in world.pb.getClosestPoints(bodyA=world.hull, bodyB=body, distance=1.0)]
        assert min(p[8] for p in near) >= CLEARANCE_M - 1e-6, (seed, x, y, yaw)
        assert not world.in_contact(world.x, world.y, world.yaw)
        world._place(-100.0, -100.0, 0.0)  # the hull out of the rays' way
        assert enclosed(world, x, y), (seed, x, y)
        assert -180.0 <= yaw < 180.0


def test_the_same_seed_gives_the_same_pose_whatever_the_world_did_before(world):
    first = free_pose(world, 7)
    world.rng = np.random.default_rng(123)  # the noise stream the flights draw from
    world.reset(start=1)
    world.move("forward")
    assert free_pose(world, 7) == first
    fresh = World(world.arena)
    try:
        assert free_pose(fresh, 7) == first
    finally:
        fresh.close()


def test_seeds_give_different_poses(world):
    poses = [free_pose(world, s) for s in range(30)]
    assert len({p[:2] for p in poses}) == 30
    xs, ys = np.array(poses)[:, 0], np.array(poses)[:, 1]
    assert np.ptp(xs) > 2.0 and np.ptp(ys) > 2.0  # spread over the floor, not one corner of it


def test_bad_seeds_and_an_impossible_clearance_are_refused(world):
    with pytest.raises(ValueError, match="seed must be an integer ≥ 0"):
        free_pose(world, -1)
    with pytest.raises(ValueError, match="no pose 99 m clear"):
        free_pose(world, 0, clearance_m=99.0, tries=5)


def test_the_gym_env_resets_at_a_free_pose():
    env = gym.make("sim_client:navren/Arena-v0", arena="sc_room")
    try:
        _, info = env.reset(seed=3, options={"free_pose_seed": 11})
        x, y, _, yaw = info["pose"]
        assert (x, y, yaw) == pytest.approx(free_pose(env.unwrapped.world, 11))
        with pytest.raises(ValueError, match="one of start, pose and free_pose_seed"):
            env.reset(options={"start": 0, "free_pose_seed": 11})
    finally:
        env.close()


def test_a_reset_request_names_one_place():
    assert ResetRequest(free_pose_seed=5, seed=9).free_pose_seed == 5
    with pytest.raises(ValidationError, match="one of start, pose and free_pose_seed"):
        ResetRequest(start=0, free_pose_seed=5)
    with pytest.raises(ValidationError, match="one of start, pose and free_pose_seed"):
        ResetRequest(pose=Pose(x=1, y=1, z=1, yaw_deg=0), free_pose_seed=5)
