"""The server's side of one vehicle on the bus: presence, info, reset and lock-step I/O.

A `Link` is what the stepper (server/runtime/stepper.py) flies through. `VehicleLink` is the bus's;
`server/runtime/sim_link.py` has the in-process one over the Gymnasium env.
"""

import logging
import queue
import threading
import time
from typing import Protocol

import zenoh

from protocol import (Action, Command, Observation, Pose, ProtocolError, ResetRequest, SessionStatus, VehicleInfo,
                      decode, encode)
from protocol.bus import BusSettings, put
from protocol.errors import Rejects
from protocol.messages import MOVES, ArenaPlan

log = logging.getLogger("navren.server")


class FlightError(RuntimeError):
    pass


class Link(Protocol):
    """One vehicle, lock-step: each request is answered by the observation after the action."""
    vid: str
    info: VehicleInfo
    present: threading.Event  # the vehicle is there to answer (a bus vehicle can leave and come back)
    arrivals: int  # times it has arrived: one that comes back anew counts again
    rejects: int  # faulty messages counted (and dropped) so far

    def request(self, action: Action, last: Observation | None = None) -> Observation: ...
    # request in two halves: the move sent, then its answer awaited (a fleet sends all its moves first)
    def publish(self, action: Action, last: Observation | None = None) -> None: ...
    def reply(self) -> Observation: ...
    # A sim's start, or the random free pose it draws from free_pose_seed (evaluation); with
    # arena_seed, in that procedural arena (training across places); with arena, in that shipped one.
    def reset(self, start: int | None = None, seed: int | None = None,
              free_pose_seed: int | None = None, arena_seed: int | None = None,
              arena: str | None = None) -> Observation: ...
    def watch(self) -> None: ...  # raises VehicleLost once the vehicle has gone
    def publish_status(self, status: SessionStatus) -> None: ...
    def close(self) -> None: ...


class VehicleLost(FlightError):
    """The vehicle stopped answering, its liveliness token went, or it stopped executing moves:
    a session can wait for it to come back instead of ending."""


class VehicleNotExecuting(VehicleLost):
    """The vehicle answers, but its moves change nothing (an emergency state, a frozen camera):
    a session waits until the vehicle comes back anew (its liveliness token declared again)."""


STILL_LIMIT = 5  # moves in a row answered by the very same frame: the vehicle is not executing them


