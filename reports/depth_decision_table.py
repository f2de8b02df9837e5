"""The depth variants of reports/depth-decision.md: their flight-pose bench side by side, with 95 %
Wilson intervals on the crash call, and camera-only NAVREN-RL on one of them against the main
report's runs.

    .venv/bin/python reports/depth_decision_table.py --bench reports/depth-decision

The new runs are a report's `navren` runs made with another shipped depth network (its own
work/done folder); the main report's SS, navren (the shipped network) and navren-oracle runs are
on the same seeds and the same 20 flights each.

    .venv/bin/python reports/depth_decision_table.py NEW_DONE [reports/work/done]
"""

import json
import math
import sys
from pathlib import Path

from server.evaluation.stats import iqm, iqm_ci, iqm_ratio, iqm_ratio_ci, p_improvement, p_improvement_ci

ARENAS = ("hallway", "sc_room")


def runs(done: Path, arena: str, method: str) -> list[float]:
    out = []
    for s in range(5):
        p = done / f"run-{arena}-{method}-{s}.json"
        if p.is_file():
            out.append(json.loads(p.read_text())["result"]["safe_flight_mean"])
    return out


def cell(x: list[float]) -> str:
    lo, hi = iqm_ci([x])
    return f"{iqm(x):.1f} [{lo:.1f}, {hi:.1f}]"


def ratio(x: list[float], y: list[float]) -> str:
    lo, hi = iqm_ratio_ci([x], [y])
    plo, phi = p_improvement_ci([x], [y])
    return f"{iqm_ratio([x], [y]):.2f} [{lo:.2f}, {hi:.2f}], P {p_improvement([x], [y]):.2f} [{plo:.2f}, {phi:.2f}]"


VARIANTS = {  # bench file stem: what the network is
    "A": "shipped network (random views only)",
    "B": "+ flight data, map loss",
    "D": "+ flight data, map + window + crash losses",
    "E": "D with two frames and the step",
    "Dm": "D with the motion cue",
}


def wilson(k: int, n: int) -> tuple[float, float]:
    if n == 0:
        return float("nan"), float("nan")
    p, z = k / n, 1.96
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return c - h, c + h


def call(m: dict) -> tuple[str, str]:
    pos = m["crash_states"]
    tp = round((m["crash_recall"] or 0) * pos)
    called = round(tp / m["crash_precision"]) if m["crash_precision"] else 0
    (rl, rh), (pl, ph) = wilson(tp, pos), wilson(tp, called)
    return (f"{tp / pos:.2f} [{rl:.2f}, {rh:.2f}]" if pos else "–",
            f"{tp / called:.2f} [{pl:.2f}, {ph:.2f}]" if called else "–")


def bench_table(folder: Path) -> None:
    print("| variant | unseen: recall | unseen: precision | unseen: centre AbsRel | unseen: AbsRel | unseen: δ1 | "
          "shipped arenas: recall | shipped arenas: precision | shipped arenas: centre AbsRel |")
    print("|---|---|---|---|---|---|---|---|---|")
    for stem, what in VARIANTS.items():
        p = folder / f"bench-{stem}.json"
        if not p.is_file():
            continue
        d = json.loads(p.read_text())
        u, s = d, d["shipped"]
        (ur, up), (sr, sp) = call(u), call(s)
        print(f"| {stem}: {what} | {ur} | {up} | {u['centre_abs_rel']:.3f} | {u['abs_rel']:.3f} | {u['delta1']:.3f} | "
              f"{sr} | {sp} | {s['centre_abs_rel']:.3f} |")


def main(new: Path, main_done: Path) -> None:
    print("| arena | navren, new depth | navren, shipped depth | SS | navren-oracle | new / SS | new / oracle | "
          "new / shipped |")
    print("|---|---|---|---|---|---|---|---|")
    for a in ARENAS:
        x = runs(new, a, "navren")
        if not x:
            continue
        old, ss, orc = (runs(main_done, a, m) for m in ("navren", "ss", "navren-oracle"))
        print(f"| {a} (n={len(x)}) | {cell(x)} | {cell(old)} | {cell(ss)} | {cell(orc)} | {ratio(x, ss)} | "
              f"{ratio(x, orc)} | {ratio(x, old)} |")


if __name__ == "__main__":
    if sys.argv[1] == "--bench":
        bench_table(Path(sys.argv[2]))
    else:
        main(Path(sys.argv[1]), Path(sys.argv[2] if len(sys.argv) > 2 else "reports/work/done"))
