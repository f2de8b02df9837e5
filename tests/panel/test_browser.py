"""Headless Chromium drives the page: create and start a session, watch it fly, stop it.

Uses Debian's chromium through Playwright's `executable_path` (no browser download).
A missing chromium fails the test with a message: it never skips.
"""

from contextlib import contextmanager

import httpx
import pytest
from playwright.sync_api import sync_playwright

from panel_util import ARTIFACTS
from server.cli.bench_panel import find_chromium


pytestmark = [pytest.mark.browser, pytest.mark.process, pytest.mark.bus]  # chromium against the panel stack


def chromium() -> str:
    path = find_chromium()
    if not path:
        pytest.fail("no chromium on PATH (apt-get install -y chromium, or set NAVREN_CHROMIUM); make test installs it")
    return path


@contextmanager
def panel_page(stack, errors: list, on_response=None):
    """The panel's page in headless chromium, once it lists sim0; the page's errors go to `errors`."""
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium(), headless=True, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.on("pageerror", lambda e: errors.append(str(e)))
            if on_response is not None:
                page.on("response", on_response)
            page.goto(stack.url + "/")
            page.wait_for_selector("#vehicles li[data-id=sim0]", timeout=30_000)
            yield page
        finally:
            browser.close()


def create_on_page(page, session: str, **fields) -> None:
    """Fills the new-session form (a long expert phase: the session flies until stopped) and creates it."""
    for name, value in {"session": session, "n_expert": "5000", **fields}.items():
        page.fill(f"#create-form input[name={name}]", value)
    page.click("#create-btn")
    page.wait_for_function("document.getElementById('session-state').dataset.state === 'created'", timeout=30_000)


def test_page_creates_starts_watches_and_stops_a_session(stack):
    errors = []
    with panel_page(stack, errors) as page:
        page.fill("#create-form input[name=session]", "browser")
        page.fill("#create-form input[name=n_expert]", "5000")
        page.click("#create-btn")
        page.wait_for_function("document.getElementById('session-state').dataset.state === 'created'",
                               timeout=30_000)
        page.click("#start-btn")
        page.wait_for_function("Number(document.getElementById('step').textContent) > 0", timeout=60_000)
        page.wait_for_function("document.getElementById('frame').naturalWidth > 0", timeout=30_000)
        step0 = int(page.inner_text("#step"))
        frame0 = page.get_attribute("#frame", "src")
        page.wait_for_function(f"Number(document.getElementById('step').textContent) > {step0 + 5}",
                               timeout=60_000)
        page.wait_for_function(f"document.getElementById('frame').src !== {frame0!r}", timeout=30_000)
        assert page.inner_text("#phase") == "expert"
        assert page.evaluate("document.getElementById('depth').naturalWidth") == 480
        assert page.evaluate("window.navrenLatencies.length") > 5
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "panel-browser.png"))
        page.click("#stop-btn")
        page.wait_for_function("document.getElementById('session-state').dataset.state === 'stopped'",
                               timeout=60_000)
    assert not errors, errors
    assert (ARTIFACTS / "panel-browser.png").stat().st_size > 20_000
    with stack.client() as c:
        s = c.get("/sessions/browser").json()
        assert s["state"] == "stopped" and s["expert_points"] > 5
        assert c.delete("/sessions/browser").status_code == 204


def test_page_before_a_session_during_pretrain_and_after_it(stack):
    """Issue 20, item 9: placeholders instead of broken images, the form's arena and budgets,
    pretrain progress and its loss, a legend for crashes, links to what the session left, an evaluation."""
    errors, missing = [], []
    with panel_page(stack, errors, lambda r: missing.append(r.url) if r.status == 404 else None) as page:
        assert page.is_visible("#frame-none") and not page.is_visible("#frame")  # no broken-image icon
        assert "start" in page.inner_text("#frame-none") and page.inner_text("#estimator") == "no session"
        page.wait_for_function("document.getElementById('form-arena').textContent === 'hallway'")
        assert page.get_attribute("#create-form input[name=n_online]", "placeholder") == "2300"
        assert page.inner_text("th[title^='d_c below']") == "virtual crashes"
        for name, value in (("session", "phases"), ("n_expert", "20"), ("m_pretrain", "400"),
                            ("n_online", "25")):
            page.fill(f"#create-form input[name={name}]", value)
        page.select_option("#create-form select[name=depth_estimator]", "oracle")
        page.click("#create-btn")
        page.wait_for_function("document.getElementById('session-state').dataset.state === 'created'")
        assert "pretrain 400 updates" in page.inner_text("#session-progress")
        page.click("#start-btn")
        page.wait_for_function("/pretrain [1-9][0-9]*\\/400 updates · loss/.test("
                               "document.getElementById('session-progress').textContent)", timeout=90_000)
        page.wait_for_function("S.losses.length > 0", timeout=30_000)  # the loss chart draws during pretrain
        page.wait_for_function("document.getElementById('session-state').dataset.state === 'finished'",
                               timeout=180_000)
        page.wait_for_selector("#link-curves", timeout=30_000)
        assert page.get_attribute("#link-checkpoint", "href") == "/api/v1/sessions/phases/checkpoint"
        page.click("#eval-btn")
        page.wait_for_function("/greedy safe flight [0-9.]+ ± [0-9.]+ m over [0-9]+ starts/.test("
                               "document.getElementById('session-eval').textContent)", timeout=180_000)
    assert not errors, errors
    assert not [u for u in missing if "favicon" in u or u.endswith("/")], missing
    with stack.client() as c:
        s = c.get("/sessions/phases").json()
        assert s["state"] == "finished" and s["updates"] >= 400 + 25
        assert s["evaluation"]["state"] == "done" and s["evaluation"]["flights"] >= 1
        assert c.get("/sessions/phases/curves.png").headers["content-type"] == "image/png"
        ck = c.get("/sessions/phases/checkpoint").json()
        assert ck["stem"].endswith("checkpoints/phases/learner") and ck["use"].startswith("navren eval")
        assert c.delete("/sessions/phases").status_code == 204
    r = httpx.get(stack.url + "/favicon.ico", timeout=30)
    assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg+xml")


def test_page_draws_each_new_place_a_session_flies(stack):
    """Training across places: the trajectory view swaps to the floor plan of each arena the sim moves to,
    which is in no file the panel has (the sim sends it, `sim/arena`)."""
    from protocol.bus import BusSettings, open_session
    from server.runtime.link import reset_vehicle
    from panel_util import PREFIX

    errors = []
    try:
        with panel_page(stack, errors) as page:
            assert page.evaluate("S.arena && S.arena.name") == "hallway"
            create_on_page(page, "places", arenas="procedural:100040")
            page.click("#start-btn")
            page.wait_for_function("S.arena && S.arena.name.endsWith('-100040')", timeout=60_000)
            assert page.evaluate("S.arena.walls.length") >= 4 and page.evaluate("S.arena.starts.length") >= 1
            page.click("#stop-btn")
            page.wait_for_function("document.getElementById('session-state').dataset.state === 'stopped'",
                                   timeout=60_000)
        assert not errors, errors
    finally:  # the other tests fly the hallway
        with open_session(BusSettings(router=stack.router, prefix=PREFIX)) as zs:
            reset_vehicle(zs, BusSettings(router=stack.router, prefix=PREFIX), "sim0", start=0, arena="hallway")
        with stack.client() as c:
            assert c.get("/vehicles/sim0/arena").json()["name"] == "hallway"  # and the panel knows it again
            c.delete("/sessions/places")
