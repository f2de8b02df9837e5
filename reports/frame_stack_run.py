"""Issue 34, item 3: what the camera cannot see. NAVREN-RL on the sim's true depth in sc_room, with a
state of one frame (the paper) and of the last k frames (server/rl/frame_stack.py), beside SS, on the
same training seeds, each trained at sc_room's budget as the report trains it (lock-step) and flown as
the report flies it (its starts and random free poses). Resumable: a finished run's JSON in
reports/frame-stack/runs is kept. `reports/frame_stack_table.py` renders reports/frame-stack.md.

    OMP_NUM_THREADS=1 .venv/bin/python reports/frame_stack_run.py --variants k1,k3,ss --seeds 0,1,2,3,4
"""

import argparse
import sys
import time
from pathlib import Path

import seed_runs
from seed_runs import each_run, fly_and_write

OUT = Path(__file__).resolve().parent / "frame-stack" / "runs"
WORK = Path(__file__).resolve().parents[1] / "data" / "frame-stack-work"


def train(variant: str, arena: str, seed: int, d: Path, budget: tuple[int, int]) -> tuple[str, str]:
    """(the policy's method, its checkpoint)."""
    return seed_runs.train(variant, arena, seed, d, budget, **({} if variant == "ss" else {"frame_stack": int(variant[1:])}))


def checkpoint_of(variant: str, d: Path) -> tuple[str, str]:
    ckpt = d / "ss" if variant == "ss" else d / "checkpoints" / "s" / "learner"
    if not (ckpt.with_suffix(".json").is_file() or ckpt.is_dir() or ckpt.is_file()):
        raise FileNotFoundError(f"{ckpt}: fly {variant} first (its run trains it)")
    return ("ss" if variant == "ss" else "navren"), str(ckpt)


def run(variant: str, arena: str, seed: int, budget: tuple[int, int], out: Path, work: Path) -> Path:
    path = out / f"{arena}-{variant}-{seed}.json"
    if path.is_file():
        return path
    t0 = time.perf_counter()
    base, guard = variant.removesuffix("+guard"), variant.endswith("+guard")
    if guard:  # the base run's checkpoint, flown behind the flight guard on the sim's depth (nothing trained)
        method, ckpt = checkpoint_of(base, work / arena / f"{base}-{seed}")
    else:
        method, ckpt = train(variant, arena, seed, work / arena / f"{variant}-{seed}", budget)
    fly_and_write(path, arena, method, ckpt, {"variant": variant, "seed": seed, "budget": list(budget)}, t0,
                  time.perf_counter() - t0, guard=guard, depth="oracle")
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
    each_run(a, OUT, WORK, run)
    return 0


if __name__ == "__main__":
    sys.exit(main())
