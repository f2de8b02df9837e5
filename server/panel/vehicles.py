"""What the panel knows of the vehicles on the bus: presence (liveliness), info, telemetry,
and which sessions outside this panel fly them (their SessionStatus on the bus).

Zenoh callbacks only decode and record (calling Zenoh inside a callback may deadlock);
info queries run on the caller's thread.
"""

import logging
import threading
import time

import zenoh

from protocol import ProtocolError, SessionStatus, Telemetry, VehicleInfo, decode
from protocol.bus import BusSettings
from server.runtime.link import FlightError, query_info

log = logging.getLogger("navren.panel")
BUSY_S = 3.0  # a session that published its status this recently still flies its vehicle


class VehicleDirectory:
    def __init__(self, zs: zenoh.Session, bus: BusSettings, info_timeout_s: float = 5.0):
        self.zs, self.bus, self.info_timeout_s = zs, bus, info_timeout_s
        self._lock = threading.Lock()
        self._alive: dict[str, float] = {}
        self._info: dict[str, VehicleInfo] = {}
        self._telemetry: dict[str, Telemetry] = {}
        self._flown_by: dict[str, tuple[str, float]] = {}  # vehicle -> (session, monotonic time)
        k = bus.keys
        self._subs = [
            zs.liveliness().declare_subscriber(k.alive_vehicle("*"), self._on_alive, history=True),
            zs.declare_subscriber(f"{bus.prefix}/vehicle/*/telemetry", self._on_telemetry),
            zs.declare_subscriber(k.session_status("*"), self._on_status),
        ]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()

    # -- callbacks (Zenoh threads) ----------------------------------------------------
    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            vid = self.bus.keys.vehicle_of(str(sample.key_expr))
        except ValueError:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.setdefault(vid, time.time())
            else:  # gone: it may come back as another vehicle with the same id
                self._alive.pop(vid, None)
                self._info.pop(vid, None)
                self._telemetry.pop(vid, None)

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        msg = self._decode(sample, Telemetry)
        if msg is not None:
            with self._lock:
                self._telemetry[msg.vehicle] = msg

    def _on_status(self, sample: zenoh.Sample) -> None:
        msg = self._decode(sample, SessionStatus)
        if msg is not None and msg.phase != "stopped":
            with self._lock:
                self._flown_by[msg.vehicle] = (msg.session, time.monotonic())

    def _decode(self, sample, cls):
        try:
            att = sample.attachment.to_bytes() if sample.attachment is not None else None
            return decode(sample.payload.to_bytes(), att, cls, self.bus.max_payload_bytes)
        except ProtocolError as e:
            log.warning("panel: rejected %s on %s: %s", cls.__name__, sample.key_expr, e)
            return None

    # -- queries ------------------------------------------------------------------------
    def alive(self) -> list[str]:
        with self._lock:
            return sorted(self._alive)

    def is_alive(self, vid: str) -> bool:
        with self._lock:
            return vid in self._alive

    def info(self, vid: str, fresh: bool = False) -> VehicleInfo:
        """The vehicle's VehicleInfo, asked once per appearance (`fresh`: asked again, as a sim that has moved
        to another place answers anew). Blocking: call off the event loop."""
        with self._lock:
            if vid in self._info and not fresh:
                return self._info[vid]
        info = query_info(self.zs, self.bus, vid, self.info_timeout_s)
        with self._lock:
            if vid in self._alive:
                self._info[vid] = info
        return info

    def telemetry(self, vid: str) -> Telemetry | None:
        with self._lock:
            return self._telemetry.get(vid)

    def flown_by(self, vid: str, ignore: set[str]) -> str | None:
        """A session outside `ignore` that flew `vid` in the last few seconds."""
        with self._lock:
            sid, t = self._flown_by.get(vid, (None, 0.0))
        return sid if sid is not None and sid not in ignore and time.monotonic() - t < BUSY_S else None

    def describe(self, vid: str) -> dict:
        try:
            info = self.info(vid).model_dump(mode="json", exclude={"v"})
            error = None
        except FlightError as e:
            info, error = None, str(e)
        tel = self.telemetry(vid)
        with self._lock:
            since = self._alive.get(vid)
        return {"id": vid, "alive": since is not None, "since": since, "flown_by": self.flown_by(vid, set()),
                "info": info, "info_error": error,
                "telemetry": None if tel is None else tel.model_dump(mode="json", exclude={"v"})}
