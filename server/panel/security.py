"""Who may change things: a bearer token when the panel is exposed, and no cross-origin writes;
and what may reach the app at all: a Host that names the panel, and bodies of a bounded size.

Closed CORS alone does not stop a foreign page from *sending* a simple POST to a panel on
loopback (it only hides the answer), so mutating calls also refuse a foreign Origin.
"""

import ipaddress
import json
import secrets
from dataclasses import dataclass, field
from urllib.parse import urlsplit

from fastapi import HTTPException, Request, WebSocket

from server.panel.settings import PanelSettings, is_loopback


@dataclass
class Guard:
    token: str | None  # None: no token needed (loopback and no token set)
    origins: list[str] = field(default_factory=list)
    generated: bool = False

    @classmethod
    def from_settings(cls, s: PanelSettings) -> "Guard":
        if s.token:
            return cls(s.token, list(s.cors_origins))
        if is_loopback(s.host):
            return cls(None, list(s.cors_origins))
        return cls(secrets.token_urlsafe(24), list(s.cors_origins), generated=True)

    def problem(self, headers, token: str | None) -> tuple[int, str] | None:
        """(status, reason) when a caller may not change anything, else None."""
        origin = headers.get("origin")
        if origin and origin not in self.origins and urlsplit(origin).netloc != headers.get("host"):
            return 403, f"cross-origin request from {origin} refused (allowed: same origin, {self.origins or 'no others'})"
        if self.token is None:
            return None
        if token is None:
            auth = headers.get("authorization", "")
            token = auth[7:] if auth.lower().startswith("bearer ") else None
        if token is None:
            return 401, "this panel is exposed: send 'Authorization: Bearer <token>' (printed at start, or NAVREN_PANEL_TOKEN)"
        if not secrets.compare_digest(token.encode(), self.token.encode()):
            return 401, "wrong bearer token"
        return None


def require_token(request: Request) -> None:
    """Dependency of every endpoint that creates, starts, stops or moves anything."""
    if bad := request.app.state.guard.problem(request.headers, None):
        raise HTTPException(bad[0], bad[1], headers={"WWW-Authenticate": "Bearer"} if bad[0] == 401 else None)


def websocket_problem(ws: WebSocket) -> tuple[int, str] | None:
    # Browsers cannot set headers on a WebSocket: the token may come as ?token=.
    return ws.app.state.guard.problem(ws.headers, ws.query_params.get("token"))


def host_allowed(host: str | None, bind: str, names: list[str]) -> bool:
    """A Host header naming this panel: loopback, the bound address (any IP when bound to all), or a
    configured name. Anything else is a page whose DNS name was rebound to this machine."""
    if not host:
        return False
    name = host.rsplit("]", 1)[0].lstrip("[") if host.startswith("[") else host.rsplit(":", 1)[0]
    name = name.lower()
    if name == "localhost" or name in (n.lower() for n in names):
        return True
    try:
        ip = ipaddress.ip_address(name)
    except ValueError:
        return name == bind.lower()
    return ip.is_loopback or bind in ("0.0.0.0", "::", "") or str(ip) == bind


class InputGuard:
    """ASGI middleware: a Host allow-list (DNS rebinding) and a cap on request bodies.

    The body is read here, up to `max_body` bytes, before any endpoint sees it, so that a
    30 MB upload is refused after 64 KB instead of being parsed.
    """

    def __init__(self, app, bind: str, names: list[str], max_body: int):
        self.app, self.bind, self.names, self.max_body = app, bind, names, max_body

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        host = dict(scope.get("headers") or []).get(b"host", b"").decode("latin-1")
        if not host_allowed(host, self.bind, self.names):
            why = (f"Host {host!r} is not this panel's (allowed: localhost, its address, and "
                   f"NAVREN_PANEL_ALLOWED_HOSTS {self.names or '(none)'})")
            if scope["type"] == "websocket":
                return await send({"type": "websocket.close", "code": 4403, "reason": why[:120]})
            return await _refuse(send, 403, why)
        if scope["type"] == "websocket":
            return await self.app(scope, receive, send)
        body, more = [], True
        size = 0
        while more:
            msg = await receive()
            if msg["type"] != "http.request":
                return  # the client went away
            size += len(msg.get("body", b""))
            if size > self.max_body:
                return await _refuse(send, 413, f"request body over {self.max_body} bytes")
            body.append(msg.get("body", b""))
            more = msg.get("more_body", False)
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": b"".join(body), "more_body": False}
            return await receive()  # later: the disconnect that streaming responses wait for

        return await self.app(scope, replay, send)


async def _refuse(send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
