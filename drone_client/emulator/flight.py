"""The emulated drone: AT command rules, flight states, dynamics, watchdogs, navdata.

Rules it keeps, as the drone does:
- a command whose sequence number is not above the last one is ignored, except 1,
  which restarts the count (a client that restarted);
- REF bit 9 flies (takeoff) or lands, a rising edge of bit 8 toggles emergency;
- PCMD/PCMD_MAG flag bit 0 = 0 holds position, otherwise tilt/yaw-rate fractions of
  `euler_angle_max`, `control_yaw` and `control_vz_max`;
- CONFIG applies at once and raises state bit 6 (ACK) until CTRL 5, whether or not the
  client does the handshake;
- 50 ms without traffic raises the COM_WATCHDOG bit (AT*COMWDG clears it);
  `general:com_watchdog` seconds without traffic while flying: it lands.
Dynamics: first-order velocity and yaw-rate responses, a hover brake, battery drain.
"""

import logging
import math
import threading
import time

from drone_client.at import PCMD_PROGRESSIVE, REF_EMERGENCY, REF_TAKEOFF
from drone_client.emulator.at_parser import ATCommand
from drone_client.emulator.config import Config
from drone_client.navdata import CtrlState, Demo, State, build, demo_body

log = logging.getLogger("navren.emulator")

# State bits the drone always shows once booted.
_BOOT_BITS = (1 << State.CAMERA | 1 << State.PIC_VERSION | 1 << State.ATCODEC_THREAD | 1 << State.NAVDATA_THREAD
              | 1 << State.VIDEO_THREAD | 1 << State.ACQ_THREAD | 1 << State.ALTITUDE)
VBAT_LOW_PCT = 20
FLIGHT_HEIGHT_M = 1.0


