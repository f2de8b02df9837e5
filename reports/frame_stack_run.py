"""Issue 34, item 3: what the camera cannot see. NAVREN-RL on the sim's true depth in sc_room, with a
state of one frame (the paper) and of the last k frames (server/rl/frame_stack.py), beside SS, on the
same training seeds, each trained at sc_room's budget as the report trains it (lock-step) and flown as
the report flies it (its starts and random free poses). Resumable: a finished run's JSON in
reports/frame-stack/runs is kept. `reports/frame_stack_table.py` renders reports/frame-stack.md.

    OMP_NUM_THREADS=1 .venv/bin/python reports/frame_stack_run.py --variants k1,k3,ss --seeds 0,1,2,3,4
"""

import argparse
import shutil
import sys
import time
from pathlib import Path

from server.defaults import BUDGETS, EVAL_SEED, MAX_STEPS, RANDOM_POSES
from server.evaluation.benchio import machine, write_json

OUT = Path(__file__).resolve().parent / "frame-stack" / "runs"
WORK = Path(__file__).resolve().parents[1] / "data" / "frame-stack-work"


def train(variant: str, arena: str, seed: int, d: Path, budget: tuple[int, int]) -> tuple[str, str]:
    """(the policy's method, its checkpoint)."""
    ne, no = budget
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    if variant == "ss":
        from server.evaluation.baselines.ss import train_ss

        train_ss(arena, ne + no, str(d / "ss"), epochs=8, seed=seed, progress=False)
        return "ss", str(d / "ss")
    from server.cli.train import train_session

    k = int(variant.removeprefix("k"))
    rc = train_session(arena, d, "s", seed, ne, no, "oracle", progress=False, pretrain=ne, lockstep=True,
                       method="navren", inprocess=True, frame_stack=k)
    if rc:
        raise RuntimeError(f"training {variant} in {arena} (seed {seed}) failed with exit code {rc}")
    return "navren", str(d / "checkpoints" / "s" / "learner")


def checkpoint_of(variant: str, d: Path) -> tuple[str, str]:
    ckpt = d / "ss" if variant == "ss" else d / "checkpoints" / "s" / "learner"
    if not (ckpt.with_suffix(".json").is_file() or ckpt.is_dir() or ckpt.is_file()):
        raise FileNotFoundError(f"{ckpt}: fly {variant} first (its run trains it)")
    return ("ss" if variant == "ss" else "navren"), str(ckpt)


def run(variant: str, arena: str, seed: int, budget: tuple[int, int], out: Path) -> Path:
    path = out / f"{arena}-{variant}-{seed}.json"
    if path.is_file():
        return path
    from server.evaluation.eval_runs import run_eval

    t0 = time.perf_counter()
    base, guard = variant.removesuffix("+guard"), variant.endswith("+guard")
    if guard:  # the base run's checkpoint, flown behind the flight guard on the sim's depth (nothing trained)
        method, ckpt = checkpoint_of(base, WORK / arena / f"{base}-{seed}")
    else:
        method, ckpt = train(variant, arena, seed, WORK / arena / f"{variant}-{seed}", budget)
    t_train = time.perf_counter() - t0
    r = run_eval(arena, method, ckpt, seeds=1, seed=EVAL_SEED, max_steps=MAX_STEPS, progress=False,
                 random_poses=RANDOM_POSES, frame_encoding="jpeg", guard=guard, depth="oracle")
    write_json(path, {"arena": arena, "variant": variant, "seed": seed, "budget": list(budget),
                      "safe_flight_mean": r["safe_flight_mean"], "flights": r["flights"],
                      "distances": [f["distance_m"] for f in r["per_start"]],
                      "ends": [f.get("end") for f in r["per_start"]],
                      "train_s": round(t_train, 1), "eval_s": round(time.perf_counter() - t0 - t_train, 1),
                      "machine": machine()})
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--arena", default="sc_room")
    ap.add_argument("--variants", default="k1,k3,ss",
                    help="k<N>: NAVREN-RL with an N-frame state; ss: SS; <variant>+guard: its checkpoint behind the "
                         "flight guard (docs/architecture.md, Flight guard) on the sim's depth")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--budget", help="E,O data points (a smoke run; its runs go to a scratch folder)")
    a = ap.parse_args(argv)
    budget = tuple(int(x) for x in a.budget.split(",")) if a.budget else BUDGETS[a.arena]
    out = OUT if not a.budget else WORK / "smoke"
    out.mkdir(parents=True, exist_ok=True)
    for seed in (int(s) for s in a.seeds.split(",")):
        for variant in a.variants.split(","):
            t0 = time.perf_counter()
            path = run(variant, a.arena, seed, budget, out)
            print(f"{a.arena} {variant} seed {seed}: {time.perf_counter() - t0:.0f} s -> {path}", file=sys.stderr,
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
