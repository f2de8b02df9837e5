"""The Q-network's pre-trained conv trunk: its targets, training, saving and use by the learner."""

import math

import numpy as np
import pytest
import torch

from server.rl.learner import PRESETS, Batch, Learner, LearnerConfig
from server.rl.network import QNetwork
from server.rl.trunk import (
    SHIPPED,
    apply_trunk,
    depth_targets,
    load_trunk,
    save_trunk,
    train_trunk,
)

TINY = {"input_size": 16, "widths": (2, 2, 2, 2, 2), "fc": (3, 3)}


def test_targets_are_the_log_of_each_cells_nearest_ten_percent():
    d = np.full((1, 3, 80), 5.0, np.float32)  # 3 rows x 8 cells of 1x10 pixels: 1 pixel is 10 %
    d[0, 0, 0:10] = np.arange(1, 11)  # row 0, cell 0: nearest 10 % is the 1 m pixel
    d[0, 1, 10] = 0.05  # clipped to 0.1 m
    d[0, 2, 79] = 50.0  # beyond the cap, but not among the nearest
    t = depth_targets(d)
    assert t.shape == (1, 24)
    assert t[0, 0] == pytest.approx(math.log(1.0))
    assert t[0, 9] == pytest.approx(math.log(0.1))
    assert t[0, 23] == pytest.approx(math.log(5.0))
    assert np.allclose(np.delete(t[0], [0, 9]), math.log(5.0))
    with pytest.raises(ValueError, match="N, H, W"):
        depth_targets(np.zeros((3, 80)))


def _scene(n, seed=0):
    """A bright square whose size falls with its distance (perspective), so there is something to learn."""
    rng = np.random.default_rng(seed)
    dist = rng.uniform(0.5, 8.0, n).astype(np.float32)
    d = dist[:, None, None] * np.ones((1, 18, 32), np.float32)
    rgb = np.zeros((n, 18, 32, 3), np.uint8)
    for i, z in enumerate(dist):
        r = max(1, int(8 / z))
        rgb[i, 9 - r:9 + r, 16 - r:16 + r] = 255
    return rgb, d


def test_a_tiny_trunk_run_lowers_the_error_and_round_trips(tmp_path):
    rgb, d = _scene(160)
    torch.manual_seed(0)
    before = QNetwork(16, 24, (4, 4, 4, 4, 4), (8, 8))
    net, rep = train_trunk(rgb, d, 16, (4, 4, 4, 4, 4), (8, 8), epochs=12, batch=16, lr=1e-2, progress=False)
    first, last = rep["history"][0]["train_mse"], rep["history"][-1]["train_mse"]
    assert last < 0.2 * first
    path = save_trunk(net, tmp_path / "t", {"note": "test"})
    load_trunk(before, path)
    for (k, a), b in zip(net.features.state_dict().items(), before.features.state_dict().values()):
        assert torch.allclose(a, b, atol=1e-2 * max(1.0, float(a.abs().max()))), k  # float16 on disk
    with pytest.raises(ValueError, match="widths"):
        load_trunk(QNetwork(16, 3, (2, 2, 2, 2, 2), (3, 3)), path)
    with pytest.raises(ValueError, match="needs missing.json"):
        load_trunk(before, tmp_path / "missing")


def test_a_frozen_trunk_stays_put_while_the_head_learns(tmp_path):
    torch.manual_seed(0)
    path = save_trunk(QNetwork(16, 24, **{k: v for k, v in TINY.items() if k != "input_size"}), tmp_path / "t", {})
    lr = Learner(LearnerConfig(**TINY, lr=1e-2, trunk=str(path), freeze_trunk=True))
    conv0 = {k: v.clone() for k, v in lr.online.features.state_dict().items()}
    head0 = {k: v.clone() for k, v in lr.online.head.state_dict().items()}
    rng = np.random.default_rng(0)
    b = Batch(rng.integers(0, 256, (4, 16, 16, 3), dtype=np.uint8), np.array([0, 1, 2, 0]),
              np.full(4, 0.5, np.float32), rng.integers(0, 256, (4, 16, 16, 3), dtype=np.uint8), np.zeros(4, bool))
    for _ in range(3):
        lr.update(b)
    assert all(torch.equal(conv0[k], v) for k, v in lr.online.features.state_dict().items())
    assert any(not torch.equal(head0[k], v) for k, v in lr.online.head.state_dict().items())
    lr.save(tmp_path / "learner")
    path.with_name("t.safetensors").unlink()  # a saved learner carries its trunk: no need of the file
    again = Learner.load(tmp_path / "learner")
    assert all(torch.equal(v, again.online.state_dict()[k]) for k, v in lr.online.state_dict().items())


