"""The one error type a decoder raises, and the count of what each process refused."""

import logging
import threading
from collections import Counter


class ProtocolError(ValueError):
    """A message that cannot be trusted. `reason` is a short code, the message says why."""

    REASONS = ("header", "type", "version", "parts", "image", "value", "oversize")

    def __init__(self, reason: str, detail: str):
        assert reason in self.REASONS, reason
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")


class Rejects:
    """Refused messages by reason: ProtocolError's, plus `unrequested` (valid, but answering no pending
    command), `overflow` (dropped by a full inbox) and `internal` (a handler raised: a bug, never a crash).

    Zenoh callbacks and the serving thread both count, hence the lock.
    """

    def __init__(self, log: logging.Logger, who: str):
        self.log, self.who = log, who
        self.by_reason: Counter[str] = Counter()
        self._lock = threading.Lock()

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def add(self, reason: str, key: object, detail: object, level: int = logging.WARNING) -> None:
        with self._lock:
            self.by_reason[reason] += 1
            n = self.by_reason[reason]
        if n <= 10 or n % 100 == 0:  # a flood of bad messages must not become a flood of log lines
            self.log.log(level, "%s: rejected a message on %s (%s #%d): %s", self.who, key, reason, n, detail)

    def error(self, e: Exception, key: object) -> None:
        """Counts an exception from a handler: a ProtocolError by its reason, anything else as `internal`."""
        if isinstance(e, ProtocolError):
            self.add(e.reason, key, e)
        else:
            self.add("internal", key, f"{type(e).__name__}: {e}", logging.ERROR)
