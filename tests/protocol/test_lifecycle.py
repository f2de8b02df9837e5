"""A process asked to stop ends within its grace even when its graceful stop hangs (protocol/lifecycle.py)."""

import ctypes
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.process  # each test signals a child interpreter

CHILD = """
import sys, threading
from protocol.lifecycle import stop_on_signals, wait_for_stop
stop = threading.Event()
stop_on_signals(stop.set, grace_s=1)
other, started = [], threading.Event()
# A second thread that stays alive (a target for tgkill), as zenoh's own threads do.
threading.Thread(target=lambda: (other.append(threading.get_native_id()), started.set(), threading.Event().wait()),
                 daemon=True).start()
started.wait(10)
print("ready", other[0], flush=True)
wait_for_stop(stop)
if sys.argv[1] == "hang":  # a bus close that waits on a peer which died with us
    threading.Event().wait()
sys.exit(0)
"""


def start(mode: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", CHILD, mode], stdout=subprocess.PIPE, text=True)
    ready, p.other_thread = p.stdout.readline().split()
    assert ready == "ready"
    return p


def tgkill(pid: int, tid: int, sig: int) -> None:
    """A signal to one thread of a process: what the kernel may do with a process's SIGTERM."""
    assert ctypes.CDLL(None, use_errno=True).tgkill(pid, tid, sig) == 0


def test_a_sigterm_the_kernel_hands_to_another_thread_still_stops_it():
    p = start("clean")
    try:
        tgkill(p.pid, int(p.other_thread), signal.SIGTERM)
        assert p.wait(10) == 0  # with a bare stop.wait() the main thread never runs the handler
    finally:
        p.kill()


def test_a_graceful_stop_exits_normally():
    p = start("clean")
    p.send_signal(signal.SIGTERM)
    assert p.wait(10) == 0


def test_a_hanging_stop_is_ended_by_the_kernel_after_the_grace():
    p = start("hang")
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    assert p.wait(10) == -signal.SIGALRM
    assert 0.8 < time.monotonic() - t0 < 5


def test_a_second_request_keeps_the_first_deadline():
    p = start("hang")
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    time.sleep(0.6)  # deliberate: the second request comes 0.6 s into the first one's grace
    p.send_signal(signal.SIGTERM)  # would move the deadline to 1.6 s if it re-armed
    assert p.wait(10) == -signal.SIGALRM
    assert time.monotonic() - t0 < 1.5
