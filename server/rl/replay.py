"""Persistent replay memory D_replay = D_E ∪ online (§IV-D, Algorithm 2), kept in `<data_dir>/replay.sqlite`.

Frames are stored once (`observations`: the frame part's bytes exactly as they arrived on the wire, its
encoding, and scaled d_l, d_c, d_r), `transitions` point at them. A replay is a session's own: it samples
and evicts only its own transitions, plus the D_E of sessions it names (`expert_from`); two sessions in one
file never mix (docs/architecture.md, "One world"). Expert rows are never evicted; a session's online rows
are capped at `online_capacity`, oldest first. WAL + synchronous=NORMAL, one transaction per call: what a
call returned survives `kill -9` (an OS crash may lose the last commits, never corrupts). One lock guards
the connection (actor writes, learner samples, threads)."""

import json
import math
import os
import sqlite3
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, Self

import cv2
import numpy as np

from server.rl.replay_files import FORMAT, VERSION, check_row, read_dataset
from server.rl.replay_index import SampleIndex
from server.rl.replay_schema import COUNTS, SCHEMA

CHUNK = 500  # ids per `IN (...)`, well under SQLite's variable limit


class TransitionRow(NamedTuple):
    """A transition to store: (s, a, r, s', ...) by name (SB3 names its ReplayBufferSamples so)."""
    s_id: int  # observation ids
    action: int  # 0 forward, 1 left, 2 right
    reward: float
    s2_id: int
    terminal: bool
    expert: bool
    aggregated: bool  # a §IV-D.b knowledge-based data point, not flown
    episode: int
    step: int


@dataclass(frozen=True)
class Transition:
    """A sampled transition."""
    s: int  # observation id
    action: int  # 0 forward, 1 left, 2 right
    reward: float
    s2: int
    terminal: bool
    expert: bool
    aggregated: bool


def frame_encoding(wire_encoding: str, width: int, height: int) -> str:
    """The stored encoding of a wire frame: rgb8 bytes need their size to become a picture again."""
    if wire_encoding == "jpeg":
        return "jpeg"
    if wire_encoding == "rgb8":
        return f"rgb8:{int(width)}x{int(height)}"
    raise ValueError(f"unknown frame encoding {wire_encoding!r} (jpeg or rgb8)")


def decode_frame(data: bytes, encoding: str = "jpeg") -> np.ndarray:
    """A stored frame as H×W×3 RGB, as the codec decoded it from the wire (protocol/codec.py)."""
    if encoding == "jpeg":
        bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if len(data) else None
        if bgr is None:
            raise ValueError(f"stored frame is not a decodable JPEG ({len(data)} bytes)")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if encoding.startswith("rgb8:"):
        w, h = (int(x) for x in encoding[5:].split("x"))
        if len(data) != w * h * 3:
            raise ValueError(f"stored rgb8 frame has {len(data)} bytes, {w}x{h}x3 needs {w * h * 3}")
        return np.frombuffer(data, np.uint8).reshape(h, w, 3).copy()
    raise ValueError(f"unknown stored frame encoding {encoding!r}")


def _in(db, sql: str, ids: list[int]):
    """Rows of `sql` (holding one `IN ({})`) over ids, a chunk at a time."""
    for c in (ids[i:i + CHUNK] for i in range(0, len(ids), CHUNK)):
        yield from db.execute(sql.format(",".join("?" * len(c))), c)


