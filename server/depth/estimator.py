"""Depth estimators: an RGB uint8 H×W×3 frame in, float32 metric depth (metres) out.

- `oracle`: the sim's evaluation-only depth part; refuses frames that come without one.
- `oracle-noise`: the same with an error of a known kind (server/depth/error_depth.py; `--depth-model
  0.2`, `0,0.6` or `borrowed`): what each kind of depth error costs a flight.
- `learned`: our own monocular network (server/depth/model.py), trained on sim renders; 160×90 frames
  run on its shipped ONNX twin (ONNX Runtime, the same metres in less time), others on torch. A
  two-frame network (TwoFrameDepth) also reads the previous frame and the step it was told.
- `motion`: `learned`, its scale fixed by the image expansion of a known forward step
  (server/depth/motion.py); it keeps the previous frame, and the stepper tells it each move.
- `file`: a user-supplied TorchScript model, e.g. for a real drone.
- `onnx`: a user-supplied ONNX model run by ONNX Runtime, metric or relative inverse depth, the
  latter scaled by the commanded step (server/depth/onnx_depth.py).
Only an estimator with `camera_only = True` lets a session call itself camera-only.
"""

from server.defaults import ESTIMATORS
from server.depth.error_depth import NoisyOracleDepth, make_error_depth
from server.depth.frame_depth import WEIGHTS, FileDepth, LearnedDepth, OracleDepth, TwoFrameDepth, check_frame, learned
from server.depth.motion import MotionDepth

NAMES = ESTIMATORS
__all__ = ["NAMES", "WEIGHTS", "FileDepth", "LearnedDepth", "MotionDepth", "NoisyOracleDepth", "OracleDepth",
           "TwoFrameDepth", "check_frame", "make_estimator"]


def make_estimator(name: str, model: str | None = None):
    if name == "oracle":
        return OracleDepth()
    if name == "oracle-noise":
        return make_error_depth(model)
    if name == "learned":
        return learned(model or WEIGHTS)  # a two-frame network keeps its last frame
    if name == "motion":
        return MotionDepth(model or WEIGHTS)
    if name == "file":
        if not model:
            raise ValueError("the file depth estimator needs a model path (--depth-model)")
        return FileDepth(model)
    if name == "onnx":
        if not model:
            raise ValueError("the onnx depth estimator needs a model path (--depth-model)")
        from server.depth.onnx_depth import OnnxDepth  # onnxruntime only when asked for

        return OnnxDepth(model)
    raise ValueError(f"unknown depth estimator {name!r}; choose one of {NAMES}")
