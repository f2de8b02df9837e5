"""SB3 DQN: stable-baselines3's DQN on the same Gymnasium env, reward, discount and data budget.

It is the learner a user would pick instead of ours, so it gets the method's MDP (server/rl/method.py:
`navren`'s reward with its turn cost and crash windows, and its γ, by default; `paper`'s for the
`sb3-dqn-paper` row) on the selected depth estimator, a virtual crash ending the episode with r_crash,
and the same number of environment steps as NAVREN-RL's expert + online data points, but no expert
data: SB3's DQN has no demonstrations. After a virtual crash or a collision the episode restarts at a random
arena start (standard episodic RL; NAVREN-RL recovers in place instead).

Frames are shrunk to 84x84 (SB3's usual image size). Hyper-parameters are SB3's defaults except where the
budget forces a change: the buffer holds
the whole budget, the target net syncs every 200 updates (our n_target; SB3's 10 000 would never
sync in 3000 steps), one update per step (our rate), ε decays over half the budget, γ the method's.
Needs the optional extra: `pip install -e '.[peers]'`.
"""

import cv2
import gymnasium as gym
import numpy as np

from protocol import Action
from protocol.messages import LEARNED_ACTIONS
from server.denormals import flush_denormals
from server.evaluation.baselines.places import baseline_env
from server.evaluation.baselines.wire import WireFrames
from server.rl.method import DEFAULT_METHOD, discount, reward_settings
from server.rl.reward import RewardSettings, compute_reward


class DepthReward(gym.Wrapper):
    """Algorithm 1's reward from the estimator's depth of s and s'; a virtual crash terminates."""

    def __init__(self, env, estimator, settings: RewardSettings):
        super().__init__(env)
        self.est, self.rs = estimator, settings
        self._depth = None

    def _estimate(self, frame, info):
        return self.est.estimate(frame, info.get("depth"))

    def reset(self, **kwargs):
        frame, info = self.env.reset(**kwargs)
        self._depth = self._estimate(frame, info)
        return frame, info

    def step(self, action):
        frame, _, collided, truncated, info = self.env.step(action)
        depth = self._estimate(frame, info)
        r = compute_reward(self._depth, LEARNED_ACTIONS[int(action)], depth, self.rs)
        self._depth = depth
        info["virtual_crash"] = r.crashed
        return frame, float(r.value if not collided else self.rs.r_crash), bool(collided or r.crashed), truncated, info


INPUT = 84  # SB3's usual image size (its Atari recipe), for a CnnPolicy that fits the CPU budget


def shrink(frame: np.ndarray) -> np.ndarray:
    return cv2.resize(frame, (INPUT, INPUT), interpolation=cv2.INTER_AREA)


class Shrink(gym.ObservationWrapper):
    def __init__(self, env):
        super().__init__(env)
        self.observation_space = gym.spaces.Box(0, 255, (INPUT, INPUT, 3), np.uint8)

    def observation(self, frame):
        return shrink(frame)


def make_env(arena: str, depth: str = "learned", depth_model: str | None = None, max_steps: int = 1000,
             method: str = DEFAULT_METHOD):
    from server.depth.estimator import make_estimator

    env = WireFrames(baseline_env(arena, max_steps=max_steps))  # the frames flights see
    return Shrink(DepthReward(env, make_estimator(depth, depth_model), reward_settings(method)))


def train_sb3(arena: str, steps: int, out: str, seed: int = 0, depth: str = "learned", method: str = DEFAULT_METHOD,
              progress: bool = True):
    try:
        from stable_baselines3 import DQN
    except ImportError as e:
        raise ImportError("sb3-dqn needs stable-baselines3: pip install -e '.[peers]'") from e
    flush_denormals()  # as for our learner: a trained net's subnormal weights slow every update
    env = make_env(arena, depth, method=method)
    model = DQN("CnnPolicy", env, buffer_size=max(steps, 100), learning_starts=min(100, steps // 4),
                target_update_interval=200, train_freq=1, gradient_steps=1, exploration_fraction=0.5,
                gamma=discount(method), seed=seed, verbose=0, device="cpu")
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default leaves an empty dir in /tmp per run
    model.learn(total_timesteps=steps, progress_bar=False)
    model.save(out)
    env.close()
    return model


class SB3Policy:
    name = "sb3-dqn"

    def __init__(self, model):
        self.model = model

    @staticmethod
    def load_model(path: str):
        try:
            from stable_baselines3 import DQN
        except ImportError as e:
            raise ImportError("sb3-dqn needs stable-baselines3: pip install -e '.[peers]'") from e
        return DQN.load(path, device="cpu")

    def act(self, frame: np.ndarray, depth=None, mask: frozenset = frozenset()) -> Action:
        a, _ = self.model.predict(shrink(frame), deterministic=True)
        return LEARNED_ACTIONS[int(a)]