class EmulatedDrone:
    def __init__(self, battery_pct: float = 100.0, drain_pct_per_min: float = 8.0, takeoff_s: float = 1.5,
                 v_max: float = 3.0, tau_v_s: float = 1.4, tau_brake_s: float = 0.25, x: float = 2.0, y: float = 3.0):
        self.lock = threading.RLock()
        self.config = Config()
        self.battery = battery_pct
        self.drain = drain_pct_per_min
        self.takeoff_s, self.v_max, self.tau_v, self.tau_brake = takeoff_s, v_max, tau_v_s, tau_brake_s
        self.major = CtrlState.LANDED
        self.x, self.y, self.z = x, y, 0.0  # metres; x north, y east
        self.psi = 0.0  # degrees, clockwise positive
        self.vx = self.vy = self.vz = 0.0  # body frame, m/s (x forward, y right)
        self.yaw_rate = 0.0  # deg/s
        self.cmd = (0, 0.0, 0.0, 0.0, 0.0)  # flag, roll, pitch, gaz, yaw
        self.fly_bit = False
        self.emergency = False
        self.ack = False
        self.com_wdg = False
        self.bootstrap = True
        self.last_seq = 0
        self.t_last_cmd = time.monotonic()
        self.t_state = time.monotonic()
        self.navdata_seq = 0
        self.counts = {"accepted": 0, "stale_seq": 0, "ref_without_base": 0, "watchdog_landings": 0}
        self._select = False
        self._ids_before: tuple[str, str, str] | None = None

    # -- AT commands ----------------------------------------------------------------------
    def traffic(self) -> None:
        """Any packet on the AT port counts as traffic for the watchdogs."""
        with self.lock:
            self.t_last_cmd = time.monotonic()

    def handle(self, c: ATCommand) -> None:
        with self.lock:
            if c.seq == 1:
                self.last_seq = 0
            if c.seq <= self.last_seq:
                self.counts["stale_seq"] += 1
                return
            self.last_seq = c.seq
            self.counts["accepted"] += 1
            ids_before, self._ids_before = self._ids_before, None
            if c.name == "REF":
                self._ref(c.args[0])
            elif c.name in ("PCMD", "PCMD_MAG"):
                self.cmd = (c.args[0], *c.args[1:5])
            elif c.name == "CONFIG_IDS":
                self._ids_before = c.args
            elif c.name == "CONFIG":
                self.config.apply(c.args[0], c.args[1], ids_before)
                self.ack = True
                if c.args[0] == "general:navdata_demo":
                    self.bootstrap = False
            elif c.name == "CTRL" and c.args[0] == 5:
                self.ack = False
            elif c.name == "COMWDG":
                self.com_wdg = False

    def _ref(self, value: int) -> None:
        if value & 0x11540000 != 0x11540000:
            self.counts["ref_without_base"] += 1  # the drone takes it, with its trims off
        select = bool(value & REF_EMERGENCY)
        if select and not self._select:
            self._toggle_emergency()
        self._select = select
        self.fly_bit = bool(value & REF_TAKEOFF)

    def _toggle_emergency(self) -> None:
        if self.emergency:
            self.emergency = False
            self._set_major(CtrlState.LANDED)
            log.info("emergency reset")
        else:
            self.emergency = True
            self.vx = self.vy = self.vz = self.yaw_rate = 0.0
            self.z = 0.0
            self._set_major(CtrlState.LANDED)
            log.warning("emergency: motors cut")

    def _set_major(self, major: CtrlState) -> None:
        if major != self.major:
            log.info("state %s -> %s", self.major.name, major.name)
            self.major, self.t_state = major, time.monotonic()

    # -- dynamics -------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        with self.lock:
            now = time.monotonic()
            silence = now - self.t_last_cmd
            if silence > 0.05:
                self.com_wdg = True
            airborne = self.major in (CtrlState.FLYING, CtrlState.HOVERING, CtrlState.TRANS_TAKEOFF)
            if airborne and silence > self.config.number("general:com_watchdog"):
                self.counts["watchdog_landings"] += 1
                log.warning("no AT command for %.1f s: landing", silence)
                self.fly_bit = False
            if airborne and self.battery < VBAT_LOW_PCT / 4:
                log.warning("battery at %.0f %%: landing", self.battery)
                self.fly_bit = False
            self._states(now)
            # Between commands the drone keeps the last PCMD; only the watchdog above stops it.
            self._move(dt)
            minutes = dt / 60.0
            self.battery = max(0.0, self.battery - self.drain * minutes * (1.0 if self.z > 0 else 0.1))

    def _states(self, now: float) -> None:
        m = self.major
        if self.emergency:
            return
        if m == CtrlState.LANDED and self.fly_bit and self.battery > VBAT_LOW_PCT / 2:
            self._set_major(CtrlState.TRANS_TAKEOFF)
        elif m in (CtrlState.FLYING, CtrlState.HOVERING, CtrlState.TRANS_TAKEOFF) and not self.fly_bit:
            self._set_major(CtrlState.TRANS_LANDING)
        elif m == CtrlState.TRANS_TAKEOFF and now - self.t_state >= self.takeoff_s:
            self._set_major(CtrlState.HOVERING)
        elif m == CtrlState.TRANS_LANDING and self.z <= 0.0:
            self._set_major(CtrlState.LANDED)
        elif m in (CtrlState.FLYING, CtrlState.HOVERING):
            self._set_major(CtrlState.FLYING if self.cmd[0] & PCMD_PROGRESSIVE else CtrlState.HOVERING)

    def _move(self, dt: float) -> None:
        m = self.major
        if m == CtrlState.TRANS_TAKEOFF:
            self.z = min(FLIGHT_HEIGHT_M, self.z + FLIGHT_HEIGHT_M * dt / self.takeoff_s)
        elif m == CtrlState.TRANS_LANDING:
            self.z = max(0.0, self.z - 0.7 * dt)
        if m not in (CtrlState.FLYING, CtrlState.HOVERING):
            self.vx = self.vy = self.vz = self.yaw_rate = 0.0
            return
        flag, roll, pitch, gaz, yaw = self.cmd
        if not flag & PCMD_PROGRESSIVE:
            roll = pitch = gaz = yaw = 0.0
            tau = self.tau_brake  # the drone's own position hold brakes hard
        else:
            tau = self.tau_v
        tilt = math.degrees(self.config.number("control:euler_angle_max")) / 12.0  # 1 at the default 12°
        a = min(1.0, dt / tau)
        self.vx += (-pitch * tilt * self.v_max - self.vx) * a
        self.vy += (roll * tilt * self.v_max - self.vy) * a
        self.vz = gaz * self.config.number("control:control_vz_max") / 1000.0
        target_rate = yaw * math.degrees(self.config.number("control:control_yaw"))
        self.yaw_rate += (target_rate - self.yaw_rate) * min(1.0, dt / 0.1)
        self.psi = (self.psi + self.yaw_rate * dt + 180.0) % 360.0 - 180.0
        h = math.radians(self.psi)
        self.x += (self.vx * math.cos(h) - self.vy * math.sin(h)) * dt
        self.y += (self.vx * math.sin(h) + self.vy * math.cos(h)) * dt
        z_max = self.config.number("control:altitude_max") / 1000.0
        self.z = min(z_max, max(0.2, self.z + self.vz * dt))

    # -- navdata --------------------------------------------------------------------------
    def state_word(self) -> int:
        s = _BOOT_BITS
        bits = {State.FLY: self.major in (CtrlState.FLYING, CtrlState.HOVERING, CtrlState.TRANS_TAKEOFF,
                                          CtrlState.TRANS_LANDING),
                State.COMMAND_ACK: self.ack, State.COM_WATCHDOG: self.com_wdg, State.EMERGENCY: self.emergency,
                State.NAVDATA_BOOTSTRAP: self.bootstrap, State.VBAT_LOW: self.battery < VBAT_LOW_PCT,
                State.NAVDATA_DEMO: self.config.flag("general:navdata_demo"),
                State.MOTORS: False, State.VIDEO: True}
        for bit, on in bits.items():
            s |= int(on) << bit
        return s

    def navdata(self) -> bytes:
        """The next navdata packet: bootstrap (header only) or with the demo option."""
        with self.lock:
            self.navdata_seq += 1
            if self.bootstrap:
                return build(self.state_word(), self.navdata_seq, vision=0)
            tilt = math.degrees(self.config.number("control:euler_angle_max")) * 1000.0
            _, roll, pitch, _, _ = self.cmd if self.major == CtrlState.FLYING else (0, 0.0, 0.0, 0.0, 0.0)
            demo = Demo(ctrl_state=int(self.major) << 16, battery_pct=int(round(self.battery)),
                        theta_mdeg=pitch * tilt, phi_mdeg=roll * tilt, psi_mdeg=self.psi * 1000.0,
                        altitude_mm=int(round(self.z * 1000)), vx_mms=self.vx * 1000.0, vy_mms=self.vy * 1000.0,
                        vz_mms=self.vz * 1000.0, num_frames=0)
            return build(self.state_word(), self.navdata_seq, [(0, demo_body(demo))], vision=1)

    def pose(self) -> tuple[float, float, float, float]:
        with self.lock:
            return self.x, self.y, self.z, self.psi
