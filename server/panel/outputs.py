"""What a panel session leaves in the data folder, and the ways to look at it: its learning
curves, its checkpoint, and a quick greedy evaluation of that checkpoint in the sim's arena."""

import json
import logging
import threading
from pathlib import Path

log = logging.getLogger("navren.panel")


class SessionOutputs:
    def __init__(self, data_dir: Path, sid: str):
        self.sid = sid
        self.metrics = data_dir / "sessions" / sid / "metrics.jsonl"
        self.curves = data_dir / "sessions" / sid / "curves.png"
        self.ckpt = data_dir / "checkpoints" / sid / "learner"
        self.evaluation: dict | None = None
        self._lock = threading.Lock()

    def has_checkpoint(self) -> bool:
        return self.ckpt.with_suffix(".json").is_file() and self.ckpt.with_suffix(".safetensors").is_file()

    def links(self) -> dict:
        base = f"/api/v1/sessions/{self.sid}"
        out = {}
        if self.curves.is_file():
            out["curves"] = f"{base}/curves.png"
        if self.has_checkpoint():
            out["checkpoint"] = f"{base}/checkpoint"
        return out

    def plot(self, title: str) -> None:
        """curves.png from metrics.jsonl, as `navren train` draws it at the end of a session."""
        from server.runtime.curves import plot_curves

        if self.metrics.is_file():
            try:
                plot_curves(self.metrics, self.curves, title)
            except Exception:  # noqa: BLE001 - a figure never fails the session that made it
                log.exception("session %s: no curves", self.sid)

    def checkpoint(self) -> dict:
        """Where the checkpoint is and what it holds (its JSON), for the page's link."""
        info = json.loads(self.ckpt.with_suffix(".json").read_text())
        return {"session": self.sid, "stem": str(self.ckpt),
                "files": [str(self.ckpt.with_suffix(s)) for s in (".json", ".safetensors")],
                "updates": info.get("updates"), "config": info.get("config"),
                "use": f"navren eval --method navren --checkpoint {self.ckpt}"}

    def evaluate(self, arena: Path, max_steps: int) -> dict:
        """Starts a greedy evaluation of the checkpoint from each of the arena's starts (in process,
        on its own thread); `evaluation` says where it is."""
        with self._lock:
            if self.evaluation and self.evaluation["state"] == "running":
                return self.evaluation
            self.evaluation = {"state": "running", "arena": arena.stem, "max_steps": max_steps}
        threading.Thread(target=self._evaluate, args=(arena, max_steps), daemon=True,
                         name=f"evaluate-{self.sid}").start()
        return self.evaluation

    def _evaluate(self, arena: Path, max_steps: int) -> None:
        from server.evaluation.eval_runs import run_eval

        try:
            r = run_eval(str(arena), "navren", str(self.ckpt), seeds=1, max_steps=max_steps, progress=False)
            result = {"state": "done", **{k: r[k] for k in ("safe_flight_mean", "safe_flight_std", "total_mean",
                                                             "flights", "per_start")}}
        except Exception as e:  # noqa: BLE001 - the panel keeps running and says why
            log.exception("session %s: evaluation failed", self.sid)
            result = {"state": "failed", "error": f"{type(e).__name__}: {e}"}
        with self._lock:
            self.evaluation = {**self.evaluation, **result}
