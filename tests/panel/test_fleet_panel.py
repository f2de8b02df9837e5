"""A fleet on the panel: one session flies two sims (one replay, one learner). The API serves each
vehicle's frame, and the page shows a row of state per vehicle and the camera of the one picked."""

import pytest

from panel_util import PREFIX, stop_and_delete, wait_for
from server.runtime.procs import spawn, stop_all
from test_browser import create_on_page, panel_page

pytestmark = [pytest.mark.browser, pytest.mark.process, pytest.mark.bus]


@pytest.fixture
def sim1(stack):
    p = spawn("sim_client", "--arena", "hallway", "--router", stack.router, "--prefix", PREFIX, "--vehicle", "sim1",
              "--start", "1", "--no-noise", log_path=stack.logs / "sim1.log")
    with stack.client() as c:
        wait_for(lambda: "sim1" in [v["id"] for v in c.get("/vehicles").json()], 30, "sim1 on the panel")
    yield "sim1"
    stop_all([p])


def test_a_session_flies_two_vehicles_and_the_page_shows_each(stack, sim1):
    errors = []
    with stack.client() as c:
        r = c.post("/sessions", json={"vehicle": "sim0", "vehicles": ["sim0"], "session": "twice"})
        assert r.status_code == 422 and "appears twice" in r.text
        r = c.post("/sessions", json={"vehicle": "sim0", "vehicles": ["nobody"], "session": "ghost"})
        assert r.status_code == 404 and "no vehicle 'nobody' alive" in r.text
        with panel_page(stack, errors) as page:
            create_on_page(page, "fleet", vehicles="sim1")
            assert c.get("/sessions/fleet").json()["vehicles"] == ["sim0", "sim1"]
            page.click("#start-btn")
            for v in ("sim0", "sim1"):  # each vehicle's row fills with its own state
                page.wait_for_function(f"document.getElementById('fleet-{v}').cells[2].textContent !== '–'",
                                       timeout=60_000)
            page.select_option("#fleet-vehicle", "sim1")
            page.wait_for_function("document.getElementById('frame').src.includes('vehicle=sim1')", timeout=30_000)
            assert not page.is_hidden("#fleet")
        assert not errors, errors
        for v in ("sim0", "sim1"):
            r = c.get("/sessions/fleet/frame.jpg", params={"vehicle": v})
            assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg" and r.content[:2] == b"\xff\xd8"
        r = c.get("/sessions/fleet/frame.jpg", params={"vehicle": "sim7"})
        assert r.status_code == 404 and "flies ['sim0', 'sim1'], not 'sim7'" in r.text
        r = c.post("/sessions", json={"vehicle": "sim1", "session": "busy"})  # sim1 is the fleet's
        assert r.status_code == 201
        r = c.post("/sessions/busy/start")
        assert r.status_code == 409 and "vehicle sim1 is flown by session fleet" in r.text
        c.delete("/sessions/busy")
        stop_and_delete(c, "fleet")
