"""Screenshots of the panel for docs/: before a session, during pretrain, during online flight.

    .venv/bin/python scripts/panel-screenshots.py [--out docs]

Starts a router, a hallway sim and the panel on free loopback ports, drives the page in headless
chromium (Debian's, as the tests do), and stops everything at the end.
"""

import argparse
import tempfile
from pathlib import Path

from playwright.sync_api import sync_playwright

from server.cli.bench_panel import find_chromium
from server.runtime.procs import endpoint_port, free_port, spawn, stop_all, wait_port


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs")
    args = ap.parse_args()
    out, tmp = Path(args.out), Path(tempfile.mkdtemp(prefix="navren-shots-"))
    router, port = f"tcp/127.0.0.1:{free_port()}", free_port()
    procs = [spawn("server", "router", "--listen", router, log_path=tmp / "router.log")]
    try:
        wait_port(*endpoint_port(router), proc=procs[0])
        procs.append(spawn("sim_client", "--arena", "hallway", "--router", router, log_path=tmp / "sim.log"))
        procs.append(spawn("server", "panel", "--router", router, "--port", str(port), "--data-dir", str(tmp / "data"),
                           log_path=tmp / "panel.log"))
        wait_port("127.0.0.1", port, timeout_s=60, proc=procs[-1])
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=find_chromium(), headless=True, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(f"http://127.0.0.1:{port}/")
            page.wait_for_selector("#vehicles li[data-id=sim0]", timeout=60_000)
            page.wait_for_function("document.getElementById('form-arena').textContent === 'hallway'")
            page.screenshot(path=str(out / "panel-before.png"))
            for name, value in (("session", "hallway-demo"), ("n_expert", "150"), ("m_pretrain", "600"),
                                ("n_online", "600")):
                page.fill(f"#create-form input[name={name}]", value)
            page.click("#create-btn")
            page.wait_for_function("document.getElementById('session-state').dataset.state === 'created'")
            page.click("#start-btn")
            page.wait_for_function("/pretrain [0-9]{3}\\/600 updates/.test("
                                   "document.getElementById('session-progress').textContent)", timeout=300_000)
            page.screenshot(path=str(out / "panel-pretrain.png"))
            page.wait_for_function("document.getElementById('phase').textContent === 'online' && "
                                   "Number(document.getElementById('online').textContent.split('/')[0]) > 250",
                                   timeout=600_000)
            page.screenshot(path=str(out / "panel-online.png"))
            browser.close()
    finally:
        stop_all(procs)
    print("wrote", ", ".join(str(out / f"panel-{k}.png") for k in ("before", "pretrain", "online")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
