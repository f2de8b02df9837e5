"""Exposed panels want the bearer token for anything that changes or moves; CORS stays closed."""

import json
import re
import socket

import httpx
from websockets.sync.client import connect
import pytest

from panel_util import start_panel, stop_and_delete, wait_for
from server.runtime.procs import stop_all

pytestmark = [pytest.mark.process, pytest.mark.bus]  # the panel stack, and panels of their own


def test_exposed_panel_generates_a_token_and_refuses_calls_without_it(stack):
    log = stack.logs / "panel-exposed.log"
    proc, port = start_panel(stack.router, stack.logs / "data-exposed", log, "--host", "0.0.0.0")
    try:
        token = wait_for(lambda: re.search(r"Bearer (\S+)'", log.read_text()), 30, "the printed token").group(1)
        api = f"http://127.0.0.1:{port}/api/v1"
        with httpx.Client(base_url=api, timeout=60) as c:
            assert c.get("/health").json()["token_required"] is True  # reading needs no token
            wait_for(lambda: c.get("/vehicles").json(), 30, "the vehicle")
            body = {"vehicle": "sim0", "session": "guarded", "n_expert": 5000}
            r = c.post("/sessions", json=body)
            assert r.status_code == 401 and "Bearer" in r.json()["detail"] and r.headers["www-authenticate"] == "Bearer"
            r = c.post("/sessions", json=body, headers={"Authorization": "Bearer wrong-token"})
            assert r.status_code == 401 and "wrong" in r.json()["detail"]
            auth = {"Authorization": f"Bearer {token}"}
            assert c.post("/sessions", json=body, headers=auth).status_code == 201
            for method, path in (("POST", "/sessions/guarded/start"), ("POST", "/sessions/guarded/stop"),
                                 ("DELETE", "/sessions/guarded"), ("GET", "/datasets/guarded/export")):
                assert c.request(method, path).status_code == 401, path
            url = f"ws://127.0.0.1:{port}/api/v1/sessions/guarded/teleop"
            with connect(url) as ws:
                msg = json.loads(ws.recv(timeout=10))
                assert msg["type"] == "error" and msg["status"] == 401
            with connect(url + f"?token={token}") as ws:
                assert json.loads(ws.recv(timeout=10))["type"] == "state"
            assert c.delete("/sessions/guarded", headers=auth).status_code == 204
    finally:
        stop_all([proc])


def test_loopback_panel_refuses_foreign_origins_and_sends_no_cors_headers(stack):
    evil = {"Origin": "http://evil.example"}
    with stack.client() as c:
        r = c.post("/sessions", json={"vehicle": "sim0", "session": "csrf"}, headers=evil)
        assert r.status_code == 403 and "evil.example" in r.json()["detail"]
        assert c.get("/sessions/csrf").status_code == 404
        same = {"Origin": stack.url}
        assert c.post("/sessions", json={"vehicle": "sim0", "session": "csrf"}, headers=same).status_code == 201
        r = c.options("/sessions", headers={**evil, "Access-Control-Request-Method": "POST"})
        assert "access-control-allow-origin" not in r.headers
        assert "access-control-allow-origin" not in c.get("/health", headers=evil).headers
        ws_url = stack.url.replace("http://", "ws://") + "/api/v1/sessions/csrf/teleop"
        with connect(ws_url, origin="http://evil.example") as ws:
            assert json.loads(ws.recv(timeout=10))["status"] == 403
        stop_and_delete(c, "csrf")


def test_dns_rebinding_oversize_bodies_and_dotted_ids_are_refused(stack):
    with stack.client() as c:
        # A page on evil.example whose name now resolves to 127.0.0.1: its Origin matches its Host.
        evil = {"Host": "evil.example:8000", "Origin": "http://evil.example:8000"}
        r = c.post("/sessions", json={"vehicle": "sim0", "session": "rebound"}, headers=evil)
        assert r.status_code == 403 and "evil.example" in r.json()["detail"]
        assert c.get("/sessions", headers={"Host": "evil.example"}).status_code == 403  # reads too
        assert c.get("/health", headers={"Host": "localhost:1234"}).status_code == 200
        host, port = stack.url.removeprefix("http://").split(":")
        with socket.create_connection((host, int(port)), timeout=10) as sock:  # a WebSocket handshake by hand
            sock.sendall(b"GET /api/v1/sessions/x/teleop HTTP/1.1\r\nHost: evil.example\r\nUpgrade: websocket\r\n"
                         b"Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                         b"Sec-WebSocket-Version: 13\r\n\r\n")
            assert sock.recv(4096).split(b"\r\n")[0].split()[1] == b"403"
        # A 30 MB body is refused after 64 KB, unparsed; the panel goes on.
        r = c.post("/sessions", content=b'{"vehicle": "' + b"x" * 30_000_000 + b'"}',
                   headers={"Content-Type": "application/json"})
        assert r.status_code == 413 and "65536" in r.json()["detail"]
        for sid in (".", "..", ".hidden", "a/b"):
            r = c.post("/sessions", json={"vehicle": "sim0", "session": sid})
            assert r.status_code == 422 and "session" in r.json()["detail"], sid
        assert c.get("/health").status_code == 200
