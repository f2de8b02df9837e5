"""`navren report [--quick]`: the paper's evaluation (§V, DESIGN §7) reproduced in our arenas.

For each arena and training seed it trains every method on the paper's data budget, flies each
greedy policy from the arena's starts (the same placements and noise seeds for all methods) and
writes reports/REPORT.md (Table II analogue), reports/results.json, Fig. 4 (convergence with and
without DDQN and clipping) and Fig. 5 (trajectories on the floor plan, one panel per method).

NAVREN-RL learns from the learned depth estimator (camera-only, as in the paper); the row
`navren-oracle` learns from the sim's true depth, for reference. The row `reward-greedy` trains
nothing: it tries each action in the sim and takes the best one-step reward, which shows what
maximising Algorithm 1's reward itself flies in the arena.
"""

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from tqdm import tqdm

from server.benchio import machine, write_json

BUDGETS = {"hallway": (700, 2300), "sc_room": (600, 1400)}  # (expert, online) data points, the paper's
QUICK_BUDGET = (24, 40)
METHODS = ["sl", "lrs", "ss", "sb3-dqn", "navren", "navren-oracle", "reward-greedy"]
LABELS = {"sl": "SL", "lrs": "LRS", "ss": "SS", "sb3-dqn": "SB3 DQN", "navren": "NAVREN-RL",
          "navren-oracle": "NAVREN-RL (oracle depth)", "expert": "scripted expert",
          "reward-greedy": "reward-greedy (tries each action)"}
PAPER = {"hallway": {"sl": 16.1, "lrs": 32.6, "ss": 65.0, "navren": 71.9},
         "sc_room": {"sl": 1.3, "lrs": 2.2, "ss": 5.0, "navren": 5.8}}  # Table II safe flight (m)
ABLATIONS = {"DDQN + clip": (True, True), "DDQN, no clip": (True, False), "DQN + clip": (False, True),
             "DQN, no clip": (False, False)}
EVAL_SEED = 1000  # every method flies the same placements and noise


def add_report_parser(sub) -> None:
    p = sub.add_parser("report", help="train and evaluate every method: REPORT.md, results.json, Fig. 4 and 5")
    p.add_argument("--quick", action="store_true", help="a small smoke version (tiny budgets, 1 seed)")
    p.add_argument("--out", default="reports", help="output folder")
    p.add_argument("--seeds", type=int, help="training seeds per method (default 3, quick 1)")
    p.add_argument("--arena", action="append", choices=sorted(BUDGETS), help="default: both")
    p.add_argument("--method", action="append", choices=METHODS, help="default: all")
    p.add_argument("--max-steps", type=int, help="evaluation step cap (default 1000, quick 60)")
    p.add_argument("--no-ablation", action="store_true", help="skip the Fig. 4 ablation runs")
    p.add_argument("--render", metavar="RUNS_JSON", help="only draw the report again from a report's runs.json")
    p.set_defaults(func=cmd_report)


def _sb3_available() -> bool:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return False
    return True


