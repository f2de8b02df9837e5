"""A NAVREN-RL training session: Algorithm 2 as an explicit, persisted state machine.

    expert ──(n_expert data points)──▶ pretrain ──(m updates on D_E)──▶ online ⇄ recover
       └──────────────── stopped (from any state) ◀────────────────────────┘

- expert: the scripted sim expert (or expert commands from the session API) flies;
  every transition is stored as D_E.
- pretrain: m mini-batch updates on D_E.
- online: ε-greedy on Q (the paper's ε = probability of the greedy action, §IV-G); each
  transition is stored, the learner thread keeps the update-to-data ratio.
- recover: after a virtual crash, opposite actions until d_c ≥ d_recover, aggregating
  the knowledge-based data points of §IV-D.b; the next episode masks the crash action.
The state is saved with each checkpoint; `resume` continues from the last one, and
every transition committed since is still in the replay store.

The loop itself (act, reward, virtual crash, recovery, mask) is the stepper's (server/runtime/stepper.py);
this module decides what is flown and what is stored. A session flies any Link: the bus's
(`bus_link`) or the in-process sim (server/runtime/sim_link.py), or a fleet of them (server/runtime/fleet.py):
each vehicle flies its own episodes into the one replay, and the learner holds the replay ratio over
all of them. The store, learner and estimator can be given too, and `snapshot()` is what a live view reads.
"""

import json
import logging
import os
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from protocol import Action, Observation, VehicleInfo
from protocol.bus import BusSettings
from protocol.messages import LEARNED_ACTIONS
from server.defaults import SIM_DEPTH
from server.rl.aggregation import aggregated_transitions
from server.rl.learner import Learner
from server.rl.replay import ReplayStore, TransitionRow, open_store
from server.rl.worker import LearnerWorker
from server.rl.checkpoint_files import keep_previous
from server.runtime.commands import CommandQueue
from server.rl.frame_stack import FrameHistory
from server.runtime.fleet import VehicleRun, estimators
from server.runtime.session_acting import Acting
from server.runtime.session_report import Reporting
from server.depth.estimator import make_estimator
from server.runtime.link import Link, VehicleLink, VehicleLost
from server.runtime.policies import ScriptedExpert
from server.runtime.stepper import Step, Stepper
from server.runtime.session_config import SessionConfig, SessionState
from server.runtime.session_setup import learner_for, resumed_state
from server.runtime.tensorboard_log import TensorBoardLog
from server.runtime.threads import pin_torch_threads

log = logging.getLogger("navren.session")

TELEOP_ACTIONS = (*LEARNED_ACTIONS, Action.hover, Action.takeoff, Action.land, Action.emergency)


def bus_link(zsession: zenoh.Session, bus: BusSettings, cfg: SessionConfig, vehicle: str,
             info: VehicleInfo | None = None) -> VehicleLink:
    """The session's vehicle over the bus (its status is published under the session's id)."""
    return VehicleLink(zsession, bus, vehicle, cfg.session, need_depth=cfg.depth_estimator in SIM_DEPTH, info=info)


@dataclass(frozen=True)
class Snapshot:
    """A running session as a live view sees it (the panel), read between steps."""
    state: SessionState
    updates: int
    loss: float | None
    depth_estimator: str
    recording: bool
    obs: Observation | None  # the newest observation, its depth the estimator's
    rejects_by_reason: dict[str, int] = field(default_factory=dict)
    vehicles: dict[str, Observation | None] = field(default_factory=dict)  # each vehicle's newest


