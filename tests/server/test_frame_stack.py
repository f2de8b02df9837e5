"""A frame stack (server/rl/frame_stack.py): a state is the last k views on the vehicle's path, newest first.
The store links each view to the one before it; acting and learning build the same stack from it."""

import sqlite3

import numpy as np
import pytest
import torch

from navren_testing import arena_file
from server.rl.frame_stack import FrameHistory
from server.rl.learner import Batch, Learner, LearnerConfig
from server.rl.method import LEARNER_DEPARTURES
from server.rl.network import QNetwork
from server.rl.replay import ReplayStore
from server.rl.worker import LearnerWorker
from server.runtime.policies import GreedyQ
from server.runtime.session import TrainingSession
from server.runtime.session_config import SessionConfig
from server.runtime.sim_link import SimLink

TINY = dict(input_size=16, widths=(4, 4, 4, 4, 4), fc=(8, 4))


def frame(v: int, size: int = 20) -> np.ndarray:
    return np.random.default_rng(v).integers(0, 256, (size, size, 3), dtype=np.uint8)


def test_a_history_is_newest_first_and_repeats_its_oldest_view_until_it_is_full():
    h = FrameHistory(3)
    with pytest.raises(ValueError, match="no frame pushed yet"):
        h.state()
    a, b, c, d = (frame(i) for i in range(4))
    h.push(a)
    assert np.array_equal(h.state(), np.stack([a, a, a]))
    h.push(b)
    assert np.array_equal(h.state(), np.stack([b, a, a]))
    h.push(c)
    h.push(d)
    assert np.array_equal(h.state(), np.stack([d, c, b]))
    h.push(a, fresh=True)  # a reset: nothing before it is on the path
    assert np.array_equal(h.state(), np.stack([a, a, a]))
    with pytest.raises(ValueError, match="at least one frame"):
        FrameHistory(0)


def test_the_network_reads_every_frame_of_a_state():
    torch.manual_seed(0)
    net = QNetwork(16, 3, (8, 8, 8, 8, 8), (16, 8), frames=3)
    assert net.head[1].in_features == 3 * net.n_flat
    x = torch.randn(6, 3, 16, 16)  # two states of three frames
    q = net(x)
    assert q.shape == (2, 3)
    y = x.clone()
    y[2] = torch.randn(3, 16, 16) * 3  # the first state's oldest frame
    q2 = net(y)
    assert not torch.allclose(q2[0], q[0]) and torch.allclose(q2[1], q[1])
    with pytest.raises(ValueError, match="not whole states of 3 frames"):
        net(torch.randn(4, 3, 16, 16))


def test_a_stacked_learner_acts_learns_and_keeps_its_stack_through_a_save(tmp_path):
    learner = Learner(LearnerConfig(**TINY, frame_stack=3))
    state = np.stack([frame(1), frame(2), frame(3)])
    assert learner.q_values(state).shape == (1, 3)
    assert learner.q_values(np.stack([state, state])).shape == (2, 3)
    older = state.copy()
    older[2] = frame(9)
    assert not np.allclose(learner.q_values(state), learner.q_values(older))
    with pytest.raises(ValueError, match=r"a state is 3 frames"):
        learner.q_values(state[:2])
    b = Batch(s=np.stack([state] * 4), a=np.array([0, 1, 2, 0]), r=np.zeros(4, np.float32),
              s2=np.stack([older] * 4), terminal=np.zeros(4, bool))
    assert learner.update(b)["updates"] == 1
    learner.save(tmp_path / "l")
    back = Learner.load(tmp_path / "l")
    assert back.cfg.frame_stack == 3 and np.allclose(back.q_values(state), learner.q_values(state))
    one = Learner(LearnerConfig(**TINY))
    with pytest.raises(ValueError, match="architecture mismatch"):
        one.load_state(*learner.state())


def test_the_store_follows_each_view_back_along_its_path(tmp_path):
    store = ReplayStore(tmp_path / "r.sqlite")
    a = store.add_observation("s", b"a", (1, 1, 1), 1, 0)
    b = store.add_observation("s", b"b", (1, 1, 1), 1, 1, prev=a)
    c = store.add_observation("s", b"c", (1, 1, 1), 2, 2, prev=b)  # a new episode, the same path
    d = store.add_observation("s", b"d", (1, 1, 1), 3, 3)  # a reset
    assert store.stacks([c, b, a, d], 3) == [[c, b, a], [b, a, a], [a, a, a], [d, d, d]]
    e, f = store.add_batch("s", [(b"e", (1, 1, 1), 3, 4, "jpeg", d), (b"f", (1, 1, 1), 3, 5, "jpeg", -1)], [])
    assert store.stacks([f], 4) == [[f, e, d, d]]
    with pytest.raises(ValueError, match="names batch observation 1"):
        store.add_batch("s", [(b"g", (1, 1, 1), 3, 6, "jpeg", -2)], [])
    with pytest.raises(ValueError, match="prev must be an observation id"):
        store.add_observation("s", b"h", (1, 1, 1), 3, 7, prev="1")
    store._db.execute("DELETE FROM observations WHERE id=?", (e,))  # evicted: the path ends there
    assert store.stacks([f], 3) == [[f, f, f]]
    store.close()


