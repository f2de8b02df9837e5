"""`navren up --panel-host H --panel-port P`: the panel beside router and sim, and the vehicle is
the panel's (issue 20, item 4: no flight of up's own holds it)."""

import signal
import subprocess
import sys

import httpx
import pytest

from panel_util import wait_for
from server.runtime.procs import free_port

pytestmark = [pytest.mark.process, pytest.mark.bus]  # navren up with its panel


def test_up_with_the_panel_leaves_the_vehicle_to_a_panel_session(tmp_path):
    port = free_port()
    up = subprocess.Popen([sys.executable, "-m", "server", "up", "--router", f"tcp/127.0.0.1:{free_port()}",
                           "--panel-host", "127.0.0.1", "--panel-port", str(port), "--log-dir", str(tmp_path / "logs")],
                          cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}/api/v1", timeout=30) as c:
            def vehicles():
                try:
                    return c.get("/vehicles").json()
                except httpx.TransportError:
                    return None
            (v,) = wait_for(vehicles, 90, "the panel and its vehicle")
            assert v["id"] == "sim0" and v["info"]["arena"] == "hallway"
            assert c.get("/vehicles/sim0").json()["flown_by"] is None
            body = {"vehicle": "sim0", "session": "beside", "depth_estimator": "oracle", "n_expert": 20, "n_online": 20}
            assert c.post("/sessions", json=body).status_code == 201
            r = c.post("/sessions/beside/start")
            assert r.status_code == 200, r.text
            wait_for(lambda: c.get("/sessions/beside").json()["step"] > 0 or None, 90, "the panel's session flying")
            assert c.get("/vehicles/sim0").json()["flown_by"] == "beside"
            c.post("/sessions/beside/stop")
            assert httpx.get(f"http://127.0.0.1:{port}/", timeout=30).text.count("NAVREN panel") >= 1
    finally:
        up.send_signal(signal.SIGINT)
        out, err = up.communicate(timeout=60)
    assert f"panel on http://127.0.0.1:{port}/" in err and "the panel and sim" in err
    assert up.returncode == 0


def test_up_with_the_panel_refuses_a_command_line_pilot(tmp_path):
    r = subprocess.run([sys.executable, "-m", "server", "up", "--panel-port", str(free_port()), "--steps", "10",
                        "--log-dir", str(tmp_path / "logs")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--steps: with the panel up, the panel flies the vehicle" in r.stderr
