"""reports/depth-noise.md from reports/depth_noise_run.py's runs: NAVREN-RL on the shipped network, on the
sim's depth, and on the sim's depth with a known log error σ, beside SS, per arena (a run is a training
seed; its score is its safe flight, the mean over its flights; IQMs over runs with 95 % bootstrap
intervals; ratios against SS and against true depth on the same seeds).

    .venv/bin/python reports/depth_noise_table.py > reports/depth-noise.md
"""

import json
import sys
from collections import defaultdict
from pathlib import Path

from seed_runs import run_cells, scores_on_shared_seeds
from server.evaluation.stats import iqm_ratio, iqm_ratio_ci, p_improvement

RUNS = Path(__file__).resolve().parent / "depth-noise" / "runs"


def name(v: str) -> str:
    return {"learned": "NAVREN-RL on the shipped network (camera-only)", "oracle": "NAVREN-RL on the sim's depth",
            "calibrated": "NAVREN-RL on the shipped network, its range calibrated (camera-only)",
            "motion": "NAVREN-RL on the shipped network with the motion cue (camera-only)",
            "borrowed": "NAVREN-RL on the sim's depth times the shipped network's error on another frame",
            "ss": "SS"}.get(v) or (f"NAVREN-RL on the sim's depth, log error σ {float(v[1:]):.2f}" if v[0] == "n" else
                                   f"NAVREN-RL on the sim's depth, range squeezed to log slope {float(v[1:]):.2f}")


def order(v: str) -> tuple:
    fixed = {"oracle": (0, 0.0), "learned": (2, 0.0), "calibrated": (2, 1.0), "motion": (2, 0.5), "borrowed": (1.7, 0.0),
             "ss": (3, 0.0)}
    return fixed.get(v) or ((1, float(v[1:])) if v[0] == "n" else (1.5, -float(v[1:])))


def against(x: list, y: list) -> str:
    lo, hi = iqm_ratio_ci(x, y)
    return f"{iqm_ratio(x, y):.2f} [{lo:.2f}, {hi:.2f}], P {p_improvement(x, y):.2f}"


def table(runs: dict) -> None:
    variants = sorted(runs, key=order)
    seeds, score = scores_on_shared_seeds(runs, variants)
    print("| variant | runs | safe flight per seed (m) | IQM [95 % CI] (m) | × SS [95 % CI], P(> SS) | "
          "× true depth [95 % CI] | flight ends (collision / stuck / cap) |")
    print("|---|---|---|---|---|---|---|")
    for v in variants:
        per_seed, iqm, ends = run_cells(runs, v, seeds, score)
        ss = against(score[v], score["ss"]) if v != "ss" and "ss" in score else "–"
        true = against(score[v], score["oracle"]).split(", P")[0] if v not in ("ss", "oracle") and "oracle" in score \
            else "–"
        print(f"| {name(v)} | {len(seeds)} | {per_seed} | {iqm} | {ss} | {true} | {ends} |")


def main() -> int:
    by_arena: dict = defaultdict(lambda: defaultdict(dict))
    for p in sorted(RUNS.glob("*.json")):
        r = json.loads(p.read_text())
        by_arena[r["arena"]][r["variant"]][r["seed"]] = r
    if not by_arena:
        print(f"no runs in {RUNS}: run reports/depth_noise_run.py first", file=sys.stderr)
        return 2
    machines = sorted({r["machine"] for a in by_arena.values() for v in a.values() for r in v.values()})
    print("# How good must depth be for the flight?\n")
    print("NAVREN-RL (`navren`) learning from a depth map (the reward and its virtual crashes; the policy flies on "
          "the camera), beside SS, on the same training seeds. The maps: the shipped network's alone, with the motion "
          "cue, and with its range calibrated (`navren depth calibrate`); the sim's true depth; and the sim's depth "
          "with an error of a known kind (estimator `oracle-noise`, server/depth/error_depth.py): times a smooth "
          "random field exp(N(0, σ)) drawn anew each frame, each window its own; squeezed in range to a log slope "
          "about 0.7 m, as a least-error network reads near walls far and open views near; or times the shipped "
          "network's own error field of another frame. Each run trains at the arena's budget, lock-step, and flies "
          "greedily from the arena's starts and random free poses as REPORT.md flies them. A run's score is its safe "
          "flight (the mean over its flights); IQMs over runs with 95 % bootstrap intervals. Built by "
          "`reports/depth_noise_run.py`, rendered by `reports/depth_noise_table.py`, on "
          f"{'; '.join(machines)} (one thread a run; a run with `copied_from` is another report's run of the same "
          "runner and seed).\n")
    for arena in sorted(by_arena):
        budget = next(iter(next(iter(by_arena[arena].values())).values()))["budget"]
        print(f"## {arena} ({budget[0]} expert + {budget[1]} online data points)\n")
        table(by_arena[arena])
        print()
    print("What it shows: reports/depth-decision.md, \"What a depth error costs the flight\".")
    return 0


if __name__ == "__main__":
    sys.exit(main())
