"""The vehicle side of the wire contract (docs/architecture.md, The wire contract), shared by every vehicle client.

Every vehicle declares the same keys with the same QoS: observations (blocking, express),
telemetry, a command subscriber, an `info` queryable and its liveliness token. Incoming
samples and queries go to one inbox as (kind, item), so that a single thread executes them
in order (lock-step). A command on a vehicle's key must name that vehicle.
"""

import logging
import math
import queue
import threading
from collections.abc import Callable, Iterable
from contextlib import contextmanager

import zenoh

from protocol.bus import put
from protocol.codec import decode
from protocol.errors import ProtocolError, Rejects
from protocol.keys import Keys
from protocol.messages import Command, Telemetry


@contextmanager
def vehicle_endpoints(session: zenoh.Session, keys: Keys, vid: str, inbox: queue.Queue,
                      queryables: Iterable[tuple[str, str]] = ()):
    """Yields (observation publisher, telemetry publisher); `queryables` adds (kind, key) pairs."""
    obs = session.declare_publisher(keys.obs(vid), congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    tele = session.declare_publisher(keys.telemetry(vid))
    decl = [session.declare_subscriber(keys.cmd(vid), lambda s: inbox.put(("cmd", s))),
            session.declare_queryable(keys.info(vid), lambda q: inbox.put(("info", q)))]
    decl += [session.declare_queryable(key, lambda q, kind=kind: inbox.put((kind, q))) for kind, key in queryables]
    token = session.liveliness().declare_token(keys.alive_vehicle(vid))
    try:
        yield obs, tele
    finally:
        token.undeclare()
        for d in decl:
            d.undeclare()


def serve(inbox: queue.Queue, handle: Callable[[str, object], None], stop: threading.Event,
          rejects: Rejects, poll_s: float = 0.2) -> None:
    """Hands each inbox item to `handle(kind, item)` in arrival order until `stop` is set.

    No message ends the loop: whatever a handler raises is counted (`internal` unless it is a
    ProtocolError) and logged with the message's key.
    """
    while not stop.is_set():
        try:
            kind, item = inbox.get(timeout=poll_s)
        except queue.Empty:
            continue
        try:
            handle(kind, item)
        except Exception as e:  # noqa: BLE001 - one bad message must not stop a vehicle
            rejects.error(e, getattr(item, "key_expr", kind))


def attachment(sample) -> bytes | None:
    return sample.attachment.to_bytes() if sample.attachment is not None else None


def decode_command(sample, vid: str, max_bytes: int) -> Command:
    """The Command in a sample on `vid`'s command key; ProtocolError if malformed or for another vehicle."""
    cmd = decode(sample.payload.to_bytes(), attachment(sample), Command, max_bytes)
    if cmd.vehicle != vid:
        raise ProtocolError("value", f"command for vehicle {cmd.vehicle!r} on {vid!r}'s key")
    return cmd


def camera_fov(width: int, height: int, diag_deg: float) -> tuple[float, float]:
    """(horizontal, vertical) field of view in degrees of a camera with this diagonal FOV and size."""
    t = math.tan(math.radians(diag_deg) / 2) / math.hypot(width, height)
    return 2 * math.degrees(math.atan(t * width)), 2 * math.degrees(math.atan(t * height))


class VehicleBridge:
    """What every vehicle client's bus bridge keeps the same way: its id and keys, the counts of
    what it refused, and resend de-duplication (a repeated seq is answered again, not flown again)."""

    def __init__(self, bus, vehicle: str, log: logging.Logger):
        self.bus, self.vid, self.keys = bus, vehicle, bus.keys
        self.rejected = Rejects(log, f"vehicle {vehicle}")
        self.last_cmd = 0  # seq of the last command executed
        self.executed = 0

    @property
    def rejects(self) -> int:
        return self.rejected.total

    def is_resend(self, cmd: Command) -> bool:
        return cmd.seq == self.last_cmd

    def executed_command(self, cmd: Command) -> None:
        self.executed += 1
        self.last_cmd = cmd.seq

    def telemetry(self) -> Telemetry:
        """How the vehicle is now (battery, altitude, flight state): each vehicle says it its own way."""
        raise NotImplementedError

    def start_telemetry(self, pub, stop: threading.Event, period_s: float) -> threading.Thread:
        """A thread that publishes telemetry() every period_s until `stop`."""
        def loop():
            while not stop.wait(period_s):
                put(pub, self.telemetry())

        t = threading.Thread(target=loop, name=f"telemetry-{self.vid}", daemon=True)
        t.start()
        return t
