"""Issue 34's runs: each method trained in the hallway and, separately, across procedural places
(`--arenas procedural`), at the hallway's budget (700 expert + 2300 online data points, or 3,000
frames for the baselines), then flown on held-out arenas (server/evaluation/places.py) and, for the
runs across places, in the hallway and sc_room too. Resumable: a finished run's JSON in
reports/places/runs is kept, and the always-forward and expert flights are flown once
(reports/places/references.json).

    OMP_NUM_THREADS=1 .venv/bin/python reports/places_run.py references
    OMP_NUM_THREADS=1 .venv/bin/python reports/places_run.py runs --methods navren,ss --seeds 0,1,2 --shard 0/2
"""

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from server.defaults import BUDGETS, EVAL_SEED, MAX_STEPS, RANDOM_POSES, STUCK_AFTER
from server.evaluation.benchio import machine, write_json
from server.evaluation.methods import policy_factory
from server.evaluation.places import REFERENCES, fly_places, load_references, plan_of

OUT = Path(__file__).resolve().parent / "places"
WORK = Path(__file__).resolve().parents[1] / "data" / "places-work"
PLACES, FLIGHTS = 10, 20
# Where a run trains: its arena spec. "mix": half its episodes in the two home arenas (NAVREN-RL only).
CONDITIONS = {"hallway": "hallway", "places": "procedural", "mix": "procedural,hallway,procedural,sc_room"}
RL = {"navren": ("navren", "learned"), "navren-oracle": ("navren", "oracle"), "paper": ("paper", "learned")}
POLICY = {"ss": "ss", "lrs": "lrs", "sb3-dqn": "sb3-dqn", **{m: "navren" for m in RL}}
PLAN = plan_of(FLIGHTS, MAX_STEPS, STUCK_AFTER)


def train(method: str, spec: str, seed: int, d: Path) -> str:
    """The run's checkpoint, trained as the report trains (server/evaluation/report.py Runner)."""
    ne, no = BUDGETS["hallway"]
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    if method == "ss":
        from server.evaluation.baselines.ss import train_ss

        train_ss(spec, ne + no, str(d / "ss"), epochs=8, seed=seed, progress=False)
        return str(d / "ss")
    if method == "lrs":
        from server.evaluation.baselines.lrs import train_lrs

        train_lrs(spec, ne, str(d / "lrs"), epochs=8, seed=seed, progress=False)
        return str(d / "lrs")
    if method == "sb3-dqn":
        from server.evaluation.baselines.sb3_dqn import train_sb3

        train_sb3(spec, ne + no, str(d / "sb3"), seed=seed, depth="learned", progress=False)
        return str(d / "sb3.zip")
    from server.cli.train import train_session

    rl, depth = RL[method]
    places = {"arenas": spec} if spec != "hallway" else {}
    rc = train_session("hallway", d, "s", seed, ne, no, depth, progress=False, pretrain=ne, lockstep=True,
                       method=rl, inprocess=True, **places)
    if rc:
        raise RuntimeError(f"training {method} ({spec}, seed {seed}) failed with exit code {rc}")
    return str(d / "checkpoints" / "s" / "learner")


def trained(cond: str, method: str, seed: int) -> tuple[str, float]:
    """The run's checkpoint and training time: trained now, or earlier (its marker file)."""
    d = WORK / cond / f"{method}-{seed}"
    marker = d.with_suffix(".trained.json")
    if marker.is_file():
        m = json.loads(marker.read_text())
        return m["checkpoint"], m["train_s"]
    t0 = time.perf_counter()
    ckpt = train(method, CONDITIONS[cond], seed, d)
    t = round(time.perf_counter() - t0, 1)
    marker.write_text(json.dumps({"checkpoint": ckpt, "train_s": t}))
    return ckpt, t


def run(cond: str, method: str, seed: int, train_only: bool = False) -> Path:
    path = OUT / "runs" / f"{cond}-{method}-{seed}.json"
    if path.is_file():
        return path
    from server.evaluation.eval_runs import run_eval

    ckpt, t_train = trained(cond, method, seed)
    if train_only:
        return path
    t0 = time.perf_counter()
    while len(known := load_references(OUT / "references.json", PLAN)) < PLACES:  # flown by `references`
        time.sleep(30)
    make = {method: policy_factory(POLICY[method], ckpt)}
    rows = fly_places({**make, **{r: None for r in REFERENCES}}, PLACES, FLIGHTS, known=known)
    in_arena = {}
    if cond != "hallway":  # does generality cost in-arena skill?
        for arena in ("hallway", "sc_room"):
            r = run_eval(arena, POLICY[method], ckpt, seeds=1, seed=EVAL_SEED, max_steps=MAX_STEPS, progress=False,
                         random_poses=RANDOM_POSES)
            in_arena[arena] = {"safe_flight_mean": r["safe_flight_mean"], "flights": r["flights"],
                               "distances": [f["distance_m"] for f in r["per_start"]]}
    write_json(path, {"condition": cond, "method": method, "seed": seed, "plan": PLAN,
                      "rows": [{"arena": r["arena"], "arena_seed": r["arena_seed"], method: r[method]} for r in rows],
                      "in_arena": in_arena, "train_s": round(t_train, 1),
                      "eval_s": round(time.perf_counter() - t0, 1), "machine": machine()})
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["references", "runs"])
    ap.add_argument("--methods", default="navren,ss")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--conditions", default="hallway,places", help=f"of {', '.join(CONDITIONS)}")
    ap.add_argument("--shard", default="0/1", help="i/n: this process takes every n-th run from the i-th")
    ap.add_argument("--train-only", action="store_true", help="train (the checkpoints wait for the evaluation)")
    a = ap.parse_args(argv)
    if a.what == "references":
        known = load_references(OUT / "references.json", PLAN)
        rows = fly_places({r: policy_factory(r) for r in REFERENCES}, PLACES, FLIGHTS, known=known)
        write_json(OUT / "references.json", {"plan": PLAN, "rows": rows, "machine": machine()})
        print(json.dumps([{"arena": r["arena"], **{k: round(sum(r[k]) / len(r[k]), 2) for k in REFERENCES}}
                          for r in rows]))
        return 0
    i, n = (int(x) for x in a.shard.split("/"))
    todo = [(c, m, int(s)) for s in a.seeds.split(",") for c in a.conditions.split(",") for m in a.methods.split(",")]
    for cond, method, seed in todo[i::n]:
        t0 = time.perf_counter()
        print(f"{cond} {method} seed {seed} ...", file=sys.stderr, flush=True)
        run(cond, method, seed, a.train_only)
        print(f"{cond} {method} seed {seed}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
