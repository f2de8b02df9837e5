"""The learner thread: samples mini-batches from the replay store and updates the network.

The actor hands it a budget of updates (`allow(n)`); acting waits only when the learner
is behind the update-to-data ratio (`wait_until`). Torch releases the GIL in its kernels,
so acting and learning overlap on separate cores.
"""

import logging
import threading
from collections import OrderedDict

import numpy as np

from server.denormals import flush_denormals
from server.rl.learner import Batch, Learner
from server.rl.replay import ReplayStore

log = logging.getLogger("navren.learner")


class FrameCache:
    """Decoded frames by observation id (decoding the stored wire bytes is the costly part of sampling),
    least recently used out first, within `max_bytes` (a count would grow with the frame size: 20,000
    frames are 0.86 GB at 160×90 and 3.1 GB at 227²)."""

    def __init__(self, store: ReplayStore, max_bytes: int = 512 << 20):
        self.store, self.max_bytes = store, int(max_bytes)
        self.nbytes = 0
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()

    def get(self, ids: list[int]) -> np.ndarray:
        missing = [i for i in dict.fromkeys(ids) if i not in self._cache]
        out = dict(zip(missing, self.store.frame_arrays(missing))) if missing else {}
        for i in dict.fromkeys(ids):
            if i in out:
                self._cache[i] = out[i]
                self.nbytes += out[i].nbytes
            else:
                out[i] = self._cache[i]
                self._cache.move_to_end(i)
        while self.nbytes > self.max_bytes and len(self._cache) > 1:
            self.nbytes -= self._cache.popitem(last=False)[1].nbytes
        return np.stack([out[i] for i in ids])

    def __len__(self) -> int:
        return len(self._cache)


class FeatureCache:
    """The frozen first layers' output by observation id (Learner.features): fixed layers give a
    frame the same output forever, so each is computed once and updates skip those layers."""

    def __init__(self, frames: FrameCache, learner: Learner, floats: int = 50_000_000):
        self.frames, self.learner, self.floats = frames, learner, floats  # ~200 MB of float32
        self.size = 1_000
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()

    def get(self, ids: list[int]) -> np.ndarray:
        missing = [i for i in dict.fromkeys(ids) if i not in self._cache]
        if missing:
            feats = self.learner.features(self.frames.get(missing)).cpu().numpy()
            self.size = max(1_000, self.floats // max(1, feats[0].size))
            self._cache.update(zip(missing, feats))
            while len(self._cache) > self.size:
                self._cache.popitem(last=False)
        return np.stack([self._cache[i] for i in ids])


class LearnerWorker(threading.Thread):
    """Learns from one session's replay: its own transitions and the D_E of `expert_from`."""

    def __init__(self, learner: Learner, store: ReplayStore, session: str, seed: int = 0,
                 expert_from: tuple[str, ...] = ()):
        super().__init__(daemon=True, name="navren-learner")
        self.learner, self.store = learner, store
        self.session, self.expert_from = session, tuple(expert_from)
        self.frames = FrameCache(store)
        self.features = FeatureCache(self.frames, learner) if learner.n_frozen else None
        self.rng = np.random.default_rng(seed)
        self.lock = threading.Lock()  # guards the online network between acting and learning
        self._cv = threading.Condition()
        self._budget = learner.updates
        self._stopping = False
        self.error: BaseException | None = None
        self.last: dict = {}
        self.expert_only = False  # pre-training samples D_E alone

    @property
    def updates(self) -> int:
        return self.learner.updates

    def allow(self, total_updates: int) -> None:
        with self._cv:
            self._budget = max(self._budget, total_updates)
            self._cv.notify_all()

    def wait_until(self, updates: int, stop: threading.Event | None = None, watch=None) -> None:
        """Blocks until the learner has done `updates` updates (or failed, or `stop`). `watch()` is
        called while waiting (it may raise: the trainer keeps an eye on its vehicle meanwhile)."""
        with self._cv:
            while self.learner.updates < updates and self.error is None and not (stop and stop.is_set()):
                self._cv.wait(0.2)
                if watch is not None:
                    watch()
        if self.error is not None:
            raise RuntimeError("the learner thread failed") from self.error

    def stop(self) -> None:
        with self._cv:
            self._stopping = True
            self._cv.notify_all()

    def run(self) -> None:
        flush_denormals()
        try:
            while True:
                with self._cv:
                    while not self._stopping and self.learner.updates >= self._budget:
                        self._cv.wait()
                    if self._stopping:
                        return
                batch = self._batch()
                with self.lock:
                    self.last = self.learner.update(batch)
                with self._cv:
                    self._cv.notify_all()
        except BaseException as e:  # surfaced to the actor by wait_until
            log.exception("learner thread failed")
            self.error = e
            with self._cv:
                self._cv.notify_all()

    def _batch(self) -> Batch:
        ts = self.store.sample(self.learner.cfg.batch, self.rng, session=self.session, expert_only=self.expert_only,
                               expert_from=self.expert_from)
        src, k = self.features or self.frames, self.learner.cfg.frame_stack
        if k > 1:  # each state is its last k views on the vehicle's path (server/rl/frame_stack.py)
            ids = [i for c in self.store.stacks([t.s for t in ts] + [t.s2 for t in ts], k) for i in c]
            rows = src.get(ids)
            s, s2 = rows.reshape(2, len(ts), k, *rows.shape[1:])
        else:
            s = src.get([t.s for t in ts])
            s2 = src.get([t.s2 for t in ts])
        return Batch(s=s, a=np.array([t.action for t in ts], np.int64), r=np.array([t.reward for t in ts], np.float32),
                     s2=s2, terminal=np.array([t.terminal for t in ts], bool),
                     demo=np.array([t.expert and not t.aggregated and not t.terminal for t in ts], bool),
                     features=self.features is not None)
