"""One frame contract (docs/architecture.md, "One world"): the store keeps each frame's wire bytes as they
arrived, and training and evaluation fly byte-identical frames at the same pose and seed, JPEG at the wire
quality by default and rgb8 when asked, for both."""

import sqlite3

import numpy as np
import pytest

from navren_testing import arena_file
from protocol import Action
from protocol.codec import WIRE_JPEG_QUALITY, on_the_wire
from server.evaluation.greedy_flights import eval_link
from server.rl.replay import decode_frame
from server.runtime.session import TrainingSession
from server.runtime.session_config import SessionConfig
from server.runtime.sim_link import SimLink


class Recording(SimLink):
    """SimLink that remembers the wire bytes of every observation it hands out."""

    def __init__(self, *a, **kw):
        self.sent: list[tuple[bytes, str, np.ndarray]] = []
        super().__init__(*a, **kw)

    def _encoded(self, *a, **kw):
        obs = super()._encoded(*a, **kw)
        self.sent.append((obs.wire_frame, obs.wire_encoding, obs.frame.copy()))
        return obs


@pytest.mark.parametrize("encoding", ["jpeg", "rgb8"])
def test_the_store_keeps_the_wire_bytes_and_learning_decodes_what_acting_saw(tmp_path, encoding):
    link = Recording(arena_file(tmp_path), seed=1, frame_encoding=encoding)
    cfg = SessionConfig(session="w", n_expert=6, n_online=0, m_pretrain=0, depth_estimator="oracle", device="cpu",
                        lockstep=True, seed=1)
    TrainingSession(link, cfg, tmp_path / "data").run()
    with sqlite3.connect(tmp_path / "data" / "replay.sqlite") as db:
        stored = db.execute("SELECT jpeg, encoding FROM observations WHERE session='w' ORDER BY id").fetchall()
    sent = {data: (enc, frame) for data, enc, frame in link.sent}
    assert len(stored) >= 7  # s_0 and one s' per expert step
    for data, enc in stored:
        assert data in sent, "a stored frame is not byte for byte a frame that arrived"
        h, w = sent[data][1].shape[:2]
        assert enc == ("jpeg" if encoding == "jpeg" else f"rgb8:{w}x{h}")
        assert np.array_equal(decode_frame(data, enc), sent[data][1])  # what the learner decodes is what acting saw


@pytest.mark.parametrize("encoding", ["jpeg", "rgb8"])
def test_training_and_evaluation_fly_byte_identical_frames(tmp_path, encoding):
    arena = arena_file(tmp_path)
    train = SimLink(arena, seed=7, start=1, frame_encoding=encoding)  # as a session's link
    ev = eval_link(arena, frame_encoding=encoding)
    try:
        a, b = train.request(Action.observe), ev.reset(1, seed=7)
        assert a.wire_encoding == b.wire_encoding == encoding
        assert a.wire_frame == b.wire_frame
        for action in (Action.left, Action.forward):
            a, b = train.request(action), ev.request(action)
            assert a.wire_frame == b.wire_frame and a.pose == b.pose
    finally:
        train.close()
        ev.close()
    assert eval_link(arena).frame_encoding == "jpeg" and train.jpeg_quality == WIRE_JPEG_QUALITY


def test_the_baselines_data_is_the_frames_a_vehicle_sends(tmp_path):
    """LRS, SS and SB3 learn from frames rendered in process (server/evaluation/baselines/wire.py): the
    same encoding makes them the frames a session decodes at the same pose and seed."""
    import gymnasium as gym

    from server.evaluation.baselines.wire import WireFrames
    from server.runtime.sim_link import ENV_ID

    arena = arena_file(tmp_path)
    env = WireFrames(gym.make(ENV_ID, arena=arena, max_steps=100))
    link = SimLink(arena, seed=3, start=0)
    try:
        frame, _ = env.reset(seed=3, options={"start": 0})
        assert np.array_equal(frame, link.request(Action.observe).frame)
        frame = env.step(0)[0]  # forward
        assert np.array_equal(frame, link.request(Action.forward).frame)
    finally:
        env.close()
        link.close()
    rgb = np.random.default_rng(0).integers(0, 256, (9, 16, 3), np.uint8)
    assert np.array_equal(on_the_wire(rgb, "rgb8"), rgb) and not np.array_equal(on_the_wire(rgb), rgb)
