"""Every estimator honours the contract: RGB uint8 HxWx3 in, finite float32 metres HxW out."""

import warnings

import numpy as np
import pytest
import torch

from server.depth.estimator import NAMES, WEIGHTS, make_estimator

FRAME = np.random.default_rng(0).integers(0, 256, (90, 160, 3), dtype=np.uint8)
ORACLE = np.full((90, 160), 2.5, np.float32)


class Constant(torch.nn.Module):
    def forward(self, x):
        return torch.full((1, 1, x.shape[2] // 2, x.shape[3] // 2), 3.0)


class HalfOf(torch.nn.Module):
    """3 m at half the input's size, from the input (an ONNX graph keeps only what its output uses)."""

    def forward(self, x):
        return x[:, :1, ::2, ::2] * 0.0 + 3.0


class WrongShape(torch.nn.Module):
    def forward(self, x):
        return torch.zeros(2, 3, 4, 5)


def estimators(tmp_path):
    ts, ox = tmp_path / "const.pt", tmp_path / "const.onnx"
    torch.jit.script(Constant()).save(str(ts))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation
        torch.onnx.export(HalfOf(), (torch.zeros(1, 3, 8, 8),), str(ox), dynamo=False, input_names=["rgb"],
                          dynamic_axes={"rgb": {2: "h", 3: "w"}})
    return [make_estimator("oracle"), make_estimator("learned"), make_estimator("motion"), make_estimator("file", str(ts)),
            make_estimator("onnx", str(ox)), make_estimator("oracle-noise", "0.2")]


def test_names_and_camera_only(tmp_path):
    ests = estimators(tmp_path)
    assert [e.name for e in ests] == list(NAMES)
    assert [e.camera_only for e in ests] == [False, True, True, True, True, False]


@pytest.mark.parametrize("shape", [(90, 160, 3), (48, 64, 3)])
def test_contract_for_every_estimator(tmp_path, shape):
    frame = np.ascontiguousarray(FRAME[:shape[0], :shape[1]])
    for est in estimators(tmp_path):
        d = est.estimate(frame, np.full(shape[:2], 2.5, np.float32))
        assert d.dtype == np.float32 and d.shape == shape[:2] and est.resolution(frame.shape) == shape[:2]
        assert np.isfinite(d).all() and (d > 0).all()


def test_wrong_frames_are_refused_by_every_estimator(tmp_path):
    for est in estimators(tmp_path):
        for bad in (FRAME.astype(np.float32), FRAME[:, :, :2], FRAME[:, :, 0]):
            with pytest.raises(ValueError, match="RGB uint8 HxWx3"):
                est.estimate(bad, ORACLE)


def test_oracle_needs_the_depth_part():
    with pytest.raises(ValueError, match="needs the sim's depth part"):
        make_estimator("oracle").estimate(FRAME, None)
    with pytest.raises(ValueError, match="oracle depth is"):
        make_estimator("oracle").estimate(FRAME, ORACLE[:10])


def test_oracle_noise_errs_by_its_sigma_smoothly_and_names_bad_input():
    assert np.array_equal(make_estimator("oracle-noise", "0").estimate(FRAME, ORACLE), ORACLE)
    est = make_estimator("oracle-noise", "0.2")
    logs = np.array([np.log(est.estimate(FRAME, ORACLE) / ORACLE) for _ in range(400)])
    assert not np.allclose(logs[0], logs[1])  # drawn anew each frame
    # At the grid's cell centres (here a frame's corners) the log error is N(0, σ); between them, a blend.
    assert logs[:, 0, 0].std() == pytest.approx(0.2, rel=0.15) and abs(logs[:, 0, 0].mean()) < 0.04
    assert np.abs(np.diff(logs, axis=2)).max() < 0.2  # smooth: no jumps from pixel to pixel
    assert np.corrcoef(logs[:, 45, 0], logs[:, 45, 159])[0, 1] < 0.3  # left and right windows err apart
    # Squeezed about 0.7 m with log slope 0.5 and no noise: 2.8 m reads 0.7 * (2.8 / 0.7) ** 0.5 = 1.4 m.
    squeezed = make_estimator("oracle-noise", "0,0.5").estimate(FRAME, np.full((90, 160), 2.8, np.float32))
    assert np.allclose(squeezed, 1.4)
    for bad in (None, "x", "-0.1", "3", "0,0.1", "0,2", "0.1,0.5,3"):
        with pytest.raises(ValueError, match="oracle-noise"):
            make_estimator("oracle-noise", bad)
    with pytest.raises(ValueError, match="needs the sim's depth part"):
        est.estimate(FRAME, None)


def test_borrowed_error_is_the_networks_own_of_another_frame():
    est, net = make_estimator("oracle-noise", "borrowed"), make_estimator("learned")
    frames = np.random.default_rng(3).integers(0, 256, (6, 90, 160, 3), dtype=np.uint8)
    assert np.allclose(est.estimate(frames[0], ORACLE), net.estimate(frames[0]), rtol=1e-4)  # only its own to borrow
    fields = [np.log(net.estimate(f) / ORACLE) for f in frames]
    for f in frames[1:]:
        got = np.log(est.estimate(f, ORACLE) / ORACLE)
        assert min(np.abs(got - e).max() for e in fields) < 1e-4  # some frame's error field, whole
    assert len(est.fields) == 6 and not est.camera_only


def test_the_shipped_checkpoint_loads_and_gives_finite_depth():
    assert WEIGHTS.with_suffix(".safetensors").stat().st_size <= 5 * 1024 * 1024
    d = make_estimator("learned").estimate(FRAME)
    assert np.isfinite(d).all() and 0 < d.min() and d.max() <= 20.0


def test_file_estimator_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        make_estimator("file", str(tmp_path / "nope.pt"))
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a TorchScript model"):
        make_estimator("file", str(junk))
    wrong = tmp_path / "wrong.pt"
    torch.jit.script(WrongShape()).save(str(wrong))
    with pytest.raises(ValueError, match="expected"):
        make_estimator("file", str(wrong)).estimate(FRAME)
    with pytest.raises(ValueError, match="needs a model path"):
        make_estimator("file")
    with pytest.raises(ValueError, match="unknown depth estimator"):
        make_estimator("lidar")
