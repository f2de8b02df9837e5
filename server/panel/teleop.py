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


MAX_MESSAGE = 4096  # a command is a few dozen bytes


class BadCommand(ValueError):
    pass


def parse(text: str) -> TeleopCommand:
    """The command in one text message; BadCommand naming what is wrong with it."""
    if len(text) > MAX_MESSAGE:
        raise BadCommand(f"message of {len(text)} characters, a command has at most {MAX_MESSAGE}")
    text = text.strip()
    try:
        raw = json.loads(text) if text.startswith("{") else {"cmd": text}
    except json.JSONDecodeError as e:
        raise BadCommand(f"not JSON: {e}") from None
    except RecursionError:
        raise BadCommand("not a command: JSON nested too deep") from None
    try:
        return TeleopCommand.model_validate(raw)
    except ValidationError as e:
        err = e.errors()[0]
        field = ".".join(str(x) for x in err["loc"]) or "(message)"
        raise BadCommand(f"{field}: {err['msg']}") from None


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
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                text = msg.get("text")
                try:
                    if text is None:
                        raise BadCommand("a binary frame is not a command: send text (JSON or a bare word)")
                    reply = m.teleop(sid, parse(text))  # only queues the command: never blocks
                except BadCommand as e:
                    reply = {"type": "error", "status": 422, "error": str(e), "received": (text or "")[:200]}
                except PanelError as e:
                    reply = {"type": "error", "status": e.status, "error": e.reason}
                await send(reply)
        except (WebSocketDisconnect, RuntimeError):
            pass  # the client went away mid-reply
        finally:
            sender.cancel()


async def _forward(send, q: asyncio.Queue) -> None:
    try:
        while True:
            await send(await q.get())
    except (WebSocketDisconnect, RuntimeError):
        pass  # the client went away; the reader sees it too
