"""A real stack for the panel tests: Zenoh router, sim client and `navren panel`, each a process."""

import shutil

import pytest

from panel_util import ARTIFACTS, PREFIX, Stack, start_panel, wait_for
from server.runtime.procs import free_port, spawn, stop_all, wait_port


@pytest.fixture(scope="session")
def stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("panel")
    port = free_port()
    router = f"tcp/127.0.0.1:{port}"
    procs = [spawn("server", "router", "--listen", router, log_path=tmp / "router.log")]
    try:
        wait_port("127.0.0.1", port, proc=procs[0])
        procs.append(spawn("sim_client", "--arena", "hallway", "--router", router, "--prefix", PREFIX, "--no-noise",
                           log_path=tmp / "sim.log"))
        panel, pport = start_panel(router, tmp / "data", tmp / "panel.log")
        procs.append(panel)
        s = Stack(router, f"http://127.0.0.1:{pport}", tmp / "data", tmp)
        with s.client() as c:
            wait_for(lambda: c.get("/vehicles").json(), 30, "the sim vehicle on the panel")
        yield s
    finally:
        stop_all(procs)
        for name in ("router", "sim", "panel"):
            log = tmp / f"{name}.log"
            if log.exists():
                ARTIFACTS.mkdir(parents=True, exist_ok=True)
                shutil.copy(log, ARTIFACTS / f"{name}.log")
