"""`navren up --panel-host H --panel-port P` serves the panel beside router, server and sim."""

import signal
import subprocess
import sys

import httpx

from panel_util import wait_for
from server.procs import free_port


def test_up_serves_the_panel_beside_the_rest(tmp_path):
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
            assert c.post("/sessions", json={"vehicle": "sim0", "session": "beside"}).status_code == 201
            flight = wait_for(lambda: c.get("/vehicles/sim0").json()["flown_by"], 60, "up's own flight on the bus")
            r = c.post("/sessions/beside/start")
            assert r.status_code == 409 and f"flown by session {flight}" in r.json()["detail"]  # no second pilot
            assert httpx.get(f"http://127.0.0.1:{port}/", timeout=30).text.count("NAVREN panel") >= 1
    finally:
        up.send_signal(signal.SIGINT)
        out, err = up.communicate(timeout=60)
    assert f"panel on http://127.0.0.1:{port}/" in err
