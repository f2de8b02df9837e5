"""`navren actor`: a group of vehicles flown for a learner's session on another machine
(docs/architecture.md, "A fleet across machines").

An actor is a training session (server/runtime/session.py) whose replay is the learner's across the
bus and whose network is the learner's newest weights: each vehicle has its own stepper, depth and
ε-greedy acting as in the learner's own session, and what a tick stores goes to the learner as one
TransitionBatch (protocol/fleet.py). It flies only the data points the learner grants it, so the
budgets and the replay ratio are the learner's. With no word from the learner (it restarted, or the
link is down) the actor sends its vehicles nothing, and they hover; when a learner run answers, every
vehicle starts a new episode where it is.
"""

import json
import logging
import math
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import zenoh

from protocol import decode
from protocol.bus import BusSettings, put
from protocol.errors import Rejects
from protocol.fleet import FleetEpisode, FleetObservation, FleetProgress, FleetRow, TransitionBatch, Weights
from server.runtime.fleet_hub import WEIGHTS_MAX_BYTES
from server.runtime.session import TrainingSession
from server.runtime.session_config import SessionState

log = logging.getLogger("navren.actor")

LEARNER_SILENT_S = 5.0  # no progress for this long: the learner is gone, the vehicles hover


def apex_epsilon(i: int, n: int, eps: float = 0.4, alpha: float = 7.0) -> float:
    """Ape-X's per-actor exploration ε_i = ε^(1 + α i / (N - 1)) (Horgan et al. 2018, §4)."""
    return eps if n <= 1 else eps ** (1 + alpha * i / (n - 1))


class Outbox:
    """The actor's stand-in for the replay store: a tick's observations and rows, sent as one batch."""

    def __init__(self, zs: zenoh.Session, bus: BusSettings, sid: str, actor: str, run: str, vehicles: int):
        self.sid, self.actor, self.run, self.vehicles = sid, actor, run, vehicles
        self._pub = zs.declare_publisher(bus.keys.fleet_transitions(sid, actor),
                                         congestion_control=zenoh.CongestionControl.BLOCK)
        self.seq = self._next = 0
        self._obs: list[FleetObservation] = []
        self._frames: list[bytes] = []
        self._rows: list[FleetRow] = []
        self.episodes: list[FleetEpisode] = []

    def add_observation(self, session: str, frame: bytes, windows, episode: int, step: int,
                        encoding: str = "jpeg", prev: int | None = None) -> int:
        self._next += 1
        d_l, d_c, d_r = (float(x) for x in windows)
        self._obs.append(FleetObservation(local=self._next, episode=episode, step=step, d_l=d_l, d_c=d_c, d_r=d_r,
                                          encoding=encoding, length=len(frame), prev=prev))
        self._frames.append(bytes(frame))
        return self._next

    def add_transitions(self, session: str, rows) -> list[int]:
        self._rows += [FleetRow(s=r.s_id, action=r.action, reward=r.reward, s2=r.s2_id, terminal=r.terminal,
                                expert=r.expert, aggregated=r.aggregated, episode=r.episode, step=r.step) for r in rows]
        return []

    def flush(self, learner_run: str, crashes: int = 0, collisions: int = 0) -> None:
        """Sends what the tick stored (nothing, if it stored nothing); an empty batch is a hello."""
        self.seq += 1
        put(self._pub, TransitionBatch(session=self.sid, actor=self.actor, run=self.run, learner_run=learner_run,
                                       seq=self.seq, vehicles=self.vehicles, observations=self._obs, rows=self._rows,
                                       episodes=self.episodes, crashes=crashes, collisions=collisions,
                                       blobs={"frames": b"".join(self._frames)}))
        self._obs, self._frames, self._rows, self.episodes = [], [], [], []

    @property
    def pending(self) -> bool:
        return bool(self._obs or self._rows)

    def close(self) -> None:
        self._pub.undeclare()


