"""Training sessions run by the panel: each a TrainingSession on its own thread, with the
live view (events, frame, depth, trajectory, per-episode curves) kept beside it."""

import itertools
import json
import logging
import threading
import time
from collections import deque
from pathlib import Path

from protocol import Action
from protocol.bus import BusSettings
from protocol.messages import LEARNED_ACTIONS
from server.rl.replay import ReplayStore
from server.runtime.commands import QueueFull
from server.runtime.link import FlightError
from server.panel.events import EventHub, episode_event, episode_stats, status_event, window_boxes
from server.panel.images import depth_png, frame_jpeg
from server.panel.models import CreateSession, TeleopCommand
from server.panel.outputs import SessionOutputs
from server.panel.vehicles import VehicleDirectory
from server.rl.reward import depth_values
from server.runtime.session import TrainingSession, bus_link
from server.runtime.session_config import SessionConfig

log = logging.getLogger("navren.panel")
ACTIVE = ("starting", "running", "stopping")


class PanelError(Exception):
    def __init__(self, status: int, reason: str):
        super().__init__(reason)
        self.status, self.reason = status, reason


class PanelSession:
    def __init__(self, cfg: SessionConfig, vehicles: list[str], arena: str | None, data_dir: Path,
                 hub: EventHub, directory: VehicleDirectory):
        # A fleet's first vehicle is the one its trajectory, arena and evaluation are of.
        self.cfg, self.id, self.vehicles, self.arena = cfg, cfg.session, list(vehicles), arena
        self.vehicle = self.vehicles[0]
        self.hub, self.directory = hub, directory
        self.state, self.error, self.created = "created", None, time.time()
        self.ts: TrainingSession | None = None
        self.thread: threading.Thread | None = None
        self.stop_requested = False
        self.last_event: dict | None = None
        metrics = data_dir / "sessions" / self.id / "metrics.jsonl"
        self.episodes = episode_stats(_records(metrics)) if metrics.exists() else []
        self.trajectory: deque = deque(maxlen=20_000)  # [x, y] points, None where the vehicle was restarted
        self._losses: list[float] = []
        self._collisions = 0
        self._episode = 0
        self._frame: tuple[str, int, bytes] | None = None  # (vehicle, seq, image): the last one drawn
        self._depth: tuple[str, int, bytes] | None = None
        self.outputs = SessionOutputs(data_dir, self.id)

    # -- hooks, on the session's thread -----------------------------------------------
    def on_status(self, ts: TrainingSession, status) -> None:
        snap = ts.snapshot()
        obs = snap.vehicles.get(status.vehicle, snap.obs)
        pose = obs.pose if obs is not None else None
        boxes = None
        if obs is not None and obs.depth is not None:
            w = depth_values(obs.depth, self.cfg.reward)
            boxes = window_boxes((w.left, w.centre, w.right), obs.depth.shape)
        restarted = status.collisions > self._collisions
        if pose is not None and status.vehicle == self.vehicle:
            if self.trajectory and (restarted or status.episode != self._episode):  # no line across the room
                self.trajectory.append(None)
            self._episode = status.episode
            self.trajectory.append([round(pose.x, 3), round(pose.y, 3)])
        tel = self.directory.telemetry(status.vehicle)
        st = snap.state
        ev = status_event(status, pose, boxes, {
            "state": self.state, "recording": snap.recording, "expert_source": self.cfg.expert_source,
            "expert_points": st.n_expert_done, "online_points": st.n_online_done, "n_expert": self.cfg.n_expert,
            "n_online": self.cfg.n_online, "updates": snap.updates, "frame_seq": obs.seq if obs else None,
            "battery_pct": tel.battery_pct if tel else None, "flight_state": tel.state.value if tel else None})
        self.last_event = ev
        self.hub.publish(self.id, ev)
        if status.crashed:
            self.hub.publish(self.id, {"type": "crash", "kind": "virtual", "step": status.step, "pose": ev["pose"]})
        if restarted:
            self._collisions = status.collisions
            self.hub.publish(self.id, {"type": "crash", "kind": "collision", "step": status.step,
                                       "collisions": status.collisions})

    def on_record(self, ts: TrainingSession, rec: dict) -> None:
        if rec.get("event") == "step" and rec.get("loss") is not None:
            self._losses.append(rec["loss"])
        elif rec.get("event") == "episode":
            ev = episode_event(rec, self._losses)
            self._losses = []
            self.episodes.append(ev)
            self.hub.publish(self.id, ev)
        elif rec.get("event") == "place":  # the page draws the new place's floor plan
            self.hub.publish(self.id, {"type": "place", "vehicle": rec.get("vehicle", self.vehicle),
                                       "episode": rec["episode"], "arena": rec["arena"]})

    # -- views --------------------------------------------------------------------------
    def _obs(self, vehicle: str | None):
        vid = vehicle or self.vehicle
        if vid not in self.vehicles:
            raise PanelError(404, f"session {self.id} flies {self.vehicles}, not {vid!r}")
        obs = self.ts.snapshot().vehicles.get(vid) if self.ts is not None else None
        if obs is None:
            raise PanelError(404, f"session {self.id} has no frame of {vid} yet: start it and let it fly a step")
        return vid, obs

    def frame(self, vehicle: str | None = None) -> bytes:
        vid, obs = self._obs(vehicle)
        if self._frame is None or self._frame[:2] != (vid, obs.seq):
            self._frame = (vid, obs.seq, frame_jpeg(obs.frame))
        return self._frame[2]

    def depth(self, vehicle: str | None = None) -> bytes:
        vid, obs = self._obs(vehicle)
        if obs.depth is None:
            raise PanelError(404, f"session {self.id}: the last observation of {vid} has no depth map")
        if self._depth is None or self._depth[:2] != (vid, obs.seq):
            self._depth = (vid, obs.seq, depth_png(obs.depth, self.cfg.reward))
        return self._depth[2]

    def summary(self) -> dict:
        snap = self.ts.snapshot() if self.ts is not None else None
        st = snap.state if snap else None
        return {"id": self.id, "vehicle": self.vehicle, "vehicles": self.vehicles, "arena": self.arena,
                "state": self.state,
                "running": self.state in ACTIVE, "error": self.error, "created": self.created,
                "phase": st.phase if st else None, "step": st.steps if st else 0, "episode": st.episode if st else 0,
                "expert_points": st.n_expert_done if st else 0, "online_points": st.n_online_done if st else 0,
                "crashes": st.crashes if st else 0, "collisions": st.collisions if st else 0,
                "updates": snap.updates if snap else 0, "m_pretrain": self.cfg.m_pretrain,
                "n_expert": self.cfg.n_expert, "n_online": self.cfg.n_online,
                "loss": snap.loss if snap else None,
                "depth_estimator": snap.depth_estimator if snap else self.cfg.depth_estimator,
                "recording": snap.recording if snap else True,
                "links": self.outputs.links(), "evaluation": self.outputs.evaluation,
                "config": self.cfg.model_dump(mode="json", exclude={"reward"})}

    def announce(self) -> None:
        self.hub.publish(self.id, {"type": "state", **self.summary()})


