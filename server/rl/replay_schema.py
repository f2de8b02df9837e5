"""The replay store's tables (server/rl/replay.py): observations (a frame's wire bytes, its depth windows
and the view before it on the vehicle's path), transitions among them, and the kept counts."""

SCHEMA = """
CREATE TABLE IF NOT EXISTS observations (
    id INTEGER PRIMARY KEY AUTOINCREMENT, session TEXT NOT NULL, episode INTEGER NOT NULL,
    step INTEGER NOT NULL, jpeg BLOB NOT NULL, d_l REAL NOT NULL, d_c REAL NOT NULL, d_r REAL NOT NULL,
    encoding TEXT NOT NULL DEFAULT 'jpeg', prev INTEGER);
CREATE TABLE IF NOT EXISTS transitions (
    id INTEGER PRIMARY KEY AUTOINCREMENT, session TEXT NOT NULL, origin TEXT NOT NULL,
    s_id INTEGER NOT NULL REFERENCES observations(id), action INTEGER NOT NULL, reward REAL NOT NULL,
    s2_id INTEGER NOT NULL REFERENCES observations(id), terminal INTEGER NOT NULL, expert INTEGER NOT NULL,
    aggregated INTEGER NOT NULL, episode INTEGER NOT NULL, step INTEGER NOT NULL);
CREATE INDEX IF NOT EXISTS transitions_expert ON transitions(expert, id);
CREATE INDEX IF NOT EXISTS transitions_session ON transitions(session, expert, id);
CREATE INDEX IF NOT EXISTS observations_session ON observations(session, id);
CREATE INDEX IF NOT EXISTS transitions_s ON transitions(s_id);
CREATE INDEX IF NOT EXISTS transitions_s2 ON transitions(s2_id);
CREATE TABLE IF NOT EXISTS sessions (session TEXT PRIMARY KEY, state TEXT NOT NULL, updated REAL NOT NULL);
"""
# Each session's online row count, kept by the file itself: every connection reads it in O(1), where a
# COUNT(*) (after every add, or whenever another connection had written) made filling a store quadratic.
COUNTS = """
CREATE TABLE online_counts (session TEXT PRIMARY KEY, n INTEGER NOT NULL);
CREATE TRIGGER online_added AFTER INSERT ON transitions WHEN NEW.expert=0 BEGIN
    INSERT INTO online_counts VALUES (NEW.session, 1) ON CONFLICT(session) DO UPDATE SET n=n+1; END;
CREATE TRIGGER online_dropped AFTER DELETE ON transitions WHEN OLD.expert=0 BEGIN
    UPDATE online_counts SET n=n-1 WHERE session=OLD.session; END;
INSERT INTO online_counts SELECT session, COUNT(*) FROM transitions WHERE expert=0 GROUP BY session;
"""
