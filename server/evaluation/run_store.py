"""A report's finished runs and sittings, kept on disk so that a report cut short resumes where it stopped."""

import json
from pathlib import Path

from server.evaluation.benchio import machine


class RunStore:
    """Each finished run of a report, one JSON file, so that a report cut short resumes where it stopped.

    A run is kept only for the same commit (a clean tree: a dirty one may not be the code that made it)
    and the same settings (quick, step cap, evaluation seed, budget); `--fresh` keeps none.
    """

    def __init__(self, folder: Path, commit: str, settings: dict, fresh: bool = False):
        self.folder, self.fresh = folder, fresh
        self.stamp = {"commit": commit, **settings}
        self.usable = not fresh and commit != "unknown" and not commit.endswith("+dirty")
        self.machines: dict[tuple, str] = {}  # the box each run was made on: lock-step holds on one CPU kind only

    def _path(self, key: tuple) -> Path:
        return self.folder / ("-".join(str(k) for k in key).replace(" ", "_").replace(",", "") + ".json")

    def get(self, key: tuple, budget) -> object | None:
        p = self._path(key)
        if not self.usable or not p.is_file():
            return None
        try:
            saved = json.loads(p.read_text())
        except (OSError, ValueError):
            return None  # half-written by a killed report: run it again
        if saved.get("stamp") != {**self.stamp, "budget": list(budget)} or saved.get("key") != list(key):
            return None
        self.machines[key] = saved.get("machine", "not recorded")
        return saved["result"]

    def put(self, key: tuple, budget, result) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = self._path(key).with_suffix(".tmp")
        self.machines[key] = machine()
        tmp.write_text(json.dumps({"key": list(key), "stamp": {**self.stamp, "budget": list(budget)},
                                   "machine": self.machines[key], "result": result}))
        tmp.replace(self._path(key))

    def add_sitting(self, wall_s: float, made: int) -> list[dict]:
        """Records one invocation's wall time; returns every sitting at this commit and settings, this one last.

        A report may take several sittings (it resumes), so its wall time is theirs together.
        """
        sitting = {"stamp": self.stamp, "machine": machine(), "wall_s": round(wall_s, 1), "runs_made": made}
        if not self.usable:
            return [sitting]
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / "sittings.jsonl"
        text = path.read_text() if path.is_file() else ""
        cut = text != "" and not text.endswith("\n")  # a line cut short by a killed report
        with open(path, "a") as f:
            f.write(("\n" if cut else "") + json.dumps(sitting) + "\n")
        sittings = []
        for line in path.read_text().splitlines():
            try:
                s = json.loads(line)
            except ValueError:
                continue  # the cut line itself
            if isinstance(s, dict) and s.get("stamp") == self.stamp:
                sittings.append(s)
        return sittings
