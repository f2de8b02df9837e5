"""REST under /api/v1: health, vehicles, sessions (CRUD, start, stop), live views, datasets."""

import json
import tempfile
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Depends, Path as PathParam, Query, Request, Response
from fastapi.responses import FileResponse
from fastapi.sse import EventSourceResponse, ServerSentEvent
from starlette.background import BackgroundTask

from protocol import PROTOCOL_VERSION
from server.panel.manager import PanelError, PanelSession, SessionManager
from server.panel.models import ID, CreateSession
from server.panel.security import require_token
from server.runtime.link import FlightError, query_arena
from server.runtime.session_config import SessionConfig

router = APIRouter()
Id = Annotated[str, PathParam(pattern=ID, max_length=64)]
Guarded = [Depends(require_token)]
NO_CACHE = {"Cache-Control": "no-store"}


def manager(request: Request) -> SessionManager:
    return request.app.state.manager


Manager = Annotated[SessionManager, Depends(manager)]


def session(sid: Id, m: Manager) -> PanelSession:
    return m.get(sid)


Session = Annotated[PanelSession, Depends(session)]


@router.get("/health")
def health(request: Request, m: Manager) -> dict:
    s = request.app.state
    return {"ok": True, "protocol": PROTOCOL_VERSION, "router": s.bus.router, "prefix": s.bus.prefix,
            "vehicles": len(s.directory.alive()), "sessions": len(m.sessions), "token_required": s.guard.token is not None}


def _with_budget(v: dict) -> dict:
    """A vehicle as the directory describes it, with the budgets a new session gets by default."""
    cfg = SessionConfig(arena=(v.get("info") or {}).get("arena"))
    return {**v, "budget": {"n_expert": cfg.n_expert, "n_online": cfg.n_online, "m_pretrain": cfg.m_pretrain}}


@router.get("/vehicles")
def vehicles(request: Request) -> list[dict]:
    d = request.app.state.directory
    return [_with_budget(d.describe(v)) for v in d.alive()]


def _alive(request: Request, vid: str):
    d = request.app.state.directory
    if not d.is_alive(vid):
        raise PanelError(404, f"no vehicle {vid!r} alive (alive: {d.alive() or 'none'})")
    return d


@router.get("/vehicles/{vid}")
def vehicle(vid: Id, request: Request) -> dict:
    return _with_budget(_alive(request, vid).describe(vid))


def _arena_file(request: Request, name: str) -> Path:
    dirs = request.app.state.settings.arena_dirs
    for d in dirs:
        if (p := Path(d) / f"{name}.json").is_file():
            return p
    raise PanelError(404, f"no {name}.json in the panel's arena folders {[str(d) for d in dirs]} "
                          "(NAVREN_PANEL_ARENA_DIRS)")


@router.get("/vehicles/{vid}/arena")
def vehicle_arena(vid: Id, request: Request) -> dict:
    """The floor plan of a sim vehicle's arena now (its JSON file: docs/architecture.md, Arenas; a place in no
    file, a procedural one, from the sim itself), for the trajectory view."""
    d = _alive(request, vid)
    try:
        info = d.info(vid, fresh=True)  # training across places moves it
    except FlightError as e:
        raise PanelError(504, str(e)) from None
    if not info.arena:
        raise PanelError(404, f"vehicle {vid} reports no arena (kind {info.kind})")
    try:
        p = _arena_file(request, info.arena)
    except PanelError:
        if info.kind != "sim":
            raise
        try:
            return query_arena(d.zs, d.bus, vid).model_dump(mode="json", exclude={"v"})
        except FlightError as e:
            raise PanelError(504, str(e)) from None
    try:
        raw = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise PanelError(409, f"arena file {p} is unreadable: {e}") from None
    return {k: raw.get(k) for k in ("name", "walls", "objects", "starts")}


@router.get("/sessions")
def list_sessions(m: Manager) -> list[dict]:
    return [ps.summary() for ps in m.sessions.values()]


@router.post("/sessions", status_code=201, dependencies=Guarded)
def create_session(body: CreateSession, m: Manager) -> dict:
    return m.create(body).summary()


@router.get("/sessions/{sid}")
def get_session(ps: Session) -> dict:
    return ps.summary()


@router.post("/sessions/{sid}/start", dependencies=Guarded)
def start_session(sid: Id, m: Manager) -> dict:
    return m.start(sid).summary()


@router.post("/sessions/{sid}/stop", dependencies=Guarded)
def stop_session(sid: Id, m: Manager) -> dict:
    return m.stop(sid).summary()


@router.delete("/sessions/{sid}", status_code=204, dependencies=Guarded)
def delete_session(sid: Id, m: Manager) -> Response:
    m.delete(sid)
    return Response(status_code=204)


