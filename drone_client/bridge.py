"""The drone's bus bridge: lock-step `cmd` → `obs`, telemetry and `info`, as the sim's.

Zenoh callbacks only enqueue or flip flags; one thread executes commands in arrival
order. An observation is the first frame decoded after the command's move and settle
time, so it shows the drone where it now is, not where it was.
"""

import logging
import queue
import threading
import time

import cv2
import zenoh

from drone_client.drone import Drone
from drone_client.navdata import CtrlState, State
from drone_client.primitives import Pilot, PrimitiveSettings
from drone_client.safety import Safety, SafetySettings
from protocol import Action, Command, FlightState, Observation, ProtocolError, Telemetry, VehicleInfo, encode
from protocol.bus import BusSettings, open_session, put
from protocol.messages import MOVES
from protocol.vehicle import VehicleBridge, camera_fov, decode_command, serve, vehicle_endpoints

log = logging.getLogger("navren.drone")

DIAG_FOV_DEG = 92.0  # the AR.Drone 2.0 front camera
STATES = {CtrlState.LANDED: FlightState.landed, CtrlState.DEFAULT: FlightState.landed,
          CtrlState.INIT: FlightState.landed, CtrlState.FLYING: FlightState.flying,
          CtrlState.HOVERING: FlightState.hovering, CtrlState.TRANS_GOTOFIX: FlightState.hovering,
          CtrlState.TRANS_TAKEOFF: FlightState.taking_off, CtrlState.TRANS_LANDING: FlightState.landing}


def flight_state(drone: Drone) -> FlightState:
    nav = drone.navdata.latest()
    if nav is None or nav.demo is None or not drone.link_ok(1.0):
        return FlightState.unknown
    if nav.bit(State.EMERGENCY):
        return FlightState.emergency
    return STATES.get(nav.demo.major, FlightState.unknown)


