"""Train DepthNet on sim renders (docs/architecture.md, Depth).

Loss (per mini-batch, over the valid pixels min_depth < gt < max_depth):
    SILog = 10 * sqrt(mean(d^2) - lambda * mean(d)^2),  d = log(pred) - log(gt),  lambda = 0.5
    loss  = SILog + 0.1 * mean(|pred - gt|)   (metres)
Beside it, optionally, the losses on what the reward reads (server/depth/decision_loss.py):
    loss += window_weight * window loss + crash_weight * crash loss   (navren's reward settings)
SILog is BTS's scale-invariant log loss. With lambda = 1 it is blind to a global scale (a
constant offset in log depth costs nothing), which would lose the metric scale the reward needs;
with lambda = 0.5 a scale error s = mean(d) still costs (1 - lambda) * s^2 (Eigen et al.'s choice),
and the L1 term in metres anchors the scale further.

Optimiser AdamW with a one-cycle cosine LR (10 % warm-up to `lr`, then cosine down). Light
augmentation on the training split only: horizontal flip of rgb and depth together (p = 0.5),
colour jitter on rgb (brightness, contrast, saturation, each x U[0.8, 1.2]).

Deterministic for a seed: the net's init, the shuffles and the augmentation draws come from
seeded generators, the thread count is fixed for the run and torch's deterministic algorithms
are on (CPU); two runs with the same data, seed and thread count give identical losses.

On a GPU (`device="cuda"`) the whole set is copied to the device once (uint8 frames, float32
depth: 7 GB for 72k frames at 160x90), so batches are gathered and augmented there and the
device never waits for a loader; `amp` runs the forward pass in bfloat16 autocast (no loss
scaling needed), and `max_seconds` ends training at a time bound with the best epoch kept.

Validation split: the LAST ceil(val_fraction * N) frames, contiguous, so frames of one scene or
shard stay on one side when the generator writes them in order (a random split would put near
duplicates on both sides and flatter the numbers).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from server.depth.decision_loss import decision_losses
from server.depth.metrics import MetricAccumulator
from server.depth.model import (
    DepthNet,
    DepthNetConfig,
    load_checkpoint,
    n_params,
    predict,
    save_checkpoint,
    step_plane,
    with_prev_input,
)
from server.rl.method import reward_settings

SILOG_LAMBDA = 0.5
SILOG_SCALE = 10.0
L1_WEIGHT = 0.1
MIN_DEPTH = 0.1  # metres; gt at or below is treated as invalid (0 = no return)
JITTER = 0.2  # colour jitter factors in [1 - JITTER, 1 + JITTER]
LOSS_DOC = f"{SILOG_SCALE:g}*SILog(lambda={SILOG_LAMBDA}) + {L1_WEIGHT}*L1(m) over valid pixels"


def depth_loss(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor,
               lam: float = SILOG_LAMBDA, l1_weight: float = L1_WEIGHT) -> torch.Tensor:
    """Scale-aware SILog (lambda < 1) + L1 in metres over the valid pixels; 0 if none is valid."""
    if not bool(valid.any()):
        return pred.sum() * 0.0
    p, g = pred[valid], gt[valid]
    d = torch.log(p.clamp_min(1e-4)) - torch.log(g)
    silog = SILOG_SCALE * torch.sqrt((d * d).mean() - lam * d.mean() ** 2 + 1e-8)
    return silog + l1_weight * (p - g).abs().mean()


def loss_doc(window_weight: float = 0.0, crash_weight: float = 0.0) -> str:
    terms = ((window_weight, "window(navren)"), (crash_weight, "crash(navren)"))
    extra = "".join(f" + {w:g}*{name}" for w, name in terms if w)
    return LOSS_DOC + extra


def _augment(x: torch.Tensor, d: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """x: RGB [B, 3k, H, W] in [0, 1] (k frames of one camera), d: [B, H, W]. Joint h-flip, colour
    jitter on x only, the same for the k frames of a sample."""
    b, c, h, w = x.shape
    flip = torch.rand(b, generator=gen, device=gen.device) < 0.5
    x = torch.where(flip.view(b, 1, 1, 1), x.flip(-1), x)
    d = torch.where(flip.view(b, 1, 1), d.flip(-1), d)
    f = 1.0 + JITTER * (2.0 * torch.rand(3, b, generator=gen, device=gen.device) - 1.0)
    x = x.reshape(b * c // 3, 3, h, w)
    f = f.repeat_interleave(c // 3, dim=1)
    n = x.shape[0]
    x = x * f[0].view(n, 1, 1, 1)  # brightness
    m = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - m) * f[1].view(n, 1, 1, 1) + m  # contrast
    gray = (0.299 * x[:, 0:1] + 0.587 * x[:, 1:2] + 0.114 * x[:, 2:3])
    x = (x - gray) * f[2].view(n, 1, 1, 1) + gray  # saturation
    return x.clamp_(0.0, 1.0).reshape(b, c, h, w), d


def _batch(rgb, depth, idx: np.ndarray, cfg: DepthNetConfig, gen: torch.Generator | None, prev=None, step=None):
    """A normalised, augmented batch; from numpy arrays (CPU) or from tensors already on the device.
    A two-frame config reads `prev` (frames like `rgb`) and `step` (metres, [N]) too."""
    frames = [rgb] + ([prev] if cfg.prev else [])
    if isinstance(rgb, torch.Tensor):
        i = torch.from_numpy(idx).to(rgb.device)
        x = torch.cat([f[i].permute(0, 3, 1, 2).float().div_(255.0) for f in frames], 1)
        d = depth[i]
    else:
        x = torch.cat([torch.from_numpy(f[idx]).permute(0, 3, 1, 2).float().div_(255.0) for f in frames], 1)
        d = torch.from_numpy(np.asarray(depth[idx], dtype=np.float32))
    if gen is not None:
        x, d = _augment(x, d, gen)
    k = x.shape[1] // 3
    mean = torch.tensor(cfg.mean, device=x.device).view(1, 3, 1, 1).repeat(1, k, 1, 1)
    std = torch.tensor(cfg.std, device=x.device).view(1, 3, 1, 1).repeat(1, k, 1, 1)
    x = (x - mean) / std
    if cfg.prev:
        s = step[torch.from_numpy(idx).to(step.device)] if isinstance(step, torch.Tensor) else torch.from_numpy(
            np.asarray(step[idx], np.float32))
        x = torch.cat([x, step_plane(s.to(x.device), x)], 1)
    return x, d


def evaluate(net: DepthNet, rgb: np.ndarray, depth_m: np.ndarray, min_depth: float = MIN_DEPTH,
             max_depth: float | None = None, chunk: int = 64, prev=None, step=None) -> dict:
    """Pooled AbsRel / RMSE / delta1 of `net` on frames rgb [N,H,W,3] uint8 vs depth_m [N,H,W]."""
    acc = MetricAccumulator(min_depth, max_depth or net.cfg.max_depth)
    two = net.cfg.prev and prev is not None
    for i in range(0, len(rgb), chunk):
        sl = slice(i, i + chunk)
        acc.update(predict(net, rgb[sl], batch_size=chunk, prev=prev[sl] if two else None,
                           step_m=step[sl] if two else None), depth_m[sl])
    return acc.result()


def plot_curve(step_losses: list[float], history: list[dict], path: str | Path, steps_per_epoch: int) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(np.arange(1, len(step_losses) + 1), step_losses, lw=0.7, alpha=0.6, label="step")
    ep = [h["epoch"] for h in history]
    ax[0].plot([e * steps_per_epoch for e in ep], [h["train_loss"] for h in history], "o-", label="epoch mean")
    ax[0].set(title=f"train loss ({LOSS_DOC})", xlabel="step", yscale="log")
    ax[0].legend()
    val = [(h["epoch"], h["val"]["abs_rel"], h["val"]["delta1"]) for h in history
           if h.get("val") and h["val"]["n"] > 0]
    if val:
        ax[1].plot([v[0] for v in val], [v[1] for v in val], "o-", color="C3", label="AbsRel")
        ax[1].set(title="validation", xlabel="epoch", ylabel="AbsRel")
        t = ax[1].twinx()
        t.plot([v[0] for v in val], [v[2] for v in val], "s--", color="C2", label="delta1")
        t.set_ylabel("delta1")
        t.set_ylim(0, 1)
    else:
        ax[1].set(title="validation (no val split)")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p


# Long on purpose: one training loop read top to bottom (data, epochs, validation, best checkpoint), as CleanRL writes one.
def train_depth(rgb: np.ndarray, depth_m: np.ndarray, *, epochs: int, batch: int = 32, lr: float = 2e-3,
                seed: int = 0, val_fraction: float = 0.1, out: str | Path | None = None,
                curve_png: str | Path | None = None, progress: bool = True,
                log: Callable[[str], None] | None = None, command: str = "", dataset: dict | None = None,
                cfg: DepthNetConfig | None = None, threads: int | None = None, weight_decay: float = 1e-4,
                min_depth: float = MIN_DEPTH, augment: bool = True, init: str | Path | None = None,
                device: str = "cpu", amp: bool = False, max_seconds: float | None = None,
                window_weight: float = 0.0, crash_weight: float = 0.0, prev_rgb: np.ndarray | None = None,
                step_m: np.ndarray | None = None) -> dict:
    """Train a DepthNet on rgb uint8 [N,H,W,3] and depth_m float metres [N,H,W]: a fresh one, or
    the checkpoint `init` further (its config wins over `cfg`; a one-frame `init` with a two-frame
    `cfg` is widened by with_prev_input). A two-frame net (cfg.prev) trains on `prev_rgb` (like rgb)
    and `step_m` ([N] metres along the axis, 0 where the move was none).

    Keeps the epoch with the lowest validation AbsRel (the last epoch when there is no val split)
    and saves it with save_checkpoint at `out` (path without suffix) whenever it improves, then
    once more at the end with the whole history in its meta. `dataset` (e.g. the shard manifest's
    seed and n) and `command` go into the checkpoint meta. Returns a JSON-able dict:
    metrics (the saved epoch's val metrics), last_metrics, best_epoch, epoch_losses,
    step_losses, history, params, checkpoint, curve_png, n_train, n_val, seconds.
    """
    rgb = np.asarray(rgb)
    depth_m = np.asarray(depth_m)
    if rgb.dtype != np.uint8 or rgb.ndim != 4 or rgb.shape[-1] != 3:
        raise ValueError(f"rgb must be uint8 [N,H,W,3], got {rgb.dtype} {rgb.shape}")
    if not np.issubdtype(depth_m.dtype, np.floating):
        raise ValueError(f"depth_m must be float metres, got {depth_m.dtype} (shards store depth_mm: divide by 1000)")
    if depth_m.shape != rgb.shape[:3]:
        raise ValueError(f"depth_m {depth_m.shape} does not match rgb {rgb.shape[:3]}")
    if epochs < 1 or batch < 1 or not lr > 0 or not 0 <= val_fraction < 1:
        raise ValueError("need epochs >= 1, batch >= 1, lr > 0 and 0 <= val_fraction < 1")
    if not (window_weight >= 0 and crash_weight >= 0):
        raise ValueError(f"loss weights must be >= 0, got window {window_weight}, crash {crash_weight}")
    rs = reward_settings("navren")  # the reward the flights read the windows and the crash call with
    n = len(rgb)
    n_val = min(n - 2, math.ceil(val_fraction * n)) if val_fraction > 0 else 0
    n_train = n - n_val
    if n_train < 2:
        raise ValueError(f"need at least 2 training frames, got {n} frames with val_fraction {val_fraction}")
    start = load_checkpoint(init) if init is not None else None
    if start and cfg is not None and cfg.prev and not start[1].prev:
        wide = with_prev_input(start[0])
        start = (wide, wide.cfg, start[2])
    cfg = start[1] if start else (cfg or DepthNetConfig())
    if cfg.prev:
        if prev_rgb is None or step_m is None:
            raise ValueError("a two-frame net trains on prev_rgb and step_m beside rgb")
        prev_rgb, step_m = np.asarray(prev_rgb), np.asarray(step_m, np.float32)
        if prev_rgb.shape != rgb.shape or prev_rgb.dtype != np.uint8 or step_m.shape != (len(rgb),):
            raise ValueError(f"prev_rgb {prev_rgb.dtype}{prev_rgb.shape} / step_m {step_m.shape} do not match "
                             f"rgb {rgb.shape}")
    steps_per_epoch = n_train // batch if n_train >= batch else 1  # drop the ragged last batch (BN)
    eff_batch = min(batch, n_train)
    emit = log or (lambda s: None)
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device}: this torch ({torch.__version__}) sees no CUDA device; train with --device cpu")

    prev_threads = torch.get_num_threads()
    threads = int(threads or prev_threads)
    prev_det = torch.are_deterministic_algorithms_enabled()
    prev_det_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    t0 = time.time()
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(dev.type == "cpu")  # cuDNN's fastest kernels are not all deterministic
    try:
        with torch.random.fork_rng(devices=[]):  # leave the caller's global RNG as it was
            torch.manual_seed(seed)
            net = DepthNet(cfg)
            if start:
                net.load_state_dict(start[0].state_dict())
            net.to(dev)
            gen = torch.Generator().manual_seed(seed + 1)  # shuffles
            aug_gen = torch.Generator(dev).manual_seed(seed + 2) if augment else None
            opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=weight_decay)
            sched = torch.optim.lr_scheduler.OneCycleLR(
                opt, max_lr=lr, total_steps=epochs * steps_per_epoch, pct_start=0.1,
                anneal_strategy="cos", cycle_momentum=False)
            params = n_params(net)
            meta_train = {"epochs": epochs, "batch": eff_batch, "lr": lr, "seed": seed, "val_fraction": val_fraction,
                          "weight_decay": weight_decay, "threads": threads, "optimizer": "AdamW",
                          "schedule": "OneCycleLR(cos, pct_start=0.1)", "loss": loss_doc(window_weight, crash_weight),
                          "min_depth": min_depth,
                          "augment": "hflip(rgb+depth), colour jitter 0.2 (rgb)" if augment else "none",
                          "init": str(init) if init is not None else None, "n_train": n_train, "n_val": n_val,
                          "frame_hw": list(rgb.shape[1:3]),
                          "val_split": "last n_val frames", "torch": torch.__version__, "device": str(dev),
                          "amp": "bfloat16 autocast" if amp else None, "max_seconds": max_seconds,
                          "gpu": torch.cuda.get_device_name(dev) if dev.type == "cuda" else None}
            emit(f"depth: {params} params, {n_train} train / {n_val} val frames {rgb.shape[1]}x{rgb.shape[2]}, "
                 f"{epochs} epochs x {steps_per_epoch} steps of {eff_batch}, {threads} threads")

            step_losses: list[float] = []
            history: list[dict] = []
            best: dict | None = None
            best_state = None
            ckpt = None
            rgb_tr, d_tr = rgb[:n_train], depth_m[:n_train]
            rgb_val, d_val = rgb[n_train:], depth_m[n_train:]
            two = cfg.prev
            prev_tr, step_tr = (prev_rgb[:n_train], step_m[:n_train]) if two else (None, None)
            prev_val, step_val = (prev_rgb[n_train:], step_m[n_train:]) if two else (None, None)
            if dev.type != "cpu":  # the whole training split on the device, once
                rgb_tr = torch.from_numpy(np.ascontiguousarray(rgb_tr)).to(dev)
                d_tr = torch.from_numpy(np.ascontiguousarray(d_tr, dtype=np.float32)).to(dev)
                if two:
                    prev_tr = torch.from_numpy(np.ascontiguousarray(prev_tr)).to(dev)
                    step_tr = torch.from_numpy(np.ascontiguousarray(step_tr)).to(dev)
                torch.backends.cudnn.benchmark = True
            timed_out = False

            def meta(final: bool) -> dict:
                return {"command": command, "dataset": dataset or {}, "train": meta_train, "params": params,
                        "best_epoch": best["epoch"] if best else None,
                        "metrics": best["val"] if best else None, "history": history,
                        "complete": final, "timed_out": timed_out, "seconds": round(time.time() - t0, 1)}

            for epoch in range(1, epochs + 1):
                if timed_out:
                    break
                net.train()
                perm = torch.randperm(n_train, generator=gen).numpy()
                losses = []
                bar = tqdm(range(steps_per_epoch), desc=f"depth epoch {epoch}/{epochs}", disable=not progress,
                           leave=False, unit="step")
                for s in bar:
                    idx = np.sort(perm[s * eff_batch:(s + 1) * eff_batch])
                    x, d = _batch(rgb_tr, d_tr, idx, cfg, aug_gen, prev_tr, step_tr)
                    valid = torch.isfinite(d) & (d > min_depth) & (d < cfg.max_depth)
                    with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=amp):
                        pred = net(x)[:, 0]
                    loss = depth_loss(pred.float(), d, valid)
                    if window_weight or crash_weight:
                        win, crash = decision_losses(pred.float(), d, rs)
                        loss = loss + window_weight * win + crash_weight * crash
                    if not torch.isfinite(loss):
                        raise FloatingPointError(f"depth loss is {loss.item()} at epoch {epoch} step {s}")
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()
                    sched.step()
                    losses.append(float(loss.item()))
                    bar.set_postfix(loss=f"{losses[-1]:.3f}")
                    if max_seconds is not None and time.time() - t0 > max_seconds:
                        timed_out = True  # this epoch is scored as it stands, then training ends
                        emit(f"depth: time bound of {max_seconds:.0f} s reached at epoch {epoch} step {s + 1}")
                        break
                bar.close()
                step_losses += losses
                rec = {"epoch": epoch, "train_loss": float(np.mean(losses)), "lr_end": sched.get_last_lr()[0]}
                if n_val:
                    rec["val"] = evaluate(net, rgb_val, d_val, min_depth, cfg.max_depth, prev=prev_val, step=step_val)
                history.append(rec)
                v = rec.get("val")
                score = v["abs_rel"] if v and v["n"] > 0 else -epoch  # no val: keep the last epoch
                if best is None or score < best["score"]:
                    best = {"epoch": epoch, "score": score, "val": v}
                    best_state = {k: t.detach().clone() for k, t in net.state_dict().items()}
                    if out is not None:
                        ckpt = save_checkpoint(net, cfg, out, meta(final=False))
                msg = f"depth epoch {epoch}/{epochs}: train loss {rec['train_loss']:.4f}"
                if v:
                    msg += f", val AbsRel {v['abs_rel']:.4f} RMSE {v['rmse']:.3f} m delta1 {v['delta1']:.3f}"
                emit(msg + (" *" if best["epoch"] == epoch else ""))
                if curve_png is not None:
                    plot_curve(step_losses, history, curve_png, steps_per_epoch)

            if out is not None and best_state is not None:
                last_state = {k: t.detach().clone() for k, t in net.state_dict().items()}
                net.load_state_dict(best_state)
                ckpt = save_checkpoint(net, cfg, out, meta(final=True))
                net.load_state_dict(last_state)
    finally:
        torch.set_num_threads(prev_threads)
        torch.use_deterministic_algorithms(prev_det, warn_only=prev_det_warn)
    return {"metrics": best["val"] if best else None, "last_metrics": history[-1].get("val"),
            "best_epoch": best["epoch"] if best else None, "epoch_losses": [h["train_loss"] for h in history],
            "step_losses": step_losses, "history": history, "params": params,
            "checkpoint": str(ckpt) if ckpt else None, "curve_png": str(curve_png) if curve_png else None,
            "n_train": n_train, "n_val": n_val, "timed_out": timed_out, "seconds": round(time.time() - t0, 1)}
