"""A process asked to stop ends within its grace even when its graceful stop hangs (protocol/lifecycle.py)."""

import signal
import subprocess
import sys
import time

CHILD = """
import sys, threading, time
from protocol.lifecycle import stop_on_signals
stop = threading.Event()
stop_on_signals(stop.set, grace_s=1)
print("ready", flush=True)
stop.wait()
if sys.argv[1] == "hang":  # a bus close that waits on a peer which died with us
    threading.Event().wait()
sys.exit(0)
"""


def start(mode: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", CHILD, mode], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    return p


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
    time.sleep(0.6)
    p.send_signal(signal.SIGTERM)  # would move the deadline to 1.6 s if it re-armed
    assert p.wait(10) == -signal.SIGALRM
    assert time.monotonic() - t0 < 1.5
