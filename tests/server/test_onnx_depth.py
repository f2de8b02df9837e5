"""The `onnx` depth estimator (server/depth/onnx_depth.py) on small models each test exports itself,
the inverse-depth scale from the commanded step, and DepthNet's own export against torch."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from protocol.messages import FORWARD_STEP_M
from server.depth.estimator import make_estimator
from server.depth.frame_depth import WEIGHTS, LearnedDepth, safetensors_sha256, twin_path
from server.depth.onnx_depth import PRIOR_M, OnnxDepth, centre
from server.depth.onnx_export import export_depthnet, parity
from test_motion_depth import plane, rgb

# torch's TorchScript exporter (the one that needs no onnxscript) says it is deprecated, and traces fixed sizes
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::torch.jit.TracerWarning")


class Const(torch.nn.Module):
    """Every pixel `value`, at the input's size."""

    def __init__(self, value: float):
        super().__init__()
        self.value = value

    def forward(self, x):
        return x[:, :1] * 0.0 + self.value


class Red(torch.nn.Module):
    """The normalised red channel: shows what the estimator feeds."""

    def forward(self, x):
        return x[:, :1]


def export(module, path, size=(90, 160), dynamic=False, sidecar=None):
    kw = {"dynamic_axes": {"rgb": {2: "h", 3: "w"}}} if dynamic else {}
    torch.onnx.export(module.eval(), (torch.zeros(1, 3, *size),), str(path), dynamo=False, input_names=["rgb"],
                      output_names=["out"], **kw)
    if sidecar is not None:
        path.with_suffix(".json").write_text(json.dumps(sidecar))
    return path


def test_a_metric_model_is_used_as_it_is_and_fed_as_its_side_file_says(tmp_path):
    frame = np.zeros((90, 160, 3), np.uint8)
    frame[..., 0] = 255
    est = make_estimator("onnx", str(export(Red(), tmp_path / "red.onnx", sidecar={"mean": [0.5, 0, 0],
                                                                                   "std": [0.25, 1, 1]})))
    d = est.estimate(frame)
    assert d.shape == (90, 160) and d.dtype == np.float32
    assert np.allclose(d, (1.0 - 0.5) / 0.25)  # (255 / 255 - mean) / std
    assert est.camera_only and est.name == "onnx"


def test_a_fixed_size_model_gets_the_frame_resized_and_its_output_resized_back(tmp_path):
    est = OnnxDepth(export(Const(2.5), tmp_path / "c.onnx", size=(32, 48)))
    assert est.size == (32, 48)
    d = est.estimate(np.full((90, 160, 3), 100, np.uint8))
    assert d.shape == (90, 160) and np.allclose(d, 2.5)
    dyn = OnnxDepth(export(Const(1.0), tmp_path / "d.onnx", dynamic=True))
    assert dyn.size is None and dyn.estimate(np.zeros((30, 40, 3), np.uint8)).shape == (30, 40)


def test_inverse_depth_takes_its_scale_from_the_commanded_step(tmp_path):
    # A uniform inverse depth r = 0.5: only the step's expansion can say how far the plane is.
    est = OnnxDepth(export(Const(0.5), tmp_path / "inv.onnx", sidecar={"output": "inverse"}))
    before, after = rgb(plane(1.25)), rgb(plane(1.0))
    est.moved(None)
    assert np.median(centre(est.estimate(before))) == pytest.approx(PRIOR_M)  # no scale yet: the prior
    est.moved(FORWARD_STEP_M)
    d = est.estimate(after)
    assert est.last["depth_m"] == pytest.approx(1.0, rel=0.03)
    assert est.scale() == pytest.approx(0.5 * est.last["depth_m"]) and np.allclose(d, est.scale() / 0.5)
    est.moved(None)  # a turn: no cue, the scale holds
    assert np.allclose(est.estimate(rgb(plane(3.0))), est.scale() / 0.5) and "depth_m" not in est.last
    scale = est.scale()
    est.estimate(rgb(plane(2.0)))
    est.moved(FORWARD_STEP_M)  # "moved" but the view did not change: no sharp expansion, no sample
    est.estimate(rgb(plane(2.0)))
    assert est.scale() == scale and len(est.samples) == 1


def test_an_inverse_model_starts_from_its_side_files_scale(tmp_path):
    est = OnnxDepth(export(Const(0.25), tmp_path / "inv.onnx", sidecar={"output": "inverse", "scale": 0.5}))
    assert np.allclose(est.estimate(rgb(plane(1.0))), 2.0)  # Z = a / r