class DroneBridge(VehicleBridge):
    def __init__(self, drone: Drone, bus: BusSettings, vehicle: str = "drone0", frame_encoding: str = "jpeg",
                 jpeg_quality: int = 90, size: tuple[int, int] | None = None, telemetry_hz: float = 5.0,
                 auto_takeoff: bool = True, primitives: PrimitiveSettings | None = None,
                 safety: SafetySettings | None = None, frame_timeout_s: float = 1.0):
        super().__init__(bus, vehicle, log)
        self.drone = drone
        self.frame_encoding, self.jpeg_quality = frame_encoding, jpeg_quality
        self.size = size or (640, 360)  # the published frame size; the drone streams 640×360
        self.telemetry_period = 1.0 / telemetry_hz
        # The server never sends takeoff (the sim starts in the air): a move while landed
        # takes off first, unless disabled.
        self.auto_takeoff = auto_takeoff
        self.frame_timeout_s = frame_timeout_s
        self.safety = Safety(drone, safety)
        self.pilot = Pilot(drone, primitives, self.safety.abort)
        self.inbox: queue.Queue = queue.Queue()
        self.seq = 0
        self.no_frame = 0

    def info(self) -> VehicleInfo:
        w, h = self.size
        hfov, vfov = camera_fov(w, h, DIAG_FOV_DEG)
        return VehicleInfo(vehicle=self.vid, kind="ardrone", camera_width=w, camera_height=h, hfov_deg=hfov,
                           vfov_deg=vfov, primitives=list(Action), frame_encoding=self.frame_encoding)

    def run(self, stop: threading.Event) -> None:
        k, vid = self.keys, self.vid
        self.safety.start()
        with open_session(self.bus) as session, vehicle_endpoints(session, k, vid, self.inbox) as (obs, tele_pub):
            self.obs_pub = obs
            servers = session.liveliness().declare_subscriber(k.alive_server("*"), self._on_server, history=True)
            tele = self.start_telemetry(tele_pub, stop, self.telemetry_period)
            log.info("ardrone vehicle %s up (drone %s) on %s", vid, self.drone.host, self.bus.router)
            try:
                serve(self.inbox, self._handle, stop, self.rejected)
            finally:
                servers.undeclare()
                tele.join(timeout=1.0)
                self.safety.close()
                if not self.drone.landed():
                    log.warning("bridge stopping: landing")
                    self.drone.land(timeout_s=5.0)

    def _on_server(self, sample) -> None:
        self.safety.server_alive(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    def _handle(self, kind: str, item) -> None:
        if kind == "info":
            try:
                payload, att = encode(self.info())
                item.reply(item.key_expr, payload, attachment=att)
            finally:
                item.drop()
            return
        t_recv = time.perf_counter_ns()
        try:
            cmd = decode_command(item, self.vid, self.bus.max_payload_bytes)
        except ProtocolError as e:
            self.rejected.error(e, item.key_expr)
            return
        self.safety.command_seen(executing=True)
        try:
            moved = False if self.is_resend(cmd) else self._execute(cmd.action)
        finally:
            self.safety.command_seen(executing=False)
        self.executed_command(cmd)
        self._publish(cmd, t_recv, settle=moved)

    def _execute(self, action: Action) -> bool:
        """Runs one action; True when the drone moved (so it settles before the frame)."""
        d, p = self.drone, self.pilot
        if action in MOVES or action == Action.takeoff:
            if self.safety.low_battery:
                log.warning("vehicle %s: %s refused, battery low", self.vid, action.value)
                return False
            if not d.flying() and (action == Action.takeoff or self.auto_takeoff):
                if not d.takeoff(abort=self.safety.abort):
                    log.warning("vehicle %s: takeoff did not reach hover", self.vid)
                    return True
        if action in MOVES and d.flying():
            out = {Action.forward: lambda: p.step(p.s.step_m), Action.backward: lambda: p.step(-p.s.step_m),
                   Action.left: lambda: p.turn(p.s.turn_deg), Action.right: lambda: p.turn(-p.s.turn_deg)}[action]()
            level = logging.INFO if out.ok else logging.WARNING
            log.log(level, "vehicle %s: %s %s (%.3f left, %.2f s)", self.vid, action.value, out.reason,
                    out.error, out.duration_s)
            return True
        if action == Action.land:
            d.land()
        elif action == Action.emergency:
            d.emergency()
        elif action == Action.hover:
            d.at.hover()
            return True
        return action == Action.takeoff

    def _publish(self, cmd: Command, t_recv: int, settle: bool) -> None:
        video = self.drone.video
        if settle:
            self.pilot.settle()
        frame = video.wait_newer(video.index, self.frame_timeout_s) if video else None
        if frame is None:
            self.no_frame += 1
            log.warning("vehicle %s: no video frame for command %d within %.1f s (%d so far)", self.vid, cmd.seq,
                        self.frame_timeout_s, self.no_frame)
            return
        img = frame.image
        w, h = self.size
        if img.shape[1] != w or img.shape[0] != h:
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        self.seq += 1
        # The drone's own clock is not ours: the capture time is when the frame arrived.
        obs = Observation(vehicle=self.vid, seq=self.seq, cmd_seq=cmd.seq, t_capture_ns=frame.t_recv_ns,
                          exec_ns=time.perf_counter_ns() - t_recv, t_send_ns=time.time_ns(), width=w, height=h,
                          frame=img)
        put(self.obs_pub, obs, frame_encoding=self.frame_encoding, jpeg_quality=self.jpeg_quality)

    def telemetry(self) -> Telemetry:
        nav = self.drone.navdata.latest()
        demo = nav.demo if nav else None
        return Telemetry(vehicle=self.vid, t_ns=time.time_ns(),
                         battery_pct=float(min(100, max(0, demo.battery_pct))) if demo else 0.0,
                         altitude_m=max(-10.0, min(100.0, demo.altitude_mm / 1000.0)) if demo else 0.0,
                         state=flight_state(self.drone))
