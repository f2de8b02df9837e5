"""The report's main thread waits on its runs in a way that lets a stop signal in at once."""

import signal
import threading
import time
from concurrent.futures import Future

import pytest

from server.evaluation.report import as_finished


class Stopped(Exception):
    pass


def stop(signum, frame):
    raise Stopped


def test_a_signal_taken_by_another_thread_stops_the_wait_at_once():
    # The kernel may hand SIGTERM to any thread; Python then runs the handler on the main thread at
    # its next bytecode. A wait that never wakes would run it only when a run ends (here at 5 s).
    running, ends_late = Future(), Future()
    previous = signal.signal(signal.SIGUSR1, stop)
    sender = threading.Timer(0.2, lambda: signal.pthread_kill(threading.get_ident(), signal.SIGUSR1))
    finisher = threading.Timer(5.0, ends_late.set_result, args=(None,))
    t0 = time.monotonic()
    try:
        sender.start()
        finisher.start()
        with pytest.raises(Stopped):
            for _ in as_finished([running, ends_late]):
                pass
        waited = time.monotonic() - t0
    finally:
        finisher.cancel()
        signal.signal(signal.SIGUSR1, previous)
    assert waited < 2.0, f"the stop signal waited {waited:.1f} s for a run to end"


def test_it_yields_every_future_once_as_it_finishes():
    fs = [Future() for _ in range(3)]
    for i, f in enumerate(fs):
        threading.Timer(0.05 * (3 - i), f.set_result, args=(i,)).start()
    assert [f.result() for f in as_finished(fs, poll_s=0.01)] == [2, 1, 0]
