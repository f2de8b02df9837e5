"""Link and battery safety for the drone bridge.

Rules, checked every tick unless fresh navdata says the drone is landed:
- no server command for `hover_after_s`: hover (stop whatever motion is set);
- no server command for `land_after_s`, or the server's liveliness token vanished: land;
- the drone reports low battery: land, refuse further takeoffs, say so.
A rule that lands also sets `abort`, which stops a primitive in progress.
"""

import logging
import threading
import time
from collections.abc import Callable

from pydantic import BaseModel, Field

from drone_client.navdata import State
from drone_client.worker import Worker

log = logging.getLogger("navren.drone.safety")


class SafetySettings(BaseModel):
    hover_after_s: float = Field(default=1.0, gt=0)
    land_after_s: float = Field(default=20.0, gt=0)
    tick_s: float = Field(default=0.05, gt=0)


class Safety(Worker):
    def __init__(self, drone, settings: SafetySettings | None = None,
                 on_land: Callable[[str], None] | None = None):
        super().__init__("safety")
        self.drone, self.s = drone, settings or SafetySettings()
        self.on_land = on_land
        self.abort = threading.Event()
        self.low_battery = False
        self.landings: list[str] = []  # reasons, newest last
        self._lock = threading.Lock()
        self._last_cmd = time.monotonic()
        self._servers: set[str] = set()
        self._seen_server = False
        self._hovered = False
        self._executing = False
        self._quiet_until = 0.0  # after a landing, while the drone leaves the flying states

    # -- inputs (cheap, safe from Zenoh callbacks) ----------------------------------------
    def command_seen(self, executing: bool) -> None:
        """Called when a command arrives (executing) and when it is done; the silence
        counts from the end of the last command, and a command in progress is not hovered."""
        with self._lock:
            self._last_cmd = time.monotonic()
            self._hovered = False
            self._executing = executing
        if executing:
            self.abort.clear()

    def server_alive(self, key: str, alive: bool) -> None:
        with self._lock:
            if alive:
                self._servers.add(key)
                self._seen_server = True
            else:
                self._servers.discard(key)

    def link_lost(self) -> bool:
        """A server was there and none is now."""
        with self._lock:
            return self._seen_server and not self._servers

    # -- the thread -----------------------------------------------------------------------
    def check(self) -> str | None:
        """One pass of the rules; returns the landing reason if it landed."""
        nav = self.drone.navdata.latest()
        if nav is not None and nav.bit(State.VBAT_LOW) and not self.low_battery:
            self.low_battery = True
            pct = nav.demo.battery_pct if nav.demo else "?"
            log.warning("battery low (%s %%): landing, takeoffs refused", pct)
            if not self.drone.landed():
                return self._land(f"battery low ({pct} %)")
        # Stale or missing navdata is "unknown", and unknown is treated as flying.
        if self.drone.landed() or time.monotonic() < self._quiet_until:
            return None
        with self._lock:
            silence = time.monotonic() - self._last_cmd
            hovered = self._hovered or self._executing
        if self.link_lost():
            return self._land("the server's liveliness token vanished")
        if silence > self.s.land_after_s:
            return self._land(f"no server command for {silence:.1f} s")
        if silence > self.s.hover_after_s and not hovered:
            self.drone.at.hover()
            with self._lock:
                self._hovered = True
        return None

    def _land(self, reason: str) -> str:
        log.warning("landing: %s", reason)
        self._quiet_until = time.monotonic() + 1.0
        self.abort.set()
        self.drone.at.set_flying(False)  # the sender lands at its next tick
        self.landings.append(reason)
        if self.on_land:
            self.on_land(reason)
        return reason

    def _run(self) -> None:
        while not self._stop.wait(self.s.tick_s):
            try:
                self.check()
            except Exception:  # a safety loop that dies is worse than one that logs
                log.exception("safety check failed")
