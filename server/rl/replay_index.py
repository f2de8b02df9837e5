"""The replay store's sample index of online ids (server/rl/replay.py): oldest first, dropped from the
front as rows are evicted, read by position as a sample draws."""


class Fifo:
    """Ids, oldest first: appended at the end, dropped from the front, read by position in O(1) (a
    deque reads its middle in O(n): sampling a million-row index spent milliseconds there)."""

    def __init__(self, items=()):
        self._items, self._head = list(items), 0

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
