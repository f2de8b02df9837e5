"""Server v0: fly one vehicle lock-step over the bus with a pluggable policy.

obs s → policy → cmd a → obs s′ → reward f_r(s, a, s′) (Algorithm 1, oracle depth) → log.
On a virtual crash (d_c(s′) < d_thresh, or a reported contact) it performs the paper's
recovery (§IV-C): opposite actions until d_c ≥ d_recover; the next episode starts from
the recovered state with the crash action masked at its first state. A real contact
reported by the sim (evaluation-only) ends the episode; the sim restarts the vehicle.
"""

import json
import logging
import math
import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from protocol import Action, Command, Observation, ProtocolError, SessionStatus, VehicleInfo, decode
from protocol.bus import BusSettings, put
from server.policies import make_policy
from server.reward import depth_values, reward_from_windows
from server.settings import FlightSettings

log = logging.getLogger("navren.server")

OPPOSITE = {Action.forward: Action.backward, Action.left: Action.right, Action.right: Action.left}


class FlightError(RuntimeError):
    pass


@dataclass
class FlightStats:
    steps: int = 0
    episodes: int = 0
    virtual_crashes: int = 0
    collisions: int = 0
    recoveries_failed: int = 0
    distance_m: float = 0.0
    rejects: int = 0
    rtt_ns: list[int] = field(default_factory=list)
    step_ns: list[int] = field(default_factory=list)

    def summary(self) -> dict:
        return {"steps": self.steps, "episodes": self.episodes, "distance_m": round(self.distance_m, 2),
                "virtual_crashes": self.virtual_crashes, "collisions": self.collisions,
                "recoveries_failed": self.recoveries_failed, "rejects": self.rejects}


