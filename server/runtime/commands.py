"""The expert's command queue (teleop): bounded, and the safety commands jump it.

A person at the keyboard can type faster than the vehicle moves. Queued moves are flown in
order, up to `capacity`; beyond that a move is refused (the panel answers 429). `land` and
`emergency` clear whatever moves are waiting and go first: when a person says stop, the
vehicle must not first fly the ten forwards still queued.
"""

import queue
import threading
from collections import deque

from protocol import Action

URGENT = (Action.emergency, Action.land)


class QueueFull(RuntimeError):
    pass


class CommandQueue:
    def __init__(self, capacity: int = 16):
        self.capacity = capacity
        self._q: deque[Action] = deque()
        self._cv = threading.Condition()

    def put(self, a: Action) -> None:
        with self._cv:
            if a in URGENT:
                self._q = deque([a, *[x for x in self._q if x in URGENT]])  # the waiting moves are dropped
            elif len(self._q) >= self.capacity:
                raise QueueFull(f"{len(self._q)} expert commands are waiting already (the most is {self.capacity})")
            else:
                self._q.append(a)
            self._cv.notify()

    def get(self, timeout: float | None = None) -> Action:
        with self._cv:
            if not self._cv.wait_for(lambda: self._q, timeout):
                raise queue.Empty
            return self._q.popleft()

    def get_nowait(self) -> Action:
        return self.get(timeout=0)

    def qsize(self) -> int:
        with self._cv:
            return len(self._q)
