"""Losses on what the reward reads from a depth map (docs/architecture.md, "Depth").

The map loss (server/depth/train.py) weighs every pixel alike, but Algorithm 1 reads three
numbers from the map: the window distances d_l, d_c, d_r (the mean of each window's nearest
n %, server/rl/reward.py), and the virtual crash reads one bit, clearance < d_thresh. These
losses train those directly, beside the map loss:

    window loss = mean over windows of  w * |log d̂_win - log d_win|,  w = 1 + NEAR_BOOST where
                  the true d_win < 2 d_thresh (metres), else 1
    crash loss  = BCE(sigmoid((log d_thresh - log ĉ) / TAU), c < d_thresh)

with d̂_win the predicted map's window distance over the true map's windows (their size depends
on the global depth; the true map's is the one a correct estimate would give), c the clearance
in metres (the nearest window where crash_windows is "all", else the centre) and ĉ the same
from the prediction. The nearest-n % selection is a top-k, so the gradient flows to those pixels.
"""

import math

import numpy as np
import torch
import torch.nn.functional as F

from server.rl.reward import RewardSettings, global_depth, windows

NEAR_BOOST = 3.0  # near windows count 4x: a virtual crash is called there
TAU = 0.1  # the crash logit's width in log-metres: ±10 % around d_thresh spans most of the sigmoid


def thresh_m(rs: RewardSettings) -> float:
    """d_thresh in metres (it is scaled: metres / cap / (1 + alpha))."""
    return rs.d_thresh * rs.depth_cap_m * (1.0 + rs.alpha)


def _nearest_mean(v: torch.Tensor, n_pct: float) -> torch.Tensor:
    n = max(1, math.ceil(round(n_pct * v.numel() / 100.0, 9)))  # as reward.window_distance counts them
    return torch.topk(v.reshape(-1), n, largest=False).values.mean()


def window_distances(pred: torch.Tensor, gt: torch.Tensor, rs: RewardSettings) -> tuple[torch.Tensor, torch.Tensor]:
    """([B, 3] predicted, [B, 3] true) window distances in metres, over the true map's windows.
    Both maps are read as the reward reads them: no return (<= 0) or beyond the cap is the cap."""
    cap = rs.depth_cap_m
    g_true = torch.where(gt > 0, gt.clamp(max=cap), torch.full_like(gt, cap))
    p = pred.clamp(1e-3, cap)
    out_p, out_g = [], []
    gt_np = g_true.detach().cpu().numpy().astype(np.float64)
    for b in range(pred.shape[0]):
        wins = windows(tuple(gt.shape[1:]), global_depth(gt_np[b], rs), rs)
        out_p.append(torch.stack([_nearest_mean(p[b][w], rs.n_pct) for w in wins]))
        out_g.append(torch.stack([_nearest_mean(g_true[b][w], rs.n_pct) for w in wins]))
    return torch.stack(out_p), torch.stack(out_g)


def decision_losses(pred: torch.Tensor, gt: torch.Tensor, rs: RewardSettings) -> tuple[torch.Tensor, torch.Tensor]:
    """(window loss, crash loss) for predicted and true maps [B, H, W] in metres."""
    wp, wg = window_distances(pred, gt, rs)
    t = thresh_m(rs)
    weight = 1.0 + NEAR_BOOST * (wg < 2 * t).float()
    window = (weight * (torch.log(wp) - torch.log(wg.clamp_min(1e-3))).abs()).mean()
    if rs.crash_windows == "all":
        cp, cg = wp.min(dim=1).values, wg.min(dim=1).values
    else:
        cp, cg = wp[:, 1], wg[:, 1]
    logit = (math.log(t) - torch.log(cp)) / TAU
    crash = F.binary_cross_entropy_with_logits(logit, (cg < t).float())
    return window, crash
