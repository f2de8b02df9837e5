"""Every exit path of `navren up`, `train` and `report` stops all its children (issue 20, item 3):
SIGTERM from a supervisor, kill -9, and a router port someone else holds."""

import ctypes
import itertools
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from navren_testing import wait_until
from server.runtime.procs import free_port, wait_port


pytestmark = [pytest.mark.process, pytest.mark.bus]  # navren up, train and report, and what they start


def children_of(pid: int) -> dict[int, str]:
    """Every live descendant of pid (from /proc): {pid: command line}."""
    parents: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                parents[int(d.name)] = int(stat[stat.rindex(")") + 2:].split()[1])
            except (OSError, ValueError):
                continue
    found, todo = {}, [pid]
    while todo:
        p = todo.pop()
        for c, pp in parents.items():
            if pp == p and c not in found:
                try:
                    state = Path(f"/proc/{c}/stat").read_text().rsplit(")", 1)[1].split()[0]
                    cmd = Path(f"/proc/{c}/cmdline").read_bytes().replace(b"\0", b" ").decode()
                except OSError:
                    continue
                if state != "Z":
                    found[c] = cmd
                    todo.append(c)
    return found


def alive(pids) -> list[int]:
    out = []
    for p in pids:
        try:
            if Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
                out.append(p)
        except OSError:
            pass
    return out


def navren(tmp_path, *args) -> subprocess.Popen:
    log = open(tmp_path / "parent.log", "wb")
    return subprocess.Popen([sys.executable, "-m", "server", *args], stdout=log, stderr=subprocess.STDOUT,
                            cwd=tmp_path)


def started(proc, tmp_path, names, timeout_s=90.0) -> dict[int, str]:
    """Waits until the parent runs a child whose command line holds each of `names`."""
    def ready():
        assert proc.poll() is None, (tmp_path / "parent.log").read_text()[-2000:]
        kids = children_of(proc.pid)
        return all(any(n in cmd for cmd in kids.values()) for n in names)
    wait_until(ready, timeout_s, f"children {names}", poll_s=0.3)
    time.sleep(1.0)  # deliberate: the signal comes in the middle of its work, not at its start
    return children_of(proc.pid)


def assert_all_gone(kids: dict[int, str], timeout_s: float) -> None:
    try:
        wait_until(lambda: not alive(kids), timeout_s, "its children to exit", poll_s=0.2)
    except AssertionError:
        pass  # named below, once killed
    left = {p: kids[p] for p in alive(kids)}
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, f"left running: {left}"


def threads(pid: int) -> list[int]:
    return sorted(int(t) for t in os.listdir(f"/proc/{pid}/task"))


READY = {"router": "zenoh router", "drone-emulator": "AR.Drone emulator on"}  # their start lines


@pytest.mark.parametrize("verb", ["router", "drone-emulator"])
def test_a_sigterm_on_any_thread_stops_a_bus_process(tmp_path, verb):
    """The kernel may give a process's SIGTERM (the parent-death signal, `kill PID`) to any of its
    threads, zenoh's included; each must still stop it (protocol/lifecycle.py, wait_for_stop)."""
    libc = ctypes.CDLL(None, use_errno=True)
    n = None
    for i in itertools.count():
        port = free_port()
        args = ["--listen", f"tcp/127.0.0.1:{port}"] if verb == "router" else ["--navdata-port", str(free_port()),
                                                                                "--video-port", str(port),
                                                                                "--at-port", str(free_port())]
        proc = navren(tmp_path, verb, *args)
        try:
            wait_port("127.0.0.1", port, 60, proc)
            # In its wait for a stop: past the line it logs once it has started.
            wait_until(lambda: READY[verb] in (tmp_path / "parent.log").read_text(), 30, f"{verb}'s start line")
            tids = threads(proc.pid)
            n = n or len(tids)
            assert libc.tgkill(proc.pid, tids[i % len(tids)], signal.SIGTERM) == 0
            assert proc.wait(10) == 0, f"thread {i % len(tids)} of {len(tids)}"
        finally:
            proc.kill()
        if i + 1 >= min(n, 4):  # the main thread and three others
            break


def up(tmp_path, panel: bool):
    pilot = ["--panel-port", str(free_port())] if panel else ["--steps", "100000"]
    return navren(tmp_path, "up", *pilot, "--router", f"tcp/127.0.0.1:{free_port()}", "--log-dir", str(tmp_path / "logs"))


@pytest.mark.parametrize("sig, panel", [(signal.SIGTERM, False), (signal.SIGTERM, True), (signal.SIGKILL, False)])
def test_up_stopped_by_a_signal_leaves_no_child(tmp_path, sig, panel):
    proc = up(tmp_path, panel)
    kids = started(proc, tmp_path, ["router", "sim_client", "panel" if panel else "--policy"])
    assert len(kids) >= 3
    proc.send_signal(sig)
    rc = proc.wait(30)
    assert rc == (143 if sig == signal.SIGTERM else -9)
    assert_all_gone(kids, 15)


def test_train_stopped_by_sigterm_leaves_no_child(tmp_path):
    proc = navren(tmp_path, "train", "--depth", "oracle", "--expert", "5000", "--online", "10", "--no-progress",
                  "--router", f"tcp/127.0.0.1:{free_port()}", "--data-dir", str(tmp_path / "data"))
    kids = started(proc, tmp_path, ["router", "sim_client"])
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) in (0, 143)
    assert_all_gone(kids, 15)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_report_stopped_by_a_signal_leaves_no_worker_router_or_sim(tmp_path, sig):
    proc = navren(tmp_path, "report", "--quick", "--jobs", "1", "--out", str(tmp_path / "r"))
    kids = started(proc, tmp_path, ["router", "sim_client"], timeout_s=180)
    proc.send_signal(sig)
    assert proc.wait(60) == (143 if sig == signal.SIGTERM else -9)
    assert_all_gone(kids, 20)


@pytest.mark.parametrize("verb", ["up", "train"])
def test_a_router_port_in_use_is_refused_at_once(tmp_path, verb):
    with socket.socket() as other:  # someone else's router
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        t0 = time.monotonic()
        proc = navren(tmp_path, verb, "--router", f"tcp/127.0.0.1:{port}", "--log-dir" if verb == "up" else
                      "--data-dir", str(tmp_path / "d"))
        rc = proc.wait(30)
        took = time.monotonic() - t0
    out = (tmp_path / "parent.log").read_text()
    assert rc == 2, out
    assert f"port {port} on 127.0.0.1 is taken" in out and "--router tcp/127.0.0.1:" in out
    assert took < 5.0 + 5.0  # a message within 5 s (plus the interpreter's start on a busy box)
