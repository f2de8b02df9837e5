"""`navren depth export` (DepthNet to ONNX) and `navren bench depth-runtime` (torch and ONNX Runtime
side by side: time per frame and parity on rendered views)."""

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from protocol.depth_shards import read_shards
from server.evaluation.benchio import write_json


def add_onnx_parsers(dsub, bsub) -> None:
    x = dsub.add_parser("export", help="write a DepthNet checkpoint as ONNX (for `--depth onnx`)")
    x.add_argument("--model", help="checkpoint (default: the shipped one)")
    x.add_argument("--out", required=True, help="the .onnx file (a .json beside it says what it returns)")
    x.add_argument("--size", default="160x90", help="frame size WxH it is traced at (default 160x90)")
    x.set_defaults(func=cmd_export)
    b = bsub.add_parser("depth-runtime", help="DepthNet on torch and on ONNX Runtime: ms per frame and parity")
    b.add_argument("--json", required=True)
    b.add_argument("--model", help="checkpoint (default: the shipped one)")
    b.add_argument("--frames", type=int, default=200, help="timed single-frame estimates per runtime and thread count")
    b.add_argument("--views", type=int, default=40, help="rendered views per arena for the parity check")
    b.set_defaults(func=cmd_bench_runtime)


def size_arg(s: str) -> tuple[int, int]:
    """'WxH' -> (H, W)."""
    try:
        w, h = (int(v) for v in s.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size must be WxH in pixels, e.g. 160x90, got {s!r}") from None
    if w < 1 or h < 1:
        raise ValueError(f"--size must be positive, got {s!r}")
    return h, w


def cmd_export(args) -> int:
    from server.depth.frame_depth import WEIGHTS
    from server.depth.onnx_export import export_depthnet

    try:
        out = export_depthnet(args.model or WEIGHTS, args.out, size_arg(args.size))
    except ValueError as e:
        print(f"navren depth export: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out} and {out.with_suffix('.json')} ({out.stat().st_size / 1e6:.2f} MB); "
          f"fly it with --depth onnx --depth-model {out}")
    return 0


def rendered_views(arenas: list[str], n: int, seed: int = 7) -> np.ndarray:
    """`n` random evaluation views per arena, rendered by the sim in its own process."""
    frames = []
    for i, arena in enumerate(arenas):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, "-m", "sim_client.depth_dataset", "--out", tmp, "--arena", arena, "--eval",
                   "--n", str(n), "--seed", str(seed + i)]
            if subprocess.call(cmd, stdout=subprocess.DEVNULL):
                raise ValueError(f"rendering arena {arena} failed")
            frames.append(read_shards(tmp)[0])
    return np.concatenate(frames)


def cmd_bench_runtime(args) -> int:
    import torch

    from server.depth.frame_depth import WEIGHTS, LearnedDepth
    from server.depth.onnx_depth import OnnxDepth
    from server.depth.onnx_export import FRAME, export_depthnet, parity, time_estimator

    model = args.model or WEIGHTS
    views = rendered_views(["hallway", "sc_room"], args.views)
    frame = views[0]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        onnx_file = export_depthnet(model, Path(tmp) / "depthnet.onnx", FRAME)
        par = parity(views, model, onnx_file)
        for threads in (1, 2):
            torch.set_num_threads(threads)
            rows.append({"runtime": "torch", "threads": threads,
                         **time_estimator(LearnedDepth(model, runtime="torch"), frame, args.frames)})
            rows.append({"runtime": "onnxruntime", "threads": threads,
                         **time_estimator(OnnxDepth(onnx_file, threads=threads), frame, args.frames)})
    print(f"DepthNet {FRAME[1]}x{FRAME[0]}, one frame at a time, {args.frames} frames ({os.cpu_count()} cores)")
    print(f"{'runtime':<13}{'threads':>8}{'ms median':>11}{'ms p90':>9}")
    for r in rows:
        print(f"{r['runtime']:<13}{r['threads']:>8}{r['ms_median']:>11.2f}{r['ms_p90']:>9.2f}")
    print(f"parity over {par['frames']} rendered views: median |torch - onnx| {par['median_m'] * 100:.4f} cm, "
          f"p99 {par['p99_m'] * 100:.4f} cm, max {par['max_m'] * 100:.4f} cm")
    write_json(args.json, {"frame": f"{FRAME[1]}x{FRAME[0]}", "model": str(args.model or "shipped"),
                           "cpu_count": os.cpu_count(), "runtimes": rows, "parity": par})
    return 0
