"""The replay store's row checks and its expert-dataset file (`navren data export`): a SQLite file with
the store's two tables and a `meta` table, read whole and checked before anything is imported."""

import sqlite3
from pathlib import Path

import numpy as np

FORMAT, VERSION = "navren-expert-dataset", 1
# `jpeg` holds the frame's wire bytes whatever their `encoding` (the name is older than rgb8 frames; kept so
# that stores and exports written before still open). A file without `encoding` holds JPEG.
OBS_COLS = ("id", "session", "episode", "step", "jpeg", "d_l", "d_c", "d_r")
TR_COLS = ("id", "session", "origin", "s_id", "action", "reward", "s2_id", "terminal", "expert",
           "aggregated", "episode", "step")


def check_row(i: int, row) -> tuple:
    if len(row) != 9:
        raise ValueError(f"row {i}: expected 9 fields (s_id, action, reward, s2_id, ..., step), got {len(row)}")
    s, a, r, s2, term, exp, agg, ep, st = row
    if not all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) and abs(x) < 2**63
               for x in (s, s2, ep, st)):
        raise ValueError(f"row {i}: s_id, s2_id, episode and step must be 64-bit integers")
    if isinstance(a, bool) or not isinstance(a, (int, np.integer)) or int(a) not in (0, 1, 2):
        raise ValueError(f"row {i}: action {a!r} is not in {{0, 1, 2}}")
    if isinstance(r, bool) or not isinstance(r, (int, float, np.number)) or not -1.0 <= float(r) <= 1.0:
        raise ValueError(f"row {i}: reward {r!r} is not a finite number in [-1, 1]")  # NaN fails too
    return int(s), int(a), float(r), int(s2), int(bool(term)), int(bool(exp)), int(bool(agg)), int(ep), int(st)


def read_dataset(path: Path) -> tuple[list, list]:
    """Validate an exported expert dataset and read it whole (expert sets are small: D_E is ~10^3 rows)."""
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    with open(path, "rb") as f:
        if f.read(16) != b"SQLite format 3\x00":
            raise ValueError(f"{path}: not a SQLite file")
    src = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    try:
        tables = {t for (t,) in src.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "meta" not in tables:
            raise ValueError(f"{path}: no meta table, not a {FORMAT} file")
        meta = dict(src.execute("SELECT key, value FROM meta"))
        if meta.get("format") != FORMAT:
            raise ValueError(f"{path}: meta format is {meta.get('format')!r}, expected {FORMAT!r}")
        if meta.get("version") != str(VERSION):
            raise ValueError(f"{path}: unsupported format version {meta.get('version')!r}, expected {VERSION}")
        for table, cols in (("observations", OBS_COLS), ("transitions", TR_COLS)):
            have = [r[1] for r in src.execute(f"PRAGMA table_info({table})")] if table in tables else []
            if missing := [c for c in cols if c not in have]:
                raise ValueError(f"{path}: schema mismatch, table {table} lacks column(s) {missing}")
        cols = [r[1] for r in src.execute("PRAGMA table_info(observations)")]
        extra = ", encoding" if "encoding" in cols else ""
        extra += ", prev" if extra and "prev" in cols else ""  # the view before each (stacked frames)
        obs = src.execute(f"SELECT {', '.join(OBS_COLS)}{extra} FROM observations").fetchall()
        trs = src.execute(f"SELECT {', '.join(TR_COLS)} FROM transitions ORDER BY id").fetchall()
    except sqlite3.Error as e:
        raise ValueError(f"{path}: unreadable dataset ({e})") from None
    finally:
        src.close()
    known = {o[0] for o in obs}
    for i, t in enumerate(trs):
        check_row(i, t[3:])
        if t[3] not in known or t[6] not in known:
            raise ValueError(f"{path}: transition {t[0]} references a missing observation")
    return obs, trs
