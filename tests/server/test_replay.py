"""The persistent replay store (server/rl/replay.py) and `navren data` (server/cli/data.py)."""

import argparse
import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import threading
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from server.rl.replay import ReplayStore, Transition
from server.cli.data import add_data_parser

REPO = Path(__file__).resolve().parents[2]
KEYS = {"transitions", "expert", "online", "aggregated", "episodes"}


def jpeg(i: int) -> bytes:
    return b"\xff\xd8\xff\xe0" + i.to_bytes(4, "big") + bytes(range(256)) * 3 + b"\xff\xd9"


@pytest.fixture
def store(tmp_path):
    s = ReplayStore(tmp_path / "replay.sqlite")
    yield s
    s.close()


def chain(store, session, n, *, expert=False, episode=0, start=0):
    """n transitions o_k -> o_{k+1} over n+1 fresh observations; returns (obs ids, transition ids)."""
    obs = [store.add_observation(session, jpeg(start + k), (0.01 * k, 0.02, 0.03), episode, k) for k in range(n + 1)]
    tids = []
    for k in range(n):
        tids += store.add_transitions(session, [(obs[k], k % 3, -0.5 + 0.01 * k, obs[k + 1], k == n - 1, expert,
                                                 False, episode, k)])
    return obs, tids


def test_round_trip_observations_and_transitions(store):
    a = store.add_observation("s1", jpeg(1), (0.1, 0.2, 0.3), 4, 7)
    b = store.add_observation("s1", jpeg(2), (0.25, 0.0, 1e-9), 4, 8)
    ids = store.add_transitions("s1", [(a, 2, -0.75, b, True, True, False, 4, 7),
                                       (b, 1, 1.0, b, False, False, True, 4, 8)])
    assert len(ids) == 2 and ids[0] != ids[1]
    assert store.frames([b, a, b]) == [jpeg(2), jpeg(1), jpeg(2)]
    assert store.windows(a) == (0.1, 0.2, 0.3) and store.windows(b) == (0.25, 0.0, 1e-9)
    got = set(store.sample(2, np.random.default_rng(0), session="s1"))
    assert got == {Transition(a, 2, -0.75, b, True, True, False), Transition(b, 1, 1.0, b, False, False, True)}
    for t in got:
        assert type(t.s) is int and type(t.action) is int and type(t.reward) is float and type(t.terminal) is bool
    with pytest.raises(KeyError):
        store.frames([a, 999])
    with pytest.raises(KeyError):
        store.windows(999)
    assert sqlite3.connect(store.path).execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    store.close()
    again = ReplayStore(store.path)  # persisted, not just cached
    assert again.frames([a]) == [jpeg(1)] and again.counts()["transitions"] == 2
    again.close()


def test_frames_are_stored_once(store):
    a = store.add_observation("s", jpeg(1), (0.1, 0.1, 0.1), 0, 0)
    b = store.add_observation("s", jpeg(2), (0.1, 0.1, 0.1), 0, 1)
    # a crash step and its aggregated points all reference the same frames (§IV-D b)
    store.add_transitions("s", [(a, 0, 0.2, b, False, False, False, 0, 0), (b, 0, -1.0, b, True, False, True, 0, 1),
                                (b, 1, -1.0, a, True, False, True, 0, 1)])
    db = sqlite3.connect(store.path)
    assert db.execute("SELECT COUNT(*) FROM observations").fetchone()[0] == 2
    assert db.execute("SELECT COUNT(*) FROM observations WHERE jpeg=?", (jpeg(2),)).fetchone()[0] == 1
    db.close()
    assert store.counts()["observations"] == 2