class MirrorWorker:
    """The actor's stand-in for the learner thread: it learns nothing (the grants hold the replay ratio);
    its lock guards the network while new weights are loaded."""

    def __init__(self):
        self.lock = threading.Lock()
        self.last: dict = {}
        self.expert_only = False

    def start(self) -> None: ...
    def stop(self) -> None: ...
    def allow(self, total_updates: int) -> None: ...
    def wait_until(self, updates: int, stop=None, watch=None) -> None: ...


class LearnerFeed:
    """The learner's progress and weights as they arrive."""

    def __init__(self, zs: zenoh.Session, bus: BusSettings, sid: str):
        self.rejected = Rejects(log, f"actor's feed of {sid}")
        self.changed = threading.Event()
        self._lock = threading.Lock()
        self._progress: tuple[FleetProgress, float] | None = None
        self._weights: Weights | None = None
        self.bus = bus
        self._subs = [zs.declare_subscriber(bus.keys.fleet_progress(sid), self._on_progress),
                      zs.declare_subscriber(bus.keys.fleet_weights(sid), self._on_weights)]

    def _on_progress(self, sample) -> None:
        try:
            p = decode(sample.payload.to_bytes(), sample.attachment.to_bytes() if sample.attachment else None,
                       FleetProgress, self.bus.max_payload_bytes)
        except Exception as e:  # noqa: BLE001
            self.rejected.error(e, sample.key_expr)
            return
        with self._lock:
            self._progress = (p, time.monotonic())
        self.changed.set()

    def _on_weights(self, sample) -> None:
        try:
            w = decode(sample.payload.to_bytes(), sample.attachment.to_bytes() if sample.attachment else None,
                       Weights, WEIGHTS_MAX_BYTES)
        except Exception as e:  # noqa: BLE001
            self.rejected.error(e, sample.key_expr)
            return
        self.offer(w)

    def offer(self, w: Weights) -> None:
        with self._lock:
            if self._weights is None or (w.learner_run, w.updates) != (self._weights.learner_run, self._weights.updates):
                self._weights = w
        self.changed.set()

    def progress(self) -> tuple[FleetProgress | None, float]:
        with self._lock:
            if self._progress is None:
                return None, math.inf
            return self._progress[0], time.monotonic() - self._progress[1]

    def take_weights(self) -> Weights | None:
        with self._lock:
            w, self._weights = self._weights, None
        return w

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def mirror_learner(w: Weights):
    """A learner of the learner's configuration, its online network the weights' (it never updates)."""
    from server.rl.learner import Learner, LearnerConfig

    learner = Learner(LearnerConfig(**w.learner), device="cpu")
    load_weights(learner, w)
    return learner


def load_weights(learner, w: Weights) -> None:
    from safetensors.torch import load

    learner.online.load_state_dict(load(w.blobs["tensors"]))
    learner.updates = w.updates


