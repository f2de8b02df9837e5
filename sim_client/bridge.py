"""The sim's bus bridge: lock-step `cmd` → `obs`, telemetry, `info`, `sim/reset`, `sim/pose`.

Zenoh callbacks only enqueue (calling Zenoh or blocking inside a callback may deadlock);
one thread owns pybullet and answers everything in arrival order.
"""

import logging
import queue
import threading
import time

import numpy as np

from protocol import (Action, Command, FlightState, Observation, Pose, ProtocolError, ResetRequest,
                      Telemetry, VehicleInfo, decode, encode)
from protocol.bus import BusSettings, open_session, put
from protocol.codec import WIRE_JPEG_QUALITY
from protocol.messages import MOVES, ArenaPlan
from protocol.vehicle import VehicleBridge, attachment, decode_command, serve, vehicle_endpoints
from sim_client.free_pose import free_pose
from sim_client.random_arenas import arena_json, world_in_arena, world_in_shipped
from sim_client.world import World

log = logging.getLogger("navren.sim")


class SimBridge(VehicleBridge):
    def __init__(self, world: World, bus: BusSettings, vehicle: str = "sim0",
                 frame_encoding: str = "jpeg", jpeg_quality: int = WIRE_JPEG_QUALITY, telemetry_hz: float = 5.0,
                 send_depth: bool = True, reset_on_collision: bool = True):
        super().__init__(bus, vehicle, log)
        self.world = world
        self.frame_encoding, self.jpeg_quality = frame_encoding, jpeg_quality
        self.telemetry_period = 1.0 / telemetry_hz
        self.send_depth = send_depth
        # After a real contact the sim puts the vehicle back at the next start, as a person
        # would pick up a crashed drone; the observation says `collided` (evaluation-only).
        self.reset_on_collision = reset_on_collision
        self._next_start = 0
        self.state = FlightState.hovering
        self.inbox: queue.Queue = queue.Queue()
        self.seq = 0
        self.t0 = time.monotonic()
        self._lock = threading.Lock()  # guards `state` between the main and telemetry threads

    def info(self) -> VehicleInfo:
        s = self.world.s
        return VehicleInfo(vehicle=self.vid, kind="sim", camera_width=s.width, camera_height=s.height,
                           hfov_deg=self.world.hfov_deg, vfov_deg=self.world.vfov_deg,
                           primitives=list(Action), frame_encoding=self.frame_encoding,
                           arena=self.world.arena.name, starts=len(self.world.arena.starts))

    def pose(self) -> Pose:
        x, y, z, yaw = self.world.pose()
        return Pose(x=x, y=y, z=z, yaw_deg=yaw)

    def run(self, stop: threading.Event) -> None:
        k, vid = self.keys, self.vid
        with open_session(self.bus) as session, vehicle_endpoints(
                session, k, vid, self.inbox, [("reset", k.sim_reset(vid)), ("pose", k.sim_pose(vid)),
                                           ("arena", k.sim_arena(vid))]) as (obs, tele_pub):
            self.obs_pub = obs
            tele = self.start_telemetry(tele_pub, stop, self.telemetry_period)
            log.info("sim vehicle %s up in arena %s on %s", vid, self.world.arena.name, self.bus.router)
            try:
                serve(self.inbox, self._handle, stop, self.rejected)
            finally:
                tele.join(timeout=1.0)

    def _handle(self, kind: str, item) -> None:
        if kind == "cmd":
            t_recv = time.perf_counter_ns()
            try:
                cmd = decode_command(item, self.vid, self.bus.max_payload_bytes)
            except ProtocolError as e:
                self.rejected.error(e, item.key_expr)
                return
            self._execute(cmd, t_recv)
            return
        try:
            if kind == "info":
                reply = self.info()
            elif kind == "pose":
                reply = self.pose()
            elif kind == "arena":  # the floor plan of where it flies now (a procedural place is in no file)
                plan = arena_json(self.world.arena)
                reply = ArenaPlan(**{k: plan.get(k, []) for k in ("walls", "objects", "starts")}, name=plan["name"])
            else:
                payload = item.payload.to_bytes() if item.payload is not None else b""
                req = decode(payload, attachment(item), ResetRequest) if attachment(item) else ResetRequest()
                if req.arena_seed is not None or req.arena is not None:  # another place first (training across places)
                    self.world = world_in_arena(self.world, req.arena_seed) if req.arena is None \
                        else world_in_shipped(self.world, req.arena)
                    self._next_start = 0
                    log.info("sim vehicle %s now in arena %s", self.vid, self.world.arena.name)
                if req.seed is not None:
                    self.world.rng = np.random.default_rng(req.seed)
                pose = (req.pose.x, req.pose.y, req.pose.yaw_deg) if req.pose else None
                if req.free_pose_seed is not None:
                    pose = free_pose(self.world, req.free_pose_seed)
                self.world.reset(start=req.start, pose=pose)
                with self._lock:
                    self.state = FlightState.hovering
                reply = self.pose()
            payload, att = encode(reply)
            item.reply(item.key_expr, payload, attachment=att)
        except (ProtocolError, ValueError) as e:
            self.rejected.add(e.reason if isinstance(e, ProtocolError) else "value", item.key_expr, e)
            item.reply_err(str(e).encode())
        except Exception as e:  # noqa: BLE001 - answer, then let serve() count it as internal
            item.reply_err(f"internal error: {type(e).__name__}".encode())
            raise
        finally:
            item.drop()

    def _execute(self, cmd: Command, t_recv: int) -> None:
        collided = False
        with self._lock:
            state = self.state
        if self.is_resend(cmd):
            pass  # a resent command: answer with a fresh observation, do not move again
        elif cmd.action in MOVES and state in (FlightState.hovering, FlightState.flying):
            collided = self.world.move(cmd.action.value).collided
            if collided and self.reset_on_collision:
                self._next_start = (self._next_start + 1) % len(self.world.arena.starts)
                self.world.reset(start=self._next_start)
        elif cmd.action == Action.takeoff:
            state = FlightState.hovering
        elif cmd.action == Action.land:
            state = FlightState.landed
        elif cmd.action == Action.emergency:
            state = FlightState.emergency
        with self._lock:
            self.state = state
        self.executed_command(cmd)
        self.publish_observation(cmd, collided, t_recv)

    def publish_observation(self, cmd: Command, collided: bool, t_recv: int) -> None:
        rgb, depth = self.world.render()
        t_capture = time.time_ns()
        self.seq += 1
        s = self.world.s
        obs = Observation(vehicle=self.vid, seq=self.seq, cmd_seq=cmd.seq, t_capture_ns=t_capture,
                          exec_ns=time.perf_counter_ns() - t_recv, t_send_ns=time.time_ns(),
                          width=s.width, height=s.height, collided=collided, pose=self.pose(),
                          frame=rgb, depth=depth if self.send_depth else None)
        put(self.obs_pub, obs, frame_encoding=self.frame_encoding, jpeg_quality=self.jpeg_quality)

    def telemetry(self) -> Telemetry:
        with self._lock:
            state = self.state
        minutes = (time.monotonic() - self.t0) / 60.0
        battery = max(0.0, 100.0 - 100.0 * minutes / 60.0)  # an hour of "flight"
        altitude = 0.0 if state == FlightState.landed else self.world.z
        return Telemetry(vehicle=self.vid, t_ns=time.time_ns(), battery_pct=battery, altitude_m=altitude, state=state)

