"""`GET /metrics` for Prometheus (issue 20): requests by route, sessions, steps, updates, rejects."""

import re

import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from panel_util import new_session, stop_and_delete, wait_for
from server.panel.app import create_app
from server.panel.settings import PanelSettings


def samples(text: str) -> dict[tuple[str, tuple], float]:
    return {(s.name, tuple(sorted(s.labels.items()))): s.value
            for fam in text_string_to_metric_families(text) for s in fam.samples}


def test_requests_are_counted_by_route_template_and_timed(tmp_path):
    app = create_app(PanelSettings(data_dir=tmp_path))
    c = TestClient(app, base_url="http://127.0.0.1")  # no lifespan: no bus, no sessions; the routes below need neither
    assert c.get("/favicon.ico").status_code == 200
    assert c.get("/favicon.ico").status_code == 200
    assert c.get("/api/v1/no-such-thing").status_code == 404
    assert c.get("/", headers={"host": "evil.example"}).status_code == 403  # refused by the input guard
    r = c.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    s = samples(r.text)
    ok = (("method", "GET"), ("route", "/favicon.ico"), ("status", "200"))
    assert s[("navren_panel_requests_total", ok)] == 2
    assert s[("navren_panel_requests_total", (("method", "GET"), ("route", "unmatched"), ("status", "404")))] == 1
    assert s[("navren_panel_requests_total", (("method", "GET"), ("route", "/"), ("status", "403")))] == 1
    assert s[("navren_panel_request_seconds_count", (("method", "GET"), ("route", "/favicon.ico")))] == 2
    assert not any(k[0] == "navren_sessions" for k in s)  # no manager yet: no sessions, no error


@pytest.mark.process
@pytest.mark.bus  # the panel stack
def test_a_flying_session_shows_in_metrics(stack):
    with stack.client() as c:
        new_session(c, session="metered", n_expert=5000)
        try:
            assert c.post("/sessions/metered/start").status_code == 200
            wait_for(lambda: c.get("/sessions/metered").json()["step"] > 3 or None, 60, "steps")
            text = c.get(stack.url + "/metrics").text
            s = samples(text)
            running = {dict(k[1])["phase"]: v for k, v in s.items()
                       if k[0] == "navren_sessions" and dict(k[1])["state"] == "running"}
            assert sum(running.values()) == 1 and set(running) <= {"expert", "recover", "waiting"}, running
            assert s[("navren_session_steps_total", (("session", "metered"),))] > 3
            assert ("navren_session_updates_total", (("session", "metered"),)) in s
            assert re.search(r'navren_panel_requests_total\{method="GET",route="/api/v1/sessions/\{sid\}",'
                             r'status="200"\} [1-9]', text)
        finally:
            stop_and_delete(c, "metered")
