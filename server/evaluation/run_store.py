"""A report's finished runs and sittings, kept on disk so that a report cut short resumes where it stopped."""

import hashlib
import json
import shutil
import subprocess
from pathlib import Path

from server.evaluation.benchio import machine


NOT_CODE = ["tests", "docs", "**/*.md"]  # what cannot change a run: a fix to a test keeps a report's runs


def _outside(out: Path | None, skip: tuple[str, ...] = ()) -> list[str]:
    """A git pathspec: the tracked files outside `out` (all of them when `out` is not in the repository)."""
    top = subprocess.run(["git", "rev-parse", "--show-toplevel"], capture_output=True, text=True, check=True).stdout
    inside = out is not None and out.resolve().is_relative_to(Path(top.strip()).resolve())
    return ["--", ":/", *([f":(exclude){out.resolve()}"] if inside else []), *(f":(top,glob,exclude){s}" for s in skip)]


def head_commit(out: Path | None = None, skip: tuple[str, ...] = ()) -> str:
    """HEAD, "+dirty" if tracked files differ from it (the report's own outputs in `out`, and `skip`, aside)."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", *_outside(out, skip)],
                               capture_output=True, text=True, check=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def code_id(out: Path) -> str:
    """The code the runs are made with: a hash of the tracked files outside `out` and NOT_CODE, "+dirty" if they
    differ from HEAD.

    Unlike HEAD it stays the same when a commit adds only the report's outputs, its finished runs among them,
    so a report made over several sittings can be committed between them and resumed from any clone.
    """
    commit = head_commit(out, tuple(NOT_CODE))
    try:
        listing = subprocess.run(["git", "ls-files", "-s", *_outside(out, tuple(NOT_CODE))], capture_output=True,
                                 text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    if commit == "unknown" or not listing:
        return "unknown"
    return hashlib.sha1(listing.encode()).hexdigest()[:12] + ("+dirty" if commit.endswith("+dirty") else "")


class RunStore:
    """Each finished run of a report, one JSON file, so that a report cut short resumes where it stopped.

    A run is kept only for the same code (the clean tree outside the report's folder: a dirty one may not be
    the code that made it) and the same settings (quick, step cap, evaluation seed, budget); `--fresh` keeps
    none. The folder may be committed: a commit that adds runs to it leaves the code, and so the runs, as they are.
    """

    def __init__(self, folder: Path, code: str, settings: dict, fresh: bool = False, commit: str = "unknown"):
        self.folder, self.fresh, self.commit = folder, fresh, commit
        self.stamp = {"code": code, **settings}
        self.usable = not fresh and code != "unknown" and not code.endswith("+dirty")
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
                                   "machine": self.machines[key], "commit": self.commit, "result": result}))
        tmp.replace(self._path(key))

    def curve(self, key: tuple, metrics: Path | None = None) -> Path:
        """Run `key`'s training curve kept beside its result (copied from `metrics` when given): Fig. 4 needs it."""
        kept = self._path(key).with_suffix(".metrics.jsonl")
        if metrics is not None:
            self.folder.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(metrics, kept)
        return kept

    def add_sitting(self, wall_s: float, made: int) -> list[dict]:
        """Records one invocation's wall time; returns every sitting with this code and settings, this one last.

        A report may take several sittings (it resumes), so its wall time is theirs together.
        """
        sitting = {"stamp": self.stamp, "commit": self.commit, "machine": machine(), "wall_s": round(wall_s, 1),
                   "runs_made": made}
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
