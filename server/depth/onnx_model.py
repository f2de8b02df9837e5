"""An ONNX depth model run by ONNX Runtime's CPU provider, fed as the JSON file beside it says
(`model.onnx` -> `model.json`): the `onnx` estimator (server/depth/onnx_depth.py) and our own
network's ONNX twin (server/depth/frame_depth.py `LearnedDepth`) both run through it."""

import json
from pathlib import Path

import cv2
import numpy as np

OUTPUTS = ("metric", "inverse")
SIDE_KEYS = ("output", "mean", "std", "input_size", "scale", "source_sha256")


def read_sidecar(model: Path) -> dict:
    p = model.with_suffix(".json")
    if not p.is_file():
        return {}
    try:
        spec = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{p}: not JSON ({e})") from None
    if not isinstance(spec, dict):
        raise ValueError(f"{p}: expected an object with output, mean, std, input_size")
    unknown = set(spec) - set(SIDE_KEYS)
    if unknown:
        raise ValueError(f"{p}: unknown keys {sorted(unknown)} (known: {', '.join(SIDE_KEYS)})")
    if spec.get("output", "metric") not in OUTPUTS:
        raise ValueError(f"{p}: output must be one of {OUTPUTS}, got {spec['output']!r}")
    for k in ("mean", "std"):
        v = spec.get(k)
        if v is not None and (not isinstance(v, list) or len(v) != 3 or not all(isinstance(x, (int, float)) for x in v)
                              or (k == "std" and min(v) <= 0)):
            raise ValueError(f"{p}: {k} must be three numbers{' > 0' if k == 'std' else ''}, got {v!r}")
    size = spec.get("input_size")
    if size is not None and (not isinstance(size, list) or len(size) != 2 or not all(isinstance(x, int) and x > 0
                                                                                      for x in size)):
        raise ValueError(f"{p}: input_size must be [H, W] in pixels, got {size!r}")
    scale = spec.get("scale")
    if scale is not None and (not isinstance(scale, (int, float)) or scale <= 0):
        raise ValueError(f"{p}: scale must be a positive number, got {scale!r}")
    return spec


class OnnxModel:
    """An ONNX depth model on ONNX Runtime's CPU provider, as its side file says to feed it."""

    def __init__(self, path: str | Path, threads: int = 1):
        try:
            import onnxruntime as ort
        except ImportError:
            raise ValueError("the onnx depth estimator needs onnxruntime (a dependency of navren: "
                             "pip install -e .)") from None

        p = Path(path)
        if not p.is_file():
            raise ValueError(f"depth model file {p} does not exist")
        spec = read_sidecar(p)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = threads  # one core per estimator, as torch's
        try:
            self.session = ort.InferenceSession(str(p), opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # noqa: BLE001 (onnxruntime raises its own exception types for every bad file)
            raise ValueError(f"{p} is not an ONNX model ONNX Runtime can run: {str(e).splitlines()[0]}") from None
        inputs = self.session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise ValueError(f"{p}: expected one input [1, 3, H, W], got "
                             f"{[(i.name, i.shape) for i in inputs]}")
        self.input = inputs[0].name
        fixed = [d for d in inputs[0].shape[2:] if isinstance(d, int)]
        self.size = tuple(spec["input_size"]) if "input_size" in spec else (
            tuple(inputs[0].shape[2:]) if len(fixed) == 2 else None)
        self.output = spec.get("output", "metric")
        self.mean = np.array(spec.get("mean", [0.0, 0.0, 0.0]), np.float32).reshape(1, 3, 1, 1)
        self.std = np.array(spec.get("std", [1.0, 1.0, 1.0]), np.float32).reshape(1, 3, 1, 1)
        self.model = str(p)
        self.spec = spec

    def run(self, f: np.ndarray) -> np.ndarray:
        """The model's own output at the size of `f` (an RGB uint8 HxWx3 frame): metres, or relative
        inverse depth."""
        h, w = f.shape[:2]
        x = f if self.size is None or self.size == (h, w) else cv2.resize(f, self.size[::-1],
                                                                          interpolation=cv2.INTER_AREA)
        x = (x.transpose(2, 0, 1)[None].astype(np.float32) / 255.0 - self.mean) / self.std
        y = np.asarray(self.session.run(None, {self.input: x})[0])
        d = y.squeeze()
        if d.ndim != 2:
            raise ValueError(f"depth model {self.model} returned shape {y.shape}, expected [1, (1,) h, w]")
        if not np.isfinite(d).all():
            raise ValueError(f"depth model {self.model} returned non-finite values")
        d = d.astype(np.float32, copy=False)
        return d if d.shape == (h, w) else cv2.resize(d, (w, h), interpolation=cv2.INTER_LINEAR)
