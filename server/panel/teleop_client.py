"""`navren teleop --session ID [--panel URL]`: fly a panel session from a terminal (curses, no X).

Keys (LeRobot-style): arrows or WASD forward/left/right, space hover, t takeoff, l land,
e emergency (asks first), r recording on/off, n new episode, q quit. The status line is
fed by the same WebSocket; a dropped link is retried with backoff, and commands typed
while it is down are refused on screen, never queued to fire later.
"""

import curses
import json
import sys
import threading
from urllib.parse import quote

from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.sync.client import connect

KEYS = {curses.KEY_UP: "forward", ord("w"): "forward", curses.KEY_LEFT: "left", ord("a"): "left",
        curses.KEY_RIGHT: "right", ord("d"): "right", ord(" "): "hover", ord("t"): "takeoff", ord("l"): "land",
        ord("e"): "emergency", ord("r"): "record", ord("n"): "episode"}
FATAL = {4401, 4403, 4404}  # refused for good: wrong token, foreign origin, no such session
HELP = "arrows/WASD move  space hover  t takeoff  l land  e emergency  r record  n new episode  q quit"


def teleop_url(panel: str, session: str, token: str | None) -> str:
    base = panel.rstrip("/").replace("https://", "wss://", 1).replace("http://", "ws://", 1)
    return f"{base}/api/v1/sessions/{quote(session)}/teleop" + (f"?token={quote(token)}" if token else "")


class Link:
    """The WebSocket, kept up by a thread: the latest status and reply, reconnecting on loss."""

    def __init__(self, url: str):
        self.url, self.ws = url, None
        self.status: dict = {}
        self.note, self.alert, self.fatal, self.acks = "connecting…", "", None, 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        delay = 0.5
        while not self.stop.is_set():
            try:
                with connect(self.url, open_timeout=5, close_timeout=1) as ws:
                    self.ws, delay = ws, 0.5
                    self.note = "link up"
                    for raw in ws:
                        self._on(json.loads(raw))
            except ConnectionClosed as e:
                if e.rcvd is not None and e.rcvd.code in FATAL:
                    self.fatal = e.rcvd.reason or f"refused ({e.rcvd.code})"
                    return
            except (OSError, InvalidHandshake, InvalidURI, TimeoutError) as e:
                self.note = f"link down ({type(e).__name__}), retrying in {delay:.1f} s"
            self.ws = None
            if not self.note.startswith("link down"):
                self.note = f"link down, retrying in {delay:.1f} s"
            self.stop.wait(delay)
            delay = min(4.0, delay * 2)

    def _on(self, msg: dict) -> None:
        kind = msg.get("type")
        if kind == "status":
            self.status.update(msg)
        elif kind == "state":
            self.status.update({k: msg[k] for k in ("state", "phase", "recording") if k in msg})
        elif kind == "ack":
            self.status["recording"] = msg.get("recording")
            self.acks += 1
            self.note = f"#{self.acks} sent {msg['cmd']} (phase {msg.get('phase')})"
        elif kind == "error":
            self.note = f"refused: {msg.get('error')}"
        elif kind == "crash":
            self.alert = f"last crash: {msg.get('kind')} at step {msg.get('step')}"

    def send(self, cmd: str, on: bool | None = None) -> None:
        ws = self.ws
        if ws is None:
            self.note = f"link down: {cmd} not sent"
            return
        try:
            ws.send(json.dumps({"cmd": cmd} if on is None else {"cmd": cmd, "on": on}))
        except ConnectionClosed:
            self.note = f"link down: {cmd} not sent"

    def close(self) -> None:
        self.stop.set()
        if self.ws is not None:
            self.ws.close()


def status_line(s: dict, connected: bool) -> str:
    def f(k, d=3):
        v = s.get(k)
        return "–" if v is None else (f"{v:.{d}f}" if isinstance(v, float) else str(v))
    rec = {True: "REC on", False: "REC off"}.get(s.get("recording"), "REC ?")
    bat = "–" if s.get("battery_pct") is None else f"{s['battery_pct']:.0f}%"
    return (f"step {f('step')}  reward {f('reward')}  d_c {f('d_c')}  battery {bat}  {rec}  "
            f"phase {f('phase')}  {'link up' if connected else 'LINK DOWN'}")


def _ui(scr, link: Link, session: str) -> int:
    curses.curs_set(0)
    scr.timeout(100)
    confirm = False
    while link.fatal is None:
        scr.erase()
        w = max(10, scr.getmaxyx()[1] - 1)
        scr.addnstr(0, 0, f"navren teleop · session {session}", w, curses.A_BOLD)
        scr.addnstr(1, 0, HELP, w)
        scr.addnstr(3, 0, status_line(link.status, link.ws is not None), w, curses.A_REVERSE)
        scr.addnstr(4, 0, "EMERGENCY: cut the motors? y/N" if confirm else link.note, w)
        scr.addnstr(5, 0, link.alert, w)
        scr.refresh()
        key = scr.getch()
        if key == -1:
            continue
        if confirm:
            confirm = False
            if key in (ord("y"), ord("Y")):
                link.send("emergency")
            else:
                link.note = "emergency cancelled"
        elif key == ord("q"):
            return 0
        elif KEYS.get(key) == "emergency":
            confirm = True
        elif KEYS.get(key) == "record":
            link.send("record", not link.status.get("recording", True))
        elif key in KEYS:
            link.send(KEYS[key])
    return 2


def run_teleop(panel: str, session: str, token: str | None = None) -> int:
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        print("navren teleop: needs a terminal (run it in a shell, ssh or tmux)", file=sys.stderr)
        return 2
    link = Link(teleop_url(panel, session, token))
    try:
        rc = curses.wrapper(_ui, link, session)
    finally:
        link.close()
    if link.fatal:
        print(f"navren teleop: {link.fatal}")
    return rc
