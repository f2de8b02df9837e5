"""The two-frame depth network (DepthNetConfig.prev) and its estimator (frame_depth.TwoFrameDepth):
it starts as the one-frame net it widens, trains on the view before a move and the step, and in
flight reads the frame it kept only after an axial move it was told of."""

import numpy as np
import pytest
import torch

from protocol.depth_shards import read_previous, write_manifest, write_shard
from server.cli.depth import _load_previous
from server.depth.estimator import LearnedDepth, TwoFrameDepth, make_estimator
from server.depth.model import (DepthNet, DepthNetConfig, load_checkpoint, predict, save_checkpoint, to_input,
                                with_prev_input)
from server.depth.train import train_depth


def _frames(n=2, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (n, 90, 160, 3), dtype=np.uint8)


def test_a_widened_net_computes_the_one_frame_map_until_trained():
    torch.manual_seed(0)
    net = DepthNet(DepthNetConfig(coords=True)).eval()
    wide = with_prev_input(net)
    f = _frames()
    assert wide.cfg.prev and wide.stem.conv.weight.shape[1] == 9  # RGB, previous RGB, step, row, column
    assert np.array_equal(predict(net, f), predict(wide, f))
    assert np.array_equal(predict(wide, f), predict(wide, f, prev=f[::-1].copy(), step_m=[0.25, -0.25]))


def test_the_input_holds_the_previous_frame_and_the_step_plane():
    cfg = DepthNetConfig(prev=True)
    f = _frames()
    x = to_input(f, cfg, prev=f[::-1].copy(), step_m=[0.25, -0.25])
    assert x.shape == (2, 7, 90, 160)
    assert torch.equal(x[0, 3:6], to_input(f[1], cfg)[0, :3])  # the previous frame, normalised alike
    assert float(x[0, 6].unique()) == 1.0 and float(x[1, 6].unique()) == -1.0  # ±0.25 m reads ±1
    y = to_input(f, cfg)  # no previous frame: the frame itself and step 0
    assert torch.equal(y[:, 3:6], y[:, :3]) and float(y[:, 6].abs().max()) == 0.0
    with pytest.raises(ValueError, match="previous frames"):
        to_input(f, cfg, prev=f[:1])


def test_the_estimator_reads_the_kept_frame_only_after_an_axial_move(tmp_path, monkeypatch):
    torch.manual_seed(0)
    net = with_prev_input(DepthNet(DepthNetConfig(coords=True)).eval())
    with torch.no_grad():
        net.stem.conv.weight[:, 3:7] += 0.5  # the second frame and the step now change the map
    save_checkpoint(net, None, tmp_path / "two", {"train": {"frame_hw": [90, 160]}})
    est = make_estimator("learned", str(tmp_path / "two"))
    assert isinstance(est, TwoFrameDepth) and est.runtime == "torch"
    net = est.net  # as loaded: the checkpoint holds float16 weights
    a, b = _frames(2, seed=1)
    first = est.estimate(a)  # nothing kept: the frame twice, step 0
    assert np.allclose(first, predict(net, a[None])[0], atol=1e-5)
    est.moved(0.25)
    after = est.estimate(b)
    assert np.allclose(after, predict(net, b[None], prev=a[None], step_m=0.25)[0], atol=1e-5)
    assert not np.allclose(after, predict(net, b[None])[0], atol=1e-3)
    est.moved(None)  # a turn: the kept frame says nothing of depth
    assert np.allclose(est.estimate(a), predict(net, a[None])[0], atol=1e-5)
    assert np.allclose(est.estimate(b), predict(net, b[None])[0], atol=1e-5)  # not told of a move: none
    one = make_estimator("learned")
    assert type(one) is LearnedDepth
    with pytest.raises(ValueError, match="one-frame"):
        TwoFrameDepth()


def test_training_widens_a_one_frame_init_and_reads_pairs(tmp_path):
    f = _frames(16, seed=2)
    depth = np.random.default_rng(3).uniform(0.3, 5.0, (16, 90, 160)).astype(np.float32)
    save_checkpoint(DepthNet(DepthNetConfig(coords=True)), None, tmp_path / "one")
    kw = {"epochs": 1, "batch": 8, "val_fraction": 0.0, "progress": False}
    r = train_depth(f, depth, cfg=DepthNetConfig(prev=True), init=tmp_path / "one", prev_rgb=f[::-1].copy(),
                    step_m=np.full(16, 0.25, np.float32), out=tmp_path / "two", **kw)
    net, cfg, _ = load_checkpoint(r["checkpoint"])
    assert cfg.prev and cfg.coords and net.stem.conv.weight.abs()[:, 3:7].sum() > 0  # it learnt from them
    with pytest.raises(ValueError, match="prev_rgb and step_m"):
        train_depth(f, depth, cfg=DepthNetConfig(prev=True), **kw)


def test_sets_without_previous_views_read_as_the_frame_itself(tmp_path):
    f, d = _frames(4), np.ones((4, 90, 160), np.float32)
    for name, extra in (("pairs", {"prev_rgb": f[::-1].copy(), "step_m": np.array([0.25, 0, -0.25, 0], np.float32)}),
                        ("random", {})):
        (tmp_path / name).mkdir()
        write_manifest(tmp_path / name, [write_shard(tmp_path / name, 0, f, d, **extra)], 0, 160, 90, {})
    assert read_previous(tmp_path / "random") is None
    prev, step = read_previous(tmp_path / "pairs")
    assert np.array_equal(prev, f[::-1]) and step.tolist() == [0.25, 0, -0.25, 0]
    both = np.concatenate([f, f])
    prev, step = _load_previous([tmp_path / "random", tmp_path / "pairs"], both)
    assert np.array_equal(prev[:4], f) and np.array_equal(prev[4:], f[::-1]) and step.tolist() == [0] * 4 + [
        0.25, 0, -0.25, 0]
