"""How a navren process stops (docs/architecture.md, "Processes"): SIGTERM or SIGINT asks for a
graceful stop, and if that has not ended the process `grace_s` later, the kernel ends it.

The deadline is SIGALRM (a real-time timer) with its default action, so it needs no thread, lock or GIL: a bus close
that waits on a peer which died at the same moment (a router and its sim both told to stop by the
kernel when their parent is killed) cannot keep the process running.
"""

import signal
import threading
from collections.abc import Callable

STOP_GRACE_S = 5  # a bus process holds nothing to save: its stop is closing its session
LAND_GRACE_S = 15  # a drone client lands first (up to 5 s) and then closes its links
SAVE_GRACE_S = 30  # a training process writes its checkpoint and state first


def stop_on_signals(stop: Callable[[], None], grace_s: float = STOP_GRACE_S) -> None:
    """Call from the main thread. `stop` should only ask (set an event): the work unwinds elsewhere."""
    def handler(signum, frame):
        end_after(grace_s)
        stop()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, handler)


def end_after(grace_s: float) -> None:
    """The kernel ends this process in grace_s seconds; a second request keeps the first deadline."""
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    if signal.getitimer(signal.ITIMER_REAL)[0] == 0:
        signal.setitimer(signal.ITIMER_REAL, grace_s)


def wait_for_stop(stop: threading.Event, poll_s: float = 0.25) -> None:
    """Block the main thread until `stop` is set. Never a bare stop.wait(): the kernel may hand
    SIGTERM to any thread (zenoh's own, say), and Python then runs its handler only once the main
    thread next executes bytecode, which a lock wait without timeout never does."""
    while not stop.wait(poll_s):
        pass