class TrainingSession(Acting, Reporting):
    """`link`: the vehicle, or a list of them (a fleet, flown in that order), closed at the end. `store`,
    `learner`, `depth`: made from `cfg` unless given (a given store stays open: its owner closes it)."""

    def __init__(self, link: Link | Sequence[Link], cfg: SessionConfig, data_dir: str | Path, resume: bool = False,
                 on_step=None, *, store: ReplayStore | None = None, learner: Learner | None = None, depth=None,
                 hub=None):
        self.links = list(link) if isinstance(link, Sequence) else [link]
        self.cfg, self.on_step, self.hub = cfg, on_step, hub
        self.link = self.links[0] if self.links else None
        self._own_store, self.store = store is None, store
        try:
            self._check_fleet()
            self.vid, self.info = (self.link.vid, self.link.info) if self.link else (f"actors:{hub.ids}", None)
            self._setup(data_dir, resume, learner, depth)
        except BaseException:  # a session that cannot start leaves no link or store of its own open
            for each in self.links:
                each.close()
            if hub is not None:
                hub.close()
            if self._own_store and self.store is not None:
                self.store.close()
            raise

    def _check_fleet(self) -> None:
        if self.hub is not None:  # the actors fly: the learner's own vehicles would need grants of their own
            if self.links:
                raise ValueError("a session's vehicles are either its own or its actors', not both")
            if self.cfg.lockstep or self.cfg.expert_source == "teleop":
                raise ValueError("actors fly free-running with the scripted expert: no --lockstep, no teleop")
            return
        if not self.links:
            raise ValueError("a session needs a vehicle")
        if len(ids := [x.vid for x in self.links]) != len(set(ids)):
            raise ValueError(f"a fleet's vehicle ids must differ: {ids}")
        if self.cfg.arenas and (real := [x.vid for x in self.links if x.info.kind != "sim"]):
            raise ValueError(f"--arenas moves sims between arenas; {real} cannot be moved")
        fov = {x.vid: (x.info.hfov_deg, x.info.vfov_deg) for x in self.links}
        if len(set(fov.values())) > 1:  # the expert and the reward's windows read one camera geometry
            raise ValueError(f"a fleet's cameras must share their field of view (hfov, vfov): {fov}")

    def _setup(self, data_dir, resume: bool, learner: Learner | None, depth) -> None:
        cfg = self.cfg
        pin_torch_threads()  # before the learner and the estimator exist: acting and learning share the cores
        self.sid = cfg.session
        self.dir = Path(data_dir)
        for sub in ("sessions", "checkpoints"):  # an id never leaves its folder (ID_PATTERN forbids "..", "/")
            if os.path.dirname(os.path.abspath(self.dir / sub / self.sid)) != os.path.abspath(self.dir / sub):
                raise ValueError(f"session id {self.sid!r} would write outside {self.dir / sub}")
        (self.dir / "sessions" / self.sid).mkdir(parents=True, exist_ok=True)
        self.ckpt = self.dir / "checkpoints" / self.sid / "learner"
        self.ckpt.parent.mkdir(parents=True, exist_ok=True)
        if self._own_store:
            self.store = open_store(self.dir, cfg.online_capacity)
        if not resume and self.store.load_state(self.sid) is not None:
            raise ValueError(f"session {self.sid!r} already exists in {self.dir}: use --resume or another name")
        self.learner = learner or learner_for(cfg, self.ckpt, self.dir, resume)
        self._resumed = resume
        # An expert set imported into this session (`navren data import`) counts as D_E.
        self.state = (resumed_state(self.store, cfg, self.learner, self.dir) if resume else SessionState(
            n_expert_done=self.store.data_points(self.sid, expert=True, expert_from=tuple(cfg.expert_from))))
        if missing := [s for s in cfg.expert_from if not self.store.data_points(s, expert=True)]:
            raise ValueError(f"--expert-from names session(s) with no expert data in {self.dir}: {missing}")
        self.worker = LearnerWorker(self.learner, self.store, self.sid, seed=cfg.seed,
                                    expert_from=tuple(cfg.expert_from))
        self.rng = np.random.default_rng(cfg.seed)
        if self.state.rng:
            self.rng.bit_generator.state = self.state.rng
        self._setup_acting(depth)
        self.metrics = open(self.dir / "sessions" / self.sid / "metrics.jsonl", "a", buffering=1)
        self.tensorboard = TensorBoardLog(self.dir / "sessions" / self.sid)  # event files beside it

    def _setup_acting(self, depth) -> None:
        """What flies the vehicles: the expert, teleop's queue, the estimators and each vehicle's stepper."""
        cfg = self.cfg
        self.expert = ScriptedExpert(self.info.hfov_deg, self.info.vfov_deg, cap_m=cfg.reward.depth_cap_m) \
            if self.info is not None else None  # a learner whose vehicles are actors' (server/runtime/fleet_hub.py)
        self.expert_commands = CommandQueue()  # bounded; land and emergency go first
        # Hooks for a live view (the panel): each SessionStatus and metrics record as it happens.
        self.on_status = None  # callable(session, SessionStatus)
        self.on_record = None  # callable(session, dict)
        self.recording = True  # teleop: learned moves are stored as D_E only while on
        self._new_episode = threading.Event()
        self.depth = depth or make_estimator(cfg.depth_estimator, cfg.depth_model)
        depths = estimators(len(self.links), self.depth, lambda: make_estimator(cfg.depth_estimator, cfg.depth_model))
        # Each vehicle its own episode: the first continues the state's, the others start new ones (a
        # resumed fleet starts every vehicle anew: the newest episode may have been any vehicle's).
        first = self.state.episode + (1 if self._resumed and len(self.links) > 1 else 0)
        k = self.learner.cfg.frame_stack
        self.runs = [VehicleRun(x, Stepper(x, d, cfg.reward, cfg.d_recover, cfg.max_recover_steps), first + i,
                                history=FrameHistory(k) if k > 1 else None)
                     for i, (x, d) in enumerate(zip(self.links, depths))]
        if self.runs:
            self.state.episode = first + len(self.runs) - 1  # the newest episode begun
        self.stepper = self.runs[0].stepper if self.runs else None
        self.stop_event = threading.Event()

    def submit_expert(self, action: Action | str) -> None:
        """An expert command from the session API (teleop).

        forward/left/right are recorded as D_E in the expert phase (while `recording`);
        hover/takeoff/land/emergency are executed in any phase and never stored. Outside
        the expert phase land and emergency end the session: the agent cannot fly a
        landed vehicle.
        """
        a = Action(action)
        if a not in TELEOP_ACTIONS:
            raise ValueError(f"teleop actions are {[x.value for x in TELEOP_ACTIONS]}, got {a.value}")
        self.expert_commands.put(a)

    def new_episode(self) -> None:
        """Teleop: close the current episode before the next command."""
        self._new_episode.set()

    # -- the loop -----------------------------------------------------------------------
    def run(self) -> SessionState:
        st, cfg = self.state, self.cfg
        self.worker.start()
        if st.phase == "online":  # resumed: catch up on data committed after the checkpoint
            self.worker.allow(self._update_target())
        log.info(json.dumps({"event": "session", "session": self.sid, "vehicle": self.vid, "phase": st.phase,
                             "preset": cfg.preset, "depth_estimator": self.depth.name,
                             "camera_only": self.depth.camera_only, "resume_at": st.n_online_done}))
        self._save_state()  # resumable (with its config) even if killed before the first checkpoint
        if self.hub is not None:
            self.hub.start(self)
        try:
            for run in self.runs:
                run.seen = run.link.arrivals
                try:
                    obs = run.stepper.observe()
                except VehicleLost as e:
                    if len(self.runs) > 1:  # the others fly; it joins when it answers
                        run.left(e)
                        continue
                    obs = self._wait_for_vehicle(run, e)
                    if obs is None:
                        return st
                if not self._new_place(run):  # across places, even the first episode is in one
                    run.s_id = self._store_obs(run, obs, fresh=True)
            while not self.stop_event.is_set():
                if st.phase in ("expert", "pretrain") and st.n_expert_done >= cfg.n_expert:
                    self._pretrain()
                if st.phase == "online" and st.n_online_done >= cfg.n_online:
                    self.worker.wait_until(self._update_target(), self.stop_event)  # the last updates
                    break
                if st.phase == "stopped":
                    break
                if not self._tick():
                    break
        finally:
            self.worker.stop()
            st.resume_phase = "online" if st.phase == "recover" else st.phase
            st.phase = "stopped"
            self.checkpoint(final=True)
            if self.hub is not None:
                self.hub.finish(self)
            for link in self.links:
                link.close()
            self.metrics.close()
            self.tensorboard.close()
            if self._own_store:
                self.store.close()
        return st

    def stop(self) -> None:
        self.stop_event.set()

    def snapshot(self) -> Snapshot:
        rejected = getattr(self.link, "rejected", None)
        return Snapshot(self.state.model_copy(), self.learner.updates, self.worker.last.get("loss"), self.depth.name,
                        self.recording, self.stepper.obs if self.stepper else None,
                        dict(rejected.by_reason) if rejected else {},
                        {run.vid: run.stepper.obs for run in self.runs})

    def _step(self, run: VehicleRun, action: Action, q, greedy, step: Step) -> bool:
        """What one command stores: the transition; a virtual crash recovers."""
        st, cfg = self.state, self.cfg
        s_id = run.s_id
        nxt, r = step.obs, step.reward
        st.steps += 1
        expert = st.phase == "expert"
        if step.collided:
            # A physical collision (what the virtual crash failed to prevent, e.g. glass the
            # camera cannot see). The vehicle restarted, so there is no s'; the action that
            # hit is stored as a crash of s (terminal: s' is never read), as SS learns from it.
            st.collisions += 1
            if cfg.learn_collisions and action in LEARNED_ACTIONS and not (expert and not self.recording):
                self.store.add_transitions(self.sid, [TransitionRow(
                    s_id, LEARNED_ACTIONS.index(action), cfg.reward.r_crash, s_id, terminal=True, expert=expert,
                    aggregated=False, episode=run.episode, step=st.steps)])
                self._count_data_point(expert)
            if not self._end_episode(run, nxt):
                run.s_id = self._store_obs(run, nxt, fresh=True)  # it restarted elsewhere
            return True
        if action not in LEARNED_ACTIONS or (expert and not self.recording):
            # A teleop control, or teleop with recording off: the vehicle acted, nothing is stored.
            self._publish_status(run, action, r)
            if action in (Action.land, Action.emergency) and not self._teleop_expert():
                return False
            run.s_id = self._store_obs(run, nxt)
            return True
        run.s_id = self._store_obs(run, nxt)
        self.store.add_transitions(self.sid, [TransitionRow(
            s_id, LEARNED_ACTIONS.index(action), r.value, run.s_id, terminal=r.crashed, expert=expert,
            aggregated=False, episode=run.episode, step=st.steps)])
        self._count_data_point(expert)
        self._log_step(run, action, r, q, greedy, step)
        run.ret += r.value
        if r.crashed:
            st.crashes += 1
            self._recover(run, action, expert)
        if (st.n_expert_done + st.n_online_done) % cfg.checkpoint_every == 0:
            self.checkpoint()
        return True

    def _update_target(self) -> int:
        return self.cfg.m_pretrain + int(round(self.cfg.utd * self.state.n_online_done))

    def _count_data_point(self, expert: bool) -> None:
        st = self.state
        if expert:
            st.n_expert_done += 1
        else:
            st.n_online_done += 1
            self.worker.allow(self._update_target())
            if self.cfg.lockstep:  # the updates sample the store as it is now, whatever the timing
                self.worker.wait_until(self._update_target(), self.stop_event,
                                       watch=self.link.watch if len(self.runs) == 1 else None)

    def _pretrain(self) -> None:
        st = self.state
        st.phase = "pretrain"
        for run in self.runs:
            self._publish_status(run, None, None)
        log.info(json.dumps({"event": "pretrain", "session": self.sid, "updates": self.cfg.m_pretrain,
                             "expert": st.n_expert_done}))
        if self.hub is not None:
            self.hub.publish(self)  # the actors hover meanwhile
        if st.n_expert_done:
            self.worker.expert_only = True
            self.worker.allow(self.cfg.m_pretrain)
            self.worker.wait_until(self.cfg.m_pretrain, self.stop_event)
            self.worker.expert_only = False
        st.phase = "online"
        self.checkpoint()
        if self.hub is not None:  # the actors fly on, on the pre-trained weights
            self.hub.publish(self, weights=True)

    def _recover(self, run: VehicleRun, crash_action: Action, expert: bool) -> None:
        """The stepper recovers; this stores the §IV-D.b aggregated data points of its states.
        The episode ends at the recovered state (or where a contact restarted the vehicle)."""
        st, cfg = self.state, self.cfg
        crash_id = run.s_id
        before, st.phase = st.phase, "recover"
        states, crashing = [], []

        def stored(step: Step) -> None:
            st.steps += 1
            states.append(self._store_obs(run, step.obs))
            crashing.append(step.reward.clearance < cfg.reward.d_thresh)
            self._publish_status(run, step.action, None)

        try:  # a vehicle lost meanwhile: the crash is stored; a recovery cut short stores nothing more
            rec = run.stepper.recover(crash_action, stored, self.stop_event)
        finally:
            st.phase = before
        if rec.gave_up:
            log.warning("session %s: recovery gave up after %d steps", self.sid, cfg.max_recover_steps)
        rows = aggregated_transitions(LEARNED_ACTIONS.index(crash_action), crash_id, states,
                                      cfg.reward.r_crash, cfg.turn_label,
                                      crashing if cfg.resolved("recover_forward") == "crashing" else None)
        self.store.add_transitions(self.sid, [TransitionRow(s, a, r, s2, terminal=True, expert=expert, aggregated=True,
                                                            episode=run.episode, step=st.steps)
                                              for s, a, s2, r in rows])
        if rec.collision is not None:
            st.steps += 1
            st.collisions += 1
        if self._end_episode(run, run.stepper.obs):
            pass  # the next episode starts in another place
        elif rec.collision is not None:  # nothing of the restart pose is a recovery state
            run.s_id = self._store_obs(run, run.stepper.obs, fresh=True)
        else:
            run.s_id = states[-1] if states else crash_id

    def _end_episode(self, run: VehicleRun, start: Observation) -> bool:
        """Closes the vehicle's episode; its next one starts at `start` (a recovered or restarted pose),
        or, training across places, in the next arena (True: run.s_id is that place's first state)."""
        st = self.state
        self._write(self._tagged(run, {"event": "episode", "episode": run.episode, "return": round(run.ret, 4),
                                       "length": run.length, "distance_m": round(run.dist, 3), "phase": st.phase}))
        st.episode += 1
        run.episode, run.last = st.episode, None
        run.ret, run.length, run.dist = 0.0, 0, 0.0
        return self._new_place(run)


    # -- persistence and reporting -----------------------------------------------------------
    def checkpoint(self, final: bool = False) -> None:
        st = self.state
        st.rng = self.rng.bit_generator.state
        with self.worker.lock:
            keep_previous(self.ckpt)
            self.learner.save(self.ckpt)
        self._save_state()
        if final:
            log.info(json.dumps({"event": "checkpoint", "session": self.sid, "final": True, "path": str(self.ckpt)}))

    def _save_state(self) -> None:
        st = self.state
        self.store.save_state(self.sid, {"state": st.model_dump(), "config": self.cfg.model_dump(mode="json"),
                                         "vehicle": self.vid, "vehicles": [run.vid for run in self.runs],
                                         "arena": self.info.arena if self.info else None, "t": time.time()})
