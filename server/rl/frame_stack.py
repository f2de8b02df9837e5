"""A frame stack (docs/architecture.md, "What the camera cannot see"): a state is the vehicle's last k
views, newest first, so that an obstacle that left the 84° view before a turn is still in the state.

Acting and learning build the same stack. The store links each view to the one stored before it on the
vehicle's path (`observations.prev`, ReplayStore.stacks); a reset (a new place, a restart after a
collision, a vehicle back after it was lost) starts a new path. Where a path is shorter than k, its
oldest view repeats (as Atari's stacks at an episode's start).
"""

from collections import deque

import numpy as np


class FrameHistory:
    """The acting side: the last k frames of one vehicle's path."""

    def __init__(self, k: int):
        if k < 1:
            raise ValueError(f"a frame stack holds at least one frame, got k={k}")
        self.k = int(k)
        self._frames: deque[np.ndarray] = deque(maxlen=self.k)

    def push(self, frame: np.ndarray, fresh: bool = False) -> None:
        """The view just stored; `fresh`: the path starts here (it follows nothing seen before)."""
        if fresh:
            self._frames.clear()
        self._frames.appendleft(np.asarray(frame))

    def reset(self) -> None:
        self._frames.clear()

    def state(self) -> np.ndarray:
        """[k,H,W,3], newest first."""
        if not self._frames:
            raise ValueError("no frame pushed yet: a state needs the current view")
        frames = list(self._frames)
        return np.stack(frames + [frames[-1]] * (self.k - len(frames)))
