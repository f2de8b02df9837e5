"""reports/frame-stack.md from reports/frame_stack_run.py's runs: NAVREN-RL on the sim's depth with a
state of one frame and of k frames, beside SS, in sc_room (a run is a training seed; its score is its
safe flight, the mean over its flights; IQMs over runs with their 95 % bootstrap intervals).

    .venv/bin/python reports/frame_stack_table.py > reports/frame-stack.md
"""

import json
import sys
from collections import Counter, defaultdict
from pathlib import Path

from server.evaluation.stats import iqm_ci, iqm_of_tasks, iqm_ratio, iqm_ratio_ci, p_improvement, p_improvement_ci

RUNS = Path(__file__).resolve().parent / "frame-stack" / "runs"
NAMES = {"ss": "SS"}


def name(variant: str) -> str:
    k = variant.removeprefix("k")
    return NAMES.get(variant) or ("NAVREN-RL (oracle depth), one frame (the paper)" if k == "1"
                                  else f"NAVREN-RL (oracle depth), {k}-frame stack")


def main() -> int:
    runs = defaultdict(dict)
    for p in sorted(RUNS.glob("*.json")):
        r = json.loads(p.read_text())
        runs[r["variant"]][r["seed"]] = r
    seeds = sorted(set.intersection(*(set(v) for v in runs.values())))  # the same seeds for every variant
    score = {v: [[runs[v][s]["safe_flight_mean"] for s in seeds]] for v in runs}
    arena = next(iter(next(iter(runs.values())).values()))["arena"]
    budget = next(iter(next(iter(runs.values())).values()))["budget"]
    machines = sorted({r["machine"] for v in runs.values() for r in v.values()})
    print(f"# What the camera cannot see: a frame stack in {arena}\n")
    print(f"NAVREN-RL learning from the sim's depth (the reward; the policy flies on the camera), with a state of "
          f"the last k views on the vehicle's path (server/rl/frame_stack.py), beside SS, on training seeds "
          f"{', '.join(map(str, seeds))}. Each trained at {arena}'s budget ({budget[0]} expert + {budget[1]} online "
          f"data points; {sum(budget)} frames for SS), lock-step, and flown greedily from the arena's starts and "
          f"random free poses as REPORT.md flies them. Built by `reports/frame_stack_run.py`, on "
          f"{'; '.join(machines)} (one thread a run).\n")
    print("| variant | runs | safe flight per seed (m) | IQM [95 % CI] (m) | × SS [95 % CI] | P(> SS) | "
          "flight ends (collision / stuck / cap) | train (s) |")
    print("|---|---|---|---|---|---|---|---|")
    order = sorted(runs, key=lambda v: (v == "ss", int(v[1:]) if v != "ss" else 0))
    for v in order:
        lo, hi = iqm_ci(score[v])
        ends = Counter(e for s in seeds for e in runs[v][s]["ends"])
        ratio = "–" if v == "ss" else (f"{iqm_ratio(score[v], score['ss']):.2f} "
                                       f"[{iqm_ratio_ci(score[v], score['ss'])[0]:.2f}, "
                                       f"{iqm_ratio_ci(score[v], score['ss'])[1]:.2f}]")
        p = "–" if v == "ss" else f"{p_improvement(score[v], score['ss']):.2f}"
        train = sum(runs[v][s]["train_s"] for s in seeds) / len(seeds)
        print(f"| {name(v)} | {len(seeds)} | {', '.join(f'{x:.1f}' for x in score[v][0])} | "
              f"{iqm_of_tasks(score[v]):.2f} [{lo:.2f}, {hi:.2f}] | {ratio} | {p} | "
              f"{ends['collision']} / {ends['stuck']} / {ends['cap']} | {train:.0f} |")
    stacks = [v for v in order if v not in ("ss", "k1")]
    if "k1" in runs:
        print("\nAgainst one frame, on the same seeds:\n")
        for v in stacks:
            lo, hi = iqm_ratio_ci(score[v], score["k1"])
            plo, phi = p_improvement_ci(score[v], score["k1"])
            print(f"- {name(v)}: IQM ratio {iqm_ratio(score[v], score['k1']):.2f} [{lo:.2f}, {hi:.2f}], "
                  f"P(improvement) {p_improvement(score[v], score['k1']):.2f} [{plo:.2f}, {phi:.2f}]")
    print("\nGoal: NAVREN-RL on oracle depth ≥ 1.5× SS in sc_room:\n")
    for v in [v for v in order if v != "ss"]:
        r, (lo, hi) = iqm_ratio(score[v], score["ss"]), iqm_ratio_ci(score[v], score["ss"])
        print(f"- {name(v)}: {r:.2f} [{lo:.2f}, {hi:.2f}]: " + ("met" if lo >= 1.5 else "not shown" if r >= 1.5
                                                               else "not met"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
