"""Server ↔ router ↔ drone bridge ↔ emulator, each its own process on loopback."""

import json

import pytest

from protocol import Telemetry, VehicleInfo, decode
from protocol.bus import BusSettings, open_session

from helpers import wait_until
from navren_testing import free_port, free_udp_port, start, stop

pytestmark = [pytest.mark.process, pytest.mark.bus]  # router, emulator, bridge and server processes

PREFIX = "dtest"


def test_scripted_session_over_the_bus_then_landing_on_server_loss(tmp_path):
    rport = free_port()
    router = f"tcp/127.0.0.1:{rport}"
    ports = ["--navdata-port", str(free_udp_port()), "--video-port", str(free_port()),
             "--at-port", str(free_udp_port())]
    procs = [start(tmp_path, "router", "server", "router", "--listen", router)]
    try:
        procs.append(start(tmp_path, "emulator", "drone_client.emulator", "--takeoff-s", "0.5", *ports))
        procs.append(start(tmp_path, "drone", "drone_client", "--host", "127.0.0.1", *ports, "--router", router,
                           "--prefix", PREFIX, "--settle-s", "0.1", "--euler-max-deg", "20",
                           "--control-yaw-deg", "200"))
        bus = BusSettings(router=router, prefix=PREFIX)
        states = []
        with open_session(bus) as session:
            sub = session.declare_subscriber(bus.keys.telemetry("drone0"), lambda s: states.append(
                decode(s.payload.to_bytes(), s.attachment.to_bytes(), Telemetry)))
            summary = tmp_path / "summary.json"
            server = start(tmp_path, "server", "server", "server", "--router", router, "--prefix", PREFIX,
                           "--policy", "expert", "--depth", "learned", "--steps", "20",
                           "--summary-json", str(summary))
            procs.append(server)
            assert server.wait(120) == 0, (tmp_path / "server.log").read_text()[-3000:]
            info = None
            for reply in session.get(bus.keys.info("drone0"), timeout=5.0):
                info = decode(reply.ok.payload.to_bytes(), reply.ok.attachment.to_bytes(), VehicleInfo)
            # The server is gone, its liveliness token with it: the bridge lands the drone.
            wait_until(lambda: states and states[-1].state.value in ("landing", "landed"), 10.0, "a landing")
            sub.undeclare()
        result = json.loads(summary.read_text())
        assert result["steps"] == 20 and result["rejects"] == 0 and result["depth_estimator"] == "learned"
        assert info.kind == "ardrone" and (info.camera_width, info.camera_height) == (640, 360)
        assert info.arena is None and 80 < info.hfov_deg < 90
        flown = [t.state.value for t in states]
        assert "hovering" in flown or "flying" in flown
        steps = [json.loads(line[line.index("{"):]) for line in (tmp_path / "server.log").read_text().splitlines()
                 if '"event": "step"' in line]
        assert [s["step"] for s in steps] == list(range(1, 21))
        drone_log = (tmp_path / "drone.log").read_text()
        assert drone_log.count(" reached (") >= 15, drone_log[-2000:]  # closed-loop primitives ran
        assert "landing: the server's liveliness token vanished" in drone_log
        assert "rejected" not in (tmp_path / "emulator.log").read_text()
    finally:
        stop(procs)
