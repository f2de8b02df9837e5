"""`navren report [--quick]`: the paper's evaluation (§V; docs/architecture.md, Evaluation) reproduced in our arenas.

For each arena and training seed it trains every method on the paper's data budget, flies each
greedy policy from the arena's starts and seeded random free poses (the same poses and noise seeds
for all methods) and writes reports/REPORT.md (Table II analogue, with IQMs and their intervals),
reports/results.json, reports/claims.json (every claim REPORT.md states, server/evaluation/claims.py),
Fig. 4 (convergence with and without DDQN and clipping) and Fig. 5 (trajectories on the floor plan,
one panel per method); the README's results block is rendered from results.json.

NAVREN-RL appears as two methods (docs/architecture.md): `navren` (the default, the paper plus measured
departures) and `paper` (the method as written), each learning from the learned depth estimator
(camera-only, as in the paper; the headline) and from the sim's true depth (`-oracle`, a
reference row). The ablation table turns each `navren` departure back to the paper's value.
The row `reward-greedy` trains nothing: it tries each action in the sim and takes the best
one-step reward, which shows what maximising Algorithm 1's reward itself flies in the arena.

Runs go to `--jobs` worker processes, one torch thread each; every learned run is lock-step,
so a run's numbers do not depend on how many run beside it.
"""

import json
import os
import shutil
import sys
import time
from pathlib import Path

from tqdm import tqdm

from server.evaluation.benchio import machine, write_json
from server.evaluation.greedy_flights import RANDOM_POSES
from server.evaluation.report_pool import as_finished, make_pool, stop_workers
from server.evaluation.run_store import RunStore, code_id, head_commit
from server.rl.method import DEFAULT_METHOD, DEPARTURES
from server.defaults import BUDGETS, EVAL_SEED, MAX_STEPS, STUCK_AFTER

QUICK_BUDGET = (24, 40)
RL = {"navren": ("navren", "learned"), "navren-oracle": ("navren", "oracle"),
      "paper": ("paper", "learned"), "paper-oracle": ("paper", "oracle"),
      "navren-motion": ("navren", "motion")}  # key: (method, depth)
SB3 = {"sb3-dqn": ("navren", "learned"), "sb3-dqn-oracle": ("navren", "oracle"),
       "sb3-dqn-paper": ("paper", "learned")}  # key: (the method whose reward and γ it learns, depth)
METHODS = ["sl", "lrs", "ss", *SB3, *RL, "reward-greedy"]
# Run only when asked for (--method): the motion-cue depth, measured against `navren` (learned depth),
# and SB3's DQN on the paper's reward and γ.
OPTIONAL = {"navren-motion", "sb3-dqn-paper"}
LABELS = {"sl": "SL", "lrs": "LRS", "ss": "SS", "sb3-dqn": "SB3 DQN", "sb3-dqn-oracle": "SB3 DQN (oracle depth)",
          "sb3-dqn-paper": "SB3 DQN (the paper's reward and γ)",
          "navren": "NAVREN-RL", "navren-oracle": "NAVREN-RL (oracle depth)",
          "navren-motion": "NAVREN-RL (motion-cue depth)",
          "paper": "NAVREN-RL as written (`paper`)", "paper-oracle": "NAVREN-RL as written (`paper`, oracle depth)",
          "expert": "scripted expert", "reward-greedy": "reward-greedy (tries each action)"}
# The ablation: `navren` with one departure turned back to the paper's value (server/rl/method.py).
ABLATION_DEPARTURES = [d for d in DEPARTURES if d.paper != d.navren]
PAPER = {"hallway": {"sl": 16.1, "lrs": 32.6, "ss": 65.0, "navren": 71.9},
         "sc_room": {"sl": 1.3, "lrs": 2.2, "ss": 5.0, "navren": 5.8}}  # Table II safe flight (m)
FIG4 = {"DDQN + clip": (True, True), "DDQN, no clip": (True, False), "DQN + clip": (False, True),
             "DQN, no clip": (False, False)}
QUICK_RANDOM_POSES = 2  # the quick report's random free poses per checkpoint (the full one: RANDOM_POSES)


