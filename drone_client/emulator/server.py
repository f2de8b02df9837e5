"""The emulator's network side: UDP 5556 (AT), UDP 5554 (navdata), TCP 5555 (video).

Threads: one reads AT packets, one answers navdata requests and streams navdata (15 Hz
in demo mode, 200 Hz in full mode, one packet per request in bootstrap), one steps the
dynamics at 100 Hz, one renders/encodes video at `video:codec_fps` and one per video
client sends it (a client that falls behind skips to the next IDR).
"""

import logging
import queue
import socket
import threading
import time
from dataclasses import dataclass

from drone_client.emulator.at_parser import parse_packet
from drone_client.emulator.camera import RoomCamera, paint_stamp
from drone_client.emulator.flight import EmulatedDrone
from drone_client.emulator.video import PaVEEncoder
from drone_client.navdata_client import REQUEST
from drone_client.pave import FRAME_IDR, parse_header

log = logging.getLogger("navren.emulator")


@dataclass
class EmulatorPorts:
    navdata: int = 5554
    video: int = 5555
    at: int = 5556


class Emulator:
    def __init__(self, host: str = "127.0.0.1", ports: EmulatorPorts | None = None, drone: EmulatedDrone | None = None,
                 stamp: bool = False, header_size: int = 64, max_navdata_clients: int = 4):
        self.host, self.ports = host, ports or EmulatorPorts()
        self.drone = drone or EmulatedDrone()
        self.stamp, self.header_size = stamp, header_size
        self.max_navdata_clients = max_navdata_clients
        self.at_errors = 0
        self.frames_sent = 0
        self._navdata_clients: list[tuple[str, int]] = []
        self._video_clients: list[queue.Queue] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._at = self._udp(self.ports.at)
        self._nav = self._udp(self.ports.navdata)
        self._video = socket.create_server((host, self.ports.video), reuse_port=False)
        self._video.settimeout(0.2)
        # Port 0 picks free ports; report the real ones.
        self.ports = EmulatorPorts(self._nav.getsockname()[1], self._video.getsockname()[1], self._at.getsockname()[1])
        self._threads = [threading.Thread(target=f, name=n, daemon=True) for f, n in (
            (self._at_loop, "emu-at"), (self._navdata_loop, "emu-navdata"), (self._physics_loop, "emu-physics"),
            (self._camera_loop, "emu-camera"), (self._accept_loop, "emu-accept"))]

    def _udp(self, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.host, port))
        s.settimeout(0.2)
        return s

    def start(self) -> "Emulator":
        for t in self._threads:
            t.start()
        log.info("AR.Drone emulator on %s: navdata udp/%d, video tcp/%d, AT udp/%d", self.host, self.ports.navdata,
                 self.ports.video, self.ports.at)
        return self

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        for s in (self._at, self._nav, self._video):
            s.close()

    # -- AT --------------------------------------------------------------------------------
    def _at_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self._at.recvfrom(4096)
            except (TimeoutError, OSError):
                continue
            self.drone.traffic()
            cmds, errors = parse_packet(data)
            for e in errors:
                self.at_errors += 1
                log.warning("AT rejected (%d so far): %s", self.at_errors, e)
            for c in cmds:
                self.drone.handle(c)

    # -- navdata ---------------------------------------------------------------------------
    def _navdata_loop(self) -> None:
        self._nav.settimeout(0.005)
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                data, addr = self._nav.recvfrom(64)
                # The drone takes any datagram as the wake-up (node-ar-drone sends one byte, 01).
                self._add_navdata_client(addr)
                if self.drone.bootstrap:
                    self._nav.sendto(self.drone.navdata(), addr)
                if data != REQUEST:
                    log.debug("navdata port: a %d-byte wake-up from %s:%d", len(data), *addr)
            except (TimeoutError, BlockingIOError):
                pass
            except OSError as e:
                log.debug("navdata socket: %s", e)
            now = time.monotonic()
            if self.drone.bootstrap or now < next_t:
                continue
            hz = 15.0 if self.drone.config.flag("general:navdata_demo") else 200.0
            next_t = max(next_t + 1.0 / hz, now)
            packet = self.drone.navdata()
            with self._lock:
                clients = list(self._navdata_clients)
            for addr in clients:
                try:
                    self._nav.sendto(packet, addr)
                except OSError as e:
                    log.debug("navdata to %s:%d: %s", *addr, e)

    def _add_navdata_client(self, addr) -> None:
        with self._lock:
            if addr in self._navdata_clients:
                return
            self._navdata_clients.append(addr)
            del self._navdata_clients[:-self.max_navdata_clients]
        log.info("navdata client %s:%d", *addr)

    # -- dynamics --------------------------------------------------------------------------
    def _physics_loop(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(0.01):
            now = time.monotonic()
            self.drone.step(now - last)
            last = now

    # -- video -----------------------------------------------------------------------------
    def _camera_loop(self) -> None:
        cam = RoomCamera()
        fps = int(self.drone.config.number("video:codec_fps")) or 30
        enc = PaVEEncoder(fps=fps, header_size=self.header_size)
        period, next_t = 1.0 / fps, time.monotonic()
        while not self._stop.is_set():
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_t = time.monotonic()  # behind: do not try to catch up with old frames
            with self._lock:
                if not self._video_clients:
                    continue
            x, y, z, psi = self.drone.pose()
            img = cam.render(x, y, max(z, 0.05), psi)
            t_capture = time.time_ns()
            if self.stamp:
                paint_stamp(img, t_capture)
            ms = int((time.monotonic() - self._t0) * 1000)
            for packet in enc.encode(img, ms):
                self._broadcast(packet)

    def _broadcast(self, packet: bytes) -> None:
        with self._lock:
            clients = list(self._video_clients)
        self.frames_sent += 1
        for q in clients:
            try:
                q.put_nowait(packet)
            except queue.Full:
                pass  # its sender notices the gap and waits for an IDR

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, addr = self._video.accept()
            except (TimeoutError, OSError):
                continue
            q: queue.Queue = queue.Queue(maxsize=8)
            with self._lock:
                self._video_clients.append(q)
            log.info("video client %s:%d", *addr)
            threading.Thread(target=self._send_video, args=(conn, q), name="emu-video-client", daemon=True).start()

    def _send_video(self, conn: socket.socket, q: queue.Queue) -> None:
        conn.settimeout(2.0)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        need_key = True  # a new client, or one that lost frames, starts at an IDR
        try:
            while not self._stop.is_set():
                try:
                    packet = q.get(timeout=0.2)
                except queue.Empty:
                    continue
                if q.full():
                    need_key = True
                if need_key:
                    if parse_header(packet).frame_type != FRAME_IDR:
                        continue
                    need_key = False
                conn.sendall(packet)
        except OSError as e:
            log.info("video client gone: %s", e)
        finally:
            with self._lock:
                self._video_clients.remove(q)
            conn.close()