def test_counts_keys_values_and_episodes(store):
    assert store.counts() == {k: 0 for k in KEYS} | {"observations": 0}
    chain(store, "A", 4, expert=True, episode=0)
    chain(store, "A", 3, episode=1, start=10)
    chain(store, "A", 2, episode=2, start=20)
    obs, _ = chain(store, "B", 5, episode=0, start=30)
    store.add_transitions("B", [(obs[1], 0, -1.0, obs[1], True, False, True, 0, 1)] * 2)
    c = store.counts()
    assert set(c) >= KEYS
    assert (c["transitions"], c["expert"], c["online"], c["aggregated"], c["episodes"]) == (16, 4, 12, 2, 4)
    a = store.counts("A")
    assert (a["transitions"], a["expert"], a["online"], a["aggregated"], a["episodes"]) == (9, 4, 5, 0, 3)
    b = store.counts("B")
    assert (b["transitions"], b["expert"], b["online"], b["aggregated"], b["episodes"]) == (7, 0, 7, 2, 1)
    assert store.counts("nobody")["transitions"] == 0
    assert store.sessions() == ["A", "B"]


def test_expert_never_evicted_online_bounded(tmp_path):
    s = ReplayStore(tmp_path / "r.sqlite", online_capacity=10)
    rng = np.random.default_rng(1)
    stray = s.add_observation("s", jpeg(500), (0.1, 0.2, 0.3), 0, 0)  # stored, never used (a dropped frame)
    online = [s.add_observation("s", jpeg(k), (0.1, 0.2, 0.3), 1, k) for k in range(26)]
    expert = [s.add_observation("s", jpeg(100 + k), (0.3, 0.2, 0.1), 0, k) for k in range(5)]
    e_rows = [(expert[k], 1, 0.5, expert[k + 1], False, True, False, 0, k) for k in range(4)]
    e_rows.insert(0, (online[3], 0, -1.0, online[3], True, True, True, 0, 4))  # expert row on an early online frame
    for k in range(25):
        if k == 24:  # the actor's next s_t: stored, not yet in any transition, newer than all: must survive
            pending = s.add_observation("s", jpeg(999), (0.1, 0.1, 0.1), 1, 26)
        s.add_transitions("s", [(online[k], 0, 0.1, online[k + 1], False, False, False, 1, k)])
        if k % 5 == 2:
            s.add_transitions("s", [e_rows[k // 5]])
        if k == 1:
            s.sample(4, rng, session="s")  # the sampling index exists from here on and must follow the evictions
    c = s.counts()
    assert (c["online"], c["expert"]) == (10, 5)
    db = sqlite3.connect(s.path)
    left = [r[0] for r in db.execute("SELECT s_id FROM transitions WHERE expert=0 ORDER BY id")]
    assert left == online[15:25]  # the oldest online rows went first
    obs = {r[0] for r in db.execute("SELECT id FROM observations")}
    db.close()
    assert obs == set(online[15:]) | set(expert) | {online[3], pending}  # orphans gone, referenced and pending kept
    assert stray not in obs
    assert s.evict("s") == 0
    seen = {t.s for t in s.sample(2000, rng, session="s")}
    assert seen == set(online[15:25]) | set(expert[:4]) | {online[3]}
    assert len(s.frames(sorted(obs))) == len(obs)
    s.close()


def test_the_file_keeps_the_online_counts_for_every_connection(tmp_path):
    """Eviction reads a count the file keeps (triggers), not a COUNT(*): a second writer on the same file
    is counted as it writes, so the capacity holds; a store written before the counts gets them on open."""
    a = ReplayStore(tmp_path / "r.sqlite", online_capacity=6)
    b = ReplayStore(tmp_path / "r.sqlite", online_capacity=6)

    def add(store, k, session="s", expert=False):
        o = store.add_observation(session, jpeg(k), (0.1, 0.2, 0.3), 1, k)
        store.add_transitions(session, [(o, 0, 0.1, o, False, expert, False, 1, k)])
    for k in range(4):
        add(a, k)
    for k in range(4, 8):
        add(b, k)  # 8 rows > 6: b evicted a's two oldest
    add(a, 8)
    add(a, 9, expert=True)  # never counted, never evicted
    add(b, 10, session="t")
    with sqlite3.connect(a.path) as db:
        assert db.execute("SELECT COUNT(*) FROM transitions WHERE expert=0 AND session='s'").fetchone()[0] == 6
        assert dict(db.execute("SELECT session, n FROM online_counts")) == {"s": 6, "t": 1}
        # An older store: no counts table, no triggers. Opening it counts once, then keeps counting.
        db.executescript("DROP TRIGGER online_added; DROP TRIGGER online_dropped; DROP TABLE online_counts;")
    a.close()
    b.close()
    old = ReplayStore(tmp_path / "r.sqlite", online_capacity=6)
    with sqlite3.connect(old.path) as db:
        assert dict(db.execute("SELECT session, n FROM online_counts")) == {"s": 6, "t": 1}
    add(old, 11)
    with sqlite3.connect(old.path) as db:
        assert db.execute("SELECT n FROM online_counts WHERE session='s'").fetchone()[0] == 6
        assert db.execute("SELECT COUNT(*) FROM transitions WHERE expert=0 AND session='s'").fetchone()[0] == 6
    old.close()


def test_a_sampler_takes_in_another_writers_rows_without_rebuilding_its_index(tmp_path):
    """The index follows another connection's adds and evictions in time that grows with what changed:
    its rows are drawn, its evicted rows are not, and the index is never scanned whole again."""
    learner = ReplayStore(tmp_path / "r.sqlite", online_capacity=20)
    actor = ReplayStore(tmp_path / "r.sqlite", online_capacity=20)
    rng = np.random.default_rng(0)

    def add(store, k, session="s", expert=False):
        o = store.add_observation(session, jpeg(k), (0.1, 0.2, 0.3), 1, k)
        return store.add_transitions(session, [(o, 0, 0.1, o, False, expert, False, 1, k)])[0]
    ids = [add(learner, k) for k in range(10)]
    ids.append(add(learner, 10, expert=True))
    learner.sample(4, rng, session="s")
    built = learner._index.scopes[("s", ())]
    for k in range(11, 40):  # the actor's 29 rows: 19 online rows of the learner's evicted meanwhile
        ids.append(add(actor, k, expert=k == 30))
        add(actor, 100 + k, session="other")  # another session's rows: never drawn
        drawn = {t.s for t in learner.sample(64, rng, session="s")}
        with sqlite3.connect(learner.path) as db:
            live = dict(db.execute("SELECT id, s_id FROM transitions WHERE session='s'"))
        assert {t.s for t in learner.sample(4000, rng, session="s")} == set(live.values())  # all, and no other
        assert drawn <= set(live.values())
    assert learner._index.scopes[("s", ())] is built  # never scanned whole again
    expert, online = built
    assert list(expert) == [ids[10], ids[30]] and list(online) == sorted(i for i in live if i not in expert)
    add(learner, 200)  # the learner writes again: its index goes on from the actor's rows
    assert len(learner._index.scopes[("s", ())][1]) == 20
    learner.close()
    actor.close()


def test_sampling_is_uniform_over_expert_and_online(store):
    e_obs, _ = chain(store, "s", 30, expert=True)
    o_obs, _ = chain(store, "s", 70, episode=1, start=100)
    rng = np.random.default_rng(1234)
    draws = Counter()
    for _ in range(200):
        batch = store.sample(100, rng, session="s")
        assert len(batch) == 100 and len(set(batch)) == 100  # n <= size: without replacement
        draws.update((t.s, t.expert) for t in batch)
    assert set(draws) == {(o, True) for o in e_obs[:30]} | {(o, False) for o in o_obs[:70]}
    expect = 200.0  # each of the 100 transitions, 20000 draws
    chi2 = sum((v - expect) ** 2 / expect for v in draws.values())
    assert chi2 < 99 + 5 * math.sqrt(2 * 99), chi2  # 99 dof: mean 99, sd 14
    frac = sum(v for (_, e), v in draws.items() if e) / 20000
    assert abs(frac - 0.3) < 0.02
    assert len(store.sample(250, rng, session="s")) == 250  # more than the store holds: with replacement
    a = store.sample(16, np.random.default_rng(7), session="s")
    assert a == store.sample(16, np.random.default_rng(7), session="s")  # seeded: reproducible


def test_sample_empty_store_raises(store):
    with pytest.raises(ValueError, match="session 's' has no transitions"):
        store.sample(4, np.random.default_rng(0), session="s")


@pytest.mark.parametrize("bad, message", [
    ((0, 3, 0.0, 0, False, False, False, 0, 0), "action"),
    ((0, -1, 0.0, 0, False, False, False, 0, 0), "action"),
    ((0, 1.0, 0.0, 0, False, False, False, 0, 0), "action"),
    ((0, 1, 1.5, 0, False, False, False, 0, 0), "reward"),
    ((0, 1, -1.01, 0, False, False, False, 0, 0), "reward"),
    ((0, 1, float("nan"), 0, False, False, False, 0, 0), "reward"),
    ((0, 1, float("inf"), 0, False, False, False, 0, 0), "reward"),
    ((0, 1, "0.5", 0, False, False, False, 0, 0), "reward"),
    ((0, 1, 0.5, 12345, False, False, False, 0, 0), "unknown observation id"),
    ((0, 1, 0.5, 0, False, False, False), "9 fields"),
    ((0, 1, 0.5, 0, False, False, False, 2**63, 0), "integers"),
    ((0, 1, 0.5, None, False, False, False, 0, 0), "integers"),
])
def test_invalid_rows_raise_and_write_nothing(store, bad, message):
    a = store.add_observation("s", jpeg(1), (0.1, 0.1, 0.1), 0, 0)
    store.add_transitions("s", [(a, 0, 0.1, a, False, False, False, 0, 0)])
    before = store.counts()
    bad = tuple(a if (k in (0, 3) and v == 0) else v for k, v in enumerate(bad))
    with pytest.raises(ValueError, match=message):
        store.add_transitions("s", [(a, 1, 0.2, a, False, True, False, 0, 1), bad])
    assert store.counts() == before
    with pytest.raises(ValueError, match="windows"):
        store.add_observation("s", jpeg(2), (0.1, float("nan"), 0.1), 0, 1)
    with pytest.raises(ValueError, match="frame must be non-empty"):
        store.add_observation("s", b"", (0.1, 0.1, 0.1), 0, 1)
    with pytest.raises(ValueError, match="unknown frame encoding 'png'"):
        store.add_observation("s", jpeg(2), (0.1, 0.1, 0.1), 0, 1, encoding="png")
    assert store.counts() == before


class FailingSecondInsert:
    """Wraps the store's connection; the second transition INSERT of a batch fails inside the transaction."""

    def __init__(self, db):
        self.db, self.inserts = db, 0

    def execute(self, sql, *args):
        if sql.startswith("INSERT INTO transitions"):
            self.inserts += 1
            if self.inserts == 2:
                raise sqlite3.OperationalError("disk I/O error (simulated)")
        return self.db.execute(sql, *args)

    def __getattr__(self, name):
        return getattr(self.db, name)


def test_failure_mid_batch_rolls_back(store):
    a = store.add_observation("s", jpeg(1), (0.1, 0.1, 0.1), 0, 0)
    real, store._db = store._db, FailingSecondInsert(store._db)
    try:
        with pytest.raises(sqlite3.OperationalError):
            store.add_transitions("s", [(a, 0, 0.1, a, False, False, False, 0, k) for k in range(3)])
    finally:
        store._db = real
    assert store.counts()["transitions"] == 0
    assert store.add_transitions("s", [(a, 0, 0.1, a, False, False, False, 0, 0)])  # the store still works


def expert_set(path: Path, session: str | None = None) -> Counter:
    """Expert transitions by content (frames, windows, fields), independent of ids."""
    db = sqlite3.connect(path)
    rows = db.execute(
        "SELECT a.jpeg, a.d_l, a.d_c, a.d_r, t.action, t.reward, b.jpeg, b.d_l, t.terminal, t.aggregated, t.episode, "
        "t.step FROM transitions t JOIN observations a ON a.id=t.s_id JOIN observations b ON b.id=t.s2_id "
        "WHERE t.expert=1 AND (? IS NULL OR t.session=?)", (session, session)).fetchall()
    db.close()
    return Counter(rows)


def test_export_import_round_trips_the_expert_set(tmp_path, store):
    obs, _ = chain(store, "a", 6, expert=True)
    store.add_transitions("a", [(obs[2], 0, -1.0, obs[2], True, True, True, 0, 2)])
    chain(store, "a", 5, episode=1, start=50)  # online: not exported
    chain(store, "other", 3, expert=True, start=90)
    out, everything = tmp_path / "expert.navren", tmp_path / "all.navren"
    assert store.export_expert(out, session="a") == 7
    assert store.export_expert(everything) == 10
    meta = dict(sqlite3.connect(out).execute("SELECT key, value FROM meta"))
    assert meta["format"] == "navren-expert-dataset" and meta["version"] == "1" and meta["transitions"] == "7"
    assert float(meta["created"]) > 0

    other = ReplayStore(tmp_path / "other.sqlite")
    chain(other, "b", 2, start=500)  # the target already holds online data, so ids must be remapped
    assert other.import_expert(out, session="b") == 7
    c = other.counts("b")
    assert (c["expert"], c["online"], c["aggregated"], c["episodes"]) == (7, 2, 1, 2)
    assert expert_set(other.path, "b") == expert_set(store.path, "a") and sum(expert_set(other.path).values()) == 7
    assert other.import_expert(everything, session="c") == 10
    assert expert_set(other.path, "c") == expert_set(store.path)
    assert other.counts()["expert"] == 17 and other.sessions() == ["b", "c"]
    other.close()


def _tamper(src: Path, dst: Path, sql: str) -> Path:
    dst.write_bytes(src.read_bytes())
    db = sqlite3.connect(dst)
    db.executescript(sql)
    db.close()
    return dst


def test_import_rejects_bad_files(tmp_path, store):
    chain(store, "a", 3, expert=True)
    good = tmp_path / "good.navren"
    store.export_expert(good)
    (tmp_path / "text.navren").write_text("hello, not a database\n" * 10)
    plain = sqlite3.connect(tmp_path / "plain.sqlite")
    plain.execute("CREATE TABLE t (x)")
    plain.commit()
    plain.close()
    cases = {
        tmp_path / "missing.navren": "no such file",
        tmp_path / "text.navren": "not a SQLite file",
        tmp_path / "plain.sqlite": "no meta table",
        _tamper(good, tmp_path / "fmt.navren", "UPDATE meta SET value='other-format' WHERE key='format'"): "format",
        _tamper(good, tmp_path / "ver.navren", "UPDATE meta SET value='2' WHERE key='version'"): "version",
        _tamper(good, tmp_path / "cols.navren", "ALTER TABLE observations DROP COLUMN d_r"): "schema.*d_r",
        _tamper(good, tmp_path / "rows.navren", "UPDATE transitions SET reward=7"): "reward",
    }
    before = store.counts()
    for path, message in cases.items():
        with pytest.raises(ValueError, match=message):
            store.import_expert(path, session="x")
    assert store.counts() == before
    assert store.import_expert(good, session="x") == 3


def test_state_save_load_upsert(store):
    assert store.load_state("s") is None
    store.save_state("s", {"phase": "expert", "step": 3, "episode": 1})
    store.save_state("t", {"phase": "online", "step": 0})
    store.save_state("s", {"phase": "pretrain", "step": 40, "episode": 2, "eps": 0.1})
    assert store.load_state("s") == {"phase": "pretrain", "step": 40, "episode": 2, "eps": 0.1}
    assert store.load_state("t") == {"phase": "online", "step": 0}
    assert store.sessions() == ["s", "t"]
    n = sqlite3.connect(store.path).execute("SELECT COUNT(*) FROM sessions").fetchone()[0]
    assert n == 2


def test_actor_writes_while_learner_samples(store):
    first = store.add_observation("s", jpeg(0), (0.1, 0.1, 0.1), 0, 0)
    store.add_transitions("s", [(first, 0, 0.0, first, False, True, False, 0, 0)])
    errors, stop = [], threading.Event()

    def learner():
        rng = np.random.default_rng(0)
        try:
            while not stop.is_set():
                batch = store.sample(8, rng, session="s")
                store.frames([t.s for t in batch] + [t.s2 for t in batch])
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    th = threading.Thread(target=learner)
    th.start()
    prev = first
    for k in range(1, 150):
        o = store.add_observation("s", jpeg(k), (0.1, 0.1, 0.1), 0, k)
        store.add_transitions("s", [(prev, k % 3, 0.1, o, False, False, False, 0, k)])
        prev = o
    stop.set()
    th.join()
    assert not errors and store.counts()["transitions"] == 150


CHILD = """
import sys
from server.rl.replay import ReplayStore
store = ReplayStore(sys.argv[1])
prev = store.add_observation("crash", b"\\xff\\xd8" + bytes(4000), (0.1, 0.2, 0.3), 0, 0)
k = 0
while True:
    o = store.add_observation("crash", b"\\xff\\xd8" + bytes(4000) + k.to_bytes(4, "big"), (0.1, 0.2, 0.3), 0, k + 1)
    store.add_transitions("crash", [(prev, k % 3, 0.5, o, False, False, k % 7 == 0, 0, k)])
    print(k, flush=True)
    prev, k = o, k + 1
"""


@pytest.mark.process  # a writer process killed mid-write
def test_kill_9_loses_nothing_committed(tmp_path):
    path = tmp_path / "replay.sqlite"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, cwd=REPO, env=env)
    lines = 0
    try:
        for _ in child.stdout:
            lines += 1
            if lines >= 50:
                break
        assert lines >= 50, "the child died before committing 50 pairs"
        child.send_signal(signal.SIGKILL)
        lines += sum(1 for _ in child.stdout)  # what it printed before dying was committed too
    finally:
        child.kill()
        child.wait(10)
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert db.execute("SELECT COUNT(*) FROM transitions t WHERE NOT EXISTS (SELECT 1 FROM observations o "
                      "WHERE o.id=t.s_id) OR NOT EXISTS (SELECT 1 FROM observations o WHERE o.id=t.s2_id)"
                      ).fetchone()[0] == 0
    n = db.execute("SELECT COUNT(*) FROM transitions").fetchone()[0]
    db.close()
    assert n >= lines, (n, lines)
    s = ReplayStore(path)  # reopens and keeps going
    assert s.counts()["transitions"] == n and len(s.sample(8, np.random.default_rng(0), session="crash")) == 8
    s.close()


BATCH_CHILD = """
import sys
from server.rl.replay import ReplayStore, TransitionRow
store = ReplayStore(sys.argv[1])
k = 0
while True:  # batch k: 10 observations and the 9 rows among them, as a fleet actor's tick arrives
    obs = [(b"\\xff\\xd8" + bytes(4000) + i.to_bytes(4, "big"), (0.1, 0.2, 0.3), k, i, "jpeg") for i in range(10)]
    rows = [TransitionRow(-1 - i, i % 3, 0.5, -2 - i, terminal=False, expert=False, aggregated=False, episode=k, step=i)
            for i in range(9)]
    store.add_batch("crash", obs, rows)
    print(k, flush=True)
    k += 1
"""


@pytest.mark.process  # a writer process killed mid-batch
def test_kill_9_during_batched_writes_leaves_whole_batches_only(tmp_path):
    path = tmp_path / "replay.sqlite"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    child = subprocess.Popen([sys.executable, "-c", BATCH_CHILD, str(path)], stdout=subprocess.PIPE, cwd=REPO, env=env)
    try:
        for n, _ in enumerate(child.stdout, 1):
            if n >= 40:
                break
        child.send_signal(signal.SIGKILL)
        n += sum(1 for _ in child.stdout)  # what it printed before dying was committed
    finally:
        child.kill()
        child.wait(10)
        child.stdout.close()
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    per = dict(db.execute("SELECT episode, COUNT(*) FROM transitions GROUP BY episode").fetchall())
    obs = dict(db.execute("SELECT episode, COUNT(*) FROM observations GROUP BY episode").fetchall())
    db.close()
    assert len(per) >= n and set(per.values()) == {9} and set(obs.values()) == {10}  # no half batch anywhere
    assert set(per) == set(obs) == set(range(len(per)))  # every committed batch, in order


def navren(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="navren")
    add_data_parser(ap.add_subparsers(dest="cmd", required=True))
    args = ap.parse_args(argv)
    return args.func(args)


def test_data_cli_stats_export_import(tmp_path, capsys):
    d1, d2 = tmp_path / "d1", tmp_path / "d2"
    d1.mkdir()
    d2.mkdir()
    s = ReplayStore(d1 / "replay.sqlite")
    chain(s, "a", 4, expert=True)
    chain(s, "a", 3, episode=1, start=20)
    s.close()
    assert navren(["data", "stats", "--data-dir", str(d1), "--json", str(tmp_path / "st.json")]) == 0
    st = json.loads((tmp_path / "st.json").read_text())
    assert {k: st[k] for k in KEYS} == {"transitions": 7, "expert": 4, "online": 3, "aggregated": 0, "episodes": 2}
    assert "transitions" in capsys.readouterr().out
    assert navren(["data", "stats", "--data-dir", str(d1), "--session", "zz", "--json", str(tmp_path / "z.json")]) == 0
    assert json.loads((tmp_path / "z.json").read_text())["transitions"] == 0

    out = tmp_path / "expert.navren"
    assert navren(["data", "export", "--data-dir", str(d1), "--session", "a", "--out", str(out)]) == 0
    assert navren(["data", "import", "--data-dir", str(d2), "--session", "b", str(out)]) == 0
    assert "imported 4" in capsys.readouterr().out
    assert navren(["data", "stats", "--data-dir", str(d2), "--session", "b", "--json", str(tmp_path / "b.json")]) == 0
    b = json.loads((tmp_path / "b.json").read_text())
    assert (b["transitions"], b["expert"], b["online"]) == (4, 4, 0)


def test_data_cli_errors_return_2(tmp_path, capsys):
    (tmp_path / "d").mkdir()
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00" * 100)
    assert navren(["data", "import", "--data-dir", str(tmp_path / "d"), "--session", "s", str(junk)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("navren data: ") and "not a SQLite file" in err
    assert navren(["data", "stats", "--data-dir", str(tmp_path / "nope"), "--json", str(tmp_path / "x.json")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
    (tmp_path / "e").mkdir()
    assert navren(["data", "export", "--data-dir", str(tmp_path / "e"), "--out", str(tmp_path / "o")]) == 2
    assert "no replay store" in capsys.readouterr().err and not (tmp_path / "o").exists()
    s = ReplayStore(tmp_path / "e" / "replay.sqlite")
    s.close()
    bad_out = str(tmp_path / "no" / "dir" / "x")
    assert navren(["data", "export", "--data-dir", str(tmp_path / "e"), "--out", bad_out]) == 2
    assert capsys.readouterr().err.startswith("navren data: ")
    with pytest.raises(SystemExit):
        navren(["data", "import", "--data-dir", str(tmp_path / "d"), str(junk)])  # --session is required


def test_sample_expert_only_draws_from_d_e_alone(tmp_path):
    s = ReplayStore(tmp_path / "r.sqlite")
    o = [s.add_observation("x", b"\xff\xd8jpeg", (0.1, 0.2, 0.3), 1, i) for i in range(3)]
    with pytest.raises(ValueError, match="has no expert transitions"):
        s.sample(2, np.random.default_rng(0), session="x", expert_only=True)
    s.add_transitions("x", [(o[0], 0, 0.1, o[1], False, True, False, 1, 1),
                            (o[1], 1, 0.2, o[2], False, False, False, 2, 2)])
    picks = s.sample(50, np.random.default_rng(0), session="x", expert_only=True)
    assert {t.expert for t in picks} == {True}
    assert s.data_points("x", expert=True) == 1 and s.data_points("x", expert=False) == 1
    assert s.last_step("x") == (2, 1)
    s.close()


@pytest.mark.process  # the bench names its machine (platform asks the OS)
def test_bench_replay_writes_one_row_per_size_and_cleans_up(tmp_path, monkeypatch):
    import tempfile

    from server.cli.main import main

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # its temporary folder lands here, to be checked
    out = tmp_path / "replay.json"
    assert main(["bench", "replay", "--sizes", "600,3000", "--writers", "2", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [r["size"] for r in rows] == [600, 3000]
    for r in rows:
        assert {"size", "add_ms", "sample_ms", "evict_ms", "rss_mb", "bytes_per_transition"} <= set(r)
        assert r["add_ms"] > 0 and r["sample_ms"] > 0 and r["evict_ms"] >= 0 and r["rss_mb"] > 0
        assert r["batch_commits_per_s"] > 0 and r["batch_ms_per_transition"] > 0
        assert r["learner_sample_ms"] > 0 and 0 < r["frame_cache_mb"] <= 512  # the learner's cache, bounded
        assert list(r["batch_commits_per_s_by_writers"]) == ["2"] and r["batch_commits_per_s_by_writers"]["2"] > 0
        assert r["bytes_per_transition"] > r["frame_bytes_mean"] > 1000  # rendered JPEGs, each stored once
    assert not list(tmp_path.glob("navren-replay-*"))  # the store's folder is gone
    assert main(["bench", "replay", "--sizes", "10", "--json", str(out)]) == 2
    assert main(["bench", "replay", "--sizes", "600", "--writers", "0", "--json", str(out)]) == 2


def test_the_online_index_reads_by_position_and_drops_from_the_front():
    from server.rl.replay_index import Fifo

    f = Fifo(range(3000))
    assert (len(f), f[0], f[2999]) == (3000, 0, 2999)
    assert [f.popleft() for _ in range(2000)] == list(range(2000))  # the dead front is dropped on the way
    f.append(3000)
    assert (len(f), f[0], f[1000]) == (1001, 2000, 3000)
    with pytest.raises(IndexError):
        f[1001]


def test_a_sampler_never_sees_half_a_batch(tmp_path):
    """The learner samples while a fleet's batches commit: from the writer's own connection (the hub
    and the learner thread share it) and from a second one, every batch is there whole or not at all."""
    from server.rl.replay import TransitionRow

    store = ReplayStore(tmp_path / "replay.sqlite")
    first = store.add_observation("s", jpeg(0), (0.1, 0.2, 0.3), 0, 0)
    store.add_transitions("s", [(first, 0, 0.1, first, False, False, False, 0, 0)])
    done, seen, bad = threading.Event(), Counter(), []

    def writer():
        for k in range(1, 120):
            obs = [(jpeg(1000 * k + i), (0.1, 0.2, 0.3), k, i, "jpeg") for i in range(6)]
            store.add_batch("s", obs, [TransitionRow(-1 - i, 0, 0.1, -2 - i, terminal=False, expert=False,
                                                     aggregated=False, episode=k, step=i) for i in range(5)])
        done.set()

    def reader():
        other = sqlite3.connect(tmp_path / "replay.sqlite")
        while not done.is_set():
            for episode, n in other.execute("SELECT episode, COUNT(*) FROM transitions WHERE episode > 0 "
                                            "GROUP BY episode"):
                if n != 5:
                    bad.append((episode, n))
            seen["reads"] += 1
        other.close()
    threads = [threading.Thread(target=writer), threading.Thread(target=reader)]
    for t in threads:
        t.start()
    rng = np.random.default_rng(0)
    while not done.is_set():  # the sampler on the writer's connection: every row it draws has its frames
        ts = store.sample(8, rng, session="s")
        store.frames([t.s for t in ts] + [t.s2 for t in ts])  # KeyError if a row came before its observations
        seen["draws"] += 1
    for t in threads:
        t.join()
    store.close()
    assert not bad and seen["reads"] > 5 and seen["draws"] > 5, (bad[:5], seen)
