"""The panel's FastAPI app: the lifespan opens the Zenoh session, REST and teleop live
under /api/v1, the static page at /. `run_panel` serves it with uvicorn."""

import asyncio
import logging
import sys
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException

from protocol.bus import BusSettings, open_session
from server.panel import api, teleop
from server.panel.events import EventHub
from server.panel.manager import PanelError, SessionManager
from server.panel.metrics import Metrics, RequestMetrics
from server.panel.security import Guard, InputGuard
from server.panel.settings import PanelSettings
from server.panel.vehicles import VehicleDirectory

log = logging.getLogger("navren.panel")
STATIC = Path(__file__).parent / "static"


def create_app(settings: PanelSettings | None = None, bus: BusSettings | None = None) -> FastAPI:
    settings, bus = settings or PanelSettings(), bus or BusSettings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        zs = await asyncio.to_thread(open_session, bus)
        directory = VehicleDirectory(zs, bus, settings.info_timeout_s)
        hub = EventHub(asyncio.get_running_loop())
        app.state.directory, app.state.hub = directory, hub
        app.state.manager = SessionManager(zs, bus, settings.data_dir, directory, hub)
        log.info("panel on the bus %s (prefix %s), data in %s", bus.router, bus.prefix, settings.data_dir)
        try:
            yield
        finally:
            await asyncio.to_thread(app.state.manager.close)
            directory.close()
            zs.close()

    app = FastAPI(title="NAVREN panel", version="1", lifespan=lifespan, openapi_url="/api/v1/openapi.json",
                  docs_url="/api/v1/docs", redoc_url=None)
    app.state.settings, app.state.bus, app.state.guard = settings, bus, Guard.from_settings(settings)
    if settings.cors_origins:  # closed unless origins are named
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"],
                           allow_headers=["Authorization", "Content-Type"])
    app.add_middleware(InputGuard, bind=settings.host, names=settings.allowed_hosts,
                       max_body=settings.max_body_bytes)  # before CORS and every endpoint
    metrics = Metrics(lambda: getattr(app.state, "manager", None))
    app.add_middleware(RequestMetrics, metrics=metrics)  # outermost: refused requests count too
    app.add_exception_handler(PanelError, _panel_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(HTTPException, _http_error)
    app.include_router(api.router, prefix="/api/v1")
    app.include_router(teleop.router, prefix="/api/v1")
    app.add_api_route("/metrics", metrics.endpoint, include_in_schema=False)  # Prometheus, where it looks
    app.add_api_route("/favicon.ico", _favicon, include_in_schema=False)  # browsers ask for it by this name
    app.mount("/", StaticFiles(directory=STATIC, html=True), name="page")
    return app


async def _favicon() -> FileResponse:
    return FileResponse(STATIC / "favicon.svg", media_type="image/svg+xml")


def _panel_error(request: Request, e: PanelError) -> JSONResponse:
    return JSONResponse({"detail": e.reason}, status_code=e.status)


async def _http_error(request: Request, e: HTTPException) -> JSONResponse:
    return JSONResponse({"detail": e.detail}, status_code=e.status_code, headers=getattr(e, "headers", None))


async def _validation_error(request: Request, e: RequestValidationError) -> JSONResponse:
    """422 naming each field by its path, e.g. `body.n_expert: Input should be ...`."""
    errors = [{"field": ".".join(str(x) for x in err["loc"]), "message": err["msg"], "type": err["type"]}
              for err in e.errors()]
    detail = "; ".join(f"{x['field']}: {x['message']}" for x in errors)
    return JSONResponse({"detail": detail, "errors": errors}, status_code=422)


def run_panel(settings: PanelSettings, bus: BusSettings) -> int:
    import uvicorn

    app = create_app(settings, bus)
    guard = app.state.guard
    url = f"http://{settings.host}:{settings.port}/"
    print(f"navren panel: {url} (bus {bus.router}, prefix {bus.prefix})", file=sys.stderr, flush=True)
    if guard.token and guard.generated:
        print(f"navren panel: exposed on {settings.host}: mutating calls need 'Authorization: Bearer {guard.token}'",
              file=sys.stderr, flush=True)
    # WebSocket messages (teleop commands are a few bytes) are capped like bodies.
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="warning", ws_max_size=settings.max_body_bytes)
    return 0
