"""A pre-trained conv trunk for the Q-network: its 5 conv layers taught geometry on sim renders.

The authors initialised their AlexNet's conv layers from ImageNet and trained the rest by RL
(DRLwithTL: "transfer learning"; docs/architecture.md, The learner and the authors' code).
Nothing may be downloaded here, so our trunk learns on the depth dataset's randomised renders
instead (arenas of the evaluation held out):
the whole Q-network layout regresses, from the frame alone, a ROWS x COLS grid of log
"distance to the closest obstacle" (the mean of the smallest 10 % of each cell's depths, as the
reward's windows are scored). Only the conv layers are kept; the FC layers start fresh in the
learner. With ~3000 data points a trunk learnt from scratch by TD sees too little to tell a
wall at 0.4 m from one at 4 m, and the Q values of the three actions stay within their noise.

    navren trunk --data data/depth-train --out server/rl/weights/trunk-cpu
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from server.rl.network import QNetwork, preprocess
from server.rl.checkpoint_files import pair_paths, read_pair_json

FORMAT = "navren-trunk/1"
ROWS, COLS, N_PCT, CAP_M = 3, 8, 10.0, 10.0
SHIPPED = Path(__file__).with_name("weights") / "trunk-cpu"
REPRODUCE = ("navren depth dataset --out data/depth-train --n 24000 --seed 1 && "
             "OMP_NUM_THREADS=1 navren trunk --data data/depth-train --epochs 6 --seed 0 "
             "--out server/rl/weights/trunk-cpu")


def depth_targets(depth: np.ndarray, rows: int = ROWS, cols: int = COLS, chunk: int = 512) -> np.ndarray:
    """log of the mean of the smallest N_PCT % depths of each cell, clipped to [0.1, CAP_M] m:
    float32 [N, rows * cols] for depth [N, H, W] in metres (H, W cropped to multiples of the grid)."""
    d = np.asarray(depth, np.float32)
    if d.ndim != 3:
        raise ValueError(f"depth must be [N, H, W] metres, got shape {d.shape}")
    n, h, w = d.shape
    ch, cw = h // rows, w // cols
    if ch < 1 or cw < 1:
        raise ValueError(f"depth {h}x{w} is smaller than the {rows}x{cols} grid")
    k = max(1, math.ceil(N_PCT / 100 * ch * cw))
    out = np.empty((n, rows * cols), np.float32)
    for i in range(0, n, chunk):
        c = np.clip(d[i:i + chunk, :rows * ch, :cols * cw], 0.1, CAP_M)
        cells = c.reshape(len(c), rows, ch, cols, cw).transpose(0, 1, 3, 2, 4).reshape(len(c), rows * cols, -1)
        out[i:i + chunk] = np.log(np.partition(cells, k - 1, axis=2)[:, :, :k].mean(axis=2))
    return out


def train_trunk(rgb: np.ndarray, depth: np.ndarray, input_size: int, widths, fc, *, epochs: int = 6,
                batch: int = 64, lr: float = 1e-3, seed: int = 0, val_fraction: float = 0.1,
                progress: bool = True) -> tuple[QNetwork, dict]:
    """Trains the Q-network layout on the grid targets; returns (net, report with val RMSE in log m)."""
    if rgb.dtype != np.uint8 or rgb.ndim != 4 or len(rgb) != len(depth):
        raise ValueError(f"need uint8 rgb [N,H,W,3] and depth [N,H,W] of equal N, got {rgb.shape} {depth.shape}")
    y = torch.from_numpy(depth_targets(depth))
    n_val = max(1, math.ceil(val_fraction * len(rgb)))
    n_tr = len(rgb) - n_val  # the last frames (whole scenes) are validation
    if n_tr < batch:
        raise ValueError(f"need more than {batch + n_val} frames, got {len(rgb)}")
    torch.manual_seed(seed)
    net = QNetwork(input_size, ROWS * COLS, widths, fc)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    steps = n_tr // batch
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=epochs * steps, pct_start=0.1)
    gen = np.random.default_rng(seed)
    t0, history = time.time(), []
    for epoch in range(1, epochs + 1):
        net.train()
        perm, losses = gen.permutation(n_tr), []
        for s in tqdm(range(steps), desc=f"trunk epoch {epoch}/{epochs}", disable=not progress, leave=False):
            idx = np.sort(perm[s * batch:(s + 1) * batch])
            frames, target = rgb[idx], y[idx]
            if gen.random() < 0.5:  # mirror: the grid's columns swap too
                frames = frames[:, :, ::-1]
                target = target.view(-1, ROWS, COLS).flip(-1).reshape(-1, ROWS * COLS)
            loss = torch.mean((net(preprocess(frames, input_size)) - target) ** 2)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
        history.append({"epoch": epoch, "train_mse": float(np.mean(losses)),
                        "val_rmse_log": evaluate_trunk(net, rgb[n_tr:], y[n_tr:], input_size)})
        if progress:
            print(f"trunk epoch {epoch}/{epochs}: train MSE {history[-1]['train_mse']:.4f}, "
                  f"val RMSE {history[-1]['val_rmse_log']:.4f} (log m)", flush=True)
    return net, {"history": history, "n_train": n_tr, "n_val": n_val, "epochs": epochs, "batch": batch, "lr": lr,
                 "seed": seed, "seconds": round(time.time() - t0, 1), "grid": [ROWS, COLS], "n_pct": N_PCT}


def evaluate_trunk(net: QNetwork, rgb: np.ndarray, y: torch.Tensor, input_size: int, chunk: int = 256) -> float:
    net.eval()
    se = 0.0
    with torch.no_grad():
        for i in range(0, len(rgb), chunk):
            se += float(((net(preprocess(rgb[i:i + chunk], input_size)) - y[i:i + chunk]) ** 2).sum())
    net.train()
    return round(math.sqrt(se / (len(rgb) * y.shape[1])), 4)


def save_trunk(net: QNetwork, path: str | Path, meta: dict) -> Path:
    """<path>.safetensors (the conv layers, float16) + <path>.json (layout and how it was made)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    st, js = pair_paths(p)
    tensors = {k: v.detach().to(torch.float16).contiguous() for k, v in net.features.state_dict().items()}
    save_file(tensors, str(st))
    info = {"format": FORMAT, "input_size": net.input_size, "widths": list(net.widths), **meta}
    js.write_text(json.dumps(info, indent=1) + "\n")
    return p


def load_trunk(net: QNetwork, path: str | Path) -> dict:
    """Loads a saved trunk into net.features; refuses one of another layout. Returns its JSON."""
    p = Path(path)
    info, st = read_pair_json(p, FORMAT, "trunk")
    if info["input_size"] != net.input_size or tuple(info["widths"]) != net.widths:
        raise ValueError(f"trunk {p} is for input {info['input_size']} widths {tuple(info['widths'])}, "
                         f"this network is input {net.input_size} widths {net.widths}")
    own = net.features.state_dict()
    net.features.load_state_dict({k: v.to(own[k].dtype) for k, v in load_file(str(st)).items()})
    return info



def apply_trunk(net: QNetwork, trunk: str | None, freeze: bool) -> QNetwork:
    """net with its conv layers from `trunk` ("shipped": SHIPPED, else a path; None: as built),
    frozen (no gradient) if `freeze`."""
    if trunk:
        load_trunk(net, SHIPPED if trunk == "shipped" else trunk)
    if freeze:
        for p in net.features.parameters():
            p.requires_grad_(False)
    return net
