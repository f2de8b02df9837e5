"""The baselines learn from the frames flights see (docs/architecture.md, "One world").

Their data is rendered in process by the Gymnasium env, which hands out the renderer's raw pixels;
a vehicle sends those pixels as JPEG at the wire quality, and every flight (training's, evaluation's)
acts on the decoded JPEG. This wrapper makes the env's frames, side frames included, those same frames.
"""

import gymnasium as gym
import numpy as np

from protocol.codec import on_the_wire


class WireFrames(gym.Wrapper):
    def __init__(self, env, encoding: str = "jpeg"):
        super().__init__(env)
        self.encoding = encoding

    def _wire(self, frame: np.ndarray, info: dict):
        if "side_frames" in info:
            info["side_frames"] = tuple(on_the_wire(f, self.encoding) for f in info["side_frames"])
        return on_the_wire(frame, self.encoding), info

    def reset(self, **kwargs):
        return self._wire(*self.env.reset(**kwargs))

    def step(self, action):
        frame, reward, terminated, truncated, info = self.env.step(action)
        frame, info = self._wire(frame, info)
        return frame, reward, terminated, truncated, info
