"""A replay per session (server/rl/replay.py; docs/architecture.md, "One world"): two sessions in one store
never sample or evict each other's data; a session adds only the D_E sets it names; stores written before
frames kept their encoding still open, resume and export."""

import sqlite3

import cv2
import numpy as np
import pytest

from server.rl.replay import ReplayStore, TransitionRow, decode_frame, frame_encoding


def jpeg(i: int) -> bytes:
    return b"\xff\xd8\xff\xe0" + i.to_bytes(4, "big") + b"\xff\xd9"


def fly(store, session, n, *, expert, start=0):
    obs = [store.add_observation(session, jpeg(start + k), (0.1, 0.2, 0.3), 0, k) for k in range(n + 1)]
    store.add_transitions(session, [TransitionRow(obs[k], k % 3, 0.1, obs[k + 1], terminal=False, expert=expert,
                                                  aggregated=False, episode=0, step=k) for k in range(n)])
    return obs


def sessions_of(store, batch) -> set[str]:
    db = sqlite3.connect(store.path)
    ids = {t.s for t in batch}
    got = {r[0] for r in db.execute(f"SELECT session FROM observations WHERE id IN ({','.join('?' * len(ids))})",
                                     sorted(ids))}
    db.close()
    return got


def test_two_sessions_in_one_store_never_sample_each_other(tmp_path):
    s = ReplayStore(tmp_path / "replay.sqlite")
    fly(s, "A", 20, expert=True)
    fly(s, "A", 30, expert=False, start=100)
    fly(s, "B", 25, expert=True, start=200)
    fly(s, "B", 40, expert=False, start=300)
    rng = np.random.default_rng(0)
    for who in ("A", "B"):
        for expert_only in (False, True):
            batch = s.sample(500, rng, session=who, expert_only=expert_only)
            assert sessions_of(s, batch) == {who}
            assert {t.expert for t in batch} == ({True} if expert_only else {True, False})
    fly(s, "A", 5, expert=False, start=400)  # the index follows new rows, still per session
    assert sessions_of(s, s.sample(2000, rng, session="B")) == {"B"}
    with pytest.raises(ValueError, match="session 'C' has no transitions"):
        s.sample(1, rng, session="C")
    s.close()


def test_expert_from_adds_named_d_e_and_never_online_data(tmp_path):
    s = ReplayStore(tmp_path / "replay.sqlite")
    fly(s, "demo", 10, expert=True)
    fly(s, "demo", 10, expert=False, start=50)
    fly(s, "mine", 10, expert=False, start=100)
    rng = np.random.default_rng(1)
    batch = s.sample(2000, rng, session="mine", expert_from=("demo",))
    got = {(sess, t.expert) for t in batch for sess in sessions_of(s, [t])}
    assert got == {("demo", True), ("mine", False)}  # demo's online rows are never drawn
    pre = s.sample(200, rng, session="mine", expert_only=True, expert_from=("demo",))
    assert sessions_of(s, pre) == {"demo"} and all(t.expert for t in pre)
    assert s.data_points("mine", expert=True, expert_from=("demo",)) == 10
    assert s.data_points("mine", expert=True) == 0
    s.close()


def test_eviction_is_per_session_and_keeps_the_other_sessions_pending_frame(tmp_path):
    s = ReplayStore(tmp_path / "replay.sqlite", online_capacity=5)
    pending_b = s.add_observation("B", jpeg(999), (0.1, 0.1, 0.1), 0, 0)  # B's s_t, older than A's rows
    fly(s, "B", 3, expert=False, start=500)
    fly(s, "A", 12, expert=False)
    assert s.counts("A")["online"] == 5 and s.counts("B")["online"] == 3  # B is under capacity: untouched
    assert s.frames([pending_b]) == [jpeg(999)]
    s.close()


def test_a_store_written_before_frame_encodings_opens_resumes_and_exports(tmp_path):
    path = tmp_path / "replay.sqlite"
    old = sqlite3.connect(path)
    old.executescript("""
        CREATE TABLE observations (id INTEGER PRIMARY KEY AUTOINCREMENT, session TEXT NOT NULL, episode INTEGER NOT NULL,
            step INTEGER NOT NULL, jpeg BLOB NOT NULL, d_l REAL NOT NULL, d_c REAL NOT NULL, d_r REAL NOT NULL);
        CREATE TABLE transitions (id INTEGER PRIMARY KEY AUTOINCREMENT, session TEXT NOT NULL, origin TEXT NOT NULL,
            s_id INTEGER NOT NULL REFERENCES observations(id), action INTEGER NOT NULL, reward REAL NOT NULL,
            s2_id INTEGER NOT NULL REFERENCES observations(id), terminal INTEGER NOT NULL, expert INTEGER NOT NULL,
            aggregated INTEGER NOT NULL, episode INTEGER NOT NULL, step INTEGER NOT NULL);
        CREATE TABLE sessions (session TEXT PRIMARY KEY, state TEXT NOT NULL, updated REAL NOT NULL);""")
    frame = np.full((6, 8, 3), 120, np.uint8)
    data = cv2.imencode(".jpg", frame)[1].tobytes()
    for i in range(3):
        old.execute("INSERT INTO observations (session, episode, step, jpeg, d_l, d_c, d_r) VALUES (?,?,?,?,?,?,?)",
                    ("old", 0, i, data, 0.1, 0.2, 0.3))
    old.execute("INSERT INTO transitions (session, origin, s_id, action, reward, s2_id, terminal, expert, aggregated, "
                "episode, step) VALUES ('old','old',1,0,0.1,2,0,1,0,0,0)")
    old.execute("INSERT INTO transitions (session, origin, s_id, action, reward, s2_id, terminal, expert, aggregated, "
                "episode, step) VALUES ('old','old',2,1,0.2,3,0,0,0,0,1)")
    old.execute("INSERT INTO sessions VALUES ('old', '{}', 0)")
    old.commit()
    old.close()
    s = ReplayStore(path)
    assert len(s.sample(10, np.random.default_rng(0), session="old")) == 10
    assert s.frame_arrays([1])[0].shape == (6, 8, 3)  # read as the JPEG it is
    o = s.add_observation("old", b"\x01" * (4 * 2 * 3), (0.1, 0.2, 0.3), 1, 3, frame_encoding("rgb8", 4, 2))
    s.add_transitions("old", [TransitionRow(3, 0, 0.1, o, False, False, False, 1, 3)])  # a resume goes on
    assert s.frame_arrays([o])[0].shape == (2, 4, 3)
    assert s.export_expert(tmp_path / "out.navren", "old") == 1
    s.close()
    t = ReplayStore(tmp_path / "new.sqlite")
    assert t.import_expert(tmp_path / "out.navren", "copy") == 1
    assert t.frame_arrays([1])[0].shape == (6, 8, 3)
    t.close()


def test_stored_frames_decode_by_their_encoding_and_bad_ones_are_named():
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    assert np.array_equal(decode_frame(rgb.tobytes(), frame_encoding("rgb8", 3, 2)), rgb)
    with pytest.raises(ValueError, match="rgb8 frame has 5 bytes"):
        decode_frame(b"\x00" * 5, "rgb8:3x2")
    with pytest.raises(ValueError, match="not a decodable JPEG"):
        decode_frame(b"\xff\xd8junk", "jpeg")
    with pytest.raises(ValueError, match="unknown frame encoding"):
        frame_encoding("png", 3, 2)
