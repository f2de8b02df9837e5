"""`navren bench drone --json PATH`: the drone client against the emulator, measured.

- frame latency: the emulator paints each frame's capture time into the picture
  (`--stamp`); this process, acting as the server over a real router, reads it back from
  each Observation as it arrives. Same host, same clock: capture → H.264 → TCP → decode →
  JPEG → bus, all of it.
- decode rate: the client's H.264 decoder (decode + RGB) on 640×360 emulator video.
- link loss: (a) the server's liveliness token vanishes while flying → seconds until the
  drone reports landing; (b) the bridge dies (SIGKILL) while flying → seconds until the
  drone's own com watchdog lands it (its `general:com_watchdog` is 2 s).
"""

import argparse
import json
import os
import platform
import queue
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import zenoh

from drone_client.emulator.camera import RoomCamera, read_stamp
from drone_client.emulator.video import PaVEEncoder
from drone_client.navdata import CtrlState
from drone_client.navdata_client import NavdataClient
from drone_client.pave import PaVEReader
from drone_client.video import H264Decoder, to_rgb
from protocol import Action, Command, Observation, Telemetry, decode
from protocol.bus import BusSettings, open_session, put

VID = "bench0"


def _free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _spawn(log_dir: Path, name: str, *args: str) -> subprocess.Popen:
    out = open(log_dir / f"{name}.log", "wb")
    return subprocess.Popen([sys.executable, "-m", *args], stdout=out, stderr=subprocess.STDOUT)


# A real capture (in a source checkout): the emulator's flat-shaded room compresses far
# better than a camera does, so it flatters the decoder.
REAL_CAPTURE = Path(__file__).resolve().parents[1] / "tests" / "drone_client" / "fixtures" / "pave.bin"


def decode_rate(stream: bytes, repeats: int) -> float:
    """Frames per second of decode + RGB conversion, from the stream's first key frame."""
    reader = PaVEReader()
    reader.feed(stream)
    packets = list(reader.frames())
    n, t0 = 0, time.perf_counter()
    for _ in range(repeats):
        dec = H264Decoder()
        n += sum(1 for h, p in packets for pic in dec.decode(h, p) if to_rgb(pic, h) is not None)
    return n / (time.perf_counter() - t0)


def emulator_stream(frames: int = 150) -> bytes:
    cam, enc = RoomCamera(), PaVEEncoder()
    return b"".join(p for i in range(frames) for p in enc.encode(cam.render(2.0 + 0.01 * i, 3.0, 1.0, 2.0 * i), i))


class Server:
    """The server's side of the bus, enough to step a vehicle and watch its telemetry."""

    def __init__(self, session: zenoh.Session, bus: BusSettings):
        k = bus.keys
        self.obs: queue.Queue = queue.Queue()
        self.state = "unknown"
        self._subs = [session.declare_subscriber(k.obs(VID), lambda s: self.obs.put((time.time_ns(), s))),
                      session.declare_subscriber(k.telemetry(VID), self._telemetry)]
        self._cmd = session.declare_publisher(k.cmd(VID), congestion_control=zenoh.CongestionControl.BLOCK,
                                              express=True)
        self.session, self.keys, self.seq, self.token = session, k, 0, None

    def _telemetry(self, s) -> None:
        self.state = decode(s.payload.to_bytes(), s.attachment.to_bytes(), Telemetry).state.value

    def alive(self, on: bool) -> None:
        if on and self.token is None:
            self.token = self.session.liveliness().declare_token(self.keys.alive_server("bench"))
        elif not on and self.token is not None:
            self.token.undeclare()
            self.token = None

    def step(self, action: Action, timeout_s: float = 10.0) -> tuple[int, Observation]:
        self.seq += 1
        put(self._cmd, Command(vehicle=VID, seq=self.seq, action=action, t_send_ns=time.time_ns()))
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            t_recv, s = self.obs.get(timeout=left)
            obs = decode(s.payload.to_bytes(), s.attachment.to_bytes(), Observation)
            if obs.cmd_seq == self.seq:
                return t_recv, obs
        raise TimeoutError(f"no observation for {action.value}")


def _wait(pred, timeout_s: float) -> float | None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if pred():
            return time.monotonic() - t0
        time.sleep(0.01)
    return None


