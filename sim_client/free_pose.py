"""Seeded random free poses (docs/architecture.md, Evaluation): the random starts evaluation flies.

A free pose lies in the arena's flight area (a grid cell reachable from its starts without
crossing a wall, `free_cells`), with the hull at least CLEARANCE_M from every wall and object.
The pose is a pure function of the arena and the seed: the same seed gives every method the
same pose, whatever the world's own noise stream has drawn before.
"""

import math

import numpy as np

from sim_client.world import World

# One forward step. It also leaves room to turn on the spot: the hull box inflated by it holds
# the circle the hull's corners sweep (half-diagonal 0.34 m < half-width 0.225 m + 0.25 m).
CLEARANCE_M = 0.25
# Mixed into the seed so that a pose's draw never repeats the flight noise drawn from the same seed.
_STREAM = 0xF7EE


def clear_of_everything(world: World, x: float, y: float, yaw_deg: float, clearance_m: float = CLEARANCE_M) -> bool:
    """The hull at (x, y, yaw) keeps `clearance_m` from every obstacle of the world."""
    world._place(x, y, math.radians(yaw_deg))
    world.pb.performCollisionDetection()
    try:
        return not any(world.pb.getClosestPoints(bodyA=world.hull, bodyB=body, distance=clearance_m)
                       for body in world.obstacles)
    finally:
        world._place(world.x, world.y, world.yaw)  # the hull goes back where the world has it


def free_pose(world: World, seed: int, clearance_m: float = CLEARANCE_M, tries: int = 2000) -> tuple[float, float, float]:
    """(x, y, yaw_deg) drawn uniformly over the free flight area and over headings, from `seed` alone."""
    from sim_client.depth_dataset import free_cells  # OpenCV: loaded only when a free pose is asked for

    if not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"free pose seed must be an integer ≥ 0, not {seed!r}")
    cells = free_cells(world.arena)
    if not len(cells):
        raise ValueError(f"arena {world.arena.name!r} has no free space reachable from its starts")
    rng = np.random.default_rng([_STREAM, int(seed)])
    for _ in range(tries):
        xy = cells[rng.integers(len(cells))] + rng.uniform(-0.05, 0.05, 2)  # anywhere in the 0.1 m cell
        pose = round(float(xy[0]), 4), round(float(xy[1]), 4), round(float(rng.uniform(-180.0, 180.0)), 3)
        if clear_of_everything(world, *pose, clearance_m):
            return pose
    raise ValueError(f"no pose {clearance_m:g} m clear of everything found in arena {world.arena.name!r} "
                     f"after {tries} draws (seed {seed})")
