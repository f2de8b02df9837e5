"""Server v0: fly one vehicle lock-step over the bus with a pluggable policy.

obs s → policy → cmd a → obs s′ → reward f_r(s, a, s′) (Algorithm 1, oracle depth) → log.
On a virtual crash (d_c(s′) < d_thresh) it performs the paper's
recovery (§IV-C): opposite actions until d_c ≥ d_recover; the next episode starts from
the recovered state with the crash action masked at its first state. A real contact
reported by the sim (evaluation-only) ends the episode; the sim restarts the vehicle.
"""

import json
import logging
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from protocol import Action, Observation, SessionStatus, VehicleInfo
from protocol.bus import BusSettings, put
from server.link import (FlightError, VehicleLink, VehicleLost, VehicleNotExecuting, query_info,  # noqa: F401
                         wait_for_vehicle)  # FlightError, query_info and wait_for_vehicle: re-exported
from server.depth.estimator import make_estimator
from server.policies import make_policy
from server.reward import depth_values, reward_from_windows
from server.settings import FlightSettings

log = logging.getLogger("navren.server")

OPPOSITE = {Action.forward: Action.backward, Action.left: Action.right, Action.right: Action.left}


@dataclass
class FlightStats:
    steps: int = 0
    episodes: int = 0
    virtual_crashes: int = 0
    collisions: int = 0
    recoveries_failed: int = 0
    distance_m: float = 0.0
    rejects: int = 0
    rejects_by_reason: dict[str, int] = field(default_factory=dict)
    rtt_ns: list[int] = field(default_factory=list)
    step_ns: list[int] = field(default_factory=list)

    def summary(self) -> dict:
        return {"steps": self.steps, "episodes": self.episodes, "distance_m": round(self.distance_m, 2),
                "virtual_crashes": self.virtual_crashes, "collisions": self.collisions,
                "recoveries_failed": self.recoveries_failed, "rejects": self.rejects,
                "rejects_by_reason": dict(sorted(self.rejects_by_reason.items()))}


class Flight:
    """One vehicle, one lock-step loop. `run(max_steps)` returns the stats."""

    def __init__(self, session: zenoh.Session, bus: BusSettings, settings: FlightSettings, vehicle: str,
                 info: VehicleInfo, on_step=None):
        self.session, self.bus, self.s, self.vid, self.info = session, bus, settings, vehicle, info
        self.depth = make_estimator(settings.depth_estimator, settings.depth_model)
        if self.depth.name == "oracle" and info.kind != "sim":
            raise FlightError(f"vehicle {vehicle} is a {info.kind}: the oracle depth estimator needs a sim")
        self.policy = make_policy(settings.policy, info.hfov_deg, info.vfov_deg, settings.reward.depth_cap_m,
                                  settings.checkpoint)
        self.sid = f"fly-{vehicle}"
        self.stats = FlightStats()
        self.on_step = on_step
        self.link = VehicleLink(session, bus, vehicle, self.sid, settings.cmd_timeout_s, settings.cmd_retries,
                                need_depth=self.depth.name == "oracle", camera=(info.camera_width, info.camera_height))

    def close(self) -> None:
        self.link.close()

    # -- the loop ---------------------------------------------------------------------
    def run(self, max_steps: int | None = None, stop: threading.Event | None = None) -> FlightStats:
        """Flies until `max_steps` or `stop`. The next command goes out before this step's
        logging and status, so that bookkeeping overlaps the vehicle's move and render."""
        stop = stop or threading.Event()
        self.link.publish(Action.observe, None)
        obs = self._estimated(self.link.reply())
        self.stats.episodes = 1
        phase, mask, crash_action, recover_steps = "fly", frozenset(), None, 0
        action = self.policy.act(obs.frame, obs.depth, mask)
        self.link.publish(action, obs)
        t_step = time.perf_counter_ns()
        w_obs = depth_values(obs.depth, self.s.reward)
        while True:
            try:
                nxt = self._estimated(self.link.reply())
            except VehicleLost as e:  # wait for it; then a new episode from where it is
                obs = self._wait_for_vehicle(e, stop)
                if obs is None:
                    return self._final()
                self.stats.episodes += 1
                phase, mask = "fly", frozenset()
                action = self.policy.act(obs.frame, obs.depth, mask)
                self.link.publish(action, obs)
                w_obs = depth_values(obs.depth, self.s.reward)
                continue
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
                if r.clearance >= self.s.d_recover or recover_steps >= self.s.max_recover_steps:
                    if r.clearance < self.s.d_recover:
                        self.stats.recoveries_failed += 1
                        log.warning("vehicle %s: recovery gave up after %d steps (d_c %.3f)",
                                    self.vid, recover_steps, r.d_c)
                    # New episode from the recovered state; the crash action is masked there.
                    phase, mask = "fly", frozenset({crash_action})
                    self.stats.episodes += 1
            done = stop.is_set() or (max_steps is not None and self.stats.steps >= max_steps)
            if not done:
                nxt_action = self.policy.act(nxt.frame, nxt.depth, mask) if phase == "fly" else OPPOSITE[crash_action]
                mask = frozenset() if phase == "fly" else mask
                self.link.publish(nxt_action, nxt)
            self._log_step(step_phase, action, r, nxt)
            self._publish_status(phase, action, r, crashed)
            if self.on_step:
                self.on_step(self.stats)
            now = time.perf_counter_ns()
            self.stats.step_ns.append(now - t_step)
            t_step = now
            if done:
                return self._final()
            obs, action, w_obs = nxt, nxt_action, w_nxt

    def _final(self) -> FlightStats:
        self.stats.rejects, self.stats.rtt_ns = self.link.rejects, self.link.rtt_ns
        self.stats.rejects_by_reason = dict(self.link.rejected.by_reason)
        return self.stats

    def _wait_for_vehicle(self, why: VehicleLost, stop: threading.Event) -> Observation | None:
        """Hovers the loop (status `waiting`) until the vehicle answers again; None if stopped."""
        log.warning(json.dumps({"event": "waiting", "vehicle": self.vid, "why": str(why)}))
        arrivals = self.link.arrivals if isinstance(why, VehicleNotExecuting) else -1  # wait for it anew
        while not stop.is_set():
            put(self.link.status, SessionStatus(session=self.sid, vehicle=self.vid, phase="waiting",
                                                step=self.stats.steps, episode=self.stats.episodes))
            if self.link.arrivals <= arrivals:
                stop.wait(1.0)
                continue
            try:
                if self.link.present.wait(1.0):
                    obs = self._estimated(self.link.request(Action.observe))
                    log.info(json.dumps({"event": "vehicle back", "vehicle": self.vid}))
                    return obs
            except VehicleLost as e:
                log.info("vehicle %s: still waiting: %s", self.vid, e)
        return None

    def _estimated(self, obs: Observation) -> Observation:
        # From here on `obs.depth` is the selected estimator's output (for oracle, the sim's).
        obs.depth = self.depth.estimate(obs.frame, obs.depth)
        return obs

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
        put(self.link.status, SessionStatus(
            session=self.sid, vehicle=self.vid, phase=phase, step=st.steps, episode=st.episodes,
            reward=float(np.clip(r.value, -1, 1)), action=action, d_l=r.d_l, d_c=r.d_c, d_r=r.d_r,
            crashed=crashed, virtual_crashes=st.virtual_crashes, collisions=st.collisions,
            distance_m=st.distance_m, rejects=self.link.rejects, depth_estimator=self.depth.name))
