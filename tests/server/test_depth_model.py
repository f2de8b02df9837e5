"""DepthNet, its metrics, checkpoints and training (server/depth/{model,metrics,train}.py)."""

import json

import numpy as np
import pytest
import torch

from server.depth.metrics import MetricAccumulator
from server.depth.model import (
    DepthNet,
    DepthNetConfig,
    coord_channels,
    load_checkpoint,
    n_params,
    predict,
    save_checkpoint,
    to_input,
)
from server.depth.train import depth_loss, train_depth

RNG = np.random.default_rng(0)


def gt_map(shape=(4, 12, 20)) -> np.ndarray:
    return RNG.uniform(0.5, 9.0, shape)


# ------------------------------------------------------------------ metrics
def depth_metrics(pred, gt, **kw) -> dict:
    return MetricAccumulator(**kw).update(pred, gt).result()



def test_metrics_oracle():
    g = gt_map()
    m = depth_metrics(g, g)
    assert m["abs_rel"] == 0.0 and m["rmse"] == 0.0 and m["delta1"] == 1.0 and m["n"] == g.size


def test_metrics_scaled_prediction():
    g = gt_map()
    m = depth_metrics(1.3 * g, g)
    assert m["abs_rel"] == pytest.approx(0.3, abs=1e-6)
    assert m["delta1"] == 0.0
    assert m["rmse"] == pytest.approx(np.sqrt(np.mean((0.3 * g) ** 2)), rel=1e-9)
    assert depth_metrics(1.2 * g, g)["delta1"] == 1.0  # 1.2 < 1.25


def test_metrics_ignore_invalid_gt():
    g = gt_map((10, 10))
    p = g.copy()
    g[0, :] = 0.0  # no return
    g[1, :] = 25.0  # beyond max_depth
    g[2, :] = np.nan
    p[:3, :] = 1000.0  # garbage there must not count
    m = depth_metrics(p, g, min_depth=0.1, max_depth=20.0)
    assert m["n"] == 70 and m["abs_rel"] == 0.0 and m["delta1"] == 1.0
    empty = depth_metrics(p, np.zeros_like(g))
    assert empty["n"] == 0 and np.isnan(empty["abs_rel"])


def test_accumulator_pools_pixels():
    g = gt_map((6, 12, 20))
    g[0, :4] = 0.0  # frames with different numbers of valid pixels
    p = g * RNG.uniform(0.7, 1.4, g.shape)
    acc = MetricAccumulator()
    for a, b in ((0, 1), (1, 4)):
        acc.update(torch.from_numpy(p[a:b]), g[a:b])  # torch tensors are accepted too
    for frame_p, frame_g in zip(p[4:], g[4:], strict=True):
        acc.update(frame_p, frame_g)  # frame by frame
    split, pooled = acc.result(), depth_metrics(p, g)
    assert split["n"] == pooled["n"]
    for k in ("abs_rel", "rmse", "delta1"):
        assert split[k] == pytest.approx(pooled[k], rel=1e-12)


# ------------------------------------------------------------------ model


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return DepthNet().eval()


@pytest.mark.parametrize("hw", [(90, 160), (96, 160), (48, 64)])
def test_output_shape_and_range(net, hw):
    frames = RNG.integers(0, 256, (2, *hw, 3), dtype=np.uint8)
    d = predict(net, frames)
    assert d.shape == (2, *hw) and d.dtype == np.float32
    assert np.all(d > 0) and np.all(d < net.cfg.max_depth)
    x = to_input(frames[0])  # [H, W, 3] -> [1, 3, H, W]
    assert x.shape == (1, 3, *hw) and x.dtype == torch.float32
    with torch.no_grad():
        assert tuple(net(x).shape) == (1, 1, *hw)


def test_params_and_input_checks(net):
    assert n_params(net) <= 5_000_000
    with pytest.raises(ValueError):
        to_input(np.zeros((90, 160, 3), np.float32))
    with pytest.raises(ValueError):
        to_input(np.zeros((90, 160), np.uint8))


def test_coord_channels_feed_the_stem():
    torch.manual_seed(3)
    n = DepthNet(DepthNetConfig(coords=True)).eval()
    assert n.stem.conv.in_channels == 5
    c = coord_channels(torch.zeros(1, 3, 4, 6))
    assert c[0, 0, 0, 0] == -1 and c[0, 0, -1, 0] == 1 and torch.all(c[0, 0, :, 0] == c[0, 0, :, 5])  # rows
    assert c[0, 1, 0, 0] == -1 and c[0, 1, 0, -1] == 1 and torch.all(c[0, 1, 0] == c[0, 1, 3])  # columns
    frame = np.full((1, 90, 160, 3), 128, np.uint8)
    with torch.no_grad():
        n.head.weight.normal_(std=0.5)
        before = predict(n, frame)[0]
        n.stem.conv.weight[:, 3] = 0  # drop the row channel: the prediction must change
        assert predict(n, frame)[0].shape == (90, 160)
        assert np.abs(predict(n, frame)[0] - before).max() > 1e-3


