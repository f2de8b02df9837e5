"""Before -> after of the one-world issue, from finished report runs (reports/one-world.md).

Before: the runs of the report at commit a1cccbd (code e19090492787), read from git. After: the runs
in a report's work/done folder at the current code. Both are scored on the arena's 5 fixed starts,
which both evaluations fly with the same seeds (1000 + start); "after" also on all its flights.
The old evaluation counted the partial move of a flight's last, colliding step; that segment is
taken off here, so both sides measure distance flown as Step.forward_m does.

    .venv/bin/python reports/one_world_table.py reports/work/done > reports/one-world-table.md
"""

import json
import math
import subprocess
import sys
from pathlib import Path

from server.evaluation.stats import iqm, iqm_ci, iqm_ratio, iqm_ratio_ci, p_improvement, p_improvement_ci

BEFORE = "a1cccbd"
METHODS = ["sl", "lrs", "ss", "sb3-dqn", "sb3-dqn-paper", "sb3-dqn-oracle", "navren", "navren-oracle", "paper",
           "paper-oracle", "reward-greedy"]
ARENAS = ["hallway", "sc_room"]


def old_run(arena: str, method: str, seed: int) -> dict | None:
    r = subprocess.run(["git", "show", f"{BEFORE}:reports/work/done/run-{arena}-{method}-{seed}.json"],
                       capture_output=True, text=True)
    return json.loads(r.stdout)["result"] if r.returncode == 0 else None


def new_run(done: Path, arena: str, method: str, seed: int) -> dict | None:
    p = done / f"run-{arena}-{method}-{seed}.json"
    if not p.is_file():
        return None
    r = json.loads(p.read_text())["result"]
    return r if all("pose_seed" in f for f in r["per_start"]) else None  # the old evaluation's files have none


def fixed_old(r: dict) -> float:
    d = []
    for f in r["per_start"]:
        x = f["distance_m"]
        t = f["trajectory"]
        if f["end"] == "collision" and len(t) >= 2:
            seg = math.hypot(t[-1][0] - t[-2][0], t[-1][1] - t[-2][1])
            x -= seg if seg > 0.02 else 0.0  # the colliding forward move's partial step
        d.append(x)
    return round(sum(d) / len(d), 2)  # cm: the old files hold mm, the new ones differ in rounding


def fixed_new(r: dict) -> float:
    d = [f["distance_m"] for f in r["per_start"] if f.get("pose_seed") is None]
    return round(sum(d) / len(d), 2)  # cm: the old files hold mm, the new ones differ in rounding


def cell(x: list[float]) -> str:
    if not x:
        return "–"
    lo, hi = iqm_ci([x])
    return f"{iqm(x):.1f} [{lo:.1f}, {hi:.1f}] (n={len(x)})"


def main(done: Path) -> None:
    print("| arena | method | before: 5 starts | after: 5 starts | after: all 20 flights | P(after > before), 5 starts |")
    print("|---|---|---|---|---|---|")
    for a in ARENAS:
        for m in METHODS:
            pairs = [(old_run(a, m if m != "sb3-dqn-paper" else "sb3-dqn", s), new_run(done, a, m, s)) for s in range(5)]
            before = [fixed_old(o) for o, _ in pairs if o]
            after = [fixed_new(n) for _, n in pairs if n]
            full = [n["safe_flight_mean"] for _, n in pairs if n]
            if not after:
                continue
            p = p_improvement([after], [before]) if before else float("nan")
            lo, hi = p_improvement_ci([after], [before]) if before else (float("nan"),) * 2
            print(f"| {a} | {m} | {cell(before)} | {cell(after)} | {cell(full)} | {p:.2f} [{lo:.2f}, {hi:.2f}] |")


def versus(done: Path, ours: str, theirs: str) -> None:
    """After only, all flights: `ours` over `theirs` on the same seeds (SB3 on the method's reward vs the paper's)."""
    print(f"\n| arena | {ours} | {theirs} | IQM ratio [95 % CI] | P({ours} > {theirs}) |")
    print("|---|---|---|---|---|")
    for a in ARENAS:
        x = [n["safe_flight_mean"] for s in range(5) if (n := new_run(done, a, ours, s))]
        y = [n["safe_flight_mean"] for s in range(5) if (n := new_run(done, a, theirs, s))]
        if x and y:
            lo, hi = iqm_ratio_ci([x], [y])
            plo, phi = p_improvement_ci([x], [y])
            print(f"| {a} | {cell(x)} | {cell(y)} | {iqm_ratio([x], [y]):.2f} [{lo:.2f}, {hi:.2f}] | "
                  f"{p_improvement([x], [y]):.2f} [{plo:.2f}, {phi:.2f}] |")


if __name__ == "__main__":
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "reports/work/done")
    main(folder)
    versus(folder, "sb3-dqn", "sb3-dqn-paper")
