"""Hostile and broken messages against real router, sim and server processes on loopback.

One message must never end a process: the sim keeps answering, the server keeps flying, and
what they refused is counted by reason. Thousands of hostile frames leave the server's memory
where it was.
"""

import json
import signal

import cv2
import numpy as np
import pytest
import zenoh

from protocol import Command, Observation, Pose, ResetRequest, encode
from protocol.bus import BusSettings, open_session
from server.runtime.link import query_info
from navren_testing import start, wait_until
from server.runtime.procs import stop_all

pytestmark = [pytest.mark.process, pytest.mark.bus]  # router, sim and server processes

PREFIX = "hostile"
DEEP = b"[" * 30_000 + b"]" * 30_000  # past the JSON parser's recursion limit, under the header cap




def rss_mb(pid: int, field: str = "VmRSS") -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no {field} for {pid}")



def hostile_observations(w: int, h: int) -> list[tuple[bytes, bytes]]:
    """Each kind of bad frame the server must refuse: bombs, lies, strangers, floods."""
    def obs(**kw):
        fields = dict(vehicle="sim0", seq=1, cmd_seq=10**9, t_capture_ns=1, width=w, height=h,
                      frame=np.zeros((h, w, 3), np.uint8), depth=np.ones((h, w), np.float32))
        fields.update(kw)
        return Observation(**fields)

    out = [encode(obs())]  # valid, but it answers no command: unrequested
    out.append(encode(obs(vehicle="intruder")))  # someone else's frame on sim0's key
    p, a = encode(obs())
    header = json.loads(a)
    big = cv2.imencode(".jpg", np.zeros((4000, 4000, 3), np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 5])[1].tobytes()
    header["parts"][0]["length"] = len(big)  # an 8000-pixel-class JPEG in a frame that says w x h
    out.append((big + p[len(p) - header["parts"][1]["length"]:], json.dumps(header).encode()))
    bomb = cv2.imencode(".png", np.zeros((8000, 8000), np.uint16))[1].tobytes()
    header = json.loads(a)
    header["parts"][1]["length"] = len(bomb)  # a depth PNG that unpacks to 128 MB
    out.append((p[:header["parts"][0]["length"]] + bomb, json.dumps(header).encode()))
    big_obs = obs(width=w * 4, height=h * 4, frame=np.zeros((h * 4, w * 4, 3), np.uint8),
                  depth=np.ones((h * 4, w * 4), np.float32))
    out.append(encode(big_obs))  # consistent, but not this camera's size
    out += [(b"", DEEP), (b"\x00garbage", b"{}"), (b"x", None)]
    return out


def test_hostile_messages_end_no_process_and_leave_memory_bounded(router, tmp_path):
    bus = BusSettings(router=router, prefix=PREFIX)
    k = bus.keys
    sim = start(tmp_path, "sim", "sim_client", "--arena", "hallway", "--router", router, "--prefix", PREFIX,
                "--no-noise")
    summary = tmp_path / "summary.json"
    server = start(tmp_path, "server", "server", "server", "--router", router, "--prefix", PREFIX, "--policy", "sl",
                   "--depth", "oracle", "--steps", "100000", "--summary-json", str(summary))
    seen = []
    try:
        with open_session(bus) as zs:
            sub = zs.declare_subscriber(k.obs("sim0"), lambda s: seen.append(1))
            wait_until(lambda: len(seen) > 20, 60, "the server flying")
            info = query_info(zs, bus, "sim0")
            rss0 = rss_mb(server.pid)

            # The sim: a nested header, a stranger's command, an off-arena reset.
            cmd = zs.declare_publisher(k.cmd("sim0"))
            # A fresh publisher drops what it puts until it learns of a subscriber: wait for the sim's.
            wait_until(lambda: cmd.matching_status.matching, 10, "the sim's command subscriber")
            cmd.put(b"", attachment=DEEP)
            p, a = encode(Command(vehicle="sim1", seq=1, action="forward"))
            cmd.put(p, attachment=a)
            p, a = encode(ResetRequest(pose=Pose(x=1e4, y=1e4, z=1.0, yaw_deg=0.0)))
            replies = list(zs.get(k.sim_reset("sim0"), payload=p, attachment=a, timeout=5.0))
            assert replies and replies[0].err is not None
            assert "off arena 'hallway'" in replies[0].err.payload.to_string()
            replies = list(zs.get(k.sim_reset("sim0"), payload=b"", attachment=DEEP, timeout=5.0))
            assert replies and "nested too deep" in replies[0].err.payload.to_string()

            # The server: 10 000 hostile frames, every kind, as fast as the bus takes them.
            pub = zs.declare_publisher(k.obs("sim0"), congestion_control=zenoh.CongestionControl.BLOCK)  # all arrive
            kinds = hostile_observations(info.camera_width, info.camera_height)
            for i in range(10_000):
                payload, att = kinds[i % len(kinds)]
                pub.put(payload, attachment=att) if att is not None else pub.put(payload)
            n = len(seen)
            wait_until(lambda: len(seen) > n + 50, 60, "the server flying on after the flood")
            assert query_info(zs, bus, "sim0").arena == "hallway"  # the sim answers too
            peak = rss_mb(server.pid, "VmHWM")
            sub.undeclare()
        server.send_signal(signal.SIGTERM)
        assert server.wait(30) == 0, (tmp_path / "server.log").read_text()[-3000:]
        assert sim.poll() is None, (tmp_path / "sim.log").read_text()[-3000:]
    finally:
        stop_all([server, sim])
    by_reason = json.loads(summary.read_text())["rejects_by_reason"]
    print(f"server RSS {rss0:.0f} MB before the flood, peak {peak:.0f} MB; refused by reason: {by_reason}")
    assert {"unrequested", "value", "image", "header", "version", "overflow"} <= set(by_reason), by_reason
    assert by_reason.get("internal", 0) == 0, by_reason
    assert sum(by_reason.values()) >= 9_900, by_reason  # each decoded and refused, or dropped by the full inbox
    assert peak - rss0 <= 50, f"server grew from {rss0:.0f} MB to a peak of {peak:.0f} MB"
    sim_log = (tmp_path / "sim.log").read_text()
    assert "nested too deep" in sim_log and "for vehicle 'sim1'" in sim_log and "Traceback" not in sim_log
    assert "Traceback" not in (tmp_path / "server.log").read_text()