def add_report_parser(sub) -> None:
    p = sub.add_parser("report", help="train and evaluate every method: REPORT.md, results.json, Fig. 4 and 5")
    p.add_argument("--quick", action="store_true", help="a small smoke version (tiny budgets, 1 seed)")
    p.add_argument("--out", default="reports", help="output folder")
    p.add_argument("--seeds", type=int, help="training seeds per method (default 5, quick 1)")
    p.add_argument("--arena", action="append", choices=sorted(BUDGETS), help="default: both")
    p.add_argument("--method", action="append", choices=METHODS,
                   help=f"default: all but {', '.join(sorted(OPTIONAL))}")
    p.add_argument("--max-steps", type=int, help=f"evaluation step cap (default {MAX_STEPS}, quick 30)")
    p.add_argument("--no-ablation", action="store_true", help="skip the Fig. 4 and departure ablation runs")
    p.add_argument("--ablation-seeds", type=int, help="training seeds of the departure ablation (default 3, quick 1)")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                   help="runs at once, each a process with one torch thread (default: 2 on 2+ cores)")
    p.add_argument("--cluster", metavar="ADDRESS", help="run on Ray instead of local processes: local (a cluster of "
                   "--jobs workers here) or a running cluster's address; its machines share the --out folder")
    p.add_argument("--fresh", action="store_true",
                   help="run everything again (by default a report of the same code keeps the runs it finished)")
    p.add_argument("--render", metavar="RUNS_JSON", help="only draw the report again from a report's runs.json")
    p.set_defaults(func=cmd_report)


def _sb3_available() -> bool:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return False
    return True


class Runner:
    """Trains one method for one (arena, seed) and evaluates it; records wall times."""

    def __init__(self, work: Path, quick: bool, max_steps: int, log, random_poses: int):
        self.work, self.quick, self.max_steps, self.log = work, quick, max_steps, log
        self.epochs = 2 if quick else 8
        self.random_poses = random_poses

    def _eval(self, arena, method, checkpoint=None) -> dict:
        from server.evaluation.eval_runs import run_eval

        # The frames training acted on (the wire's JPEG), from the starts and the random free poses.
        return run_eval(arena, method, checkpoint, seeds=1, seed=EVAL_SEED, max_steps=self.max_steps, progress=False,
                        random_poses=self.random_poses, frame_encoding="jpeg")

    def _navren(self, arena, d, seed, ne, no, depth, double=True, clip=True, method="navren", sid=None,
                **over) -> Path:
        from server.cli.train import train_session  # trained exactly as `navren train` trains

        sid = sid or self.sid(depth, double, clip, method)
        pretrain = ne if not self.quick else 8
        # Each run gets its own, fresh data folder: a session refuses an id that exists (an earlier report's).
        shutil.rmtree(d / sid, ignore_errors=True)
        # Lock-step: the same seed trains the same network, so the report can be reproduced.
        rc = train_session(arena, d / sid, sid, seed, ne, no, depth, progress=False, pretrain=pretrain,
                           double=double, clip=clip, lockstep=True, method=method, **over)
        if rc:
            raise RuntimeError(f"training {sid} in {arena} (seed {seed}) failed with exit code {rc}")
        return d / sid / "sessions" / sid / "metrics.jsonl"

    @staticmethod
    def sid(depth: str, double: bool = True, clip: bool = True, method: str = "navren") -> str:
        return f"{method}-{depth}" + ("" if (double, clip) == (True, True) else f"-d{int(double)}c{int(clip)}")

    def curve(self, arena: str, seed: int, budget, double: bool, clip: bool) -> tuple[str, str]:
        """A Fig. 4 variant of `navren` on learned depth: (its metrics file, a log line)."""
        t0 = time.perf_counter()
        d = self.work / arena / f"seed{seed}"
        d.mkdir(parents=True, exist_ok=True)
        metrics = self._navren(arena, d, seed, *budget, "learned", double, clip)
        t = time.perf_counter() - t0
        return str(metrics), f"Fig. 4 variant d{int(double)}c{int(clip)} in {arena}: {t:.0f} s", round(t, 1)

    def departure(self, name: str, arena: str, seed: int, budget, depth: str) -> dict:
        """`navren` with departure `name` at the paper's value, trained and flown."""
        from server.rl.method import BY_NAME

        d = self.work / arena / f"seed{seed}"
        d.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        sid = f"navren-{depth}-no-{name}"
        self._navren(arena, d, seed, *budget, depth, sid=sid, **{name: BY_NAME[name].paper})
        t_train = time.perf_counter() - t0
        r = self._eval(arena, "navren", str(d / sid / "checkpoints" / sid / "learner"))
        r.update(method=f"navren-no-{name}", train_seed=seed, train_s=round(t_train, 1),
                 eval_s=round(time.perf_counter() - t0 - t_train, 1))
        r["log"] = f"{arena} seed {seed} navren without {name}: safe flight {r['safe_flight_mean']:.2f} m"
        return r

    def run(self, method: str, arena: str, seed: int, budget: tuple[int, int]) -> dict:
        ne, no = budget
        d = self.work / arena / f"seed{seed}"
        d.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        if method in ("sl", "reward-greedy"):
            ckpt = None
        elif method == "lrs":
            from server.evaluation.baselines.lrs import train_lrs

            ckpt = str(d / "lrs")
            train_lrs(arena, ne, ckpt, epochs=self.epochs, seed=seed, progress=False)
        elif method == "ss":
            from server.evaluation.baselines.ss import train_ss

            ckpt = str(d / "ss")
            train_ss(arena, ne + no, ckpt, epochs=self.epochs, seed=seed, progress=False)
        elif method in SB3:
            from server.evaluation.baselines.sb3_dqn import train_sb3

            ckpt = str(d / method)
            rl_method, depth = SB3[method]
            train_sb3(arena, ne + no, ckpt, seed=seed, depth=depth, method=rl_method, progress=False)
            ckpt += ".zip"
        else:
            rl_method, depth = RL[method]
            self._navren(arena, d, seed, ne, no, depth, method=rl_method)
            sid = self.sid(depth, method=rl_method)
            ckpt = str(d / sid / "checkpoints" / sid / "learner")
        t_train = time.perf_counter() - t0
        policy = "navren" if method in RL else "sb3-dqn" if method.startswith("sb3-dqn") else method
        r = self._eval(arena, policy, ckpt)
        r.update(method=method, train_seed=seed, train_s=round(t_train, 1),
                 eval_s=round(time.perf_counter() - t0 - t_train, 1))
        r["log"] = (f"{arena} seed {seed} {method}: safe flight {r['safe_flight_mean']:.2f} m "
                    f"(train {t_train:.0f} s, eval {r['eval_s']:.0f} s)")
        return r


