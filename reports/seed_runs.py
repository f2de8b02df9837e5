"""What the per-seed experiment scripts under reports/ share: a run trained as the report trains it
(lock-step, in process, at the arena's budget), flown as REPORT.md flies it (the arena's starts and
random free poses) and written as one run's JSON, the loop over seeds and variants, and the cells
their tables share."""

import json
import shutil
import sys
import time
from collections import Counter
from pathlib import Path

from server.defaults import BUDGETS, EVAL_SEED, MAX_STEPS, RANDOM_POSES
from server.evaluation.benchio import machine, write_json


def train(variant: str, arena: str, seed: int, d: Path, budget: tuple[int, int], depth: str = "oracle",
          **over) -> tuple[str, str]:
    """(the policy's method, its checkpoint): SS for variant "ss", else a NAVREN-RL session learning from
    `depth`, with `over` any other train flag by its name."""
    ne, no = budget
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    if variant == "ss":
        from server.evaluation.baselines.ss import train_ss

        train_ss(arena, ne + no, str(d / "ss"), epochs=8, seed=seed, progress=False)
        return "ss", str(d / "ss")
    from server.cli.train import train_session

    rc = train_session(arena, d, "s", seed, ne, no, depth, progress=False, pretrain=ne, lockstep=True,
                       method="navren", inprocess=True, **over)
    if rc:
        raise RuntimeError(f"training {variant} in {arena} (seed {seed}) failed with exit code {rc}")
    # A signal stops a session cleanly, with exit code 0: only a spent budget makes a run.
    import sqlite3

    with sqlite3.connect(d / "replay.sqlite") as db:
        st = json.loads(db.execute("SELECT * FROM sessions WHERE rowid = 1").fetchone()[1])["state"]
    if st["n_expert_done"] < ne or st["n_online_done"] < no:
        raise RuntimeError(f"training {variant} in {arena} (seed {seed}) stopped after {st['n_expert_done']} of {ne} "
                           f"expert and {st['n_online_done']} of {no} online data points")
    return "navren", str(d / "checkpoints" / "s" / "learner")


def fly_and_write(path: Path, arena: str, method: str, ckpt: str, meta: dict, t0: float, t_train: float,
                  **eval_kw) -> Path:
    from server.evaluation.eval_runs import run_eval

    r = run_eval(arena, method, ckpt, seeds=1, seed=EVAL_SEED, max_steps=MAX_STEPS, progress=False,
                 random_poses=RANDOM_POSES, frame_encoding="jpeg", **eval_kw)
    write_json(path, {"arena": arena, **meta, "safe_flight_mean": r["safe_flight_mean"], "flights": r["flights"],
                      "distances": [f["distance_m"] for f in r["per_start"]],
                      "ends": [f.get("end") for f in r["per_start"]],
                      "train_s": round(t_train, 1), "eval_s": round(time.perf_counter() - t0 - t_train, 1),
                      "machine": machine()})
    return path


def each_run(args, runs: Path, work: Path, run) -> None:
    """run(variant, arena, seed, budget, out, work) -> its JSON path (out/...), trained under work/, for
    args.variants × args.seeds, every variant of a seed before the next seed; args.budget "E,O" makes
    a smoke run, its JSON and training both under work/smoke, apart from the real runs."""
    budget = tuple(int(x) for x in args.budget.split(",")) if args.budget else BUDGETS[args.arena]
    out, work = (runs, work) if not args.budget else (work / "smoke", work / "smoke")
    out.mkdir(parents=True, exist_ok=True)
    for seed in (int(s) for s in args.seeds.split(",")):
        for variant in args.variants.split(","):
            t0 = time.perf_counter()
            path = run(variant, args.arena, seed, budget, out, work)
            print(f"{args.arena} {variant} seed {seed}: {time.perf_counter() - t0:.0f} s -> {path}",
                  file=sys.stderr, flush=True)


def scores_on_shared_seeds(runs: dict, variants: list[str]) -> tuple[list[int], dict]:
    """(the seeds every variant has, each variant's safe flights on them as one task for server/evaluation/stats.py)."""
    seeds = sorted(set.intersection(*(set(runs[v]) for v in variants)))
    return seeds, {v: [[runs[v][s]["safe_flight_mean"] for s in seeds]] for v in variants}


def run_cells(runs: dict, v: str, seeds: list[int], score: dict) -> tuple[str, str, str]:
    """A table row's shared cells: the safe flight per seed, the IQM [95 % CI], and how flights ended."""
    from server.evaluation.stats import iqm_ci, iqm_of_tasks

    lo, hi = iqm_ci(score[v])
    ends = Counter(e for s in seeds for e in runs[v][s]["ends"])
    return (", ".join(f"{x:.1f}" for x in score[v][0]), f"{iqm_of_tasks(score[v]):.2f} [{lo:.2f}, {hi:.2f}]",
            f"{ends['collision']} / {ends['stuck']} / {ends['cap']}")