class SessionManager:
    def __init__(self, zs, bus: BusSettings, data_dir: Path, directory: VehicleDirectory, hub: EventHub):
        self.zs, self.bus, self.data_dir, self.directory, self.hub = zs, bus, Path(data_dir), directory, hub
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.store = ReplayStore(self.data_dir / "replay.sqlite")  # reads: datasets, stored sessions
        self.sessions: dict[str, PanelSession] = {}
        self.ours: set[str] = set()  # every id this panel ran, deleted ones too: their status may linger
        self._lock = threading.Lock()

    def get(self, sid: str) -> PanelSession:
        ps = self.sessions.get(sid)
        if ps is None:
            raise PanelError(404, f"no session {sid!r} (known: {sorted(self.sessions) or 'none'})")
        return ps

    def create(self, body: CreateSession) -> PanelSession:
        vid = body.vehicle
        for v in body.fleet:
            if not self.directory.is_alive(v):
                raise PanelError(404, f"no vehicle {v!r} alive on {self.bus.router} "
                                      f"(alive: {self.directory.alive() or 'none'})")
        try:
            info = self.directory.info(vid)
            for v in body.vehicles:
                self.directory.info(v)
        except FlightError as e:
            raise PanelError(409, str(e)) from None
        if body.arena is not None and info.kind == "sim" and body.arena != info.arena:
            raise PanelError(409, f"vehicle {vid} flies arena {info.arena!r}, not {body.arena!r}: "
                                  f"start the sim with --arena {body.arena}")
        with self._lock:
            sid = body.session or next(f"{vid}-{i}" for i in itertools.count(1)
                                       if f"{vid}-{i}" not in self.sessions and self.store.load_state(f"{vid}-{i}") is None)
            if sid in self.sessions:
                raise PanelError(409, f"session {sid!r} exists already")
            stored = self.store.load_state(sid) is not None
            if stored and not body.resume:
                raise PanelError(409, f"session {sid!r} already has data in {self.data_dir}: "
                                      "pass \"resume\": true to continue it, or choose another id")
            if body.resume and not stored:
                raise PanelError(404, f"no stored session {sid!r} in {self.data_dir} to resume")
            try:  # unset fields: the session config's defaults (the arena's budgets among them)
                cfg = SessionConfig(session=sid, arena=info.arena,
                                    **body.model_dump(include=set(SessionConfig.model_fields), exclude_none=True,
                                                      exclude={"session", "arena", "vehicles"}))
            except ValueError as e:
                raise PanelError(422, str(e)) from None
            if missing := [s for s in cfg.expert_from if not self.store.data_points(s, expert=True)]:
                raise PanelError(404, f"expert_from: no expert data of session(s) {missing} in {self.data_dir}")
            ps = PanelSession(cfg, body.fleet, info.arena, self.data_dir, self.hub, self.directory)
            self.sessions[sid] = ps
            self.ours.add(sid)
        return ps

    def start(self, sid: str) -> PanelSession:
        with self._lock:
            ps = self.get(sid)
            if ps.state in ACTIVE:
                raise PanelError(409, f"session {sid} is {ps.state} already")
            if ps.state == "finished":
                raise PanelError(409, f"session {sid} has finished its budgets; create a new session")
            for vid in ps.vehicles:
                busy = [s.id for s in self.sessions.values() if vid in s.vehicles and s.state in ACTIVE]
                other = busy[0] if busy else self.directory.flown_by(vid, self.ours)
                if other:
                    raise PanelError(409, f"vehicle {vid} is flown by session {other}")
                if not self.directory.is_alive(vid):
                    raise PanelError(409, f"vehicle {vid} is not alive on the bus")
            before, ps.state, ps.error, ps.stop_requested = ps.state, "starting", None, False
        links = []
        try:
            for vid in ps.vehicles:
                links.append(bus_link(self.zs, self.bus, ps.cfg, vid, self.directory.info(vid)))
        except (FlightError, ValueError, OSError) as e:
            for link in links:
                link.close()
            ps.state = before
            raise PanelError(409, f"cannot start session {sid}: {e}") from None
        try:  # a session that cannot start closes its links itself
            ts = TrainingSession(links, ps.cfg, self.data_dir, resume=self.store.load_state(sid) is not None)
        except (FlightError, ValueError, OSError) as e:
            ps.state = before
            raise PanelError(409, f"cannot start session {sid}: {e}") from None
        ts.on_status, ts.on_record = ps.on_status, ps.on_record
        ps.ts, ps.state = ts, "running"
        ps.thread = threading.Thread(target=self._run, args=(ps,), name=f"session-{sid}", daemon=True)
        ps.thread.start()
        ps.announce()
        return ps

    def _run(self, ps: PanelSession) -> None:
        ts = ps.ts
        try:
            st = ts.run()
            done = st.n_expert_done >= ps.cfg.n_expert and st.n_online_done >= ps.cfg.n_online
            ps.state = "finished" if done and not ps.stop_requested else "stopped"
        except Exception as e:  # a lost vehicle, a full disk: the panel keeps running and says why
            log.exception("session %s failed", ps.id)
            ps.state, ps.error = "failed", f"{type(e).__name__}: {e}"
        finally:
            ps.outputs.plot(f"{ps.id} ({ps.arena or ps.vehicle})")
        log.info(json.dumps({"event": "session_end", "session": ps.id, "state": ps.state, "error": ps.error}))
        ps.announce()

    def stop(self, sid: str, timeout_s: float = 60.0) -> PanelSession:
        with self._lock:
            ps = self.get(sid)
            if ps.state != "running":
                raise PanelError(409, f"session {sid} is not running (it is {ps.state})")
            ps.state, ps.stop_requested = "stopping", True
        ps.ts.stop()
        ps.thread.join(timeout_s)
        return ps

    def evaluate(self, sid: str, arena: Path, max_steps: int) -> dict:
        ps = self.get(sid)
        if ps.state in ACTIVE:
            raise PanelError(409, f"session {sid} is {ps.state}: evaluate it once it has stopped")
        if not ps.outputs.has_checkpoint():
            raise PanelError(409, f"session {sid} has no checkpoint yet: start it and let it learn")
        return ps.outputs.evaluate(arena, max_steps)

    def delete(self, sid: str) -> None:
        with self._lock:
            ps = self.get(sid)
            if ps.state in ACTIVE:
                raise PanelError(409, f"session {sid} is {ps.state}: stop it first (POST /api/v1/sessions/{sid}/stop)")
            del self.sessions[sid]

    def teleop(self, sid: str, cmd: TeleopCommand) -> dict:
        ps = self.get(sid)
        if ps.state != "running":
            raise PanelError(409, f"session {sid} is {ps.state}: start it first")
        ts = ps.ts
        if cmd.cmd == "record":
            ts.recording = (not ts.recording) if cmd.on is None else cmd.on  # read by the session's next step
        elif cmd.cmd == "episode":
            ts.new_episode()
        else:
            a = Action(cmd.cmd)
            if a in LEARNED_ACTIONS and ps.cfg.expert_source != "teleop":
                raise PanelError(409, f"the scripted expert flies session {sid}: create a session with "
                                      "expert_source 'teleop' to fly it yourself")
            phase = ts.snapshot().state.phase
            if a in LEARNED_ACTIONS and phase != "expert":
                raise PanelError(409, f"session {sid} is in the {phase} phase, the agent flies: only "
                                      "hover, takeoff, land and emergency are accepted")
            try:
                ts.submit_expert(a)
            except QueueFull as e:
                raise PanelError(429, f"session {sid}: {e}; wait for the vehicle, or send land/emergency, "
                                      "which clear the queue") from None
        return {"type": "ack", "cmd": cmd.cmd, "recording": ts.recording, "phase": ts.snapshot().state.phase}

    def datasets(self) -> list[dict]:
        return [{"session": s, **self.store.counts(s)} for s in self.store.sessions()]

    def export(self, session: str, path: Path) -> int:
        if session not in self.store.sessions():
            raise PanelError(404, f"no data for session {session!r} in {self.data_dir}")
        return self.store.export_expert(path, session)

    def close(self) -> None:
        """Stops what runs, so that each session writes its final checkpoint."""
        for ps in list(self.sessions.values()):
            if ps.state == "running":
                ps.stop_requested = True
                ps.ts.stop()
        for ps in list(self.sessions.values()):
            if ps.thread is not None:
                ps.thread.join(60.0)
        self.store.close()


def _records(path: Path):
    for line in path.read_text().splitlines():
        try:
            yield json.loads(line)
        except json.JSONDecodeError:
            continue