def wait_for_vehicle(session: zenoh.Session, bus: BusSettings, vehicle: str | None, timeout_s: float,
                     stop: threading.Event | None = None) -> str:
    """The id of `vehicle` (or of the first vehicle) once its liveliness token is seen."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not (stop and stop.is_set()):
        for reply in session.liveliness().get(bus.keys.alive_vehicle(vehicle or "*"), timeout=1.0):
            if reply.ok is not None:
                return bus.keys.vehicle_of(str(reply.ok.key_expr))
        time.sleep(0.2)
    if stop and stop.is_set():
        raise FlightError("stopped while waiting for a vehicle")
    raise FlightError(f"no vehicle {vehicle or '(any)'} alive on {bus.router} after {timeout_s:.0f} s")


def query_info(session: zenoh.Session, bus: BusSettings, vehicle: str, timeout_s: float = 5.0) -> VehicleInfo:
    for reply in session.get(bus.keys.info(vehicle), timeout=timeout_s):
        if reply.ok is not None:
            return decode(reply.ok.payload.to_bytes(), reply.ok.attachment.to_bytes(), VehicleInfo)
        log.warning("info query for %s failed: %s", vehicle, reply.err.payload.to_string())
    raise FlightError(f"vehicle {vehicle} did not answer its info query")


def query_arena(session: zenoh.Session, bus: BusSettings, vehicle: str, timeout_s: float = 5.0) -> ArenaPlan:
    """The floor plan of the arena a sim vehicle flies now (`sim/arena`, sim only)."""
    for reply in session.get(bus.keys.sim_arena(vehicle), timeout=timeout_s):
        if reply.ok is not None:
            return decode(reply.ok.payload.to_bytes(), reply.ok.attachment.to_bytes(), ArenaPlan)
        raise FlightError(f"vehicle {vehicle} refused the arena query: {reply.err.payload.to_string()}")
    raise FlightError(f"vehicle {vehicle} did not answer its arena query (a sim answers it; a drone has no arena)")


def reset_vehicle(session: zenoh.Session, bus: BusSettings, vehicle: str, start: int | None = None,
                  seed: int | None = None, timeout_s: float = 5.0, free_pose_seed: int | None = None,
                  arena_seed: int | None = None, arena: str | None = None) -> Pose:
    """Puts a sim vehicle at an arena start, or at the free pose it draws from a seed (`sim/reset`, sim only);
    with `arena_seed` (or `arena`), in that procedural (or shipped) arena first."""
    payload, att = encode(ResetRequest(start=start, seed=seed, free_pose_seed=free_pose_seed, arena_seed=arena_seed,
                                       arena=arena))
    for reply in session.get(bus.keys.sim_reset(vehicle), payload=payload, attachment=att, timeout=timeout_s):
        if reply.ok is not None:
            return decode(reply.ok.payload.to_bytes(), reply.ok.attachment.to_bytes(), Pose)
        raise FlightError(f"vehicle {vehicle} refused the reset: {reply.err.payload.to_string()}")
    raise FlightError(f"vehicle {vehicle} did not answer its reset query")


class VehicleLink:
    """Lock-step commands and observations for one vehicle, with retries and reject counts.

    `publish(action)` sends the next command and returns at once, so that a caller can do
    its bookkeeping while the vehicle moves; `reply()` then waits for the answer.
    """

    INBOX = 8  # observations held between replies; a flood beyond it is dropped and counted

    def __init__(self, session: zenoh.Session, bus: BusSettings, vehicle: str, sid: str,
                 cmd_timeout_s: float = 2.0, cmd_retries: int = 3, need_depth: bool = True,
                 info: VehicleInfo | None = None):
        self.session, self.bus, self.vid, self.sid = session, bus, vehicle, sid
        self.cmd_timeout_s, self.cmd_retries, self.need_depth = cmd_timeout_s, cmd_retries, need_depth
        self.info = info or query_info(session, bus, vehicle)
        self.camera = (self.info.camera_width, self.info.camera_height)  # a frame of another size is refused
        self.seq = 0
        self.rejected = Rejects(log, f"vehicle {vehicle}")
        self.rtt_ns: list[int] = []
        self._inbox: queue.Queue = queue.Queue(self.INBOX)
        k = bus.keys
        self._sub = session.declare_subscriber(k.obs(vehicle), self._on_obs)
        self._cmd = session.declare_publisher(k.cmd(vehicle), congestion_control=zenoh.CongestionControl.BLOCK,
                                              express=True)
        self.status = session.declare_publisher(k.session_status(sid))
        self._token = session.liveliness().declare_token(k.alive_server(sid))
        self.present = threading.Event()  # the vehicle's liveliness token is on the bus
        self.present.set()  # it was, to be found: the history below confirms or clears it
        self.arrivals = 0  # liveliness tokens seen: a restarted vehicle declares a new one
        self._last_seen = None  # pose (sim) or frame of the last answer to a move
        self.still = 0  # consecutive moves that changed nothing
        self._presence = session.liveliness().declare_subscriber(k.alive_vehicle(vehicle), self._on_token,
                                                                 history=True)  # calls back at once

    def _on_token(self, sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.arrivals += 1
            self.present.set()
        else:
            self.present.clear()
            log.warning("vehicle %s: its liveliness token is gone", self.vid)

    def watch(self) -> None:
        """Raises VehicleLost if the vehicle's token has gone (for callers that wait on something else)."""
        if not self.present.is_set():
            raise VehicleLost(f"vehicle {self.vid} left the bus (its liveliness token is gone)")

    @property
    def rejects(self) -> int:
        return self.rejected.total

    def _on_obs(self, sample) -> None:
        try:
            self._inbox.put_nowait(sample)
        except queue.Full:  # nobody asked for these: a stuck or hostile publisher
            self.rejected.add("overflow", sample.key_expr, f"inbox full ({self.INBOX}), observation dropped")

    def _drain(self) -> None:
        """Drops what arrived while no command was pending: it answers nothing we asked."""
        while True:
            try:
                sample = self._inbox.get_nowait()
            except queue.Empty:
                return
            if self._decode(sample) is not None:
                self.rejected.add("unrequested", sample.key_expr, "observation arrived with no command pending",
                                  logging.INFO)

    def _decode(self, sample) -> Observation | None:
        """The observation in a sample, or None once its fault is counted and logged (never stored)."""
        try:
            att = sample.attachment.to_bytes() if sample.attachment is not None else None
            obs = decode(sample.payload.to_bytes(), att, Observation, self.bus.max_payload_bytes, camera=self.camera)
            if self.need_depth and obs.depth is None:
                raise ProtocolError("parts", "observation has no depth part, which the oracle estimator needs")
        except Exception as e:  # noqa: BLE001 - a ProtocolError by its reason, anything else as internal
            self.rejected.error(e, sample.key_expr)
            return None
        if obs.vehicle != self.vid:
            self.rejected.add("value", sample.key_expr, f"observation from {obs.vehicle!r} on {self.vid!r}'s key")
            return None
        return obs

    def close(self) -> None:
        for x in (self._token, self._presence, self._sub, self._cmd, self.status):
            x.undeclare()

    def request(self, action: Action, last: Observation | None = None) -> Observation:
        self.publish(action, last)
        return self.reply()

    def reset(self, start: int | None = None, seed: int | None = None,
              free_pose_seed: int | None = None, arena_seed: int | None = None,
              arena: str | None = None) -> Observation:
        reset_vehicle(self.session, self.bus, self.vid, start=start, seed=seed, free_pose_seed=free_pose_seed,
                      arena_seed=arena_seed, arena=arena)
        if arena_seed is not None or arena is not None:
            self.info = query_info(self.session, self.bus, self.vid)  # the arena's name and starts
        return self.request(Action.observe)

    def publish_status(self, status: SessionStatus) -> None:
        put(self.status, status)

    def publish(self, action: Action, last: Observation | None) -> None:
        self._drain()
        self.seq += 1
        self._pending = Command(vehicle=self.vid, seq=self.seq, action=action,
                                obs_seq=last.seq if last else 0, obs_t_send_ns=last.t_send_ns if last else 0,
                                t_send_ns=time.time_ns())
        self._t_pending = time.perf_counter_ns()
        put(self._cmd, self._pending)

    def reply(self) -> Observation:
        """The observation answering the pending command; resends it on a timeout."""
        for attempt in range(self.cmd_retries + 1):
            if attempt:
                # The client answers a repeated seq with a fresh observation, without moving.
                log.warning("vehicle %s: no observation for command %d, resending (%d)", self.vid, self.seq, attempt)
                self._pending.t_send_ns = time.time_ns()
                put(self._cmd, self._pending)
            obs = self._await(self.seq, time.monotonic() + self.cmd_timeout_s)
            if obs is not None:
                self.rtt_ns.append(max(0, time.perf_counter_ns() - self._t_pending - obs.exec_ns))
                self._check_executing(obs)
                return obs
        raise VehicleLost(f"vehicle {self.vid} stopped answering (command {self.seq})")

    def _check_executing(self, obs: Observation) -> None:
        """A vehicle whose moves change nothing is not executing them (frozen by an emergency, a stuck
        video stream). A sim says where it is; a real camera's frames always differ, by sensor noise
        (a sim's do not: a plain wall renders the same from 1 m and 2 m)."""
        if self._pending.action not in MOVES or obs.collided:  # a contact stops a move, and says so
            self.still = 0
            return
        now = (obs.pose.x, obs.pose.y, obs.pose.yaw_deg) if obs.pose is not None else obs.frame.tobytes()
        self.still = self.still + 1 if now == self._last_seen else 0
        self._last_seen = now
        if self.still >= STILL_LIMIT:
            self.still = 0
            raise VehicleNotExecuting(f"vehicle {self.vid} is not executing: {STILL_LIMIT} moves in a row left it where "
                                      "it was (an emergency state, or a frozen camera?)")

    def _await(self, seq: int, deadline: float) -> Observation | None:
        while (left := deadline - time.monotonic()) > 0:
            try:
                sample = self._inbox.get(timeout=left)
            except queue.Empty:
                return None
            obs = self._decode(sample)
            if obs is None:
                continue
            if obs.cmd_seq == seq:
                return obs
            else:  # a late answer to a resent command, or one nobody sent
                self.rejected.add("unrequested", sample.key_expr, f"observation answers command {obs.cmd_seq}, "
                                  f"the pending one is {seq}", logging.INFO)
        return None

