"""The `onnx` depth estimator: a user's ONNX depth model, run by ONNX Runtime on the CPU, for a real
drone whose frames our sim-trained network has never seen (docs/architecture.md, "Depth").

The model takes float32 [1, 3, H, W] RGB, (x / 255 - mean) / std, and returns [1, (1,) h, w]. A JSON
file beside it (`model.onnx` -> `model.json`, optional) says what it returns and how it is fed:

    {"output": "metric" | "inverse", "mean": [r, g, b], "std": [r, g, b], "input_size": [H, W]}

- **metric** (the default): metres, used as they are.
- **inverse**: relative inverse depth (larger is nearer, up to a scale), as Depth Anything and MiDaS
  give it. Depth is Z = a / r. The scale a comes from the one metric fact a drone has, its commanded
  forward step: after each forward move the motion cue's image expansion gives the centre's
  distance Z′ (server/depth/motion.py `expansion_depth`); where the match is sharp, a = Z′ · r_c
  (r_c, the centre's median). The scale used is the median of the last `SCALE_WINDOW` such samples,
  so one bad match moves it little; it persists across turns. Before the first sample it is
  `"scale"` from the JSON, or else each frame's centre is put at `PRIOR_M`.
Models with a fixed input size get the frame resized to it; the output is resized to the frame.
"""

from collections import deque
from pathlib import Path

import cv2
import numpy as np

from server.depth.frame_depth import check_frame
from server.depth.motion import expansion_depth
from server.depth.onnx_model import OnnxModel

SCALE_WINDOW = 9  # cue samples the inverse scale is the median of
PRIOR_M = 3.0  # an inverse model's centre distance before any cue: the middle of an indoor room
MIN_NCC, MIN_GAIN = 0.8, 0.1  # a sharp expansion match, as the motion estimator takes one
EPS = 1e-6


def centre(d: np.ndarray) -> np.ndarray:
    """The centre window the motion cue measures: the middle third of rows, a quarter of columns."""
    h, w = d.shape
    return d[h // 3:h - h // 3, 3 * w // 8:w - 3 * w // 8]


class OnnxDepth(OnnxModel):
    name, camera_only = "onnx", True

    def __init__(self, path: str | Path, threads: int = 1):
        super().__init__(path, threads)
        self.scale0: float | None = self.spec.get("scale")
        self.samples: deque[float] = deque(maxlen=SCALE_WINDOW)
        self._prev: np.ndarray | None = None
        self._step: float | None = None
        self.last: dict = {}  # the last estimate's cue and scale (for tests and benches)

    def moved(self, step_m: float | None) -> None:
        """The camera moved `step_m` metres along its axis since the last frame (None: a turn or a
        restart). Only an inverse model uses it."""
        self._step = step_m

    def raw(self, frame) -> np.ndarray:
        """The model's own output at the frame's size (metres, or relative inverse depth)."""
        return self.run(check_frame(frame))

    def estimate(self, frame, oracle_depth=None) -> np.ndarray:
        f = check_frame(frame)
        y = self.raw(f)
        if self.output == "metric":
            return y
        grey = cv2.GaussianBlur(cv2.cvtColor(f, cv2.COLOR_RGB2GRAY).astype(np.float32), (3, 3), 0)
        prev, step, self._prev, self._step = self._prev, self._step, grey, None
        r = np.maximum(y, EPS)
        r_c = float(np.median(centre(r)))
        self.last = {}
        if prev is not None and step is not None and prev.shape == grey.shape:
            cue = expansion_depth(prev, grey, step)
            if cue is not None and cue[1] >= MIN_NCC and cue[2] >= MIN_GAIN:
                self.samples.append(cue[0] * r_c)
                self.last = {"depth_m": cue[0], "ncc": cue[1], "gain": cue[2]}
        a = self.scale()
        if a is None:
            a = PRIOR_M * r_c  # no scale yet: the centre at the prior distance
        self.last["scale"] = a
        return (a / r).astype(np.float32)

    def scale(self) -> float | None:
        """a in Z = a / r: the median of the recent cue samples, else the JSON's, else None."""
        return float(np.median(self.samples)) if self.samples else self.scale0

    def resolution(self, frame_shape) -> tuple[int, int]:
        return tuple(frame_shape[:2])