def test_a_store_written_before_paths_opens_with_none(tmp_path):
    db = sqlite3.connect(tmp_path / "old.sqlite")
    db.execute("CREATE TABLE observations (id INTEGER PRIMARY KEY AUTOINCREMENT, session TEXT NOT NULL, episode "
               "INTEGER NOT NULL, step INTEGER NOT NULL, jpeg BLOB NOT NULL, d_l REAL NOT NULL, d_c REAL NOT NULL, "
               "d_r REAL NOT NULL)")
    db.execute("INSERT INTO observations (session, episode, step, jpeg, d_l, d_c, d_r) VALUES ('s',1,0,x'00',1,1,1)")
    db.commit()
    db.close()
    store = ReplayStore(tmp_path / "old.sqlite")
    assert store.stacks([1], 2) == [[1, 1]]
    n = store.add_observation("s", b"x", (1, 1, 1), 1, 1, prev=1)
    assert store.stacks([n], 3) == [[n, 1, 1]]
    store.close()


def test_an_exported_expert_set_keeps_its_paths(tmp_path):
    from server.rl.replay import TransitionRow

    src = ReplayStore(tmp_path / "a.sqlite")
    ids = [src.add_observation("s", bytes([i + 1]), (1, 1, 1), 1, i, prev=None if i == 0 else i) for i in range(4)]
    src.add_transitions("s", [TransitionRow(ids[i], 0, 0.5, ids[i + 1], terminal=False, expert=True,
                                            aggregated=False, episode=1, step=i) for i in range(3)])
    src.export_expert(tmp_path / "e.sqlite", "s")
    dst = ReplayStore(tmp_path / "b.sqlite")
    dst.add_observation("t", b"z", (1, 1, 1), 1, 0)  # ids differ from the file's
    dst.import_expert(tmp_path / "e.sqlite", "t")
    last = dst._db.execute("SELECT MAX(id) FROM observations").fetchone()[0]
    chain = dst.stacks([last], 4)[0]
    assert [dst.frames([i])[0] for i in chain] == [b"\x04", b"\x03", b"\x02", b"\x01"]
    src.close()
    dst.close()


def recording_policy(k: int) -> tuple[GreedyQ, list[np.ndarray]]:
    """A greedy policy on a k-frame learner, and the states its choices are made on (it always flies forward)."""
    learner = Learner(LearnerConfig(**TINY, frame_stack=k))
    states: list[np.ndarray] = []
    learner.greedy = lambda state, masked: states.append(state) or 0
    return GreedyQ(learner), states


def test_a_greedy_flight_stacks_its_own_views():
    policy, seen = recording_policy(2)
    policy.act(frame(1), None)
    policy.act(frame(2), None)
    assert np.array_equal(seen[0], np.stack([frame(1), frame(1)]))
    assert np.array_equal(seen[1], np.stack([frame(2), frame(1)]))
    assert GreedyQ(policy.learner).history.k == 2  # a new flight: a new path


def test_a_deployed_flight_stacks_its_recoveries_and_starts_anew_after_a_restart():
    policy, seen = recording_policy(3)
    a, b, c, d = (frame(i) for i in range(4))
    policy.act(a, None)
    policy.seen(b)  # a recovery move's view
    policy.act(b, None)  # acting on it pushes it once
    assert np.array_equal(seen[-1], np.stack([b, a, a]))
    policy.seen(c, fresh=True)  # the vehicle restarted
    policy.act(c, None)
    assert np.array_equal(seen[-1], np.stack([c, c, c]))
    policy.act(d, None)
    assert np.array_equal(seen[-1], np.stack([d, c, c]))


def test_acting_and_learning_see_the_same_stacks(tmp_path):
    """Every online state the session acted on is the stack the learner samples for that stored view."""
    cfg = SessionConfig(session="fs", n_expert=10, m_pretrain=4, n_online=30, lockstep=True, depth_estimator="oracle",
                        method="navren", device="cpu", checkpoint_every=1000, seed=2, frame_stack=3)
    learner = Learner(LearnerConfig(**TINY, seed=4, frame_stack=3,
                                    **{k: cfg.resolved(k) for k in LEARNER_DEPARTURES}))
    ts = TrainingSession(SimLink(arena_file(tmp_path), seed=2), cfg, tmp_path / "data", learner=learner)
    acted = []
    q_values = learner.q_values
    learner.q_values = lambda states: acted.append((ts.runs[0].s_id, np.array(states[0]))) or q_values(states)
    st = ts.run()
    assert st.n_online_done == 30 and len(acted) >= 30
    store = ReplayStore(tmp_path / "data" / "replay.sqlite")
    stacks = store.stacks([s for s, _ in acted], 3)
    for (s, state), ids in zip(acted, stacks):
        assert np.array_equal(state, np.stack(store.frame_arrays(ids))), f"state of observation {s}"
    assert any(len(set(ids)) == 3 for ids in stacks)  # the stacks hold earlier views, not copies
    worker = LearnerWorker(learner, store, "fs", seed=1)
    batch = worker._batch()
    assert batch.s.shape[:2] == (learner.cfg.batch, 3) and batch.s2.shape == batch.s.shape
    store.close()
