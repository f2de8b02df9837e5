"""`navren server`: fly one vehicle lock-step over the bus with a pluggable policy, no learning.

The loop is the stepper's (server/runtime/stepper.py): the policy acts, the reward (Algorithm 1) is
logged, a virtual crash recovers and masks the crash action at the next episode's first state.
A real contact reported by the sim (evaluation-only) ends the episode; the sim restarts the vehicle.
"""

import json
import logging
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from protocol import Action, Observation, SessionStatus, VehicleInfo
from protocol.bus import BusSettings
from server.defaults import SIM_DEPTH
from server.depth.estimator import make_estimator
from server.runtime.link import (FlightError, VehicleLink, VehicleLost, query_info,  # noqa: F401
                         wait_for_vehicle)  # FlightError, query_info and wait_for_vehicle: re-exported
from server.runtime.policies import make_policy
from server.runtime.settings import FlightSettings
from server.runtime.stepper import Step, Stepper

log = logging.getLogger("navren.server")


@dataclass
class FlightStats:
    steps: int = 0
    episodes: int = 0
    virtual_crashes: int = 0
    collisions: int = 0
    recoveries_failed: int = 0
    distance_m: float = 0.0  # flown forward (Step.forward_m), recovery moves not counted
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
        self.s, self.vid, self.info = settings, vehicle, info
        self.depth = make_estimator(settings.depth_estimator, settings.depth_model)
        if self.depth.name in SIM_DEPTH and info.kind != "sim":
            raise FlightError(f"vehicle {vehicle} is a {info.kind}: the oracle depth estimator needs a sim")
        self.policy = make_policy(settings.policy, info.hfov_deg, info.vfov_deg, settings.reward.depth_cap_m,
                                  settings.checkpoint, settings.reward if settings.flight_guard else None)
        self.sid = f"fly-{vehicle}"
        self.stats = FlightStats()
        self.on_step = on_step
        self.link = VehicleLink(session, bus, vehicle, self.sid, settings.cmd_timeout_s, settings.cmd_retries,
                                need_depth=self.depth.name in SIM_DEPTH, info=info)
        self.stepper = Stepper(self.link, self.depth, settings.reward, settings.d_recover, settings.max_recover_steps)

    def close(self) -> None:
        self.link.close()

    # -- the loop ---------------------------------------------------------------------
    def run(self, max_steps: int | None = None, stop: threading.Event | None = None) -> FlightStats:
        """Flies until `max_steps` commands (recoveries included) or `stop`."""
        stop = stop or threading.Event()
        self.stepper.observe()
        self.stats.episodes = 1
        self._t_step = time.perf_counter_ns()
        while not stop.is_set() and (max_steps is None or self.stats.steps < max_steps):
            try:
                self._fly(None if max_steps is None else max_steps - self.stats.steps, stop)
            except VehicleLost as e:  # wait for it; then a new episode from where it is
                if self._wait_for_vehicle(e, stop) is None:
                    break
                self.stats.episodes += 1
        return self._final()

    def _fly(self, budget: int | None, stop: threading.Event) -> None:
        """One policy step; a virtual crash recovers within `budget` commands."""
        sp, st = self.stepper, self.stats
        seen = getattr(self.policy, "seen", lambda frame, fresh=False: None)  # a frame stack keeps the path
        action = self.policy.act(sp.obs.frame, sp.obs.depth, sp.mask)
        step = sp.step(action)
        self._record("fly", step)
        if step.collided:
            # A real contact (sim, evaluation-only): the sim has put the vehicle back at a
            # start, so the episode ends there without a recovery.
            st.collisions += 1
            st.episodes += 1
            seen(sp.obs.frame, fresh=True)
            return
        if not step.reward.crashed:
            return
        st.virtual_crashes += 1

        def recovered(s: Step) -> None:
            self._record("recover", s)
            seen(s.obs.frame)
        rec = sp.recover(action, recovered, stop, None if budget is None else budget - 1)
        if rec.collision is not None:
            self._record("recover", rec.collision)
            st.collisions += 1
            seen(sp.obs.frame, fresh=True)
        elif rec.gave_up:
            st.recoveries_failed += 1
            log.warning("vehicle %s: recovery gave up after %d steps (d_c %.3f)", self.vid, len(rec.steps),
                        rec.steps[-1].reward.d_c)
        if not rec.cut:  # a new episode from the recovered state, the crash action masked there
            st.episodes += 1

    def _record(self, phase: str, step: Step) -> None:
        st, r = self.stats, step.reward
        st.steps += 1
        st.distance_m += step.forward_m  # forward moves only (server/runtime/stepper.py Step.forward_m)
        self._log_step(phase, step.action, r, step.obs)
        self._publish_status(phase, step.action, r, r.crashed or step.collided)
        if self.on_step:
            self.on_step(st)
        now = time.perf_counter_ns()
        st.step_ns.append(now - self._t_step)
        self._t_step = now

    def _final(self) -> FlightStats:
        self.stats.rejects, self.stats.rtt_ns = self.link.rejects, self.link.rtt_ns
        self.stats.rejects_by_reason = dict(self.link.rejected.by_reason)
        return self.stats

    def _wait_for_vehicle(self, why: VehicleLost, stop: threading.Event) -> Observation | None:
        """Hovers the loop (status `waiting`) until the vehicle answers again; None if stopped."""
        def tick():
            self.link.publish_status(SessionStatus(session=self.sid, vehicle=self.vid, phase="waiting",
                                                   step=self.stats.steps, episode=self.stats.episodes))
        return self.stepper.wait_back(why, stop, tick, f"flight {self.sid}")

    def _log_step(self, phase: str, action: Action, r, obs: Observation) -> None:
        log.info(json.dumps({
            "event": "step", "session": self.sid, "vehicle": self.vid, "step": self.stats.steps, "phase": phase,
            "action": action.value, "reward": round(r.value, 4), "d_l": round(r.d_l, 4), "d_c": round(r.d_c, 4),
            "d_r": round(r.d_r, 4), "crash": r.crashed, "collided": bool(obs.collided)}))

    def _publish_status(self, phase: str, action: Action, r, crashed: bool) -> None:
        st = self.stats
        self.link.publish_status(SessionStatus(
            session=self.sid, vehicle=self.vid, phase=phase, step=st.steps, episode=st.episodes,
            reward=float(np.clip(r.value, -1, 1)), action=action, d_l=r.d_l, d_c=r.d_c, d_r=r.d_r,
            crashed=crashed, virtual_crashes=st.virtual_crashes, collisions=st.collisions,
            distance_m=st.distance_m, rejects=self.link.rejects, depth_estimator=self.depth.name))
