"""A training session's metrics as TensorBoard event files in its own folder, beside
metrics.jsonl, so that `tensorboard --logdir data/sessions` shows every session.

Keys are the ones RL users know from Stable-Baselines3 (`rollout/`, `train/`, `time/`); ours
are under `navren/`. The x axis is the session's step (every command, recoveries included).
"""

import time
from collections import deque
from pathlib import Path

EPISODES = 100  # rollout/ means over the last 100 episodes, as SB3's ep_info_buffer
FPS_EVERY = 50  # steps between time/fps points


class TensorBoardLog:
    def __init__(self, folder: Path, clock=time.monotonic):
        from torch.utils.tensorboard import SummaryWriter  # the tensorboard package writes the files

        self.writer = SummaryWriter(log_dir=str(folder), flush_secs=10)
        self.returns: deque = deque(maxlen=EPISODES)
        self.lengths: deque = deque(maxlen=EPISODES)
        self.distances: deque = deque(maxlen=EPISODES)
        self.clock, self._clock = clock, None  # _clock: (time, step) of the last fps point

    def record(self, rec: dict, state) -> None:
        """One metrics.jsonl record (a step or an episode), with the session's counters."""
        w, step = self.writer, state.steps
        if rec.get("event") == "step":
            for key, field in (("train/loss", "loss"), ("train/q_mean", "mean_max_q"), ("navren/reward", "reward"),
                               ("navren/d_c", "d_c"), ("navren/epsilon_greedy", "p_greedy"),
                               ("train/n_updates", "updates")):
                if rec.get(field) is not None:
                    w.add_scalar(key, rec[field], step)
            w.add_scalar("navren/virtual_crashes", state.crashes, step)
            w.add_scalar("navren/collisions", state.collisions, step)
            self._fps(step)
        elif rec.get("event") == "episode":
            self.returns.append(rec["return"])
            self.lengths.append(rec["length"])
            self.distances.append(rec["distance_m"])
            w.add_scalar("rollout/ep_rew_mean", sum(self.returns) / len(self.returns), step)
            w.add_scalar("rollout/ep_len_mean", sum(self.lengths) / len(self.lengths), step)
            w.add_scalar("navren/safe_flight_m", sum(self.distances) / len(self.distances), step)
            w.add_scalar("navren/episode_distance_m", rec["distance_m"], step)

    def _fps(self, step: int) -> None:
        now = self.clock()
        if self._clock is None:
            self._clock = (now, step)
        elif step - self._clock[1] >= FPS_EVERY:
            t0, s0 = self._clock
            self.writer.add_scalar("time/fps", (step - s0) / max(now - t0, 1e-9), step)
            self._clock = (now, step)

    def close(self) -> None:
        self.writer.close()
