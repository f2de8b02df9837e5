"""LRS and SS baselines: labelling, the SS controller, the shared classifier."""

import json

import numpy as np
import pytest

from protocol import Action
from server.evaluation.baselines.classifier import FrameClassifier
from server.evaluation.baselines.lrs import CLASSES as LRS_CLASSES
from server.evaluation.baselines.lrs import LRSPolicy, collect_lrs
from server.evaluation.baselines.ss import CLASSES as SS_CLASSES
from server.evaluation.baselines.ss import SSPolicy, collect_ss, label_flight, windows
from server.evaluation.methods import policy_factory


def test_label_flight_by_hand():
    # 8 frames before a collision, crash_k 2, safe_gap 4: frames 0-3 safe, 4-5 dropped, 6-7 crash.
    assert label_flight(8, True, crash_k=2, safe_gap=4) == [1, 1, 1, 1, None, None, 0, 0]
    assert label_flight(3, False, crash_k=2, safe_gap=4) == [1, 1, 1]


class FixedSS(FrameClassifier):
    """P(safe) per window from a script: full, centre, left, right."""

    def __init__(self, script):
        super().__init__(SS_CLASSES)
        self.script = list(script)

    def probs(self, frames):
        p = np.array(self.script.pop(0), np.float32)
        return np.stack([1 - p, p], axis=1)


def test_ss_controller_turns_to_the_safer_side_with_hysteresis():
    frame = np.zeros((90, 160, 3), np.uint8)
    pol = SSPolicy(FixedSS([(0.9, 0.8, 0.1, 0.1),   # safe ahead
                            (0.2, 0.3, 0.1, 0.7),   # blocked: right is safer
                            (0.2, 0.3, 0.9, 0.1),   # still blocked: keep turning right although left looks safer
                            (0.9, 0.4, 0.9, 0.1),   # the centre is not yet safe
                            (0.9, 0.9, 0.5, 0.5),   # safe again
                            (0.1, 0.1, 0.8, 0.2)]))  # blocked again: a fresh choice, left
    assert [pol.act(frame) for _ in range(6)] == [Action.forward, Action.right, Action.right, Action.right,
                                                 Action.forward, Action.left]


def test_ss_windows_are_halves_and_the_centre():
    f = np.arange(90 * 160 * 3, dtype=np.int64).reshape(90, 160, 3)
    full, centre, left, right = windows(f)
    assert full.shape == (90, 160, 3) and centre.shape == left.shape == right.shape == (90, 80, 3)
    assert np.array_equal(left, f[:, :80]) and np.array_equal(right, f[:, 80:]) and np.array_equal(centre, f[:, 40:120])


def test_lrs_data_has_three_cameras_labelled_by_geometry():
    frames, labels = collect_lrs("hallway", 12, offset_deg=30.0, seed=0, progress=False)
    assert len(frames) == len(labels) and len(frames) % 3 == 0 and len(frames) > 0
    assert list(labels[:3]) == [LRS_CLASSES.index("forward"), LRS_CLASSES.index("right"), LRS_CLASSES.index("left")]
    assert not np.array_equal(frames[1], frames[2])


def test_ss_data_labels_the_frames_before_a_crash():
    frames, labels = collect_ss("hallway", 120, seed=0, progress=False)
    assert frames.shape[1:] == (90, 160, 3) and set(labels) <= {0, 1}
    assert (labels == 0).sum() >= 3 and (labels == 1).sum() > 0  # at least one collision in 120 steps


@pytest.mark.slow
def test_classifier_learns_and_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    dark = rng.integers(0, 60, (24, 90, 160, 3), dtype=np.uint8)
    bright = dark.copy()
    bright[:, :, 80:] = 255  # right half bright: a class the net must tell apart
    frames, labels = np.concatenate([dark, bright]), np.array([0] * 24 + [1] * 24)
    clf = FrameClassifier(SS_CLASSES, "cpu", seed=0, meta={"method": "ss"})
    hist = clf.fit(frames, labels, epochs=8, lr=1e-3, seed=0)
    assert hist[-1] < hist[0] * 0.7
    assert (clf.probs(frames).argmax(1) == labels).mean() > 0.9
    clf.save(tmp_path / "ss")
    back = FrameClassifier.load(tmp_path / "ss", expect="ss")
    assert np.allclose(back.probs(frames[:4]), clf.probs(frames[:4]), atol=1e-5)
    with pytest.raises(ValueError, match="is a 'ss' checkpoint, not 'lrs'"):
        FrameClassifier.load(tmp_path / "ss", expect="lrs")
    with pytest.raises(ValueError, match="need as many labels as frames"):
        clf.fit(frames, labels[:3])


def test_policy_factory_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown method 'dqn'"):
        policy_factory("dqn")
    with pytest.raises(ValueError, match="method lrs needs --checkpoint"):
        policy_factory("lrs")
    with pytest.raises(FileNotFoundError, match="needs nope.json"):
        policy_factory("ss", str(tmp_path / "nope"))
    (tmp_path / "bad.json").write_text(json.dumps({"format": "something"}))
    (tmp_path / "bad.safetensors").write_bytes(b"")
    with pytest.raises(ValueError, match="is not a navren-classifier/1 checkpoint"):
        policy_factory("lrs", str(tmp_path / "bad"))


def test_lrs_policy_argmax_respects_the_mask():
    class Fixed(FrameClassifier):
        def probs(self, frames):
            return np.array([[0.6, 0.3, 0.1]], np.float32)

    pol = LRSPolicy(Fixed(LRS_CLASSES))
    frame = np.zeros((90, 160, 3), np.uint8)
    assert pol.act(frame) == Action.forward
    assert pol.act(frame, mask=frozenset({Action.forward})) == Action.left


@pytest.mark.slow
def test_sb3_dqn_trains_saves_and_flies_without_litter(tmp_path, monkeypatch):
    import tempfile

    from server.evaluation.baselines.sb3_dqn import SB3Policy, train_sb3

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    out = tmp_path / "dqn"
    train_sb3("hallway", 40, str(out), seed=0, depth="oracle", progress=False)
    assert not list(scratch.glob("SB3-*"))  # no empty SB3-<date> log folder per run
    policy = SB3Policy(SB3Policy.load_model(str(out) + ".zip"))
    assert policy.act(np.zeros((90, 160, 3), np.uint8)) in (Action.forward, Action.left, Action.right)
