"""Headless Chromium drives the page: create and start a session, watch it fly, stop it.

Uses Debian's chromium through Playwright's `executable_path` (no browser download).
A missing chromium fails the test with a message: it never skips.
"""

import pytest
from playwright.sync_api import sync_playwright

from panel_util import ARTIFACTS
from server.panel.bench import find_chromium


def chromium() -> str:
    path = find_chromium()
    if not path:
        pytest.fail("no chromium on PATH (apt-get install -y chromium, or set NAVREN_CHROMIUM); make test installs it")
    return path


def test_page_creates_starts_watches_and_stops_a_session(stack):
    errors = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium(), headless=True, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(stack.url + "/")
            page.wait_for_selector("#vehicles li[data-id=sim0]", timeout=30_000)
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
        finally:
            browser.close()
    assert not errors, errors
    assert (ARTIFACTS / "panel-browser.png").stat().st_size > 20_000
    with stack.client() as c:
        s = c.get("/sessions/browser").json()
        assert s["state"] == "stopped" and s["expert_points"] > 5
        assert c.delete("/sessions/browser").status_code == 204
