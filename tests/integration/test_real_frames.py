"""The whole real-camera path on the AR.Drone 2.0 captures: PaVE -> H.264 -> the wire -> an estimator ->
the depth windows -> the reward, as a drone client and the server run it (docs/architecture.md, "Depth")."""

from pathlib import Path

import numpy as np
import pytest

from drone_client.pave import PaVEReader
from drone_client.video import H264Decoder, to_rgb
from protocol.codec import decode, encode, on_the_wire
from protocol.messages import Action, Observation
from server.depth.estimator import make_estimator
from server.depth.frame_depth import WEIGHTS, LearnedDepth
from server.depth.onnx_export import export_depthnet
from server.rl.method import reward_settings
from server.rl.reward import compute_reward, depth_values

FIXTURES = Path(__file__).resolve().parents[1] / "drone_client" / "fixtures"
SIZE = (640, 360)  # what DroneBridge publishes: the drone's own stream size

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::torch.jit.TracerWarning")


def pictures(name: str) -> list[np.ndarray]:
    reader, decoder, out = PaVEReader(), H264Decoder(), []
    data = (FIXTURES / name).read_bytes()
    for i in range(0, len(data), 1460):  # TCP-sized pieces, as the video socket delivers them
        reader.feed(data[i:i + 1460])
        for header, payload in reader.frames():
            out += [to_rgb(p, header) for p in decoder.decode(header, payload)]
    assert decoder.errors == 0
    return out


def over_the_wire(rgb: np.ndarray, seq: int, size: tuple[int, int] = SIZE) -> Observation:
    obs = Observation(vehicle="drone0", seq=seq, cmd_seq=seq, t_capture_ns=0, exec_ns=0, t_send_ns=0,
                      width=size[0], height=size[1], frame=rgb)
    return decode(*encode(obs), expect=Observation, camera=size)


@pytest.fixture(scope="module")
def frames():
    rgb = pictures("pave.bin") + pictures("pave-68.bin")
    assert len(rgb) >= 10 and all(p.shape == (SIZE[1], SIZE[0], 3) for p in rgb)
    return rgb


def test_the_server_gets_the_drones_picture_as_the_wire_carries_it(frames):
    for i, rgb in enumerate(frames[:3]):
        obs = over_the_wire(rgb, i + 1)
        assert np.array_equal(obs.frame, on_the_wire(rgb))  # JPEG at the wire's quality, nothing else
        assert np.abs(obs.frame.astype(int) - rgb).mean() < 3  # and close to what the drone sent


@pytest.mark.parametrize("estimator", ["learned", "onnx"])
def test_each_estimator_gives_a_reward_on_the_real_frames(frames, estimator, tmp_path):
    model = str(export_depthnet(WEIGHTS, tmp_path / "depthnet.onnx", size=(SIZE[1], SIZE[0]))) \
        if estimator == "onnx" else None
    est, settings = make_estimator(estimator, model), reward_settings("navren")
    maps = [est.estimate(over_the_wire(rgb, i + 1).frame) for i, rgb in enumerate(frames[:6])]
    for d in maps:
        assert d.shape == (SIZE[1], SIZE[0]) and d.dtype == np.float32
        assert np.isfinite(d).all() and d.min() > 0 and d.max() < 20  # metres, indoors
    for d0, d1 in zip(maps, maps[1:]):
        w = depth_values(d1, settings)
        for win in (w.left, w.centre, w.right):  # each window lies inside the frame
            assert 0 <= win[0].start < win[0].stop <= SIZE[1] and 0 <= win[1].start < win[1].stop <= SIZE[0]
        r = compute_reward(d0, Action.forward, d1, settings)
        assert -1.0 <= r.value <= 1.0
        assert r.crashed == (r.clearance < settings.d_thresh)
        assert r.d_m == pytest.approx((w.d_l, w.d_c, w.d_r))


def test_our_network_on_onnx_runtime_reads_the_real_frames_as_torch_does(frames):
    on_ort, on_torch = make_estimator("learned"), LearnedDepth(runtime="torch")
    assert on_ort.runtime == "onnxruntime"
    diff = np.stack([np.abs(on_ort.estimate(f) - on_torch.estimate(f)) for f in frames[:4]])
    assert np.median(diff) <= 0.01  # the parity: 1 cm median


def test_the_docs_real_frame_figures_are_what_the_path_gives_now():
    import json

    from server.depth.model import predict
    from server.rl.reward import clearance

    shown = json.loads((Path(__file__).resolve().parents[2] / "reports" / "real-frames.json").read_text())
    est, settings = make_estimator(shown["estimator"]), reward_settings(shown["reward"])
    for row in shown["frames"]:
        frame = over_the_wire(pictures(row["capture"])[row["picture"]], 1).frame
        d = est.estimate(frame) if row["reading"] == "learned" else predict(est.net, frame[None])[0]
        w = depth_values(d, settings)
        assert [w.d_l, w.d_c, w.d_r] == pytest.approx(row["d_m"], abs=1e-3)
        assert (clearance(w, settings) < settings.d_thresh) == row["virtual_crash"]
    # what docs/architecture.md says of them: the network at 640x360 called a crash on every frame, learned on none
    assert {r["virtual_crash"] for r in shown["frames"] if r["reading"] == "network at 640x360"} == {True}
    assert {r["virtual_crash"] for r in shown["frames"] if r["reading"] == "learned"} == {False}


def test_learned_reads_a_drone_frame_at_the_size_it_was_trained_at(frames):
    import cv2

    est = make_estimator("learned")
    assert est.resolution((360, 640, 3)) == (90, 160) == est.trained_hw
    small = cv2.resize(frames[0], (160, 90), interpolation=cv2.INTER_AREA)
    at_640 = est.estimate(frames[0])
    assert at_640.shape == (360, 640)
    back = cv2.resize(at_640, (160, 90), interpolation=cv2.INTER_AREA)
    assert np.median(np.abs(back - est.estimate(small))) < 0.05  # the same reading, resized back
