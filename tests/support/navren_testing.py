"""Shared by the test packages (a pytest plugin, `-p navren_testing`): real processes and a real
Zenoh router on free loopback ports, waiting on conditions, arenas, and the test markers."""

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from server.runtime.procs import free_port, stop_all, wait_port

__all__ = ["free_port", "free_udp_port", "start", "stop", "wait_port", "wait_until"]
stop = stop_all  # SIGTERM in reverse order, then kill what has not exited after 5 s

# Folders whose tests start processes, a bus or a browser: `make test-unit` leaves them out.
E2E = ("integration", "deploy", "hostile", "panel")


def pytest_configure(config):
    config.addinivalue_line("markers", "e2e: starts real processes, a bus or a browser (tests/" + ", ".join(E2E) + ")")
    config.addinivalue_line("markers", "slow: takes more than a few seconds on 2 cores (training, rendering sets)")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if Path(str(item.fspath)).parent.name in E2E:
            item.add_marker(pytest.mark.e2e)


@pytest.fixture(autouse=True)
def _subnormals_back():
    """A Learner flushes denormals in the thread that builds it (server/denormals.py): that is
    pytest's own thread here, so put IEEE floats back for the next test (hypothesis checks them)."""
    yield
    if "torch" in sys.modules:
        sys.modules["torch"].set_flush_denormal(False)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(folder, name: str, *module_args: str, append: bool = False) -> subprocess.Popen:
    """`python -m module_args...`, its output in folder/name.log (appended to, for a restart)."""
    log = open(Path(folder) / f"{name}.log", "ab" if append else "wb")
    return subprocess.Popen([sys.executable, "-m", *module_args], stdout=log, stderr=subprocess.STDOUT)


@pytest.fixture
def router(tmp_path):
    """A real eclipse-zenoh router process on a loopback port chosen free now."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    log = open(tmp_path / "router.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "server", "router", "--listen", endpoint],
                            stdout=log, stderr=subprocess.STDOUT)
    wait_port("127.0.0.1", port, proc=proc)
    yield endpoint
    stop_all([proc])


def wait_until(pred, timeout_s: float = 20.0, what: str = "condition", poll_s: float = 0.05):
    """pred()'s first true value, polled until timeout_s; an AssertionError naming `what` after that."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if v := pred():
            return v
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def tensorboard_scalars(folder) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of the TensorBoard event files in folder: {key: [(step, value), ...]}."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder))
    acc.Reload()
    return {k: [(e.step, round(e.value, 6)) for e in acc.Scalars(k)] for k in acc.Tags()["scalars"]}


# A small room with a pillar: random flight crashes often (training and stepper tests).
SMALL_ROOM = {
    "name": "small_room", "flight_height": 0.8,
    "walls": [{"from": a, "to": b, "height": 2.6} for a, b in
              [[[0, 0], [4, 0]], [[4, 0], [4, 3]], [[4, 3], [0, 3]], [[0, 3], [0, 0]]]],
    "objects": [{"kind": "box", "label": "pillar", "center": [2.6, 1.5, 1.3], "size": [0.4, 0.4, 2.6]}],
    "starts": [{"xy": [1.0, 1.5], "yaw_deg": 0}, {"xy": [3.3, 0.7], "yaw_deg": 90}],
}


def arena_file(folder, arena: dict = SMALL_ROOM) -> str:
    """The arena as a JSON file in `folder` (what `--arena` and SimLink take)."""
    import json
    from pathlib import Path

    p = Path(folder) / f"{arena['name']}.json"
    p.write_text(json.dumps(arena))
    return str(p)
