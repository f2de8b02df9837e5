"""The range calibration of a depth network (server/depth/calibration.py): the fit undoes a squeezed
log slope on hand-made cases, a calibrated checkpoint maps exactly as its formula says, bad input is
refused by name, and `navren depth calibrate` fits it from a flight-view set."""

import json

import numpy as np
import pytest

from protocol.depth_shards import write_manifest, write_shard
from server.cli.main import main
from server.cli.depth_calibrate import write_calibrated
from server.depth.calibration import KEY, apply, check, fit
from server.depth.frame_depth import WEIGHTS, LearnedDepth

FRAMES = np.random.default_rng(1).integers(0, 256, (30, 90, 160, 3), dtype=np.uint8)


def test_the_fit_undoes_a_squeezed_range():
    true = np.exp(np.random.default_rng(0).uniform(np.log(0.2), np.log(5.0), 500))
    est = 0.7 * (true / 0.7) ** 0.6  # near reads far, far reads near; 0.7 m reads right
    cal = fit(est, true)
    assert cal["slope"] == pytest.approx(0.6, abs=1e-3) and cal["pivot_m"] == pytest.approx(0.7, abs=1e-3)
    assert cal["exponent"] == pytest.approx(1 / 0.6, abs=1e-3)
    assert np.allclose(apply(est.astype(np.float32), cal), true, rtol=1e-3)
    # pivot 0.7, exponent 1.5, by hand: 0.7 * (2.8 / 0.7) ** 1.5 = 0.7 * 8 = 5.6
    assert apply(np.float32([2.8]), {"pivot_m": 0.7, "exponent": 1.5})[0] == pytest.approx(5.6)
    assert apply(np.float32([2.8]), None)[0] == np.float32(2.8)


def test_bad_calibrations_and_fits_are_refused_by_name():
    with pytest.raises(ValueError, match="at least 20"):
        fit(np.ones(5), np.ones(5))
    with pytest.raises(ValueError, match="too far from 1"):
        fit(np.full(100, 1.0), np.linspace(0.3, 4.0, 100))  # a constant: slope 0
    for bad in (None, {"pivot_m": "x", "exponent": 1}, {"pivot_m": 0.7}, {"pivot_m": 0.7, "exponent": 9}):
        with pytest.raises(ValueError, match=KEY):
            check(bad)


def test_a_calibrated_checkpoint_maps_by_its_formula_and_keeps_its_twin(tmp_path):
    cal = {"pivot_m": 0.8, "exponent": 1.25}
    out = write_calibrated(WEIGHTS, tmp_path / "cal", cal, ["here"])
    plain, calibrated = LearnedDepth(WEIGHTS), LearnedDepth(out)
    assert calibrated.runtime == plain.runtime == "onnxruntime"  # the twin came along and still matches
    assert json.loads(out.with_suffix(".json").read_text())["meta"][KEY]["fitted_on"] == ["here"]
    d0, d1 = plain.estimate(FRAMES[0]), calibrated.estimate(FRAMES[0])
    assert np.allclose(d1, 0.8 * (d0 / 0.8) ** 1.25, rtol=1e-5)
    big = np.ascontiguousarray(np.repeat(np.repeat(FRAMES[0], 4, 0), 4, 1))  # a drone's 640x360: read at 160x90
    # calibrated at the size read, then resized: equal up to the blend between pixels
    assert np.allclose(calibrated.estimate(big), 0.8 * (plain.estimate(big) / 0.8) ** 1.25, rtol=1e-2)
    doc = json.loads(out.with_suffix(".json").read_text())
    doc["meta"][KEY] = {"pivot_m": 0.8, "exponent": 7}
    out.with_suffix(".json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="exponent 7"):
        LearnedDepth(out)


def test_navren_depth_calibrate_fits_a_flight_view_set(tmp_path, capsys):
    net = LearnedDepth(WEIGHTS)
    est = np.stack(net.estimate_many(list(FRAMES)))
    true = 0.6 * (est / 0.6) ** 1.25  # the network's log slope against these is 0.8, 0.6 m reads right
    (tmp_path / "set").mkdir()
    write_manifest(tmp_path / "set", [write_shard(tmp_path / "set", 0, FRAMES, true)], seed=101, width=160,
                   height=90, settings={})
    rc = main(["depth", "calibrate", "--data", str(tmp_path / "set"), "--out", str(tmp_path / "cal" / "depthnet")])
    assert rc == 0 and "log slope 0.80" in capsys.readouterr().out
    got = json.loads((tmp_path / "cal" / "depthnet.json").read_text())["meta"][KEY]
    # The windows are the true map's, and the truth was stored in millimetres: the fit is close, not exact.
    assert got["exponent"] == pytest.approx(1.25, abs=0.02) and got["pivot_m"] == pytest.approx(0.6, abs=0.03)
    assert main(["depth", "calibrate", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "x")]) == 2
    assert "manifest" in capsys.readouterr().err
