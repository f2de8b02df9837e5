"""reports/frame-stack.md from reports/frame_stack_run.py's runs: NAVREN-RL on the sim's depth with a
state of one frame and of k frames, beside SS, in sc_room (a run is a training seed; its score is its
safe flight, the mean over its flights; IQMs over runs with their 95 % bootstrap intervals).

    .venv/bin/python reports/frame_stack_table.py > reports/frame-stack.md
"""

import json
import sys
from collections import defaultdict
from pathlib import Path

from seed_runs import run_cells, scores_on_shared_seeds
from server.evaluation.stats import iqm_ratio, iqm_ratio_ci, p_improvement, p_improvement_ci

RUNS = Path(__file__).resolve().parent / "frame-stack" / "runs"
NAMES = {"ss": "SS"}


def name(variant: str) -> str:
    base, guard = variant.removesuffix("+guard"), " behind the flight guard" if variant.endswith("+guard") else ""
    k = base.removeprefix("k")
    return (NAMES.get(base) or ("NAVREN-RL (oracle depth), one frame (the paper's state)" if k == "1"
                                else f"NAVREN-RL (oracle depth), {k}-frame stack")) + guard


def _key(v: str) -> tuple:
    base = v.removesuffix("+guard")
    return base == "ss", int(base[1:]) if base != "ss" else 0


def table(runs: dict, variants: list[str], ss: str) -> dict:
    """The rows of `variants` on the seeds they all have, each against `ss`; their scores by variant."""
    seeds, score = scores_on_shared_seeds(runs, variants)
    print("| variant | runs | safe flight per seed (m) | IQM [95 % CI] (m) | × SS [95 % CI] | P(> SS) | "
          "flight ends (collision / stuck / cap) | train (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for v in variants:
        per_seed, iqm, ends = run_cells(runs, v, seeds, score)
        if v == ss:
            ratio = p = "–"
        else:
            rlo, rhi = iqm_ratio_ci(score[v], score[ss])
            ratio = f"{iqm_ratio(score[v], score[ss]):.2f} [{rlo:.2f}, {rhi:.2f}]"
            p = f"{p_improvement(score[v], score[ss]):.2f}"
        train = "–" if v.endswith("+guard") else f"{sum(runs[v][s]['train_s'] for s in seeds) / len(seeds):.0f}"
        print(f"| {name(v)} | {len(seeds)} | {per_seed} | {iqm} | {ratio} | {p} | {ends} | {train} |")
    return score


def main() -> int:
    runs = defaultdict(dict)
    for p in sorted(RUNS.glob("*.json")):
        r = json.loads(p.read_text())
        runs[r["variant"]][r["seed"]] = r
    first = next(iter(next(iter(runs.values())).values()))
    arena, budget = first["arena"], first["budget"]
    machines = sorted({r["machine"] for v in runs.values() for r in v.values()})
    plain = sorted((v for v in runs if not v.endswith("+guard")), key=_key)
    guarded = sorted((v for v in runs if v.endswith("+guard")), key=_key)
    print(f"# What the camera cannot see: a frame stack in {arena}\n")
    print(f"NAVREN-RL learning from the sim's depth (the reward; the policy flies on the camera), with a state of "
          f"the last k views on the vehicle's path (server/rl/frame_stack.py), beside SS, on the same training "
          f"seeds. Each trained at {arena}'s budget ({budget[0]} expert + {budget[1]} online data points; "
          f"{sum(budget)} frames for SS), lock-step, and flown greedily from the arena's starts and random free "
          f"poses as REPORT.md flies them. A run's score is its safe flight (the mean over its flights); IQMs "
          f"over runs with 95 % bootstrap intervals. Built by `reports/frame_stack_run.py`, rendered by "
          f"`reports/frame_stack_table.py`, on {'; '.join(machines)} (one thread a run).\n")
    score = table(runs, plain, "ss")
    if "k1" in score:
        print("\nAgainst one frame, on the same seeds:\n")
        for v in [v for v in plain if v not in ("ss", "k1")]:
            lo, hi = iqm_ratio_ci(score[v], score["k1"])
            plo, phi = p_improvement_ci(score[v], score["k1"])
            print(f"- {name(v)}: IQM ratio {iqm_ratio(score[v], score['k1']):.2f} [{lo:.2f}, {hi:.2f}], "
                  f"P(improvement) {p_improvement(score[v], score['k1']):.2f} [{plo:.2f}, {phi:.2f}]")
    goal = {v: score for v in plain if v != "ss"}
    if "ss+guard" in guarded:
        print("\nThe same checkpoints flown behind the flight guard on the sim's depth (docs/architecture.md, "
              "\"Flight guard\"; nothing trained again), each against SS behind the same guard:\n")
        gscore = table(runs, guarded, "ss+guard")
        goal.update({v: gscore for v in guarded if v != "ss+guard"})
    print(f"\nGoal: NAVREN-RL on oracle depth ≥ 1.5× SS in {arena} (each against SS flown the same way):\n")
    for v, sc in goal.items():
        ref = "ss+guard" if v.endswith("+guard") else "ss"
        r, (lo, hi) = iqm_ratio(sc[v], sc[ref]), iqm_ratio_ci(sc[v], sc[ref])
        print(f"- {name(v)}: {r:.2f} [{lo:.2f}, {hi:.2f}]: " + ("met" if lo >= 1.5 else "not shown" if r >= 1.5
                                                               else "not met"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