def test_the_shipped_trunk_fits_the_cpu_preset():
    cfg = PRESETS["cpu"]
    assert SHIPPED.with_name(SHIPPED.name + ".safetensors").is_file()
    net = apply_trunk(QNetwork(cfg.input_size, 3, cfg.widths, cfg.fc), "shipped", True)
    assert not any(p.requires_grad for p in net.features.parameters())
    q = net(torch.zeros(2, 3, cfg.input_size, cfg.input_size))
    assert q.shape == (2, 3) and torch.isfinite(q).all()


def _frozen_pair(tmp_path):
    torch.manual_seed(0)
    path = save_trunk(QNetwork(16, 24, **{k: v for k, v in TINY.items() if k != "input_size"}), tmp_path / "t", {})
    cfg = LearnerConfig(**TINY, lr=1e-2, trunk=str(path), freeze_trunk=True)
    return Learner(cfg), Learner(cfg)


def test_an_update_on_cached_features_is_the_update_on_frames(tmp_path):
    on_frames, on_features = _frozen_pair(tmp_path)
    rng = np.random.default_rng(1)
    s, s2 = (rng.integers(0, 256, (6, 16, 16, 3), dtype=np.uint8) for _ in range(2))
    a, r, term = np.array([0, 1, 2, 0, 1, 2]), np.linspace(-1, 1, 6).astype(np.float32), np.arange(6) % 3 == 0
    demo = np.array([True, False, True, False, False, True])
    for _ in range(3):
        x = on_frames.update(Batch(s, a, r, s2, term, demo))
        y = on_features.update(Batch(on_features.features(s).numpy(), a, r, on_features.features(s2).numpy(),
                                     term, demo, features=True))
        assert math.isclose(x["loss"], y["loss"], rel_tol=1e-5)
    for k, v in on_frames.online.state_dict().items():
        assert torch.allclose(v, on_features.online.state_dict()[k], atol=1e-5), k


def test_features_need_a_frozen_trunk():
    with pytest.raises(ValueError, match="frozen trunk"):
        Learner(LearnerConfig(**TINY)).features(np.zeros((1, 16, 16, 3), np.uint8))


def test_the_worker_samples_features_once_per_frame_when_the_trunk_is_frozen(tmp_path):
    import cv2

    from server.rl.replay import ReplayStore
    from server.rl.worker import LearnerWorker

    lr, _ = _frozen_pair(tmp_path)
    store = ReplayStore(tmp_path / "replay.sqlite")
    rng = np.random.default_rng(2)
    ids = [store.add_observation("s", cv2.imencode(".jpg", rng.integers(0, 256, (16, 16, 3), np.uint8))[1].tobytes(),
                                 (1.0, 1.0, 1.0), 0, i) for i in range(5)]
    store.add_transitions("s", [(ids[i], i % 3, 0.1, ids[i + 1], False, True, False, 0, i) for i in range(4)])
    w = LearnerWorker(lr, store, "s")
    b = w._batch()
    assert b.features and b.s.shape[0] == lr.cfg.batch and b.s[0].size == lr.online.n_flat and b.s2.shape == b.s.shape
    assert len(w.features._cache) <= 5  # one entry per distinct frame, whatever the batch repeats
    frame = w.frames.get([ids[0]])
    assert np.allclose(w.features.get([ids[0]]), lr.features(frame).numpy(), atol=1e-6)


@pytest.mark.parametrize("k", [1, 2, 4])
def test_frozen_first_convs_train_the_rest_and_cached_features_give_the_same_update(tmp_path, k):
    cfg = LearnerConfig(**TINY, lr=1e-2, frozen_convs=k)
    on_frames, on_features = Learner(cfg), Learner(cfg)
    cut = on_frames.online.conv_end(k)
    assert sum(isinstance(m, torch.nn.Conv2d) for m in on_frames.online.features[:cut]) == k
    fixed = {n: p.clone() for n, p in on_frames.online.features[:cut].named_parameters()}
    rng = np.random.default_rng(k)
    s, s2 = (rng.integers(0, 256, (6, 16, 16, 3), dtype=np.uint8) for _ in range(2))
    a, r, term = np.array([0, 1, 2, 0, 1, 2]), np.linspace(-1, 1, 6).astype(np.float32), np.zeros(6, bool)
    for _ in range(3):
        x = on_frames.update(Batch(s, a, r, s2, term))
        y = on_features.update(Batch(on_features.features(s).numpy(), a, r, on_features.features(s2).numpy(), term,
                                     features=True))
        assert math.isclose(x["loss"], y["loss"], rel_tol=1e-5)
    assert all(torch.equal(p, fixed[n]) for n, p in on_frames.online.features[:cut].named_parameters())
    later = [p for p in on_frames.online.features[cut:].parameters()]
    assert later and all(p.requires_grad for p in later)
    for n, v in on_frames.online.state_dict().items():
        assert torch.allclose(v, on_features.online.state_dict()[n], atol=1e-5), n