def test_inference_folds_batchnorm_exactly():
    torch.manual_seed(1)
    n = DepthNet()
    n.train()
    n(to_input(RNG.integers(0, 256, (4, 48, 64, 3), dtype=np.uint8)))  # move the running stats
    n.eval()
    x = to_input(RNG.integers(0, 256, (2, 48, 64, 3), dtype=np.uint8))
    with torch.enable_grad():
        ref = n(x).detach()  # unfused path
    with torch.inference_mode():
        fused = n(x)
    assert torch.allclose(ref, fused, atol=1e-5)


# ------------------------------------------------------------------ checkpoints


@pytest.mark.slow
def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(2)
    n = DepthNet()
    n.train()
    n(to_input(RNG.integers(0, 256, (4, 48, 64, 3), dtype=np.uint8)))  # non-trivial BN stats
    n.eval()
    frames = RNG.integers(0, 256, (3, 90, 160, 3), dtype=np.uint8)
    before = predict(n, frames)
    st = save_checkpoint(n, n.cfg, tmp_path / "depthnet", {"command": "navren test", "dataset": {"seed": 3, "n": 9}})
    assert st == tmp_path / "depthnet.safetensors" and (tmp_path / "depthnet.json").is_file()
    assert st.stat().st_size <= 5 * 2**20
    net2, cfg2, meta = load_checkpoint(tmp_path / "depthnet")
    assert cfg2 == n.cfg and not net2.training and meta["dataset"] == {"seed": 3, "n": 9}
    assert all(p.dtype == torch.float32 for p in net2.parameters())
    after = predict(net2, frames)
    assert np.allclose(after, before, rtol=2e-2, atol=2e-2)  # fp16 weights
    net3, _, _ = load_checkpoint(st)  # the .safetensors path works too
    assert np.array_equal(predict(net3, frames), after)


