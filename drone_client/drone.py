"""One AR.Drone 2.0 over its three channels, and the SDK's start-up and config rules.

Start-up: ask for navdata, leave bootstrap by switching to `navdata_demo`, announce our
own session/profile/application ids (multiconfig), select the H.264 360p stream.
Every config goes through the ACK handshake: CONFIG, wait for state bit 6, CTRL 5,
wait for bit 6 to clear; one config in flight at a time.
"""

import logging
import secrets
import threading
import time
import zlib
from dataclasses import dataclass

from drone_client.at import CTRL_ACK, Ids
from drone_client.at_sender import ATSender
from drone_client.navdata import CtrlState, Navdata, State
from drone_client.navdata_client import NavdataClient
from drone_client.video import VideoClient

log = logging.getLogger("navren.drone")

H264_360P = 0x81
FLYING_STATES = {CtrlState.FLYING, CtrlState.HOVERING, CtrlState.TRANS_GOTOFIX}
STALE_S = 0.5  # navdata older than this says nothing about the drone now (it streams at 15-200 Hz)


class DroneError(RuntimeError):
    pass


@dataclass
class Ports:
    navdata: int = 5554
    video: int = 5555
    at: int = 5556


def app_ids(app: str = "navren", user: str = "navren") -> Ids:
    """Ids the way the SDK makes them: crc32 of names, a random session."""
    return Ids(session=secrets.token_hex(4), profile=f"{zlib.crc32(user.encode()):08x}",
               application=f"{zlib.crc32(f'{app}:1'.encode()):08x}")


class Drone:
    def __init__(self, host: str = "192.168.1.1", ports: Ports | None = None, video: bool = True,
                 ack_timeout_s: float = 2.0):
        self.host, self.ports = host, ports or Ports()
        self.ack_timeout_s = ack_timeout_s
        self.at = ATSender(host, self.ports.at)
        self.navdata = NavdataClient(host, self.ports.navdata, on_packet=self._on_navdata)
        self.video = VideoClient(host, self.ports.video) if video else None
        self._config_lock = threading.Lock()

    # -- lifecycle ------------------------------------------------------------------------
    def start(self, timeout_s: float = 10.0, user_config: dict | None = None) -> "Drone":
        """Connects and configures; `user_config` (e.g. control:control_yaw) is applied
        last, under our own ids, since those keys are per user."""
        self.navdata.start()
        self.at.start()
        if self.video:
            self.video.start()
        if self.navdata.wait(lambda n: True, timeout_s) is None:
            raise DroneError(f"no navdata from {self.host}:{self.ports.navdata} within {timeout_s:.0f} s")
        self.configure("general:navdata_demo", True)
        if self.navdata.wait(lambda n: n.demo is not None, timeout_s) is None:
            raise DroneError("the drone did not leave bootstrap: no navdata_demo packets")
        ids = app_ids()
        self.at.enc.ids = ids  # the CONFIG_IDS that announce them carry the new ids
        for key, value in (("custom:session_id", ids.session), ("custom:profile_id", ids.profile),
                           ("custom:application_id", ids.application), ("video:video_codec", H264_360P),
                           *(user_config or {}).items()):
            self.configure(key, value)
        log.info("drone %s ready: session %s, battery %d %%", self.host, ids.session, self.state().demo.battery_pct)
        return self

    def close(self) -> None:
        for part in (self.video, self.at, self.navdata):
            if part:
                part.close()

    # -- state ----------------------------------------------------------------------------
    def state(self) -> Navdata:
        nav = self.navdata.latest()
        if nav is None:
            raise DroneError("no navdata yet")
        return nav

    def link_ok(self, max_age_s: float = 0.5) -> bool:
        return self.navdata.age_s() <= max_age_s

    def flying(self) -> bool:
        nav = self.navdata.latest()
        return bool(nav and nav.demo and nav.demo.major in FLYING_STATES)

    def landed(self, max_age_s: float = STALE_S) -> bool:
        """Known to be on the ground: fresh navdata says so. Old or no navdata is unknown, never landed,
        so that the safety rules treat it as flying."""
        nav = self.navdata.latest()
        return bool(self.link_ok(max_age_s) and nav and nav.demo and nav.demo.major not in FLYING_STATES)

    def _on_navdata(self, nav: Navdata) -> None:
        # The drone raises the watchdog bit after 50 ms without traffic; COMWDG resets it.
        if nav.bit(State.COM_WATCHDOG) and not nav.bit(State.NAVDATA_BOOTSTRAP):
            self.at.comwdg()

    # -- config ---------------------------------------------------------------------------
    def configure(self, key: str, value) -> None:
        with self._config_lock:
            self._clear_ack()
            deadline = time.monotonic() + self.ack_timeout_s
            while True:
                self.at.send(lambda e: e.config(key, value))
                if self.navdata.wait(lambda n: n.bit(State.COMMAND_ACK), 0.3):
                    break
                if time.monotonic() > deadline:
                    raise DroneError(f"config {key}={value!r} was not acknowledged within {self.ack_timeout_s} s")
            self._clear_ack()
            log.debug("config %s = %r acknowledged", key, value)

    def _clear_ack(self) -> None:
        deadline = time.monotonic() + self.ack_timeout_s
        while (nav := self.navdata.latest()) is not None and nav.bit(State.COMMAND_ACK):
            self.at.send(lambda e: e.ctrl(CTRL_ACK))
            self.navdata.wait(lambda n: not n.bit(State.COMMAND_ACK), 0.05)
            if time.monotonic() > deadline:
                raise DroneError("the drone did not clear its command ACK bit after CTRL 5")

    # -- flight ---------------------------------------------------------------------------
    def takeoff(self, timeout_s: float = 10.0, abort: threading.Event | None = None) -> bool:
        nav = self.state()
        if nav.bit(State.EMERGENCY):
            self._toggle_emergency(want=False)
        if nav.demo and nav.demo.major == CtrlState.LANDED:
            self.at.send(lambda e: e.ftrim())  # flat trim: only on the ground
        self.at.set_flying(True)
        return self._wait_major(FLYING_STATES, timeout_s, abort)

    def land(self, timeout_s: float = 10.0) -> bool:
        self.at.set_flying(False)
        return self._wait_major({CtrlState.LANDED}, timeout_s, None)

    def emergency(self) -> bool:
        """Cuts the motors (passed through whatever the state)."""
        self.at.set_flying(False)
        return self._toggle_emergency(want=True)

    def _toggle_emergency(self, want: bool, timeout_s: float = 1.0) -> bool:
        # SELECT toggles on its rising edge: hold it until the state flips, then release.
        self.at.set_emergency(True)
        ok = self.navdata.wait(lambda n: n.bit(State.EMERGENCY) == want, timeout_s) is not None
        self.at.set_emergency(False)
        time.sleep(3 * self.at.period_s)  # the release must go out, or the next toggle has no edge
        return ok

    def _wait_major(self, majors, timeout_s: float, abort: threading.Event | None) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if abort is not None and abort.is_set():
                return False
            if self.navdata.wait(lambda n: n.demo is not None and n.demo.major in majors, 0.1):
                return True
        return False