def _call(runner: "Runner", what: str, *args):
    return getattr(runner, what)(*args)


def _log_line(r) -> str:
    return r["log"] if isinstance(r, dict) else r[1]


# Long on purpose: the report's whole plan in one place (runs, resume, figures), in the order it executes.
def run_report(out: Path, quick: bool = False, seeds: int | None = None, arenas=None, methods=None,
               max_steps: int | None = None, ablation: bool = True, progress: bool = True,
               ablation_seeds: int | None = None, jobs: int = 1, fresh: bool = False, cluster: str | None = None) -> dict:
    seeds = seeds or (1 if quick else 5)
    ablation_seeds = ablation_seeds or (1 if quick else 3)
    arenas = arenas or list(BUDGETS)
    requested = methods or [m for m in METHODS if m not in OPTIONAL]
    skipped = [m for m in requested if m in SB3] if not _sb3_available() else []
    methods = [m for m in requested if m not in skipped]
    max_steps = max_steps or (30 if quick else MAX_STEPS)
    out.mkdir(parents=True, exist_ok=True)
    work = out / ("work-quick" if quick else "work")
    lines: list[str] = []

    def log(msg: str) -> None:
        lines.append(msg)
        if progress:
            tqdm.write(msg)

    random_poses = QUICK_RANDOM_POSES if quick else RANDOM_POSES
    runner = Runner(work, quick, max_steps, print, random_poses)
    t_start, commit, code = time.perf_counter(), head_commit(out), code_id(out)  # the code the runs are made with

    def budget(arena):
        return QUICK_BUDGET if quick else BUDGETS[arena]

    tasks = {("run", a, m, s): ("run", m, a, s, budget(a)) for a in arenas for s in range(seeds) for m in methods}
    if ablation and "navren" in methods:
        for a in arenas:
            for s in range(ablation_seeds):
                for d in ABLATION_DEPARTURES:
                    tasks[("ablation", a, d.name, s)] = ("departure", d.name, a, s, budget(a), "learned")
        for name, (double, clip) in FIG4.items():
            if (double, clip) != (True, True):  # the main curve is the navren run of seed 0
                tasks[("fig4", arenas[0], name, 0)] = ("curve", arenas[0], 0, budget(arenas[0]), double, clip)
    store = RunStore(work / "done", code, {"quick": quick, "max_steps": max_steps, "eval_seed": EVAL_SEED,
                                           "random_poses": random_poses, "frame_encoding": "jpeg"},
                     fresh=fresh, commit=commit)
    done: dict[tuple, object] = {k: r for k in tasks if (r := store.get(k, budget(k[1]))) is not None}
    for k in done:
        log(f"{_log_line(done[k])} (kept from an earlier run of this code)")
    bar = tqdm(total=len(tasks), initial=len(done), desc="report", unit="run", disable=not progress)
    pool = make_pool(jobs, cluster)
    made = 0  # runs this sitting finished
    main_curve = ("run", arenas[0], "navren", 0)  # Fig. 4's DDQN-and-clipping curve
    try:
        futures = {pool.submit(_call, runner, *spec): key for key, spec in tasks.items() if key not in done}
        for f in as_finished(futures):
            key = futures[f]
            done[key] = r = f.result()
            if key[0] == "fig4":  # the curve is kept with the run, where a clone that resumes finds it
                done[key] = r = [store.curve(key, Path(r[0])).name, *r[1:]]
            elif key == main_curve:
                store.curve(key, work / arenas[0] / "seed0" / "navren-learned" / "sessions" / "navren-learned"
                            / "metrics.jsonl")
            store.put(key, budget(key[1]), r)  # a report cut short resumes from here
            log(_log_line(r))
            bar.update(1)
            made += 1
    except BaseException:  # Ctrl-C, SIGTERM or a failed run: no worker, router or sim is left behind
        stop_workers(pool)
        store.add_sitting(time.perf_counter() - t_start, made)
        raise
    pool.shutdown()
    bar.close()
    order = sorted(done, key=lambda k: (k[0], arenas.index(k[1]), k[3]))  # seeds in order, whatever finished first
    runs: dict[str, dict[str, list[dict]]] = {a: {m: [] for m in methods} for a in arenas}
    abl: dict[str, dict[str, list[dict]]] = {a: {d.name: [] for d in ABLATION_DEPARTURES} for a in arenas}
    for key in order:
        kind, a, m, _ = key
        if kind == "run":
            runs[a][m].append(done[key])
        elif kind == "ablation":
            abl[a][m].append(done[key])
    curves = {}
    if ablation and "navren" in methods:
        for name in FIG4:
            metrics = store.curve(main_curve) if FIG4[name] == (True, True) else \
                store.folder / done[("fig4", arenas[0], name, 0)][0]
            curves[name] = str(metrics.resolve().relative_to(out.resolve()))  # relative: the folder can move

    wall = time.perf_counter() - t_start
    sittings = store.add_sitting(wall, made)
    machines: dict[str, int] = {}
    for key in tasks:
        machines[store.machines[key]] = machines.get(store.machines[key], 0) + 1
    run_s = sum(r["train_s"] + r["eval_s"] if isinstance(r, dict) else r[2] for r in done.values())
    record = {"quick": quick, "seeds": seeds, "ablation_seeds": ablation_seeds if ablation else 0, "jobs": jobs,
              "arenas": arenas, "methods": methods, "skipped": skipped, "kept": len(tasks) - len(futures),
              "runs": len(tasks), "run_s": round(run_s, 1),
              "budgets": {a: (QUICK_BUDGET if quick else BUDGETS[a]) for a in arenas}, "eval_seed": EVAL_SEED,
              "random_poses": random_poses, "frame_encoding": "jpeg",
              "max_steps": max_steps, "stuck_after": STUCK_AFTER, "lockstep": True, "commit": commit, "code": code,
              "wall_s": round(wall, 1), "sittings": sittings, "run_machines": machines,
              "command": "navren " + " ".join(sys.argv[1:]), "machine": machine(), "log": lines,
              "curves": curves, "reward_greedy_method": DEFAULT_METHOD}
    write_json(out / "runs.json", {"settings": record, "runs": runs, "ablation": abl})
    return _render(out, runs, record, abl)


