"""`navren bench learner`: Double-DQN updates per second at batch 32, cpu preset vs paper preset.

Each timed update is the full Learner.update: preprocess (resize + standardise) of 2 x 32 uint8
frames of the sim camera's size (90 x 160 x 3), the target (online + target forward on s'), the
forward/backward on s and the Adam step. Frames are synthetic (a fixed random pool). A few
warm-up updates are not timed. Runs on CUDA when available.
"""

from __future__ import annotations

import os
import time

import numpy as np
from server.evaluation.benchio import machine, write_json
from server.defaults import PRESETS

BATCH = 32
FRAME_HW = (90, 160)  # the sim's camera
WARMUP = 3


def _batches(rng: np.random.Generator, n: int, batch: int):
    from server.rl.learner import Batch

    pool = rng.integers(0, 256, (2 * batch, *FRAME_HW, 3), dtype=np.uint8)
    out = []
    for _ in range(n):
        i, j = rng.integers(0, len(pool), batch), rng.integers(0, len(pool), batch)
        out.append(Batch(s=pool[i], a=rng.integers(0, 3, batch).astype(np.int64),
                         r=rng.uniform(-1, 1, batch).astype(np.float32), s2=pool[j],
                         terminal=rng.random(batch) < 0.1))
    return out


def measure(preset: str, steps: int, device: str, seed: int = 0) -> dict:
    from server.rl.learner import PRESETS, Learner

    cfg = PRESETS[preset].model_copy(update={"batch": BATCH})
    learner = Learner(cfg, device=device)
    batches = _batches(np.random.default_rng(seed), WARMUP + steps, BATCH)
    for b in batches[:WARMUP]:
        learner.update(b)
    t0 = time.perf_counter()
    for b in batches[WARMUP:]:
        learner.update(b)  # returns python floats: synchronises CUDA each step
    dt = time.perf_counter() - t0
    return {"updates_per_s": round(steps / dt, 3), "input": cfg.input_size, "batch": BATCH,
            "device": _device_name(device), "steps": steps, "ms_per_update": round(1e3 * dt / steps, 2)}


def _device_name(device: str) -> str:
    import torch

    return torch.cuda.get_device_name(0) if device == "cuda" else "cpu"


def bench_learner(args) -> int:
    import torch

    device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cpu":
        torch.set_num_threads(os.cpu_count() or 1)  # the bench only: use every core of the box
    steps = max(1, int(getattr(args, "steps", 30)))
    res = {p: measure(p, steps, device) for p in PRESETS}
    result = {
        **res,
        "updates_per_s": res["cpu"]["updates_per_s"],
        "input": res["cpu"]["input"],
        "batch": BATCH,
        "device": res["cpu"]["device"],
        "threads": torch.get_num_threads(),
        "frame": f"{FRAME_HW[1]}x{FRAME_HW[0]} rgb8",
        "torch": torch.__version__,
        "machine": machine(),
    }
    _print_table(result)
    write_json(args.json, result)
    return 0


def _print_table(r: dict) -> None:
    print(f"learner updates/s, batch {r['batch']}, frames {r['frame']}, device {r['device']}, "
          f"{r['threads']} threads")
    print(f"{'preset':<8}{'input':>7}{'updates/s':>12}{'ms/update':>12}")
    for p in PRESETS:
        x = r[p]
        print(f"{p:<8}{x['input']:>7}{x['updates_per_s']:>12.2f}{x['ms_per_update']:>12.1f}")


def add_bench_learner_parser(bench_subparsers):
    """Add `learner` to the `navren bench` subparsers (--json required, --steps default 30)."""
    b = bench_subparsers.add_parser("learner", help="Double-DQN updates/s at batch 32 (cpu vs paper preset)")
    b.add_argument("--json", required=True, help="write the results here")
    b.add_argument("--steps", type=int, default=30,
                   help="timed updates per preset, after 3 warm-up (paper preset: ~2.5 s each on 2 CPU cores)")
    b.set_defaults(func=bench_learner)
    return b