class ReplayStore:
    def __init__(self, path: str | Path, online_capacity: int = 50_000):
        self.path, self.online_capacity = Path(path), int(online_capacity)
        self._lock = threading.RLock()
        self._db = sqlite3.connect(self.path, timeout=10.0, isolation_level=None, check_same_thread=False)
        # A 32 MB page cache keeps the upper levels of a million-row store's trees in memory (-2000, SQLite's
        # default, is 2 MB): a sample's row reads cost the same at 10⁶ as at 10⁴ (navren bench replay).
        self._db.executescript("PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL; PRAGMA foreign_keys=ON; "
                               "PRAGMA cache_size=-32768;")
        self._upgrade()
        self._db.executescript(SCHEMA)
        with self._tx() as db:  # a new store, or one written before the file kept its counts
            if not db.execute("SELECT 1 FROM sqlite_master WHERE name='online_counts'").fetchone():
                for statement in COUNTS.split(";\n"):
                    if statement.strip():
                        db.execute(statement)
        self._index = SampleIndex()

    def _upgrade(self) -> None:
        """A store written before frames kept their encoding: every frame in it is JPEG; before they kept
        the view before them (`prev`): none is known."""
        cols = [r[1] for r in self._db.execute("PRAGMA table_info(observations)")]
        if cols and "encoding" not in cols:
            self._db.execute("ALTER TABLE observations ADD COLUMN encoding TEXT NOT NULL DEFAULT 'jpeg'")
        if cols and "prev" not in cols:
            self._db.execute("ALTER TABLE observations ADD COLUMN prev INTEGER")

    @contextmanager
    def _tx(self):
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield self._db
        except BaseException:
            self._db.execute("ROLLBACK")
            self._index.reset()
            raise
        self._db.execute("COMMIT")

    def add_observation(self, session: str, frame: bytes, windows: tuple[float, float, float], episode: int,
                        step: int, encoding: str = "jpeg", prev: int | None = None) -> int:
        """`frame`: the wire bytes as they arrived; `encoding`: "jpeg" or "rgb8:WxH" (frame_encoding); `prev`:
        the stored view just before it on the vehicle's path (None: a first view, or after a reset)."""
        if not isinstance(frame, (bytes, bytearray, memoryview)) or len(frame) == 0:
            raise ValueError("frame must be non-empty bytes")
        if encoding != "jpeg" and not encoding.startswith("rgb8:"):
            raise ValueError(f"unknown frame encoding {encoding!r} (jpeg or rgb8:WxH)")
        w = tuple(float(x) for x in windows)
        if len(w) != 3 or not all(math.isfinite(x) for x in w):
            raise ValueError(f"windows must be 3 finite floats (d_l, d_c, d_r), got {windows!r}")
        if prev is not None and (isinstance(prev, bool) or not isinstance(prev, (int, np.integer))):
            raise ValueError(f"prev must be an observation id or None, got {prev!r}")
        with self._lock, self._tx() as db:
            return db.execute("INSERT INTO observations (session, episode, step, jpeg, d_l, d_c, d_r, encoding, prev) "
                              "VALUES (?,?,?,?,?,?,?,?,?)", (session, int(episode), int(step), bytes(frame), *w,
                                                             encoding, None if prev is None else int(prev))).lastrowid

    def add_batch(self, session: str, observations: list[tuple], rows: list[TransitionRow]) -> list[int]:
        """Observations (add_observation's arguments after the session) and the transitions among them in
        one transaction: all of it is committed, or none (a fleet actor's tick, server/runtime/fleet_hub.py).
        A row's s_id or s2_id below 0 names this batch's observation -1 - id; others are stored ids. So does
        an observation's optional sixth field, `prev` (add_observation). Returns the observations' ids."""
        for i, (frame, windows, _, _, enc, *_) in enumerate(observations):
            if not isinstance(frame, (bytes, bytearray)) or not frame:
                raise ValueError(f"observation {i}: frame must be non-empty bytes")
            if enc != "jpeg" and not enc.startswith("rgb8:"):
                raise ValueError(f"observation {i}: unknown frame encoding {enc!r} (jpeg or rgb8:WxH)")
            if len(windows) != 3 or not all(math.isfinite(float(x)) for x in windows):
                raise ValueError(f"observation {i}: windows must be 3 finite floats, got {windows!r}")
        with self._lock:
            with self._tx() as db:
                ids: list[int] = []

                def stored(x: int) -> int:
                    if x < 0 and -1 - x >= len(ids):
                        raise ValueError(f"row names batch observation {-1 - x}, the batch has {len(ids)}")
                    return ids[-1 - x] if x < 0 else x
                for frame, w, ep, step, enc, *prev in observations:  # a prev names an earlier one of the batch
                    p = stored(int(prev[0])) if prev and prev[0] is not None else None
                    ids.append(db.execute("INSERT INTO observations (session, episode, step, jpeg, d_l, d_c, d_r, "
                                          "encoding, prev) VALUES (?,?,?,?,?,?,?,?,?)",
                                          (session, int(ep), int(step), bytes(frame), *map(float, w), enc, p)).lastrowid)
                resolved = [r._replace(s_id=stored(r.s_id), s2_id=stored(r.s2_id)) for r in rows]
                self._insert_transitions(db, session, [check_row(i, r) for i, r in enumerate(resolved)])
            self.evict(session)
            return ids

    def add_transitions(self, session: str, rows: list[TransitionRow | tuple]) -> list[int]:
        clean = [check_row(i, r) for i, r in enumerate(rows)]
        with self._lock:
            with self._tx() as db:
                ids = self._insert_transitions(db, session, clean)
            self.evict(session)
            return ids

    def _insert_transitions(self, db, session: str, clean: list[tuple]) -> list[int]:
        """Inside a transaction: the rows, once every observation they name exists; the sample indexes."""
        self._index.catch_up(db)
        want = sorted({x for r in clean for x in (r[0], r[3])})
        found = {x for (x,) in _in(db, "SELECT id FROM observations WHERE id IN ({})", want)}
        if missing := [x for x in want if x not in found]:
            raise ValueError(f"unknown observation id(s): {missing[:10]}")
        ids = [db.execute("INSERT INTO transitions (session, origin, s_id, action, reward, s2_id, "
                          "terminal, expert, aggregated, episode, step) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                          (session, session, *r)).lastrowid for r in clean]
        self._index.added([(i, session, r[5]) for r, i in zip(clean, ids)])
        return ids

    def sample(self, n: int, rng: np.random.Generator, *, session: str, expert_only: bool = False,
               expert_from: tuple[str, ...] = ()) -> list[Transition]:
        """Uniform over the session's D_E (with the D_E of `expert_from`) ∪ its online part, or over
        that D_E alone (pre-training). No other session's row is ever drawn."""
        scope = (session, tuple(sorted(set(expert_from) - {session})))
        with self._lock:
            expert, online = self._index.get(self._db, scope)
            online = [] if expert_only else online
            if (total := len(expert) + len(online)) == 0:
                raise ValueError(f"cannot sample: session {session!r} has no "
                                 + ("expert transitions" if expert_only else "transitions") + " in the store")
            picks = rng.choice(total, size=int(n), replace=int(n) > total)
            ids = [expert[k] if k < len(expert) else online[k - len(expert)] for k in picks.tolist()]
            uniq = sorted(set(ids))
            got = {r[0]: Transition(*r[1:5], *map(bool, r[5:])) for r in _in(self._db, "SELECT id, s_id, action, "
                   "reward, s2_id, terminal, expert, aggregated FROM transitions WHERE id IN ({})", uniq)}
            if len(got) != len(uniq):  # index out of step with the file: rebuild and retry once
                self._index.forget(scope)
                return self.sample(n, rng, session=session, expert_only=expert_only, expert_from=expert_from)
            return [got[i] for i in ids]

    def frames(self, ids: list[int]) -> list[bytes]:
        """The stored wire bytes of each observation."""
        return [data for data, _ in self._stored(ids)]

    def frame_arrays(self, ids: list[int]) -> list[np.ndarray]:
        """Each observation's frame decoded as the codec decoded it on arrival."""
        return [decode_frame(data, enc) for data, enc in self._stored(ids)]

    def _stored(self, ids: list[int]) -> list[tuple[bytes, str]]:
        # No cache here: the learner keeps its decoded frames (server/rl/worker.py, FrameCache) and asks
        # only for those it lacks, so a second cache of the wire bytes only cost time at scale.
        with self._lock:
            ids = [int(i) for i in ids]
            got = {r[0]: (r[1], r[2]) for r in _in(self._db, "SELECT id, jpeg, encoding FROM observations "
                                                             "WHERE id IN ({})", sorted(set(ids)))}
            if missing := [i for i in ids if i not in got]:
                raise KeyError(f"unknown observation id(s) {missing[:10]}")
            return [got[i] for i in ids]

    def stacks(self, ids: list[int], k: int) -> list[list[int]]:
        """Each observation's last k views on its path, newest first (server/rl/frame_stack.py): its `prev`
        links followed back; where they end (a first view, a reset, an evicted one) the oldest repeats."""
        out = [[int(i)] for i in ids]
        with self._lock:
            for _ in range(k - 1):
                heads = sorted({c[-1] for c in out})
                prev = dict(_in(self._db, "SELECT id, prev FROM observations WHERE id IN ({})", heads))
                alive = {r[0] for r in _in(self._db, "SELECT id FROM observations WHERE id IN ({})",
                                           sorted({p for p in prev.values() if p is not None}))} if prev else set()
                for c in out:
                    p = prev.get(c[-1])
                    c.append(p if p in alive else c[-1])
        return out

    def windows(self, obs_id: int) -> tuple[float, float, float]:
        with self._lock:
            row = self._db.execute("SELECT d_l, d_c, d_r FROM observations WHERE id=?", (int(obs_id),)).fetchone()
        if row is None:
            raise KeyError(f"unknown observation id {obs_id}")
        return tuple(row)

    def counts(self, session: str | None = None) -> dict:
        where, args = ("WHERE session=?", (session,)) if session is not None else ("", ())
        with self._lock:
            t, e, a, eps = self._db.execute(
                "SELECT COUNT(*), COALESCE(SUM(expert),0), COALESCE(SUM(aggregated),0), "
                f"(SELECT COUNT(*) FROM (SELECT DISTINCT origin, expert, episode FROM transitions {where})) "
                f"FROM transitions {where}", args * 2).fetchone()
            obs = self._db.execute(f"SELECT COUNT(*) FROM observations {where}", args).fetchone()[0]
        return {"transitions": t, "expert": e, "online": t - e, "aggregated": a, "episodes": eps, "observations": obs}

    def data_points(self, session: str, expert: bool, expert_from: tuple[str, ...] = ()) -> int:
        """Flown (not aggregated) transitions in a session's expert or online part, imported ones included;
        with `expert_from`, the expert data points of those sessions count too (they are this session's D_E)."""
        names = (session, *(x for x in expert_from if x != session)) if expert else (session,)
        with self._lock:
            return self._db.execute(f"SELECT COUNT(*) FROM transitions WHERE session IN "
                                    f"({','.join('?' * len(names))}) AND expert=? AND aggregated=0",
                                    (*names, int(expert))).fetchone()[0]

    def last_step(self, session: str) -> tuple[int, int]:
        """(step, episode) of the newest observation a session stored: where a resume goes on."""
        with self._lock:
            row = self._db.execute("SELECT COALESCE(MAX(step), 0), COALESCE(MAX(episode), 0) FROM observations "
                                   "WHERE session=?", (session,)).fetchone()
        return int(row[0]), int(row[1])

    def evict(self, session: str) -> int:
        """Drop a session's oldest online transitions beyond capacity, then the observations they alone held."""
        with self._lock, self._tx() as db:
            self._index.catch_up(db)
            excess = self._online_rows(db, session) - self.online_capacity
            if excess <= 0:
                return 0
            doomed = db.execute("SELECT id, s_id, s2_id FROM transitions WHERE session=? AND expert=0 ORDER BY id "
                                "LIMIT ?", (session, excess)).fetchall()
            list(_in(db, "DELETE FROM transitions WHERE id IN ({})", tids := [d[0] for d in doomed]))
            # Candidates: frames of the dropped rows, and this session's never-referenced frames older than its
            # oldest online row's (the actor's pending s_t is newer than that: kept).
            floor = (db.execute("SELECT MIN(s_id, s2_id) FROM transitions WHERE session=? AND expert=0 ORDER BY id",
                                (session,)).fetchone() or (0,))[0]
            orphan = ("NOT EXISTS (SELECT 1 FROM transitions t WHERE t.s_id=o.id) AND "
                      "NOT EXISTS (SELECT 1 FROM transitions t WHERE t.s2_id=o.id)")
            gone = {i for (i,) in db.execute(f"SELECT id FROM observations o WHERE session=? AND id<? AND {orphan}",
                                             (session, floor))}
            gone |= {i for (i,) in _in(db, "SELECT id FROM observations o WHERE id IN ({}) AND " + orphan,
                                       sorted({x for d in doomed for x in d[1:]}))}
            list(_in(db, "DELETE FROM observations WHERE id IN ({})", sorted(gone)))
        self._index.evicted(session, tids)
        return len(tids) + len(gone)

    def _online_rows(self, db, session: str) -> int:
        row = db.execute("SELECT n FROM online_counts WHERE session=?", (session,)).fetchone()
        return row[0] if row else 0

    def export_expert(self, path: str | Path, session: str | None = None) -> int:
        tmp = Path(path).with_name(Path(path).name + ".tmp")
        tmp.unlink(missing_ok=True)
        where, args = ("AND session=?", (session,)) if session is not None else ("", ())
        with self._lock:
            self._db.execute("ATTACH DATABASE ? AS out", (str(tmp),))
            try:
                self._db.executescript(SCHEMA.replace("IF NOT EXISTS ", "IF NOT EXISTS out.")
                                       + "CREATE TABLE out.meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);")
                with self._tx() as db:
                    db.execute("INSERT INTO out.observations SELECT * FROM observations WHERE id IN (SELECT s_id "
                               f"FROM transitions WHERE expert=1 {where} UNION SELECT s2_id FROM transitions "
                               f"WHERE expert=1 {where})", args * 2)
                    db.execute(f"INSERT INTO out.transitions SELECT * FROM transitions WHERE expert=1 {where} "
                               "ORDER BY id", args)
                    n, n_obs = (db.execute(f"SELECT COUNT(*) FROM out.{t}").fetchone()[0]
                                for t in ("transitions", "observations"))
                    meta = {"format": FORMAT, "version": VERSION, "created": time.time(), "transitions": n,
                            "observations": n_obs, "session": session or "*"}
                    db.executemany("INSERT INTO out.meta VALUES (?,?)", [(k, str(v)) for k, v in meta.items()])
            except BaseException:
                self._db.execute("DETACH DATABASE out")
                tmp.unlink(missing_ok=True)
                raise
            self._db.execute("DETACH DATABASE out")
        os.replace(tmp, path)
        return n

    def import_expert(self, path: str | Path, session: str) -> int:
        return self.import_rows(*read_dataset(Path(path)), session)

    def import_rows(self, obs: list, trs: list, session: str) -> int:
        """Adds observations (OBS_COLS, then optionally the encoding) and expert transitions (TR_COLS, ids
        local to `obs`) to a session."""
        for i, t in enumerate(trs):
            check_row(i, t[3:])
        with self._lock, self._tx() as db:
            remap = {o[0]: db.execute("INSERT INTO observations (session, episode, step, jpeg, d_l, d_c, d_r, "
                                      "encoding) VALUES (?,?,?,?,?,?,?,?)",
                                      (session, *o[2:8], o[8] if len(o) > 8 else "jpeg")).lastrowid for o in obs}
            db.executemany("UPDATE observations SET prev=? WHERE id=?",  # the path, where the file kept it whole
                           [(remap[o[9]], remap[o[0]]) for o in obs if len(o) > 9 and o[9] in remap])
            db.executemany("INSERT INTO transitions (session, origin, s_id, action, reward, s2_id, terminal, expert, "
                           "aggregated, episode, step) VALUES (?,?,?,?,?,?,?,1,?,?,?)",
                           [(session, t[2], remap[t[3]], *t[4:6], remap[t[6]], t[7], *t[9:]) for t in trs])
            self._index.reset()
        return len(trs)

    def save_state(self, session: str, state: dict) -> None:
        with self._lock, self._tx() as db:
            db.execute("INSERT INTO sessions VALUES (?,?,?) ON CONFLICT(session) DO UPDATE SET "
                       "state=excluded.state, updated=excluded.updated", (session, json.dumps(state), time.time()))

    def load_state(self, session: str) -> dict | None:
        with self._lock:
            row = self._db.execute("SELECT state FROM sessions WHERE session=?", (session,)).fetchone()
        return None if row is None else json.loads(row[0])

    def sessions(self) -> list[str]:
        with self._lock:
            return [s for (s,) in self._db.execute(
                "SELECT session FROM sessions UNION SELECT session FROM transitions "
                "UNION SELECT session FROM observations ORDER BY 1")]

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_store(data_dir: str | Path, online_capacity: int = 50_000) -> ReplayStore:
    """The data dir's store, or a ValueError that names a damaged file and what to do about it."""
    path = Path(data_dir) / "replay.sqlite"
    try:
        store = ReplayStore(path, online_capacity)
        store.load_state("")  # reads the schema: a damaged file fails here, not mid-session
        return store
    except sqlite3.DatabaseError as e:
        raise ValueError(f"replay store {path} is damaged ({e}): `navren data check --data-dir {data_dir}` "
                         "says what can still be read; restore the file from a backup, or train in a new "
                         "--data-dir") from None
