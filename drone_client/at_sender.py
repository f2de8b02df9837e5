"""The AT sender thread: resends the current motion and REF every tick (≤ 30 ms).

The drone treats two commands more than 2 s apart as a lost link and lands, and moves
smoothly only when PCMD keeps coming, so the current command is repeated, not sent once.
One-shot commands (CONFIG, CTRL, FTRIM, COMWDG, ...) go out at the front of the next tick.
"""

import logging
import socket
import threading
import time
from collections import deque
from collections.abc import Callable

from drone_client.at import ATEncoder, pack
from drone_client.worker import Worker

log = logging.getLogger("navren.drone.at")

OneShot = Callable[[ATEncoder], str]


class ATSender(Worker):
    def __init__(self, host: str, port: int = 5556, period_s: float = 0.02, magneto: bool = True):
        super().__init__("at-sender")
        if not 0 < period_s <= 0.03:
            raise ValueError(f"the AT period must be at most 30 ms, got {period_s * 1000:.0f} ms")
        self.addr, self.period_s, self.magneto = (host, port), period_s, magneto
        self.enc = ATEncoder()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._queue: deque[OneShot] = deque()
        self._motion = (0.0, 0.0, 0.0, 0.0)  # roll, pitch, gaz, yaw; all zero = hover
        self._flying = False
        self._emergency = False
        self._comwdg = False
        self.packets = 0
        self.max_gap_s = 0.0  # the longest interval between two sends, for the ≤ 30 ms rule
        self.send_errors = 0

    def close(self) -> None:
        self._wake.set()
        super().close()
        self._sock.close()

    # -- what the next ticks send -------------------------------------------------------
    def move(self, roll: float = 0.0, pitch: float = 0.0, gaz: float = 0.0, yaw: float = 0.0) -> None:
        with self._lock:
            self._motion = (roll, pitch, gaz, yaw)

    def hover(self) -> None:
        self.move()

    def set_flying(self, flying: bool) -> None:
        with self._lock:
            self._flying = flying
            self._motion = (0.0, 0.0, 0.0, 0.0)

    def set_emergency(self, on: bool) -> None:
        """Holds the SELECT bit (the drone toggles emergency on its rising edge)."""
        with self._lock:
            self._emergency = on

    def send(self, build: OneShot) -> None:
        """Queues a one-shot command, e.g. `lambda e: e.config("general:navdata_demo", True)`."""
        with self._lock:
            self._queue.append(build)
        self._wake.set()

    def comwdg(self) -> None:
        with self._lock:
            self._comwdg = True

    # -- the thread -----------------------------------------------------------------------
    def _tick(self) -> list[bytes]:
        e = self.enc
        with self._lock:
            cmds = [build(e) for build in self._queue]
            self._queue.clear()
            if self._comwdg:
                cmds.insert(0, e.comwdg())
                self._comwdg = False
            roll, pitch, gaz, yaw = self._motion
            cmds.append(e.pcmd_mag(roll, pitch, gaz, yaw) if self.magneto else e.pcmd(roll, pitch, gaz, yaw))
            cmds.append(e.ref(takeoff=self._flying, emergency=self._emergency))
        return pack(cmds)

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            try:
                packets = self._tick()
            except ValueError as err:  # a bad one-shot (e.g. a quote in a config value)
                log.error("AT command dropped: %s", err)
                continue
            for p in packets:
                try:
                    self._sock.sendto(p, self.addr)
                except OSError as err:
                    self.send_errors += 1
                    if self.send_errors % 100 == 1:
                        log.warning("AT send to %s:%d failed (%d so far): %s", *self.addr, self.send_errors, err)
            now = time.monotonic()
            if self.packets:
                self.max_gap_s = max(self.max_gap_s, now - last)
            last = now
            self.packets += len(packets)
            self._wake.wait(self.period_s)
            self._wake.clear()
