"""Navdata receiver (UDP 5554): asks for navdata, keeps the newest valid packet.

The drone answers a request (any datagram; we send 01 00 00 00) at the sender's address; the request is
repeated whenever the stream goes quiet (in bootstrap the drone answers each request
with one packet, so the request doubles as a poll). Packets older than the last one are dropped,
except after a restart of the drone's counter (watchdog or bootstrap bit set). Only packets from
the drone's address count: anyone on the Wi-Fi can send a valid-looking one.
"""

import logging
import socket
import threading
import time
from collections.abc import Callable

from drone_client.navdata import Navdata, NavdataError, State, parse
from drone_client.worker import Worker

log = logging.getLogger("navren.drone.navdata")

REQUEST = b"\x01\x00\x00\x00"


class NavdataClient(Worker):
    def __init__(self, host: str, port: int = 5554, resend_s: float = 0.1,
                 on_packet: Callable[[Navdata], None] | None = None):
        super().__init__("navdata")
        self.addr, self.resend_s, self.on_packet = (host, port), resend_s, on_packet
        try:  # the drone's own address: a packet from anywhere else is not navdata
            self.peer = (socket.gethostbyname(host), port)
        except OSError as e:
            raise ValueError(f"cannot resolve the drone's address {host!r}: {e}") from None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("", 0))
        self._sock.settimeout(resend_s)
        self._cv = threading.Condition()
        self._last: Navdata | None = None
        self._t_last = 0.0
        self.received = 0
        self.rejected = 0
        self.foreign = 0  # packets from another address than the drone's
        self.out_of_order = 0

    def close(self) -> None:
        super().close()
        self._sock.close()

    def latest(self) -> Navdata | None:
        with self._cv:
            return self._last

    def age_s(self) -> float:
        with self._cv:
            return time.monotonic() - self._t_last if self._last else float("inf")

    def wait(self, pred: Callable[[Navdata], bool], timeout_s: float) -> Navdata | None:
        """The first packet (the current one included) for which pred holds, else None."""
        with self._cv:
            ok = self._cv.wait_for(lambda: self._last is not None and pred(self._last), timeout_s)
            return self._last if ok else None

    def wait_next(self, timeout_s: float) -> Navdata | None:
        with self._cv:
            n = self.received
            ok = self._cv.wait_for(lambda: self.received > n, timeout_s)
            return self._last if ok else None

    def _request(self) -> None:
        try:
            self._sock.sendto(REQUEST, self.addr)
        except OSError as e:
            log.warning("navdata request to %s:%d failed: %s", *self.addr, e)

    def _run(self) -> None:
        self._request()
        while not self._stop.is_set():
            try:
                data, src = self._sock.recvfrom(8192)
            except TimeoutError:
                self._request()
                continue
            except OSError as e:  # e.g. ICMP port unreachable while the drone boots
                log.debug("navdata receive: %s", e)
                self._stop.wait(self.resend_s)
                self._request()
                continue
            if src[:2] != self.peer:
                self.foreign += 1
                if self.foreign <= 10 or self.foreign % 100 == 0:
                    log.warning("navdata from %s:%d ignored (%d so far): the drone is %s:%d", *src[:2], self.foreign,
                                *self.peer)
                continue
            try:
                nav = parse(data)
            except NavdataError as e:
                self.rejected += 1
                log.warning("navdata packet rejected (%d so far): %s", self.rejected, e)
                continue
            with self._cv:
                last = self._last
                restarted = nav.bit(State.COM_WATCHDOG) or nav.bit(State.NAVDATA_BOOTSTRAP)
                if last is not None and nav.sequence <= last.sequence and not restarted \
                        and time.monotonic() - self._t_last < 1.0:
                    self.out_of_order += 1
                    continue
                self._last, self._t_last = nav, time.monotonic()
                self.received += 1
                self._cv.notify_all()
            if self.on_packet:
                self.on_packet(nav)