class Actor(TrainingSession):
    """`links`: this actor's vehicles; `weights`: the learner's newest, which also bring the session's config."""

    def __init__(self, links, weights: Weights, data_dir, zs: zenoh.Session, bus: BusSettings, actor: str,
                 seed: int = 0, epsilon: float | None = None):
        from server.runtime.session_config import SessionConfig

        self.actor, self.zs, self.bus, self._weights0 = actor, zs, bus, weights
        self._seed, self.epsilon = seed, epsilon  # epsilon: a fixed exploration rate (Ape-X's ε_i)
        super().__init__(links, SessionConfig.model_validate(weights.config), data_dir)

    def _setup(self, data_dir, resume, learner, depth) -> None:
        cfg = self.cfg
        self.sid, self.run_id = cfg.session, uuid.uuid4().hex[:12]
        self.dir = Path(data_dir) / "actors" / self.actor
        self.dir.mkdir(parents=True, exist_ok=True)
        self.store = Outbox(self.zs, self.bus, self.sid, self.actor, self.run_id, len(self.links))
        self.learner = mirror_learner(self._weights0)
        self.state, self._resumed = SessionState(phase="expert"), False
        self.worker = MirrorWorker()
        self.rng = np.random.default_rng(self._seed)
        self._setup_acting(depth)
        self.metrics = open(self.dir / "metrics.jsonl", "a", buffering=1)
        self.feed = LearnerFeed(self.zs, self.bus, self.sid)
        self.feed.offer(self._weights0)
        self._token = self.zs.liveliness().declare_token(self.bus.keys.alive_actor(self.sid, self.actor))
        self._learner_run: str | None = None
        self._sent = self._allowed = 0  # data points flown, and granted, since this learner run began

    def run(self) -> SessionState:
        st = self.state
        log.info(json.dumps({"event": "actor", "session": self.sid, "actor": self.actor, "run": self.run_id,
                             "vehicles": [r.vid for r in self.runs], "depth_estimator": self.depth.name}))
        try:
            while not self.stop_event.is_set():
                if (w := self.feed.take_weights()) is not None:
                    with self.worker.lock:
                        load_weights(self.learner, w)
                p, age = self.feed.progress()
                if p is None or age > LEARNER_SILENT_S:  # no learner: nothing is sent, the vehicles hover
                    self.feed.changed.wait(0.5)
                    self.feed.changed.clear()
                    continue
                if p.learner_run != self._learner_run:
                    self._join(p)
                if p.phase == "stopped":
                    break
                st.phase = p.phase
                g = p.grants.get(self.actor)
                self._allowed = g.allowed if g is not None and g.run == self.run_id else self._sent
                if st.phase not in ("expert", "online") or self._allowed <= self._sent:
                    self.feed.changed.wait(0.2)
                    self.feed.changed.clear()
                    continue
                # The ε of the session's next data points: its count, with what this actor has in flight.
                st.n_online_done = p.n_online_done + max(0, self._sent - (g.ingested if g else 0))
                crashes, collisions = st.crashes, st.collisions
                if not self._tick():
                    break
                self.store.flush(self._learner_run, st.crashes - crashes, st.collisions - collisions)
        finally:
            for link in self.links:
                link.close()
            self.feed.close()
            self._token.undeclare()
            self.store.close()
            self.metrics.close()
        return st

    def _join(self, p: FleetProgress) -> None:
        """A learner run to fly for (the first, or one restarted): say hello; every vehicle's episode starts
        anew where it is, its view sent again (the new run knows none of this actor's ids)."""
        first = self._learner_run is None
        log.info(json.dumps({"event": "learner", "actor": self.actor, "learner_run": p.learner_run,
                             "phase": p.phase, "first": first}))
        self._learner_run, self._sent = p.learner_run, 0
        self.store.flush(p.learner_run)  # a hello: the learner grants what it knows of
        from server.runtime.link import VehicleLost

        for run in self.runs:
            if run.away is not None:
                continue
            try:
                obs = run.stepper.observe() if first else run.stepper.obs
            except VehicleLost as e:
                run.left(e)
                continue
            if first or not self._end_episode(run, obs):
                run.s_id = self._store_obs(run, obs, fresh=first)

    def _room(self) -> int:
        return self._allowed - self._sent

    def _count_data_point(self, expert: bool) -> None:
        self._sent += 1

    def _p_greedy(self, i: int) -> float:
        return super()._p_greedy(i) if self.epsilon is None else 1.0 - self.epsilon

    def _tagged(self, run, record: dict) -> dict:
        return {**record, "vehicle": run.vid}  # an actor's records always say which vehicle

    def checkpoint(self, final: bool = False) -> None:
        pass  # the learner checkpoints the session

    def _save_state(self) -> None:
        pass

    def _write(self, record: dict) -> None:
        if record.get("event") == "episode":  # the learner's curves show it too
            self.store.episodes.append(FleetEpisode(vehicle=record.get("vehicle", self.runs[0].vid),
                                                    episode=record["episode"], ret=record["return"],
                                                    length=record["length"], distance_m=record["distance_m"]))
        self.metrics.write(json.dumps({"t": round(time.time(), 3), "actor": self.actor, **record}) + "\n")
