"""The replay store's sample indexes (server/rl/replay.py): per scope (session, expert_from), the ids
of its expert rows and of its online rows (a Fifo: oldest first, dropped from the front as rows are
evicted, read by position as a sample draws). They follow this connection's writes as it makes them,
and other connections' commits in time that grows with what changed, not with the store."""

from array import array


class Fifo:
    """Ids, oldest first: appended at the end, dropped from the front, read by position in O(1) (a
    deque reads its middle in O(n): sampling a million-row index spent milliseconds there). Held as
    8-byte ints: a list of Python ints costs 36 bytes an id."""

    def __init__(self, items=()):
        self._items, self._head = array("q", items), 0

    def append(self, x) -> None:
        self._items.append(x)

    def popleft(self):
        x = self._items[self._head]
        self._head += 1
        if self._head > 1024 and self._head * 2 > len(self._items):  # drop the dead front now and then
            del self._items[:self._head]
            self._head = 0
        return x

    def __len__(self) -> int:
        return len(self._items) - self._head

    def __getitem__(self, k: int):
        if not 0 <= k < len(self):
            raise IndexError(k)
        return self._items[self._head + k]


class SampleIndex:
    def __init__(self):
        self.scopes: dict[tuple, list] = {}  # (session, expert_from) -> [expert ids, online Fifo]
        self._version, self._seen = None, 0  # data_version read last; the newest transition id taken in

    def reset(self) -> None:
        """After a rollback: ids handed out in it may come again. Built from the file anew."""
        self.scopes, self._version, self._seen = {}, None, 0

    def get(self, db, scope: tuple) -> list:
        self.catch_up(db)
        if scope not in self.scopes:
            session, expert_from = scope
            names = (session, *expert_from)
            expert = array("q", (i for (i,) in db.execute(
                f"SELECT id FROM transitions WHERE expert=1 AND session IN ({','.join('?' * len(names))}) "
                "AND id <= ? ORDER BY id", (*names, self._seen))))
            online = Fifo(i for (i,) in db.execute(
                "SELECT id FROM transitions WHERE expert=0 AND session=? AND id <= ? ORDER BY id",
                (session, self._seen)))
            self.scopes[scope] = [expert, online]
        return self.scopes[scope]

    def added(self, rows) -> None:
        """This connection's new rows, (id, session, expert) in id order."""
        for (own, expert_from), (expert, online) in self.scopes.items():
            for i, session, is_expert in rows:
                if is_expert and (session == own or session in expert_from):
                    expert.append(i)
                elif not is_expert and session == own:
                    online.append(i)
        self._seen = max(self._seen, *(r[0] for r in rows)) if rows else self._seen

    def evicted(self, session: str, ids: list[int]) -> None:
        """This connection dropped a session's oldest online rows."""
        for key in [k for k in self.scopes if k[0] == session]:
            online = self.scopes[key][1]
            if any(not online or online.popleft() != t for t in ids):
                del self.scopes[key]  # out of step with the file: rebuilt on the next sample

    def forget(self, scope: tuple) -> None:
        self.scopes.pop(scope, None)

    def catch_up(self, db) -> None:
        """What other connections committed since: their new rows (ids only grow, and SQLite commits one
        writer at a time, in id order) and their evictions (a session's oldest online rows first)."""
        version = db.execute("PRAGMA data_version").fetchone()[0]  # changes on others' commits
        if version == self._version:
            return
        self._version = version
        top = db.execute("SELECT COALESCE(MAX(id), 0) FROM transitions").fetchone()[0]
        if self.scopes and top > self._seen:
            self.added(db.execute("SELECT id, session, expert FROM transitions WHERE id > ? AND id <= ? "
                                  "ORDER BY id", (self._seen, top)).fetchall())
        self._seen = max(self._seen, top)
        for (own, _), (_, online) in self.scopes.items():
            oldest = db.execute("SELECT MIN(id) FROM transitions WHERE session=? AND expert=0", (own,)).fetchone()[0]
            while len(online) and (oldest is None or online[0] < oldest):
                online.popleft()
