"""The motion cue (server/depth/motion.py): the image expansion of a known step along the axis
gives metric depth, Z′ = t / (s − 1), checked on a textured plane rendered at hand-set depths,
and the stepper tells the estimator each move."""

import cv2
import numpy as np
import pytest

from navren_testing import arena_file
from protocol import Action
from protocol.messages import FORWARD_STEP_M, axis_step_m
from server.depth.estimator import make_estimator
from server.depth.motion import expansion_depth
from server.runtime.sim_link import SimLink
from server.runtime.stepper import Stepper

TEXTURE = cv2.GaussianBlur(np.random.default_rng(0).uniform(0, 255, (400, 600)).astype(np.float32), (0, 0), 2)
H, W, F = 90, 160, 200.0  # frame size and focal length in pixels


def plane(z: float, texture=TEXTURE) -> np.ndarray:
    """A fronto-parallel textured plane z metres ahead (100 texture pixels per metre)."""
    k, cy, cx = z / F * 100, (H - 1) / 2, (W - 1) / 2
    m = np.array([[k, 0, 300 - cx * k], [0, k, 200 - cy * k]], np.float32)
    return cv2.warpAffine(texture, m, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


@pytest.mark.parametrize("z", [0.4, 1.0, 2.0, 3.0])
def test_forward_expansion_gives_the_distance_after_the_step(z):
    # From z + 0.25 m to z m the plane grows by s = (z + 0.25) / z; the cue inverts that.
    got, ncc, gain = expansion_depth(plane(z + 0.25), plane(z), 0.25)
    assert got == pytest.approx(z, rel=0.03) and ncc > 0.99 and gain > 0.1


def test_a_backward_step_shrinks_the_view_and_reads_the_same_way():
    got, _, _ = expansion_depth(plane(0.75), plane(1.0), -0.25)
    assert got == pytest.approx(1.0, rel=0.03)


def test_no_texture_gives_no_cue_and_no_motion_gives_no_gain():
    flat = np.full((H, W), 128.0, np.float32)
    assert expansion_depth(flat, flat, 0.25) is None
    _, _, gain = expansion_depth(plane(2.0), plane(2.0), 0.25)  # the step was not made
    assert gain < 0.01


def rgb(grey: np.ndarray) -> np.ndarray:
    return np.repeat(np.clip(grey, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)


def test_the_estimator_scales_the_network_only_after_a_move_with_a_sharp_match():
    est, net = make_estimator("motion"), make_estimator("learned")
    before, after = rgb(plane(1.25)), rgb(plane(1.0))
    est.moved(None)
    est.estimate(before)
    est.moved(None)  # a turn: the network's map alone
    assert np.array_equal(est.estimate(after), net.estimate(after)) and est.last == {}
    est.estimate(before)
    est.moved(FORWARD_STEP_M)
    d = est.estimate(after)
    assert est.last["depth_m"] == pytest.approx(1.0, rel=0.03)
    h, w = d.shape
    centre = float(np.median(d[h // 3:h - h // 3, 3 * w // 8:w - 3 * w // 8]))
    lo, hi = est.scale_clip
    raw = float(np.median(net.estimate(after)[h // 3:h - h // 3, 3 * w // 8:w - 3 * w // 8]))
    assert centre == pytest.approx(float(np.clip((1.0 / raw) ** est.weight, lo, hi)) * raw, rel=0.05)


class Spy:
    name, camera_only = "spy", True

    def __init__(self):
        self.calls = []

    def moved(self, step_m):
        self.calls.append(step_m)

    def estimate(self, frame, oracle_depth=None):
        return oracle_depth


def test_the_stepper_tells_a_motion_estimator_each_move(tmp_path):
    spy = Spy()
    sp = Stepper(SimLink(arena_file(tmp_path)), spy, None)
    try:
        sp.reset(0, 0)
        for a in (Action.forward, Action.left, Action.backward, Action.right):
            sp.step(a)
    finally:
        sp.link.close()
    assert spy.calls == [None, 0.25, None, -0.25, None]
    assert [axis_step_m(a) for a in Action] == [0.25, None, None, -0.25, None, None, None, None, None]
