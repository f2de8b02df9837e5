"""Issue 32: how good must depth be for the flight? Camera-only NAVREN-RL (the shipped network), NAVREN-RL
on the sim's true depth, and on the sim's depth with a known error (`oracle-noise`: exp(N(0, σ)) per frame,
each window its own), beside SS, on the same training seeds, trained at the arena's budget as the report
trains it (lock-step) and flown as the report flies it (its starts and random free poses). Resumable: a
finished run's JSON in reports/depth-noise/runs is kept. `reports/depth_noise_table.py` renders
reports/depth-noise.md.

    OMP_NUM_THREADS=1 .venv/bin/python reports/depth_noise_run.py --arena sc_room --variants learned,oracle,n0.2,ss
"""

import argparse
import shutil
import sys
import time
from pathlib import Path

import seed_runs
from seed_runs import each_run, fly_and_write
from server.defaults import BUDGETS

OUT = Path(__file__).resolve().parent / "depth-noise" / "runs"
WORK = Path(__file__).resolve().parents[1] / "data" / "depth-noise-work"
# The shipped network, its range calibrated on flight views of arenas no scoring set uses:
#   navren depth flight-data --out data/flight-101s --arenas 3 --seed 101 --flights 1 --free-poses 4
#   navren depth calibrate --data data/flight-101s --out data/depth-calibrated/depthnet
CALIBRATED = Path(__file__).resolve().parents[1] / "data" / "depth-calibrated" / "depthnet"


def depth_of(variant: str) -> tuple[str, str | None]:
    """(estimator, its model) of a NAVREN-RL variant: learned, motion, calibrated, oracle, n<σ> or s<log slope>."""
    if variant in ("learned", "motion", "oracle"):
        return variant, None
    if variant == "calibrated":
        if not CALIBRATED.with_suffix(".json").is_file():
            raise ValueError(f"{CALIBRATED}: calibrate first (navren depth calibrate ... --out {CALIBRATED})")
        return "learned", str(CALIBRATED)
    if variant.startswith("n"):
        return "oracle-noise", str(float(variant[1:]))
    if variant == "borrowed":  # the shipped network's error fields, each on another frame
        return "oracle-noise", "borrowed"
    if variant.startswith("s"):  # squeezed like a least-error network, no noise
        return "oracle-noise", f"0,{float(variant[1:])}"
    raise ValueError(f"unknown variant {variant!r}: learned, motion, calibrated, oracle, n<σ> (e.g. n0.2), s<slope> "
                     "(e.g. s0.6) or ss")


def train(variant: str, arena: str, seed: int, d: Path, budget: tuple[int, int]) -> tuple[str, str]:
    """(the policy's method, its checkpoint)."""
    if variant == "ss":
        return seed_runs.train(variant, arena, seed, d, budget)
    depth, model = depth_of(variant)
    return seed_runs.train(variant, arena, seed, d, budget, depth, depth_model=model)


def run(variant: str, arena: str, seed: int, budget: tuple[int, int], out: Path, work: Path) -> Path:
    path = out / f"{arena}-{variant}-{seed}.json"
    if path.is_file():
        return path
    t0 = time.perf_counter()
    work = work / arena / f"{variant}-{seed}"
    method, ckpt = train(variant, arena, seed, work, budget)
    fly_and_write(path, arena, method, ckpt, {"variant": variant, "seed": seed, "budget": list(budget)}, t0,
                  time.perf_counter() - t0)
    shutil.rmtree(work, ignore_errors=True)  # the replay and checkpoint: the run JSON is what is kept
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--arena", default="sc_room", choices=sorted(BUDGETS))
    ap.add_argument("--variants", default="learned,oracle,n0.1,n0.2,n0.3,ss",
                    help="learned: the shipped network; motion: the same with the motion cue; calibrated: the same, "
                         "its range calibrated (CALIBRATED); oracle: the sim's depth; n<σ>: the sim's depth with a log "
                         "error of σ (oracle-noise); s<k>: the sim's depth squeezed to log slope k; borrowed: the sim's "
                         "depth times the shipped network's error on another frame; ss: SS")
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--budget", help="E,O data points (a smoke run; its runs go to a scratch folder)")
    a = ap.parse_args(argv)
    for v in a.variants.split(","):
        if v != "ss":
            depth_of(v)  # refuse a bad name before any training
    each_run(a, OUT, WORK, run)
    return 0


if __name__ == "__main__":
    sys.exit(main())
