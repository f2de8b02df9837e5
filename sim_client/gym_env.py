"""Gymnasium env over the same world, with the paper's three actions (F, L, R).

The sim computes no reward (docs/architecture.md, Layout: a client computes no reward): `reward` is 0 and
`info` carries what a server-side wrapper needs (the oracle `depth`, `collided`, `pose`).
Reach it through the registry: `gymnasium.make("sim_client:navren/Arena-v0", arena=...)`.
"""

from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

from sim_client.arena import load_arena

if TYPE_CHECKING:
    from sim_client.world import SimSettings

ACTIONS = ("forward", "left", "right")
ENV_ID = "navren/Arena-v0"


class NavrenArenaEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(self, arena: str = "hallway", settings: "SimSettings | dict | None" = None,
                 max_steps: int = 1000, render_mode: str | None = None, side_cameras_deg: float = 0.0):
        from sim_client.world import SimSettings, World  # pybullet loads (and prints) only for a real env

        if isinstance(settings, dict):
            settings = SimSettings(**settings)
        self.world = World(load_arena(arena), settings)
        s = self.world.s
        self.observation_space = gym.spaces.Box(0, 255, shape=(s.height, s.width, 3), dtype=np.uint8)
        self.action_space = gym.spaces.Discrete(len(ACTIONS))
        self.max_steps = max_steps
        # > 0: info["side_frames"] holds (left, right) frames from cameras yawed by ± this (LRS data).
        self.side_cameras_deg = float(side_cameras_deg)
        self.render_mode = render_mode
        self._steps = 0
        self._rgb: np.ndarray | None = None

    def _observe(self, collided: bool) -> tuple[np.ndarray, dict]:
        self._rgb, depth = self.world.render()
        info = {"depth": depth, "collided": collided, "pose": self.world.pose(),
                "distance_m": self.world.distance_m, "steps": self._steps}
        if self.side_cameras_deg:
            info["side_frames"] = (self.world.render(self.side_cameras_deg)[0],
                                   self.world.render(-self.side_cameras_deg)[0])
        return self._rgb, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.world.rng = np.random.default_rng(seed)
        options = options or {}
        self._steps = 0
        if options.get("arena_seed") is not None:  # another place: the procedural arena of that seed
            from sim_client.random_arenas import world_in_arena

            self.world = world_in_arena(self.world, options["arena_seed"])
        elif options.get("arena") is not None:  # or a shipped arena, by name
            from sim_client.random_arenas import world_in_shipped

            self.world = world_in_shipped(self.world, options["arena"])
        pose = options.get("pose")
        if options.get("free_pose_seed") is not None:  # a random free pose, drawn from its own seed
            if pose is not None or options.get("start") is not None:
                raise ValueError("reset options: give one of start, pose and free_pose_seed")
            from sim_client.free_pose import free_pose

            pose = free_pose(self.world, options["free_pose_seed"])
        self.world.reset(start=options.get("start"), pose=pose)
        return self._observe(False)

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space} ({ACTIONS})")
        result = self.world.move(ACTIONS[int(action)])
        self._steps += 1
        obs, info = self._observe(result.collided)
        return obs, 0.0, result.collided, self._steps >= self.max_steps, info

    def move(self, primitive: str):
        """A vehicle primitive outside the paper's action space (`backward`, which a recovery flies),
        or a learned one by name: the same (obs, reward, terminated, truncated, info) as step()."""
        result = self.world.move(primitive)
        self._steps += 1
        obs, info = self._observe(result.collided)
        return obs, 0.0, result.collided, self._steps >= self.max_steps, info

    def preview(self, action) -> tuple[np.ndarray, np.ndarray, bool]:
        """(frame, depth, collided) that `step(action)` would give, without taking the step
        (nor its noise draw): for search policies that bound what a reward can achieve."""
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space} ({ACTIONS})")
        result, rgb, depth = self.world.peek(ACTIONS[int(action)])
        return rgb, depth, result.collided

    def render(self):
        return self._rgb

    def close(self):
        self.world.close()


def register_envs() -> None:
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="sim_client.gym_env:NavrenArenaEnv")