# Long on purpose: one benchmark scenario end to end (start, fly, cut the link, measure), in order.
def run(args) -> dict:
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    print("decoding ...", file=sys.stderr, flush=True)
    fps_emu = decode_rate(emulator_stream(), 3)
    fps_real = decode_rate(REAL_CAPTURE.read_bytes(), 20) if REAL_CAPTURE.is_file() else None
    rport = _free_port()
    bus = BusSettings(router=f"tcp/127.0.0.1:{rport}", prefix="bench-drone")
    nav_p, vid_p, at_p = _free_port(socket.SOCK_DGRAM), _free_port(), _free_port(socket.SOCK_DGRAM)
    ports = ["--navdata-port", str(nav_p), "--video-port", str(vid_p), "--at-port", str(at_p)]
    procs = [_spawn(log_dir, "router", "server", "router", "--listen", bus.router),
             _spawn(log_dir, "emulator", "drone_client.emulator", "--host", "127.0.0.1", "--stamp", *ports)]
    latencies, arrivals, misreads = [], [], 0
    try:
        time.sleep(1.0)
        procs.append(_spawn(log_dir, "drone", "drone_client", "--host", "127.0.0.1", *ports, "--router", bus.router,
                            "--prefix", bus.prefix, "--vehicle", VID))
        with open_session(bus) as session:
            srv = Server(session, bus)
            srv.alive(True)
            print("waiting for the drone ...", file=sys.stderr, flush=True)
            for _ in range(60):
                try:
                    srv.step(Action.observe, timeout_s=1.0)
                    break
                except (TimeoutError, queue.Empty):
                    continue
            srv.step(Action.forward)  # takes off first
            print(f"{args.frames} observations ...", file=sys.stderr, flush=True)
            for i in range(args.frames):
                action = Action.observe if i % 10 else (Action.left, Action.right)[i // 10 % 2]
                t_recv, obs = srv.step(action)
                t_cap = read_stamp(obs.frame, t_recv)
                if t_cap is None:
                    misreads += 1
                else:
                    latencies.append((t_recv - t_cap) / 1e6)
                    arrivals.append((obs.t_capture_ns - t_cap) / 1e6)  # what the bridge's stamp hides
            print("link loss: the server's token ...", file=sys.stderr, flush=True)
            srv.alive(False)
            server_loss = _wait(lambda: srv.state in ("landing", "landed"), 10.0)
            srv.alive(True)
            srv.step(Action.forward)
            print("link loss: the bridge dies ...", file=sys.stderr, flush=True)
            watcher = NavdataClient("127.0.0.1", nav_p).start()
            try:
                _wait(lambda: watcher.latest() is not None, 3.0)
                procs[2].send_signal(signal.SIGKILL)
                drone_loss = _wait(lambda: (n := watcher.latest()) is not None and n.demo is not None
                                   and n.demo.major in (CtrlState.TRANS_LANDING, CtrlState.LANDED), 10.0)
            finally:
                watcher.close()
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
    lat = np.asarray(latencies)
    return {
        "frame_latency_p50_ms": round(float(np.percentile(lat, 50)), 2),
        "frame_latency_p99_ms": round(float(np.percentile(lat, 99)), 2),
        "frame_latency_max_ms": round(float(lat.max()), 2),
        "capture_to_arrival_p50_ms": round(float(np.percentile(arrivals, 50)), 2),
        "decode_fps": round(fps_real or fps_emu, 1),
        "decode_source": "real capture pave.bin" if fps_real else "emulator stream",
        "decode_fps_emulator_stream": round(fps_emu, 1),
        "frames_measured": int(lat.size),
        "stamp_misreads": misreads,
        "server_loss_to_landing_s": None if server_loss is None else round(server_loss, 3),
        "client_loss_to_landing_s": None if drone_loss is None else round(drone_loss, 3),
        "com_watchdog_s": 2.0,
        "frame": "640x360 H.264 -> jpeg",
        "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.processor() or platform.platform()}",
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="navren bench drone", description="the drone client against the emulator: "
                                 "frame latency, decode rate, link-loss landings")
    ap.add_argument("--json", required=True, help="write the results here")
    ap.add_argument("--frames", type=int, default=200, help="observations to time")
    ap.add_argument("--log-dir", default=".navren/logs/bench-drone")
    args = ap.parse_args(argv)
    r = run(args)
    print(f"{'frame latency p50':<28}{r['frame_latency_p50_ms']:>10.1f} ms   (goal <= 50)")
    print(f"{'frame latency p99':<28}{r['frame_latency_p99_ms']:>10.1f} ms")
    print(f"{'decode (H.264 + RGB)':<28}{r['decode_fps']:>10.1f} fps   ({r['decode_source']})")
    print(f"{'server lost -> landing':<28}{r['server_loss_to_landing_s']!s:>10} s")
    print(f"{'client lost -> landing':<28}{r['client_loss_to_landing_s']!s:>10} s   (com watchdog 2 s)")
    print(f"{r['frames_measured']} frames, {r['stamp_misreads']} unreadable stamps; {r['machine']}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
