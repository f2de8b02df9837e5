"""Who may change things: a bearer token when the panel is exposed, and no cross-origin writes.

Closed CORS alone does not stop a foreign page from *sending* a simple POST to a panel on
loopback (it only hides the answer), so mutating calls also refuse a foreign Origin.
"""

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
