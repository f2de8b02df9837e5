"""`GET /metrics` for Prometheus: the panel's requests (counts and latencies by route) and its
sessions (by state and phase, steps, learner updates, rejected messages by reason).

Each app has its own registry, so two panels in one process never mix their counts.
"""

from prometheus_client import CollectorRegistry, Counter, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from starlette.requests import Request
from starlette.responses import Response

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"


class SessionCollector:
    """Read at each scrape from the session manager: no bookkeeping in the flight loop."""

    def __init__(self, manager_of):
        self.manager_of = manager_of  # () -> SessionManager, or None before start-up

    def collect(self):
        by_state = GaugeMetricFamily("navren_sessions", "panel sessions by state and phase", labels=["state", "phase"])
        steps = CounterMetricFamily("navren_session_steps", "commands flown, recoveries included", labels=["session"])
        updates = CounterMetricFamily("navren_session_updates", "learner updates", labels=["session"])
        rejects = CounterMetricFamily("navren_rejected_messages", "vehicle messages refused, by reason",
                                      labels=["session", "reason"])
        m = self.manager_of()
        counts: dict[tuple[str, str], int] = {}
        for ps in list(m.sessions.values()) if m else []:
            snap = ps.ts.snapshot() if ps.ts else None
            phase = snap.state.phase if snap else "none"
            counts[(ps.state, phase)] = counts.get((ps.state, phase), 0) + 1
            if snap is not None:
                steps.add_metric([ps.id], snap.state.steps)
                updates.add_metric([ps.id], snap.updates)
                for reason, n in sorted(snap.rejects_by_reason.items()):
                    rejects.add_metric([ps.id, reason], n)
        for (state, phase), n in sorted(counts.items()):
            by_state.add_metric([state, phase], n)
        yield from (by_state, steps, updates, rejects)


class Metrics:
    def __init__(self, manager_of):
        self.registry = CollectorRegistry()
        self.requests = Counter("navren_panel_requests", "HTTP requests by method, route and status",
                                ["method", "route", "status"], registry=self.registry)
        self.latency = Histogram("navren_panel_request_seconds", "time to the response's first byte",
                                 ["method", "route"], registry=self.registry)
        self.registry.register(SessionCollector(manager_of))

    def endpoint(self, request: Request) -> Response:
        return Response(generate_latest(self.registry), media_type=CONTENT_TYPE)


class RequestMetrics:
    """ASGI middleware: counts each HTTP request by its route's template (not its path: bounded
    labels) and times it to the start of the response (a live event stream is not one long request)."""

    def __init__(self, app, metrics: Metrics, clock=None):
        import time

        self.app, self.metrics, self.clock = app, metrics, clock or time.perf_counter

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        t0, status = self.clock(), {"code": 500}

        async def timed_send(message):
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
                self.metrics.latency.labels(scope["method"], _route(scope)).observe(self.clock() - t0)
            await send(message)

        try:
            await self.app(scope, receive, timed_send)
        finally:
            self.metrics.requests.labels(scope["method"], _route(scope), str(status["code"])).inc()


API = "/api/v1"


def _route(scope) -> str:
    """The matched route's template under its prefix (the routes of an included router hold their
    path without it); "unmatched" for an unknown API path, "/" for the page and its files."""
    path, template = scope.get("path", "/"), getattr(scope.get("route"), "path", None)
    if template:
        return API + template if path.startswith(API + "/") and not template.startswith(API) else template
    return "unmatched" if path.startswith(API + "/") else "/"