def wait_for_vehicle(session: zenoh.Session, bus: BusSettings, vehicle: str | None, timeout_s: float,
                     stop: threading.Event | None = None) -> str:
    """The id of `vehicle` (or of the first vehicle) once its liveliness token is seen."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not (stop and stop.is_set()):
        for reply in session.liveliness().get(bus.keys.alive_vehicle(vehicle or "*"), timeout=1.0):
            if reply.ok is not None:
                return bus.keys.vehicle_of(str(reply.ok.key_expr))
        time.sleep(0.2)
    if stop and stop.is_set():
        raise FlightError("stopped while waiting for a vehicle")
    raise FlightError(f"no vehicle {vehicle or '(any)'} alive on {bus.router} after {timeout_s:.0f} s")


def query_info(session: zenoh.Session, bus: BusSettings, vehicle: str, timeout_s: float = 5.0) -> VehicleInfo:
    for reply in session.get(bus.keys.info(vehicle), timeout=timeout_s):
        if reply.ok is not None:
            return decode(reply.ok.payload.to_bytes(), reply.ok.attachment.to_bytes(), VehicleInfo)
        log.warning("info query for %s failed: %s", vehicle, reply.err.payload.to_string())
    raise FlightError(f"vehicle {vehicle} did not answer its info query")


class Flight:
    """One vehicle, one lock-step loop. `run(max_steps)` returns the stats."""

    def __init__(self, session: zenoh.Session, bus: BusSettings, settings: FlightSettings, vehicle: str,
                 info: VehicleInfo, on_step=None):
        self.session, self.bus, self.s, self.vid, self.info = session, bus, settings, vehicle, info
        if info.kind != "sim":
            raise FlightError(f"vehicle {vehicle} is a {info.kind}: server v0 needs the sim's oracle depth")
        self.policy = make_policy(settings.policy, info.hfov_deg, info.vfov_deg, settings.reward.depth_cap_m)
        self.sid = f"fly-{vehicle}"
        self.stats = FlightStats()
        self.on_step = on_step
        self.seq = 0
        self._inbox: queue.Queue = queue.Queue()
        k = bus.keys
        self._sub = session.declare_subscriber(k.obs(vehicle), lambda s: self._inbox.put(s))
        self._cmd = session.declare_publisher(k.cmd(vehicle), congestion_control=zenoh.CongestionControl.BLOCK,
                                              express=True)
        self._status = session.declare_publisher(k.session_status(self.sid))
        self._token = session.liveliness().declare_token(k.alive_server(self.sid))

    def close(self) -> None:
        for x in (self._token, self._sub, self._cmd, self._status):
            x.undeclare()

    # -- lock-step ------------------------------------------------------------------
    def _publish(self, action: Action, last: Observation | None) -> None:
        self.seq += 1
        self._pending = Command(vehicle=self.vid, seq=self.seq, action=action,
                                obs_seq=last.seq if last else 0, obs_t_send_ns=last.t_send_ns if last else 0,
                                t_send_ns=time.time_ns())
        self._t_pending = time.perf_counter_ns()
        put(self._cmd, self._pending)

    def _reply(self) -> Observation:
        """The observation answering the pending command; resends it on a timeout."""
        for attempt in range(self.s.cmd_retries + 1):
            if attempt:
                # The client answers a repeated seq with a fresh observation, without moving.
                log.warning("vehicle %s: no observation for command %d, resending (%d)", self.vid, self.seq, attempt)
                self._pending.t_send_ns = time.time_ns()
                put(self._cmd, self._pending)
            obs = self._await(self.seq, time.monotonic() + self.s.cmd_timeout_s)
            if obs is not None:
                self.stats.rtt_ns.append(max(0, time.perf_counter_ns() - self._t_pending - obs.exec_ns))
                return obs
        raise FlightError(f"vehicle {self.vid} stopped answering (command {self.seq})")

    def _await(self, seq: int, deadline: float) -> Observation | None:
        while (left := deadline - time.monotonic()) > 0:
            try:
                sample = self._inbox.get(timeout=left)
            except queue.Empty:
                return None
            try:
                att = sample.attachment.to_bytes() if sample.attachment is not None else None
                obs = decode(sample.payload.to_bytes(), att, Observation, self.bus.max_payload_bytes)
                if obs.depth is None:
                    raise ProtocolError("parts", "observation has no depth part, which the oracle estimator needs")
            except ProtocolError as e:
                self.stats.rejects += 1
                log.warning("vehicle %s: rejected observation (%d so far): %s", self.vid, self.stats.rejects, e)
                continue
            if obs.cmd_seq == seq:
                return obs
        return None

    # -- the loop ---------------------------------------------------------------------
    def run(self, max_steps: int | None = None, stop: threading.Event | None = None) -> FlightStats:
        """Flies until `max_steps` or `stop`. The next command goes out before this step's
        logging and status, so that bookkeeping overlaps the vehicle's move and render."""
        stop = stop or threading.Event()
        self._publish(Action.observe, None)
        obs = self._reply()
        self.stats.episodes = 1
        phase, mask, crash_action, recover_steps = "fly", frozenset(), None, 0
        action = self.policy.act(obs.depth, mask)
        self._publish(action, obs)
        t_step = time.perf_counter_ns()
        w_obs = depth_values(obs.depth, self.s.reward)
        while True:
            nxt = self._reply()
            w_nxt = depth_values(nxt.depth, self.s.reward)  # each frame's windows once
            r = reward_from_windows(w_obs, action, w_nxt, self.s.reward)
            self.stats.steps += 1
            if not nxt.collided:  # a collided observation comes from the restart pose
                self._account_distance(obs, nxt)
            crashed = r.crashed or bool(nxt.collided)
            step_phase = phase
            if nxt.collided:
                # A real contact (sim, evaluation-only): the sim has put the vehicle back
                # at a start, so the episode ends there without a recovery.
                self.stats.collisions += 1
                self.stats.episodes += 1
                phase, mask = "fly", frozenset()
            elif phase == "fly" and crashed:
                self.stats.virtual_crashes += 1
                phase, crash_action, recover_steps = "recover", action, 0
            elif phase == "recover":
                recover_steps += 1
                if r.d_c >= self.s.d_recover or recover_steps >= self.s.max_recover_steps:
                    if r.d_c < self.s.d_recover:
                        self.stats.recoveries_failed += 1
                        log.warning("vehicle %s: recovery gave up after %d steps (d_c %.3f)",
                                    self.vid, recover_steps, r.d_c)
                    # New episode from the recovered state; the crash action is masked there.
                    phase, mask = "fly", frozenset({crash_action})
                    self.stats.episodes += 1
            done = stop.is_set() or (max_steps is not None and self.stats.steps >= max_steps)
            if not done:
                nxt_action = self.policy.act(nxt.depth, mask) if phase == "fly" else OPPOSITE[crash_action]
                mask = frozenset() if phase == "fly" else mask
                self._publish(nxt_action, nxt)
            self._log_step(step_phase, action, r, nxt)
            self._publish_status(phase, action, r, crashed)
            if self.on_step:
                self.on_step(self.stats)
            now = time.perf_counter_ns()
            self.stats.step_ns.append(now - t_step)
            t_step = now
            if done:
                return self.stats
            obs, action, w_obs = nxt, nxt_action, w_nxt

    def _account_distance(self, a: Observation, b: Observation) -> None:
        # Ground-truth pose is evaluation-only: used for the flown-distance statistic only.
        if a.pose and b.pose:
            self.stats.distance_m += math.hypot(b.pose.x - a.pose.x, b.pose.y - a.pose.y)

    def _log_step(self, phase: str, action: Action, r, obs: Observation) -> None:
        log.info(json.dumps({
            "event": "step", "session": self.sid, "vehicle": self.vid, "step": self.stats.steps, "phase": phase,
            "action": action.value, "reward": round(r.value, 4), "d_l": round(r.d_l, 4), "d_c": round(r.d_c, 4),
            "d_r": round(r.d_r, 4), "crash": r.crashed, "collided": bool(obs.collided)}))

    def _publish_status(self, phase: str, action: Action, r, crashed: bool) -> None:
        st = self.stats
        put(self._status, SessionStatus(
            session=self.sid, vehicle=self.vid, phase=phase, step=st.steps, episode=st.episodes,
            reward=float(np.clip(r.value, -1, 1)), action=action, d_l=r.d_l, d_c=r.d_c, d_r=r.d_r,
            crashed=crashed, virtual_crashes=st.virtual_crashes, collisions=st.collisions,
            distance_m=st.distance_m, rejects=st.rejects, depth_estimator="oracle"))