@router.get("/sessions/{sid}/events", response_class=EventSourceResponse)
async def session_events(ps: Session, request: Request):
    """Server-sent events: `status` per step (phase, step, ε, loss, reward, d_l/d_c/d_r, Q-values,
    pose, windows), `crash`, `episode` and `state` (running, stopped, ...)."""
    hub = request.app.state.hub
    with hub.subscribe(ps.id) as q:
        yield ServerSentEvent(data={"type": "state", **ps.summary()}, event="state")
        if ps.last_event is not None:
            yield ServerSentEvent(data=ps.last_event, event="status")
        while True:
            ev = await q.get()
            yield ServerSentEvent(data=ev, event=ev["type"])


@router.get("/sessions/{sid}/frame.jpg", response_class=Response,
            responses={200: {"content": {"image/jpeg": {}}}, 404: {"description": "no frame yet"}})
def session_frame(ps: Session, vehicle: Annotated[str | None, Query(pattern=ID)] = None) -> Response:
    """The newest camera frame of the session's vehicle (a fleet's: `?vehicle=`, default its first)."""
    return Response(ps.frame(vehicle), media_type="image/jpeg", headers=NO_CACHE)


@router.get("/sessions/{sid}/depth.png", response_class=Response,
            responses={200: {"content": {"image/png": {}}}, 404: {"description": "no depth map yet"}})
def session_depth(ps: Session, vehicle: Annotated[str | None, Query(pattern=ID)] = None) -> Response:
    """The depth map the reward used, with its left, centre and right windows (the paper's Fig. 2)."""
    return Response(ps.depth(vehicle), media_type="image/png", headers=NO_CACHE)


@router.get("/sessions/{sid}/episodes")
def session_episodes(ps: Session) -> list[dict]:
    return list(ps.episodes)


@router.get("/sessions/{sid}/trajectory")
def session_trajectory(ps: Session) -> dict:
    return {"vehicle": ps.vehicle, "arena": ps.arena, "points": list(ps.trajectory)}


@router.get("/sessions/{sid}/curves.png", response_class=FileResponse,
            responses={200: {"content": {"image/png": {}}}, 404: {"description": "no curves yet"}})
def session_curves(ps: Session) -> FileResponse:
    """Return, loss, Q and distance per episode, drawn when the session stops (as `navren train` does)."""
    if not ps.outputs.curves.is_file():
        raise PanelError(404, f"session {ps.id} has no curves yet: they are drawn when it stops")
    return FileResponse(ps.outputs.curves, media_type="image/png", headers=NO_CACHE)


@router.get("/sessions/{sid}/checkpoint")
def session_checkpoint(ps: Session) -> dict:
    """Where the session's learner checkpoint is on the server, what it holds, and how to use it."""
    if not ps.outputs.has_checkpoint():
        raise PanelError(404, f"session {ps.id} has no checkpoint yet: start it and let it learn")
    return ps.outputs.checkpoint()


@router.post("/sessions/{sid}/evaluate", status_code=202, dependencies=Guarded)
def evaluate_session(ps: Session, m: Manager, request: Request,
                     max_steps: Annotated[int, Query(ge=10, le=2000)] = 300) -> dict:
    """A greedy evaluation of the checkpoint from each start of the sim's arena (in process); the
    session's `evaluation` says when it is done and what it flew."""
    if not ps.arena:
        raise PanelError(409, f"session {ps.id} flies a vehicle without an arena: nothing to evaluate in")
    return m.evaluate(ps.id, _arena_file(request, ps.arena), max_steps)


@router.get("/datasets")
def datasets(m: Manager) -> list[dict]:
    """The replay store's sessions with their counts; each one's D_E can be exported."""
    return m.datasets()


@router.get("/datasets/{name}/export", dependencies=Guarded, response_class=FileResponse,
            responses={200: {"content": {"application/vnd.sqlite3": {}}}})
def export_dataset(name: Id, m: Manager) -> FileResponse:
    """The session's expert transitions D_E as one self-contained file (`navren data import` reads it)."""
    tmp = Path(tempfile.mkdtemp(prefix="navren-export-")) / f"{name}-expert.sqlite"
    try:
        n = m.export(name, tmp)
    except BaseException:
        _cleanup(tmp)
        raise
    return FileResponse(tmp, media_type="application/vnd.sqlite3", filename=tmp.name,
                        headers={"X-Transitions": str(n)}, background=BackgroundTask(_cleanup, tmp))


def _cleanup(p: Path) -> None:
    p.unlink(missing_ok=True)
    p.parent.rmdir()