def _render(out: Path, runs: dict, record: dict, ablation: dict | None = None) -> dict:
    """Figures, results.json, claims.json and REPORT.md from the runs (a report's, or one read back by --render);
    the README beside the report folder gets its results block again (a full report's only)."""
    from server.evaluation.claims import ablation_rows, aggregate, arena_claims
    from server.evaluation.report_figures import plot_convergence, plot_trajectories, write_markdown, write_readme_block

    results = {a: {m: aggregate(rs) for m, rs in ms.items() if rs} for a, ms in runs.items()}
    claims = [c for a, ms in runs.items() for c in arena_claims(a, ms, LABELS)]
    record["ablation"] = {a: ablation_rows(runs[a], v) for a, v in (ablation or {}).items()}
    curves = {k: p for k, v in record.get("curves", {}).items() if (p := _curve_path(out, v))}
    figures = {}
    if curves:
        figures["fig4"] = str(plot_convergence(curves, out / "fig4-convergence.png", record["arenas"][0]))
    for a in record["arenas"]:  # the fixed starts: the random poses would crowd the floor plan
        panels = {LABELS[m]: {f"start {f['start']}": f["trajectory"] for f in rs[0]["per_start"]
                              if f.get("pose_seed") is None} for m, rs in runs[a].items() if rs}
        figures[f"fig5-{a}"] = str(plot_trajectories(a, panels, out / f"fig5-{a}.png"))
    write_json(out / "results.json", results)
    write_json(out / "claims.json", claims)
    write_markdown(out / "REPORT.md", results, runs, record, figures, curves, PAPER, LABELS, claims)
    if not record["quick"]:  # a smoke run's numbers say nothing: the README keeps the last full report's
        write_readme_block(out.parent / "README.md", results)
    return {"results": results, "claims": claims, "settings": record, "figures": figures}


