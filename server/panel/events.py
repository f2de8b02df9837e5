"""Live events: session threads publish, each SSE or WebSocket client reads its own queue.

A session thread never waits on a browser: events cross into the event loop with
call_soon_threadsafe, and a client that falls behind loses its oldest events.
"""

import asyncio
import time
from contextlib import contextmanager

import numpy as np

from protocol import SessionStatus

QUEUE = 256


class EventHub:
    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.loop = loop
        self._subs: dict[str, set[asyncio.Queue]] = {}

    def publish(self, sid: str, event: dict) -> None:
        """From any thread."""
        if not self.loop.is_closed():
            self.loop.call_soon_threadsafe(self._fanout, sid, event)

    def _fanout(self, sid: str, event: dict) -> None:
        for q in self._subs.get(sid, ()):
            if q.full():
                q.get_nowait()
            q.put_nowait(event)

    @contextmanager
    def subscribe(self, sid: str):
        q: asyncio.Queue = asyncio.Queue(QUEUE)
        self._subs.setdefault(sid, set()).add(q)
        try:
            yield q
        finally:
            self._subs[sid].discard(q)


def window_boxes(windows, shape) -> dict:
    """The reward's three depth windows as [x0, y0, x1, y1] fractions of the frame."""
    h, w = shape
    out = {}
    for name, (rows, cols) in zip(("left", "centre", "right"), windows):
        out[name] = [cols.start / w, rows.start / h, cols.stop / w, rows.stop / h]
    return out


def status_event(status: SessionStatus, pose, boxes: dict | None, extra: dict) -> dict:
    """One `status` event: the bus SessionStatus plus what only the server process knows."""
    ev = {"type": "status", "t_ns": time.time_ns(), **status.model_dump(mode="json", exclude={"v"})}
    ev["epsilon"] = status.p_greedy  # the paper's ε: probability of the greedy action (§IV-G)
    ev["pose"] = None if pose is None else {"x": pose.x, "y": pose.y, "yaw_deg": pose.yaw_deg}
    ev["windows"] = boxes
    ev.update(extra)
    return ev


def episode_stats(records) -> list[dict]:
    """Per-episode reward, loss and distance from a session's metrics records (step, episode)."""
    out, losses = [], []
    for rec in records:
        if rec.get("event") == "step" and rec.get("loss") is not None:
            losses.append(rec["loss"])
        elif rec.get("event") == "episode":
            out.append(episode_event(rec, losses))
            losses = []
    return out


def episode_event(rec: dict, losses: list[float]) -> dict:
    return {"type": "episode", "episode": rec["episode"], "return": rec["return"], "length": rec["length"],
            "distance_m": rec["distance_m"], "phase": rec["phase"],
            "loss": float(np.mean(losses)) if losses else None}