def _commit(out: Path | None = None) -> str:
    """HEAD, "+dirty" if tracked files differ from it (the report's own outputs in `out` aside)."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
        spec = ["--", ".", f":(exclude){out.resolve()}"] if out is not None else []
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", *spec], capture_output=True,
                               text=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


class Runner:
    """Trains one method for one (arena, seed) and evaluates it; records wall times."""

    def __init__(self, work: Path, quick: bool, max_steps: int, log):
        self.work, self.quick, self.max_steps, self.log = work, quick, max_steps, log
        self.epochs = 2 if quick else 8

    def _eval(self, arena, method, checkpoint=None) -> dict:
        from server.eval_cli import run_eval

        return run_eval(arena, method, checkpoint, seeds=1, seed=EVAL_SEED, max_steps=self.max_steps, progress=False)

    def _navren(self, arena, d, seed, ne, no, depth, double=True, clip=True) -> Path:
        from server.train import train_session

        sid = self.sid(depth, double, clip)
        pretrain = ne if not self.quick else 8
        # Each run gets its own, fresh data folder: a replay store samples every session it holds,
        # and a session refuses an id that exists (an earlier report's).
        shutil.rmtree(d / sid, ignore_errors=True)
        # Lock-step: the same seed trains the same network, so the report can be reproduced.
        rc = train_session(arena, d / sid, sid, seed, ne, no, depth, progress=False, pretrain=pretrain,
                           double=double, clip=clip, lockstep=True)
        if rc:
            raise RuntimeError(f"training {sid} in {arena} (seed {seed}) failed with exit code {rc}")
        return d / sid / "sessions" / sid / "metrics.jsonl"

    @staticmethod
    def sid(depth: str, double: bool = True, clip: bool = True) -> str:
        return f"navren-{depth}" + ("" if (double, clip) == (True, True) else f"-d{int(double)}c{int(clip)}")

    def run(self, method: str, arena: str, seed: int, budget: tuple[int, int]) -> dict:
        ne, no = budget
        d = self.work / arena / f"seed{seed}"
        d.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        if method in ("sl", "reward-greedy"):
            ckpt = None
        elif method == "lrs":
            from server.baselines.lrs import train_lrs

            ckpt = str(d / "lrs")
            train_lrs(arena, ne, ckpt, epochs=self.epochs, seed=seed, progress=False)
        elif method == "ss":
            from server.baselines.ss import train_ss

            ckpt = str(d / "ss")
            train_ss(arena, ne + no, ckpt, epochs=self.epochs, seed=seed, progress=False)
        elif method == "sb3-dqn":
            from server.baselines.sb3_dqn import train_sb3

            ckpt = str(d / "sb3-dqn")
            train_sb3(arena, ne + no, ckpt, seed=seed, progress=False)
            ckpt += ".zip"
        else:
            depth = "oracle" if method == "navren-oracle" else "learned"
            self._navren(arena, d, seed, ne, no, depth)
            sid = self.sid(depth)
            ckpt = str(d / sid / "checkpoints" / sid / "learner")
        t_train = time.perf_counter() - t0
        r = self._eval(arena, "navren" if method.startswith("navren") else method, ckpt)
        r.update(method=method, train_seed=seed, train_s=round(t_train, 1),
                 eval_s=round(time.perf_counter() - t0 - t_train, 1))
        self.log(f"{arena} seed {seed} {method}: safe flight {r['safe_flight_mean']:.2f} m "
                 f"(train {t_train:.0f} s, eval {r['eval_s']:.0f} s)")
        return r


def run_report(out: Path, quick: bool = False, seeds: int | None = None, arenas=None, methods=None,
               max_steps: int | None = None, ablation: bool = True, progress: bool = True) -> dict:
    seeds = seeds or (1 if quick else 3)
    arenas = arenas or list(BUDGETS)
    requested = methods or METHODS
    skipped = ["sb3-dqn"] if "sb3-dqn" in requested and not _sb3_available() else []
    methods = [m for m in requested if m not in skipped]
    max_steps = max_steps or (30 if quick else 1000)
    out.mkdir(parents=True, exist_ok=True)
    work = out / ("work-quick" if quick else "work")
    lines: list[str] = []

    def log(msg: str) -> None:
        lines.append(msg)
        if progress:
            tqdm.write(msg)

    runner = Runner(work, quick, max_steps, log)
    t_start, commit = time.perf_counter(), _commit(out)  # the code the runs are made with
    jobs = [(a, s, m) for a in arenas for s in range(seeds) for m in methods]
    runs: dict[str, dict[str, list[dict]]] = {a: {m: [] for m in methods} for a in arenas}
    for arena, seed, method in tqdm(jobs, desc="report", unit="run", disable=not progress):
        budget = QUICK_BUDGET if quick else BUDGETS[arena]
        runs[arena][method].append(runner.run(method, arena, seed, budget))

    curves = {}
    if ablation and "navren" in methods:
        arena = arenas[0]
        budget = QUICK_BUDGET if quick else BUDGETS[arena]
        d = work / arena / "seed0"
        for name, (double, clip) in tqdm(ABLATIONS.items(), desc="Fig. 4 ablations", disable=not progress):
            t0 = time.perf_counter()
            main = d / "navren-learned" / "sessions" / "navren-learned" / "metrics.jsonl"
            metrics = main if (double, clip) == (True, True) else runner._navren(arena, d, 0, *budget, "learned",
                                                                                 double, clip)
            curves[name] = str(metrics.resolve().relative_to(out.resolve()))  # relative: the folder can move
            log(f"ablation {name} in {arena}: {time.perf_counter() - t0:.0f} s")

    wall = time.perf_counter() - t_start
    record = {"quick": quick, "seeds": seeds, "arenas": arenas, "methods": methods, "skipped": skipped,
              "budgets": {a: (QUICK_BUDGET if quick else BUDGETS[a]) for a in arenas}, "eval_seed": EVAL_SEED,
              "max_steps": max_steps, "stuck_after": 10, "lockstep": True, "commit": commit,
              "wall_s": round(wall, 1),
              "command": "navren " + " ".join(sys.argv[1:]), "machine": machine(), "log": lines,
              "curves": curves}
    write_json(out / "runs.json", {"settings": record, "runs": runs})
    return _render(out, runs, record)


def _render(out: Path, runs: dict, record: dict) -> dict:
    """Figures, results.json and REPORT.md from the runs (a report's, or one read back by --render)."""
    from server.report_figures import plot_convergence, plot_trajectories, write_markdown

    results = {a: {m: _aggregate(rs) for m, rs in ms.items() if rs} for a, ms in runs.items()}
    curves = {k: p for k, v in record.get("curves", {}).items() if (p := _curve_path(out, v))}
    figures = {}
    if curves:
        figures["fig4"] = str(plot_convergence(curves, out / "fig4-convergence.png", record["arenas"][0]))
    for a in record["arenas"]:
        panels = {LABELS[m]: {f"start {f['start']}": f["trajectory"] for f in rs[0]["per_start"]}
                  for m, rs in runs[a].items() if rs}
        figures[f"fig5-{a}"] = str(plot_trajectories(a, panels, out / f"fig5-{a}.png"))
    write_json(out / "results.json", results)
    write_markdown(out / "REPORT.md", results, runs, record, figures, curves, PAPER, LABELS)
    return {"results": results, "settings": record, "figures": figures}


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
                                   / "metrics.jsonl") for n, dc in ABLATIONS.items()}
    record["rendered"] = {"commit": _commit(out), "command": "navren " + " ".join(sys.argv[1:])}
    return _render(out, runs, record)


def _aggregate(rs: list[dict]) -> dict:
    import numpy as np

    sf = np.array([r["safe_flight_mean"] for r in rs])
    return {"safe_flight_mean": round(float(sf.mean()), 3), "safe_flight_std": round(float(sf.std()), 3),
            "total_mean": round(float(np.mean([r["total_mean"] for r in rs])), 3), "seeds": len(rs)}


def cmd_report(args) -> int:
    try:
        r = render_report(Path(args.render)) if args.render else run_report(
            Path(args.out), args.quick, args.seeds, args.arena, args.method, args.max_steps, not args.no_ablation)
    except (RuntimeError, ValueError) as e:
        print(f"navren report: {e}", file=sys.stderr)
        return 2
    print(json.dumps(r["results"], indent=1))
    where = Path(args.render).parent if args.render else Path(args.out)
    print(f"wrote {where / 'REPORT.md'}" + ("" if args.render else f" in {r['settings']['wall_s']:.0f} s"))
    return 0