def test_load_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_checkpoint(tmp_path / "nothing")
    n = DepthNet(DepthNetConfig(channels=(8, 16, 16, 32, 32), blocks=(1, 1, 1, 1), decoder=(16, 8, 8, 8)))
    p = tmp_path / "small"
    save_checkpoint(n, n.cfg, p, {})
    st, js = tmp_path / "small.safetensors", tmp_path / "small.json"
    good_st, good_js = st.read_bytes(), js.read_bytes()

    st.write_bytes(good_st[: len(good_st) // 2])  # truncated weights
    with pytest.raises(ValueError):
        load_checkpoint(p)
    st.write_bytes(b"\x00" * 64)  # garbage weights
    with pytest.raises(ValueError):
        load_checkpoint(p)
    st.write_bytes(good_st)
    js.write_text("{not json")
    with pytest.raises(ValueError, match="JSON"):
        load_checkpoint(p)
    doc = json.loads(good_js)
    doc["config"]["decoder"] = [32, 8, 8, 8]  # config no longer matches the weights
    js.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="does not match"):
        load_checkpoint(p)
    save_checkpoint(n, n.cfg, tmp_path / "other", {})
    js.write_bytes((tmp_path / "other.json").read_bytes())  # a json from another save
    with pytest.raises(ValueError, match="different saves"):
        load_checkpoint(p)
    js.write_bytes(good_js)
    load_checkpoint(p)  # and the intact pair still loads


# ------------------------------------------------------------------ training


def test_loss_is_scale_aware():
    g = torch.from_numpy(gt_map((2, 8, 8))).float()
    valid = torch.ones_like(g, dtype=torch.bool)
    assert depth_loss(g, g, valid) < 2e-3  # 10 * sqrt(1e-8) from the sqrt guard
    assert depth_loss(2 * g, g, valid) > 1.0  # a global scale error is penalised (lambda < 1)
    assert depth_loss(g, g, torch.zeros_like(valid)) == 0.0


def ramp_data(n=40, h=32, w=32, seed=0):
    """Depth is a smooth function of the image: a vertical ramp whose offset/slope set the colours."""
    r = np.random.default_rng(seed)
    rows = np.linspace(0.0, 1.0, h)[:, None, None]
    near, span = r.uniform(0.8, 4.0, n), r.uniform(0.5, 4.0, n)
    depth = (near[:, None, None] + span[:, None, None] * rows[None, :, :, 0]) * np.ones((1, 1, w))
    g = np.clip(depth / 8.0, 0.0, 1.0)[..., None]
    rgb = (255 * np.concatenate([g, 1 - g, 0.5 * g + 0.25], -1)).astype(np.uint8)
    return rgb, depth.astype(np.float32)


@pytest.mark.slow
def test_training_lowers_loss_and_is_deterministic(tmp_path):
    rgb, depth = ramp_data()
    lines = []
    kw = {"epochs": 4, "batch": 8, "lr": 3e-3, "seed": 7, "val_fraction": 0.125, "progress": False}
    a = train_depth(rgb, depth, out=tmp_path / "d", curve_png=tmp_path / "curve.png", log=lines.append,
                    command="navren depth train --test", dataset={"seed": 0, "n": 40}, **kw)
    b = train_depth(rgb, depth, **kw)
    assert a["step_losses"] == b["step_losses"]  # bit-identical for a seed
    assert a["epoch_losses"] == b["epoch_losses"] and a["history"] == b["history"]
    assert a["epoch_losses"][-1] < 0.7 * a["epoch_losses"][0]
    assert len(a["epoch_losses"]) == 4 and a["n_train"] == 35 and a["n_val"] == 5
    assert a["params"] <= 5_000_000 and 0 < a["metrics"]["abs_rel"] < 1 and a["metrics"]["n"] == 5 * 32 * 32
    assert (tmp_path / "curve.png").stat().st_size > 0 and len(lines) == 5
    net, cfg, meta = load_checkpoint(a["checkpoint"])
    assert cfg == DepthNetConfig() and predict(net, rgb[:2]).shape == (2, 32, 32)
    assert meta["command"] == "navren depth train --test" and meta["dataset"] == {"seed": 0, "n": 40}
    assert meta["best_epoch"] == a["best_epoch"] and len(meta["history"]) == 4 and meta["complete"]
    assert meta["metrics"] == a["metrics"]
    c = train_depth(rgb, depth, **{**kw, "seed": 8, "epochs": 1})
    assert c["step_losses"] != a["step_losses"][: len(c["step_losses"])]
    # --init: training goes on from a checkpoint, so its first steps start at the trained loss.
    d = train_depth(rgb, depth, **{**kw, "epochs": 1}, init=a["checkpoint"], out=tmp_path / "d2")
    assert d["step_losses"][0] < 0.8 * a["step_losses"][0]
    assert load_checkpoint(tmp_path / "d2")[2]["train"]["init"] == a["checkpoint"]
    with pytest.raises(ValueError, match="does not exist"):
        train_depth(rgb, depth, **kw, init=tmp_path / "missing")


def test_decision_losses_join_the_map_loss_and_are_recorded(tmp_path):
    rgb, depth = ramp_data(n=16)
    depth[:8, :, :6] = 0.25  # near views: a wall at the left edge, within d_thresh
    kw = {"epochs": 1, "batch": 8, "lr": 3e-3, "seed": 7, "val_fraction": 0.0, "progress": False}
    plain = train_depth(rgb, depth, **kw)
    both = train_depth(rgb, depth, window_weight=2.0, crash_weight=1.0, out=tmp_path / "w", **kw)
    assert all(b > p for b, p in zip(both["step_losses"], plain["step_losses"]))  # the same steps, more loss
    assert load_checkpoint(tmp_path / "w")[2]["train"]["loss"].endswith("+ 2*window(navren) + 1*crash(navren)")
    with pytest.raises(ValueError, match="loss weights"):
        train_depth(rgb, depth, window_weight=-1.0, **kw)


def test_training_input_checks():
    rgb, depth = ramp_data(n=8)
    with pytest.raises(ValueError, match="float metres"):
        train_depth(rgb, (depth * 1000).astype(np.uint16), epochs=1, progress=False)
    with pytest.raises(ValueError):
        train_depth(rgb[..., 0], depth, epochs=1, progress=False)
    with pytest.raises(ValueError):
        train_depth(rgb, depth[:, :-1], epochs=1, progress=False)


@pytest.mark.slow  # bfloat16 autocast on a CPU: ~2 s an epoch on 2 cores
def test_mixed_precision_and_the_time_bound(tmp_path):
    rgb, depth = ramp_data(n=24)
    kw = {"batch": 8, "lr": 3e-3, "seed": 7, "val_fraction": 0.25, "progress": False}
    a = train_depth(rgb, depth, epochs=2, amp=True, **kw)  # bfloat16 autocast runs on CPU too
    assert all(np.isfinite(a["step_losses"])) and not a["timed_out"] and len(a["epoch_losses"]) == 2
    b = train_depth(rgb, depth, epochs=50, max_seconds=0.0, out=tmp_path / "t", **kw)
    assert b["timed_out"] and len(b["step_losses"]) == 1 and len(b["history"]) == 1  # the bound ends it at once
    meta = load_checkpoint(tmp_path / "t")[2]
    assert meta["timed_out"] and meta["complete"] and meta["train"]["max_seconds"] == 0.0


def test_a_gpu_is_used_where_there_is_one_and_refused_clearly_where_not():
    rgb, depth = ramp_data(n=16)
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="sees no CUDA device; train with --device cpu"):
            train_depth(rgb, depth, epochs=1, device="cuda", progress=False)
        return
    r = train_depth(rgb, depth, epochs=1, batch=8, device="cuda", amp=True, progress=False)
    assert all(np.isfinite(r["step_losses"]))
