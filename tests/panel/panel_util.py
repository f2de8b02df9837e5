"""Helpers of the panel tests: the real stack's handle, panel processes, sessions, events."""

import json
import os
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import httpx

from protocol.bus import BusSettings, open_session
from server.runtime.link import reset_vehicle
from navren_testing import wait_until
from server.runtime.procs import free_port, spawn, wait_port

PREFIX = "tpanel"
ARTIFACTS = Path(os.environ.get("NAVREN_TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / ".navren" / "test-artifacts"))


@dataclass
class Stack:
    router: str
    url: str  # the panel, http://127.0.0.1:PORT
    data: Path
    logs: Path

    @property
    def api(self) -> str:
        return self.url + "/api/v1"

    def client(self, **kw) -> httpx.Client:
        return httpx.Client(base_url=self.api, timeout=60.0, **kw)


def start_panel(router: str, data: Path, log: Path, *extra: str) -> tuple[subprocess.Popen, int]:
    port = free_port()
    proc = spawn("server", "panel", "--router", router, "--prefix", PREFIX, "--port", str(port),
                 "--data-dir", str(data), *extra, log_path=log)
    wait_port("127.0.0.1", port, timeout_s=60, proc=proc)
    return proc, port


def wait_for(pred, timeout_s=30.0, what="condition"):
    return wait_until(pred, timeout_s, what, poll_s=0.1)


def reset_sim(stack: Stack, start: int = 0) -> None:
    """Puts the sim vehicle back at an arena start, so a test does not begin against a wall."""
    with open_session(BusSettings(router=stack.router, prefix=PREFIX)) as zs:
        reset_vehicle(zs, BusSettings(router=stack.router, prefix=PREFIX), "sim0", start=start)


def new_session(c: httpx.Client, **body) -> dict:
    r = c.post("/sessions", json={"vehicle": "sim0", **body})
    assert r.status_code == 201, r.text
    return r.json()


def stop_and_delete(c: httpx.Client, sid: str) -> None:
    if c.get(f"/sessions/{sid}").json()["running"]:
        assert c.post(f"/sessions/{sid}/stop").status_code == 200
    assert c.delete(f"/sessions/{sid}").status_code == 204


def sse(c: httpx.Client, sid: str, n_status: int, timeout_s: float = 60.0) -> list[tuple[str, dict]]:
    """Reads the session's event stream until n_status `status` events have arrived."""
    out, event, deadline = [], None, time.monotonic() + timeout_s
    with c.stream("GET", f"/sessions/{sid}/events", timeout=timeout_s) as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("event:"):
                event = line[6:].strip()
            elif line.startswith("data:"):
                out.append((event, json.loads(line[5:])))
                if sum(e == "status" for e, _ in out) >= n_status:
                    return out
            if time.monotonic() > deadline:
                break
    raise AssertionError(f"only {out[-3:]} after {timeout_s} s")