def test_bad_models_and_side_files_are_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="needs a model path"):
        make_estimator("onnx")
    with pytest.raises(ValueError, match="does not exist"):
        OnnxDepth(tmp_path / "none.onnx")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="junk.onnx is not an ONNX model"):
        OnnxDepth(junk)
    m = export(Const(1.0), tmp_path / "m.onnx")
    for side, msg in (("{", "not JSON"), ('{"output": "disparity"}', "output must be one of"),
                      ('{"gain": 2}', "unknown keys"), ('{"std": [1, 0, 1]}', "std must be three numbers > 0"),
                      ('{"input_size": [90]}', "input_size must be"), ('{"scale": -1}', "scale must be a positive number"),
                      ("[]", "expected an object")):
        m.with_suffix(".json").write_text(side)
        with pytest.raises(ValueError, match=msg):
            OnnxDepth(m)

    class Flat(torch.nn.Module):
        def forward(self, x):
            return x.flatten()

    est = OnnxDepth(export(Flat(), tmp_path / "flat.onnx"))
    with pytest.raises(ValueError, match=r"expected \[1, \(1,\) h, w\]"):
        est.estimate(np.zeros((90, 160, 3), np.uint8))

    class Nan(torch.nn.Module):
        def forward(self, x):
            return x[:, :1] / 0.0 * 0.0

    with pytest.raises(ValueError, match="non-finite"):
        OnnxDepth(export(Nan(), tmp_path / "nan.onnx")).estimate(np.zeros((90, 160, 3), np.uint8))
    ok = OnnxDepth(export(Const(1.0), tmp_path / "ok.onnx"))
    with pytest.raises(ValueError, match="RGB uint8"):
        ok.estimate(np.zeros((90, 160), np.uint8))


def test_depthnet_on_onnx_runtime_matches_torch_to_a_hundredth_of_a_millimetre(tmp_path):
    onnx_file = export_depthnet(WEIGHTS, tmp_path / "depthnet.onnx")
    assert json.loads(onnx_file.with_suffix(".json").read_text()) == {"output": "metric",
                                                                     "source_sha256": safetensors_sha256(WEIGHTS)}
    views = np.stack([rgb(plane(z)) for z in (0.4, 1.0, 2.5)] +
                     [np.random.default_rng(0).integers(0, 256, (90, 160, 3), dtype=np.uint8)])
    p = parity(views, WEIGHTS, onnx_file)
    assert p["median_m"] <= 1e-5 and p["max_m"] <= 1e-3, p  # the goal is a median within 1 cm
    learned, onnx = LearnedDepth(WEIGHTS, runtime="torch"), make_estimator("onnx", str(onnx_file))
    assert np.median(centre(onnx.estimate(views[1]))) == pytest.approx(np.median(centre(learned.estimate(views[1]))),
                                                                          abs=1e-4)


def test_learned_runs_its_shipped_onnx_twin_at_its_size_and_torch_at_any_other():
    assert twin_path(WEIGHTS).is_file()  # navren depth export --out server/depth/weights/depthnet-ort.onnx
    auto, torch_only = LearnedDepth(), LearnedDepth(runtime="torch")
    assert auto.runtime == "onnxruntime" and auto.twin.size == (90, 160) and torch_only.runtime == "torch"
    views = [rgb(plane(z)) for z in (0.4, 1.0, 2.5)]
    d = np.abs(np.stack([auto.estimate(v) - torch_only.estimate(v) for v in views]))
    assert np.median(d) <= 1e-5 and d.max() <= 1e-3  # the same metres
    other = np.random.default_rng(1).integers(0, 256, (48, 80, 3), dtype=np.uint8)
    assert np.array_equal(auto.estimate(other), torch_only.estimate(other))  # not the twin's size: torch
    with pytest.raises(ValueError, match="unknown depth runtime"):
        LearnedDepth(runtime="tensorrt")


def test_a_twin_exported_from_other_weights_is_not_run(tmp_path, caplog):
    import shutil

    ckpt = tmp_path / "depthnet"
    for ext in (".safetensors", ".json"):
        shutil.copy(f"{WEIGHTS}{ext}", f"{ckpt}{ext}")
    export_depthnet(ckpt, twin_path(ckpt))
    assert LearnedDepth(ckpt).runtime == "onnxruntime"
    side = twin_path(ckpt).with_suffix(".json")
    side.write_text(json.dumps({"output": "metric", "source_sha256": "0" * 64}))  # the weights moved on
    assert LearnedDepth(ckpt).runtime == "torch" and "exported from other weights" in caplog.text
    side.unlink()  # a twin that names no weights is not trusted either
    assert LearnedDepth(ckpt).runtime == "torch"


@pytest.mark.process
def test_export_cli_writes_a_model_the_estimator_flies_and_refuses_a_bad_size(tmp_path):
    out = tmp_path / "d.onnx"
    r = subprocess.run([sys.executable, "-m", "server", "depth", "export", "--out", str(out), "--size", "80x48"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "--depth onnx --depth-model" in r.stdout and OnnxDepth(out).size == (48, 80)
    r = subprocess.run([sys.executable, "-m", "server", "depth", "export", "--out", str(out), "--size", "80"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "--size must be WxH" in r.stderr
