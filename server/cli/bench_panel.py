"""`navren bench panel`: from a step on the server to its event in the browser.

Router, sim and panel run as processes; headless Chromium opens the page, creates and
starts a scripted-expert session, and the page records, for each `status` event, its
clock minus the server's stamp taken when the step's status was published (one machine,
one clock).
"""

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from server.evaluation.benchio import machine, write_json
from server.runtime.procs import free_port, spawn, stop_all, wait_port

PREFIX = "benchpanel"
WARMUP = 20


def find_chromium(explicit: str | None = None) -> str | None:
    return explicit or os.environ.get("NAVREN_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")


def bench_panel(args) -> int:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("navren bench panel: needs playwright (pip install -e '.[test]')", file=sys.stderr)
        return 2
    chromium = find_chromium(args.chromium)
    if chromium is None:
        print("navren bench panel: no chromium found (apt-get install chromium, or --chromium PATH)", file=sys.stderr)
        return 2
    tmp = Path(tempfile.mkdtemp(prefix="navren-bench-panel-"))
    rport, pport = free_port(), free_port()
    router = f"tcp/127.0.0.1:{rport}"
    procs = [spawn("server", "router", "--listen", router, log_path=tmp / "router.log")]
    try:
        wait_port("127.0.0.1", rport, proc=procs[0])
        procs.append(spawn("sim_client", "--arena", args.arena, "--router", router, "--prefix", PREFIX,
                           log_path=tmp / "sim.log"))
        procs.append(spawn("server", "panel", "--router", router, "--prefix", PREFIX, "--port", str(pport),
                           "--data-dir", str(tmp / "data"), log_path=tmp / "panel.log"))
        wait_port("127.0.0.1", pport, timeout_s=60, proc=procs[-1])
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, headless=True, args=["--no-sandbox"])
            try:
                lat, rate = _measure(browser.new_page(viewport={"width": 1280, "height": 800}),
                                        f"http://127.0.0.1:{pport}/", args.events)
            finally:
                browser.close()
    finally:
        stop_all(procs)
    ms = np.asarray(lat[WARMUP:WARMUP + args.events])
    result = {"events": int(ms.size), "p50_ms": round(float(np.percentile(ms, 50)), 3),
              "p90_ms": round(float(np.percentile(ms, 90)), 3), "p99_ms": round(float(np.percentile(ms, 99)), 3),
              "max_ms": round(float(ms.max()), 3), "mean_ms": round(float(ms.mean()), 3),
              "events_per_s": round(rate, 2), "goal_p50_ms": 100.0, "arena": args.arena,
              "browser": "headless chromium", "machine": machine()}
    print(f"{'events':<16}{result['events']:>10}")
    for k in ("p50_ms", "p90_ms", "p99_ms", "max_ms", "mean_ms", "events_per_s"):
        print(f"{k:<16}{result[k]:>10.2f}")
    print(f"step -> browser event p50 {result['p50_ms']:.2f} ms (goal <= 100 ms)")
    write_json(args.json, result)
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


def _measure(page, url: str, events: int) -> tuple[list[float], float]:
    """The page's latencies (ms) and the status events per second it saw."""
    page.goto(url)
    page.wait_for_selector("#vehicles li[data-id]", timeout=60_000)
    page.fill("#create-form input[name=session]", "bench")
    page.fill("#create-form input[name=n_expert]", "1000000")  # the expert flies all along
    page.click("#create-btn")
    page.wait_for_function("document.getElementById('session-state').dataset.state === 'created'", timeout=60_000)
    page.click("#start-btn")
    page.wait_for_function(f"window.navrenLatencies.length >= {WARMUP}", timeout=120_000)
    t0, n0 = time.monotonic(), page.evaluate("window.navrenLatencies.length")
    page.wait_for_function(f"window.navrenLatencies.length >= {WARMUP + events}", timeout=600_000, polling=200)
    lat = page.evaluate("window.navrenLatencies")
    rate = (len(lat) - n0) / (time.monotonic() - t0)
    page.click("#stop-btn")
    page.wait_for_function("document.getElementById('session-state').dataset.state === 'stopped'", timeout=60_000)
    return lat, rate
