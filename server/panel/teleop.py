"""Expert teleop over a WebSocket at /api/v1/sessions/{id}/teleop.

In: {"cmd": "forward"|"left"|"right"|"hover"|"takeoff"|"land"|"emergency"} or
{"cmd": "record", "on": true|false} or {"cmd": "episode"}; a bare word works too.
Out: an `ack` or an `error` per command, and the session's live events (`status`, ...),
so one connection is enough for a client's status line. A bad message gets an error and
the connection stays open.
"""

import asyncio
import json

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from server.panel.manager import PanelError
from server.panel.models import TeleopCommand
from server.panel.security import websocket_problem

router = APIRouter()


def parse(text: str) -> TeleopCommand:
    text = text.strip()
    raw = json.loads(text) if text.startswith("{") else {"cmd": text}
    return TeleopCommand.model_validate(raw)


@router.websocket("/sessions/{sid}/teleop")
async def teleop(ws: WebSocket, sid: str):
    await ws.accept()
    m, hub = ws.app.state.manager, ws.app.state.hub
    if bad := websocket_problem(ws):
        await ws.send_json({"type": "error", "status": bad[0], "error": bad[1]})
        await ws.close(code=4000 + bad[0], reason=bad[1][:120])
        return
    if sid not in m.sessions:
        reason = f"no session {sid!r}"
        await ws.send_json({"type": "error", "status": 404, "error": reason})
        await ws.close(code=4404, reason=reason[:120])
        return
    lock = asyncio.Lock()  # the reader's replies and the forwarded events share one socket

    async def send(msg: dict) -> None:
        async with lock:
            await ws.send_json(msg)

    with hub.subscribe(sid) as q:
        ps = m.sessions[sid]
        await send({"type": "state", **ps.summary()})
        if ps.last_event is not None:
            await send(ps.last_event)
        sender = asyncio.create_task(_forward(send, q))
        try:
            while True:
                text = await ws.receive_text()
                try:
                    cmd = parse(text)
                    reply = m.teleop(sid, cmd)  # only queues the command: never blocks
                except (json.JSONDecodeError, ValidationError) as e:
                    reply = {"type": "error", "status": 422, "error": _why(e), "received": text[:200]}
                except PanelError as e:
                    reply = {"type": "error", "status": e.status, "error": e.reason}
                await send(reply)
        except WebSocketDisconnect:
            pass
        finally:
            sender.cancel()


async def _forward(send, q: asyncio.Queue) -> None:
    try:
        while True:
            await send(await q.get())
    except (WebSocketDisconnect, RuntimeError):
        pass  # the client went away; the reader sees it too


def _why(e: Exception) -> str:
    if isinstance(e, ValidationError):
        err = e.errors()[0]
        field = ".".join(str(x) for x in err["loc"]) or "(message)"
        return f"{field}: {err['msg']}"
    return f"not JSON: {e}"
