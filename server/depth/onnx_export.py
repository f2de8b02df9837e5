"""Our DepthNet as an ONNX file that the `onnx` estimator runs (server/depth/onnx_depth.py), and the
runtimes side by side: `navren depth export`, `navren bench depth-runtime`.

The export takes RGB in [0, 1] and normalises inside the graph, so the file needs no side settings
but its output kind. It is traced at one frame size (the padding to a multiple of 16 and the
coordinate channels are fixed by it); frames of another size are resized to it.
"""

import json
import time
import warnings
from pathlib import Path

import numpy as np

FRAME = (90, 160)  # (H, W): the sim's and the shipped network's frame
OPSET = 17


def export_depthnet(checkpoint, out: str | Path, size: tuple[int, int] = FRAME) -> Path:
    """Write `out` (.onnx) and its side file (.json) from a DepthNet checkpoint."""
    import torch

    from server.depth.frame_depth import safetensors_sha256
    from server.depth.model import load_checkpoint

    try:
        import onnx  # noqa: F401 (torch's exporter writes the file with it)
    except ImportError:
        raise ValueError("exporting needs the onnx package: pip install -e '.[export]'") from None
    net, cfg, _ = load_checkpoint(checkpoint)
    if cfg.prev:
        raise ValueError(f"{checkpoint} is a two-frame network, which runs on torch: the export takes one frame")
    out = Path(out)
    if out.suffix != ".onnx":
        raise ValueError(f"{out}: an ONNX file's name ends in .onnx")

    class FromUnit(torch.nn.Module):  # [1, 3, H, W] in [0, 1] -> metres [1, 1, H, W]
        def __init__(self):
            super().__init__()
            self.net = net
            self.register_buffer("mean", torch.tensor(cfg.mean).view(1, 3, 1, 1))
            self.register_buffer("std", torch.tensor(cfg.std).view(1, 3, 1, 1))

        def forward(self, x):
            return self.net((x - self.mean) / self.std)

    out.parent.mkdir(parents=True, exist_ok=True)
    # With gradients on, ConvBN runs the plain conv and eval-mode BN, which ONNX Runtime fuses itself.
    # The exporter's constant folding turns weights to double (the coordinate channels' linspace), so
    # folding is left to ONNX Runtime's own graph optimisation at load.
    with torch.enable_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation and the tracer's fixed-size notes
        torch.onnx.export(FromUnit().eval(), (torch.zeros(1, 3, *size),), str(out), dynamo=False, opset_version=OPSET,
                          input_names=["rgb"], output_names=["depth_m"], do_constant_folding=False)
    # The weights it came from: `learned` runs a twin only while it matches them (frame_depth.onnx_twin).
    side = {"output": "metric", "source_sha256": safetensors_sha256(checkpoint)}
    out.with_suffix(".json").write_text(json.dumps(side) + "\n")
    return out


def parity(frames: np.ndarray, checkpoint, onnx_file) -> dict:
    """|torch - ONNX Runtime| in metres over every pixel of `frames` (uint8 [N, H, W, 3])."""
    from server.depth.frame_depth import LearnedDepth
    from server.depth.onnx_depth import OnnxDepth

    a, b = LearnedDepth(checkpoint, runtime="torch"), OnnxDepth(onnx_file)
    d = np.abs(np.stack([a.estimate(f) - b.estimate(f) for f in frames]))
    return {"median_m": float(np.median(d)), "p99_m": float(np.percentile(d, 99)), "max_m": float(d.max()),
            "frames": len(frames)}


def time_estimator(est, frame: np.ndarray, k: int = 100, warm: int = 5) -> dict:
    """Milliseconds per frame: median and 90th percentile of `k` single-frame estimates."""
    for _ in range(warm):
        est.estimate(frame)
    ts = []
    for _ in range(k):
        t0 = time.perf_counter()
        est.estimate(frame)
        ts.append((time.perf_counter() - t0) * 1e3)
    return {"ms_median": round(float(np.median(ts)), 3), "ms_p90": round(float(np.percentile(ts, 90)), 3)}
