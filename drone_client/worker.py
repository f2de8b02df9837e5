"""A background thread with a stop event: what the client's channel loops share."""

import threading


class Worker:
    """Subclasses implement `_run` (returning once `_stop` is set) and may extend `close`."""

    def __init__(self, name: str):
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def _run(self) -> None:
        raise NotImplementedError

    def start(self):
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=3.0)
