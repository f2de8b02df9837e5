"""The losses on what the reward reads (server/depth/decision_loss.py), on hand-computed cases."""

import math

import numpy as np
import pytest
import torch

from server.depth.decision_loss import NEAR_BOOST, TAU, decision_losses, thresh_m, window_distances
from server.rl.method import reward_settings
from server.rl.reward import depth_values

RS = reward_settings("navren")


def test_d_thresh_in_metres_is_the_scaled_threshold_times_cap_and_one_plus_alpha():
    assert thresh_m(RS) == pytest.approx(0.03 * 10.0 * (4 / 3))  # 0.40 m


def test_window_distances_are_the_rewards_own_on_the_true_map():
    rng = np.random.default_rng(0)
    gt = rng.uniform(0.2, 14.0, (4, 18, 32)).astype(np.float32)
    gt[0, :3, :5] = 0.0  # no return reads as the cap, as the reward reads it
    wp, wg = window_distances(torch.from_numpy(gt), torch.from_numpy(gt), RS)
    for b in range(4):
        w = depth_values(gt[b], RS)
        assert wg[b].tolist() == pytest.approx([w.d_l, w.d_c, w.d_r], rel=1e-5)
        assert wp[b].tolist() == pytest.approx(wg[b].tolist(), rel=1e-6)


def _const(v: float, shape=(1, 9, 16)) -> torch.Tensor:
    return torch.full(shape, v, dtype=torch.float32)


def test_window_loss_counts_near_windows_more():
    far, _ = decision_losses(_const(1.0), _const(2.0), RS)  # |ln 1 - ln 2| in every window, weight 1
    assert float(far) == pytest.approx(math.log(2), rel=1e-5)
    near, _ = decision_losses(_const(0.4), _const(0.2), RS)  # 0.2 m < 2 d_thresh: weight 1 + NEAR_BOOST
    assert float(near) == pytest.approx((1 + NEAR_BOOST) * math.log(2), rel=1e-5)
    exact, _ = decision_losses(_const(0.7), _const(0.7), RS)
    assert float(exact) == pytest.approx(0.0, abs=1e-6)


def test_crash_loss_is_the_bce_of_the_crash_call_around_d_thresh():
    t = thresh_m(RS)
    z = (math.log(t) - math.log(0.2)) / TAU  # a true crash state (0.2 m < 0.4 m)
    _, right = decision_losses(_const(0.2), _const(0.2), RS)
    assert float(right) == pytest.approx(math.log1p(math.exp(-z)), rel=1e-4)
    _, missed = decision_losses(_const(0.8), _const(0.2), RS)  # read as 0.8 m: logit -ln2/TAU
    assert float(missed) == pytest.approx(math.log1p(math.exp(math.log(2) / TAU)), rel=1e-4)
    _, false_call = decision_losses(_const(0.2), _const(0.8), RS)  # no crash, called one
    assert float(false_call) == pytest.approx(math.log1p(math.exp(math.log(0.4 / 0.2) / TAU)), rel=1e-4)


def test_the_crash_call_reads_the_nearest_window_for_navren_and_the_centre_for_paper():
    gt = _const(3.0).clone()
    gt[0, :, :2] = 0.2  # a wall at the left edge only: navren's nearest window crashes, the paper's centre does not
    pred = _const(3.0)
    _, navren = decision_losses(pred, gt, RS)
    _, paper = decision_losses(pred, gt, reward_settings("paper"))
    assert float(navren) > 5.0 > 0.01 > float(paper)


def test_the_gradient_reaches_only_the_nearest_pixels_of_each_window():
    gt = _const(2.0)
    pred = _const(3.0).clone()
    pred[0, 4, 8] = 1.0  # the centre window's one nearest pixel... with n % of 9x16 windows, a few
    pred.requires_grad_(True)
    win, crash = decision_losses(pred, gt, RS)
    (win + crash).backward()
    touched = int((pred.grad != 0).sum())
    assert 0 < touched < pred.numel() // 4
    assert pred.grad[0, 4, 8] > 0  # too near: the loss pushes it out
