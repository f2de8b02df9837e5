"""Closed-loop primitives on navdata: turn by ψ, step by integrated velocity, hover.

There are no distance or angle commands on the drone, only tilt and yaw-rate fractions,
so each primitive reads every navdata packet and steers until its target is reached, a
timeout passes, the link goes quiet, or safety aborts it; it always ends in hover.
"""

import math
import threading
import time
from dataclasses import dataclass

from pydantic import BaseModel, Field

from drone_client.drone import Drone


class PrimitiveSettings(BaseModel):
    turn_deg: float = Field(default=45.0, gt=0, le=180)
    turn_tol_deg: float = Field(default=2.0, gt=0)
    turn_timeout_s: float = Field(default=4.0, gt=0)
    yaw_max: float = Field(default=0.6, gt=0, le=1, description="yaw-rate fraction far from the target")
    yaw_min: float = Field(default=0.08, ge=0, le=1, description="floor, so that the last degrees finish")
    yaw_gain: float = Field(default=1 / 40, gt=0, description="yaw fraction per degree of error")
    step_m: float = Field(default=0.25, gt=0, le=2)
    step_tol_m: float = Field(default=0.02, gt=0)
    step_timeout_s: float = Field(default=4.0, gt=0)
    pitch_max: float = Field(default=0.3, gt=0, le=1)
    pitch_min: float = Field(default=0.05, ge=0, le=1)
    pitch_gain: float = Field(default=1.5, gt=0, description="pitch fraction per metre left")
    brake_s: float = Field(default=0.2, ge=0, description="stop early by speed × this (the hover brake's reach)")
    settle_s: float = Field(default=0.3, ge=0, description="hover this long before the observation frame")
    still_mms: float = Field(default=50.0, gt=0, description="speed under which the drone counts as stopped")
    still_timeout_s: float = Field(default=1.5, ge=0)
    link_timeout_s: float = Field(default=0.5, gt=0)


@dataclass
class Outcome:
    ok: bool
    reason: str  # "reached", "timeout", "aborted", "link lost"
    error: float  # degrees or metres left (signed)
    duration_s: float


def wrap_deg(a: float) -> float:
    """a in (-180, 180]."""
    a = math.fmod(a, 360.0)
    if a <= -180.0:
        a += 360.0
    elif a > 180.0:
        a -= 360.0
    return a


def _toward(error: float, gain: float, lo: float, hi: float) -> float:
    mag = min(hi, max(lo, abs(error) * gain))
    return math.copysign(mag, error)


class Odometry:
    """Displacement from velocity: body vx/vy (mm/s) rotated by ψ, integrated over time,
    and measured along the heading `psi0` (millidegrees) the drone had at the start."""

    def __init__(self, psi0_mdeg: float):
        self.h0 = math.radians(psi0_mdeg / 1000.0)
        self.x = self.y = 0.0
        self._t = time.monotonic()

    @property
    def along(self) -> float:
        return self.x * math.cos(self.h0) + self.y * math.sin(self.h0)

    def v_along(self, nav) -> float:
        d = nav.demo
        rel = math.radians(d.psi_mdeg / 1000.0) - self.h0
        return (d.vx_mms * math.cos(rel) - d.vy_mms * math.sin(rel)) / 1000.0

    def next(self, drone: Drone, timeout_s: float):
        """Waits for the next packet and integrates over the time since the last one."""
        nav = drone.navdata.wait_next(timeout_s)
        now = time.monotonic()
        if nav is None or nav.demo is None:
            return None
        dt, self._t = now - self._t, now
        d = nav.demo
        psi = math.radians(d.psi_mdeg / 1000.0)
        vx, vy = d.vx_mms / 1000.0, d.vy_mms / 1000.0
        self.x += (vx * math.cos(psi) - vy * math.sin(psi)) * dt
        self.y += (vx * math.sin(psi) + vy * math.cos(psi)) * dt
        return nav


class Pilot:
    def __init__(self, drone: Drone, settings: PrimitiveSettings | None = None, abort: threading.Event | None = None):
        self.drone, self.s = drone, settings or PrimitiveSettings()
        self.abort = abort or threading.Event()

    def turn(self, deg: float) -> Outcome:
        """Yaw by `deg`, counter-clockwise positive (left). ψ is clockwise positive.
        A turn flies in progressive mode, where the drone does not hold its position, so it
        first hovers until it stands still."""
        nav = self.drone.state()
        self._until_still(Odometry(nav.demo.psi_mdeg), nav)
        nav = self.drone.state()
        target = nav.demo.psi_mdeg / 1000.0 - deg
        t0 = time.monotonic()
        err = wrap_deg(target - nav.demo.psi_mdeg / 1000.0)
        try:
            while True:
                if abs(err) <= self.s.turn_tol_deg:
                    return Outcome(True, "reached", -err, time.monotonic() - t0)
                if (stop := self._stop_reason(t0, self.s.turn_timeout_s)) is not None:
                    return Outcome(False, stop, -err, time.monotonic() - t0)
                self.drone.at.move(yaw=_toward(err, self.s.yaw_gain, self.s.yaw_min, self.s.yaw_max))
                nav = self.drone.navdata.wait_next(self.s.link_timeout_s)
                if nav is not None and nav.demo is not None:
                    err = wrap_deg(target - nav.demo.psi_mdeg / 1000.0)
        finally:
            self.drone.at.hover()

    def step(self, metres: float) -> Outcome:
        """Forward (positive) or backward along the heading at the start, on vx/vy integrated
        in the world frame by ψ; brakes to a stop before it returns."""
        nav = self.drone.state()
        odo = Odometry(nav.demo.psi_mdeg)
        t0 = time.monotonic()
        sign = math.copysign(1.0, metres)
        try:
            while True:
                left = metres - odo.along
                if sign * (left - odo.v_along(nav) * self.s.brake_s) <= self.s.step_tol_m:
                    reason = "reached"
                    break
                if (reason := self._stop_reason(t0, self.s.step_timeout_s)) is not None:
                    break
                # Negative pitch is nose down: forward.
                self.drone.at.move(pitch=-_toward(left, self.s.pitch_gain, self.s.pitch_min, self.s.pitch_max))
                nav = odo.next(self.drone, self.s.link_timeout_s) or nav
            self.drone.at.hover()
            self._until_still(odo, nav)
            return Outcome(reason == "reached", reason, metres - odo.along, time.monotonic() - t0)
        finally:
            self.drone.at.hover()

    def _until_still(self, odo: "Odometry", nav) -> None:
        """Hover (the drone's own brake) until the speed is near zero, still integrating."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < self.s.still_timeout_s and not self.abort.is_set():
            d = nav.demo
            if math.hypot(d.vx_mms, d.vy_mms) < self.s.still_mms:
                return
            nav = odo.next(self.drone, self.s.link_timeout_s) or nav

    def settle(self) -> None:
        self.drone.at.hover()
        self.abort.wait(self.s.settle_s)

    def _stop_reason(self, t0: float, timeout_s: float) -> str | None:
        if self.abort.is_set():
            return "aborted"
        if not self.drone.link_ok(self.s.link_timeout_s):
            return "link lost"
        if time.monotonic() - t0 > timeout_s:
            return "timeout"
        return None
