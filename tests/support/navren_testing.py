"""Shared by the test packages (a pytest plugin, `-p navren_testing`): real processes and a real
Zenoh router on free loopback ports, waiting on conditions, arenas, and the test markers."""

import os
import socket
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from server.runtime.procs import free_port, stop_all, wait_port

__all__ = ["free_port", "free_udp_port", "start", "stop", "wait_port", "wait_until"]
stop = stop_all  # SIGTERM in reverse order, then kill what has not exited after 5 s

# A test is marked by what it does (markers declared in pyproject.toml): `process`, `bus`,
# `browser`, `slow`. Explicitly (pytestmark, decorators), or here from the fixtures it uses.
FIXTURE_MARKS = {
    "router": ("process", "bus"),  # below
    "stack": ("process", "bus"),  # tests/panel/conftest.py and tests/deploy/test_compose_smoke.py
}
# What each guarded call needs the test to be marked with (one of).
ALLOWS = {"process": ("process", "browser"), "bus": ("bus",)}


def pytest_addoption(parser):
    parser.addoption("--unit", action="store_true", default=os.environ.get("NAVREN_UNIT") == "1",
                     help="fail a test that starts a process or opens a Zenoh session without its marker "
                          "(`process`, `bus`); also NAVREN_UNIT=1")


def pytest_collection_modifyitems(config, items):
    for item in items:
        for fixture, marks in FIXTURE_MARKS.items():
            if fixture in item.fixturenames:
                for m in marks:
                    item.add_marker(m)


# --------------------------------------------------------------------------- the unit guard

_running = None  # the test item being set up, run or torn down; None while collecting
_tripped: list[str] = []


def _guard(need: str, what: str, real):
    def guarded(*args, **kwargs):
        item = _running
        if item is None or not any(item.get_closest_marker(m) for m in ALLOWS[need]):
            msg = f"unit tests {what}: mark {item.nodeid if item else 'the test'} `{need}`"
            _tripped.append(msg)
            # Failed is a BaseException: product code's `except OSError` cannot swallow it.
            raise pytest.fail.Exception(msg, pytrace=False)
        return real(*args, **kwargs)
    return guarded


def pytest_configure(config):
    if not config.getoption("--unit"):
        return
    import _posixsubprocess
    import multiprocessing.process

    import zenoh

    mp = pytest.MonkeyPatch()
    config.add_cleanup(mp.undo)
    mp.setattr(subprocess.Popen, "__init__", _guard("process", "start no process", subprocess.Popen.__init__))
    for name in ("fork", "forkpty", "posix_spawn", "posix_spawnp", "system"):
        mp.setattr(os, name, _guard("process", "start no process", getattr(os, name)))
    # Where subprocess and multiprocessing's helpers (its resource tracker, say) fork and exec.
    mp.setattr(_posixsubprocess, "fork_exec", _guard("process", "start no process", _posixsubprocess.fork_exec))
    start = multiprocessing.process.BaseProcess.start
    mp.setattr(multiprocessing.process.BaseProcess, "start", _guard("process", "start no process", start))
    mp.setattr(zenoh, "open", _guard("bus", "open no Zenoh session", zenoh.open))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    global _running
    _running = item
    _tripped.clear()
    try:
        return (yield)
    finally:
        _running = None


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """A trip the code under test caught, or one that ended a thread of its own, still fails the test."""
    report = yield
    if _tripped and report.passed:
        report.outcome, report.longrepr = "failed", _tripped[0]
    _tripped.clear()
    return report


# --------------------------------------------------------------------------- fixtures and helpers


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


def wait_until(pred, timeout_s: float = 20.0, what="condition", poll_s: float = 0.05):
    """pred()'s first true value, polled until timeout_s; an AssertionError naming `what` after that
    (`what` may be a function, called then: to say what was last seen)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if v := pred():
            return v
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what() if callable(what) else what}")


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


def write_places(root, navren_d=(6.0, 11.0), ss_d=(3.0, 6.0)):
    """Two held-out arenas whose always-forward flies 1 m and expert 11 m: a flight of d scores (d - 1) / 10."""
    refs = [{"arena": f"office-{s}", "arena_seed": s, "sl": [1.0, 1.0], "expert": [11.0, 11.0]}
            for s in (1_000_000, 1_000_001)]
    (root / "runs").mkdir(parents=True)
    (root / "references.json").write_text(json.dumps({"rows": refs}))
    for method, ds in (("navren", navren_d), ("ss", ss_d)):
        for seed in (0, 1):
            rows = [{"arena": r["arena"], "arena_seed": r["arena_seed"], method: [d, d]} for r, d in zip(refs, ds)]
            (root / "runs" / f"places-{method}-{seed}.json").write_text(json.dumps(
                {"condition": "places", "method": method, "seed": seed, "rows": rows, "in_arena": {},
                 "machine": "test box"}))

