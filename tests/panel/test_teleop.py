"""Expert teleop: the WebSocket and the terminal client move the sim vehicle and record D_E."""

import json
import os
import re
import sqlite3
import subprocess
import sys
import time

import pexpect
import pyte
from websockets.sync.client import connect
import pytest

from panel_util import new_session, reset_sim, stop_and_delete, wait_for

pytestmark = [pytest.mark.process, pytest.mark.bus]  # the panel stack, and the keyboard client in a pty


def ws_url(stack, sid, token=None):
    return stack.url.replace("http://", "ws://") + f"/api/v1/sessions/{sid}/teleop" + (f"?token={token}" if token else "")


def recv_until(ws, pred, n=200):
    for _ in range(n):
        msg = json.loads(ws.recv(timeout=30))
        if pred(msg):
            return msg
    raise AssertionError("no matching message")


def expert_rows(stack, sid):
    db = sqlite3.connect(stack.data / "replay.sqlite")
    try:
        return db.execute("SELECT action, reward FROM transitions WHERE session=? AND expert=1 AND aggregated=0",
                          (sid,)).fetchall()
    finally:
        db.close()


def test_websocket_teleop_moves_the_vehicle_and_records_expert_transitions(stack):
    with stack.client() as c:
        reset_sim(stack)
        new_session(c, session="tele", expert_source="teleop", n_expert=50)
        assert c.post("/sessions/tele/start").status_code == 200
        with connect(ws_url(stack, "tele")) as ws:
            assert json.loads(ws.recv(timeout=10))["type"] == "state"
            ws.send("hover")  # a bare word works; controls are never stored
            first = recv_until(ws, lambda m: m["type"] == "status" and m["action"] == "hover")
            x0 = first["pose"]["x"]
            for cmd in ("forward", "forward", "left", "right", "forward"):
                ws.send(json.dumps({"cmd": cmd}))
                assert recv_until(ws, lambda m: m["type"] in ("ack", "error"))["type"] == "ack"
            last = recv_until(ws, lambda m: m["type"] == "status" and m["expert_points"] == 5)
            assert last["pose"]["x"] > x0 + 0.5  # three forwards of 0.25 m along the hallway
            assert last["phase"] == "expert" and last["recording"] is True
            rows = expert_rows(stack, "tele")
            assert [a for a, _ in rows] == [0, 0, 1, 2, 0] and all(-1.0 <= r <= 1.0 for _, r in rows)

            ws.send(json.dumps({"cmd": "record", "on": False}))
            assert recv_until(ws, lambda m: m["type"] == "ack")["recording"] is False
            ws.send("forward")
            moved = recv_until(ws, lambda m: m["type"] == "status" and m["action"] == "forward")
            assert moved["pose"]["x"] > last["pose"]["x"] and len(expert_rows(stack, "tele")) == 5
            ws.send(json.dumps({"cmd": "record", "on": True}))
            ws.send("episode")
            recv_until(ws, lambda m: m["type"] == "ack" and m["cmd"] == "episode")
            ws.send("forward")
            recv_until(ws, lambda m: m["type"] == "episode")  # the closed episode, before the next move

            for bad, why in (("{oops", "not JSON"), ('{"cmd": "backflip"}', "cmd"), ('{"cmd": "record", "on": 3}', "on"),
                             (b"\x00binary", "binary frame"), ("{" + '"a":[' * 5000 + "]" * 5000 + "}", "at most 4096"),
                             ('{"cmd":' + "[" * 1500 + "]" * 1500 + "}", "nested too deep")):
                ws.send(bad)
                err = recv_until(ws, lambda m: m["type"] == "error")
                assert err["status"] == 422 and why in err["error"], err
            ws.send("hover")
            assert recv_until(ws, lambda m: m["type"] in ("ack", "error"))["type"] == "ack"  # still open
        stop_and_delete(c, "tele")


def test_teleop_refuses_moves_while_the_scripted_expert_flies(stack):
    with stack.client() as c:
        new_session(c, session="scripted", n_expert=5000)
        with connect(ws_url(stack, "scripted")) as ws:
            ws.recv(timeout=10)
            ws.send("forward")
            err = recv_until(ws, lambda m: m["type"] == "error")
            assert err["status"] == 409 and "start it first" in err["error"]
            assert c.post("/sessions/scripted/start").status_code == 200
            ws.send("forward")
            err = recv_until(ws, lambda m: m["type"] == "error")
            assert err["status"] == 409 and "teleop" in err["error"]
        with connect(ws_url(stack, "ghost")) as ws:
            err = json.loads(ws.recv(timeout=10))
            assert err["status"] == 404 and "ghost" in err["error"]
        stop_and_delete(c, "scripted")


class Terminal:
    """The client's screen as a user sees it: its pty output fed to a terminal emulator."""

    def __init__(self, child, cols=140, rows=24):
        self.child, self.screen = child, pyte.Screen(cols, rows)
        self.stream = pyte.ByteStream(self.screen)

    def expect(self, pattern, timeout_s=30.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            text = "\n".join(self.screen.display)
            if re.search(pattern, text):
                return text
            try:
                self.stream.feed(self.child.read_nonblocking(4096, timeout=0.2))
            except pexpect.TIMEOUT:
                pass
        raise AssertionError(f"{pattern!r} not on screen:\n" + "\n".join(self.screen.display))


def test_keyboard_client_in_a_pty_moves_the_vehicle(stack):
    with stack.client() as c:
        reset_sim(stack)
        new_session(c, session="keys", expert_source="teleop", n_expert=50)
        assert c.post("/sessions/keys/start").status_code == 200
        child = pexpect.spawn(sys.executable, ["-m", "server", "teleop", "--session", "keys", "--panel", stack.url],
                              env={**os.environ, "TERM": "xterm"}, dimensions=(24, 140), timeout=30)
        term = Terminal(child)
        try:
            term.expect("link up")
            child.send("w")
            term.expect("#1 sent forward")
            child.send("w")
            term.expect("#2 sent forward")
            child.send("\x1bOD")  # arrow left, as xterm sends it in keypad mode
            term.expect("#3 sent left")
            wait_for(lambda: c.get("/sessions/keys").json()["expert_points"] == 3, 30, "three expert points")
            term.expect(r"step \d+ +reward -?\d.*REC on")
            child.send("e")
            term.expect("cut the motors")
            child.send("n")
            term.expect("emergency cancelled")
            child.send("r")
            term.expect("REC off")
            child.send("w")
            term.expect("#5 sent forward")
            child.send("q")
            child.expect(pexpect.EOF)
        finally:
            child.close()
        assert child.exitstatus == 0
        assert [a for a, _ in expert_rows(stack, "keys")] == [0, 0, 1]  # the last forward was not recorded
        stop_and_delete(c, "keys")


def test_keyboard_client_says_why_it_was_refused(stack):
    child = pexpect.spawn(sys.executable, ["-m", "server", "teleop", "--session", "ghost", "--panel", stack.url],
                          env={**os.environ, "TERM": "xterm"}, dimensions=(24, 140), timeout=30)
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 2 and b"no session 'ghost'" in child.before
    r = subprocess.run([sys.executable, "-m", "server", "teleop", "--session", "x"], stdin=subprocess.DEVNULL,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "needs a terminal" in r.stderr
