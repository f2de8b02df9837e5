"""Camera-only NAVREN-RL on a depth network against the main report's runs (reports/depth-decision.md).

The new runs are a report's `navren` runs made with another shipped depth network (its own
work/done folder); the main report's SS, navren (the shipped network) and navren-oracle runs are
on the same seeds and the same 20 flights each.

    .venv/bin/python reports/depth_decision_table.py NEW_DONE [reports/work/done]
"""

import json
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


def main(new: Path, main_done: Path) -> None:
    print("| arena | navren, new depth | navren, shipped depth | SS | navren-oracle | new / SS | new / oracle | new / shipped |")
    print("|---|---|---|---|---|---|---|---|")
    for a in ARENAS:
        x = runs(new, a, "navren")
        if not x:
            continue
        old, ss, orc = (runs(main_done, a, m) for m in ("navren", "ss", "navren-oracle"))
        print(f"| {a} (n={len(x)}) | {cell(x)} | {cell(old)} | {cell(ss)} | {cell(orc)} | {ratio(x, ss)} | "
              f"{ratio(x, orc)} | {ratio(x, old)} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2] if len(sys.argv) > 2 else "reports/work/done"))