def _curve_path(out: Path, recorded: str) -> str | None:
    """A Fig. 4 metrics file: relative to the report folder (or, in older runs.json, to the working dir)."""
    for p in (out / recorded, Path(recorded)):
        if p.is_file():
            return str(p)
    return None


def render_report(runs_json: Path) -> dict:
    """Draws the report again from a runs.json, in its folder: no training, no flights."""
    try:
        saved = json.loads(Path(runs_json).read_text())
        record, runs = saved["settings"], saved["runs"]
        arenas = record["arenas"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{runs_json} is not a report's runs.json: {e}") from e
    out = Path(runs_json).parent
    if "curves" not in record:  # runs.json from before curves were recorded: the ablations' usual paths
        d = out / ("work-quick" if record.get("quick") else "work") / arenas[0] / "seed0"
        record["curves"] = {n: str(d / Runner.sid("learned", *dc) / "sessions" / Runner.sid("learned", *dc)
                                   / "metrics.jsonl") for n, dc in FIG4.items()}
    record["rendered"] = {"commit": head_commit(out), "command": "navren " + " ".join(sys.argv[1:])}
    return _render(out, runs, record, saved.get("ablation"))


def cmd_report(args) -> int:
    try:
        r = render_report(Path(args.render)) if args.render else run_report(
            Path(args.out), args.quick, args.seeds, args.arena, args.method, args.max_steps, not args.no_ablation,
            ablation_seeds=args.ablation_seeds, jobs=args.jobs, fresh=args.fresh, cluster=args.cluster)
    except (RuntimeError, ValueError) as e:
        print(f"navren report: {e}", file=sys.stderr)
        return 2
    print(json.dumps(r["results"], indent=1))
    where = Path(args.render).parent if args.render else Path(args.out)
    print(f"wrote {where / 'REPORT.md'}" + ("" if args.render else f" in {r['settings']['wall_s']:.0f} s"))
    return 0
