"""`navren bench train`: the paper's hallway budget end to end, then greedy safe flight.

Trains one session (700 expert + 2300 online data points by default) over the bus, times
it, and flies the greedy policy from the 5 hallway starts beside the scripted expert, SL and
reward-greedy (the paper's one-step reward maximised by trying each action in the sim).
"""

import tempfile
import time
from pathlib import Path

from server.evaluation.evaluate import evaluate
from server.evaluation.benchio import machine, write_json
from server.cli.train import add_method_options, add_trunk_options
from server.defaults import DEFAULT_BUDGET, PRESETS


def add_bench_train_parser(bsub) -> None:
    b = bsub.add_parser("train", help="paper-budget training run, then greedy safe flight vs expert and SL")
    b.add_argument("--json", required=True)
    b.add_argument("--arena", default="hallway")
    b.add_argument("--expert", type=int, default=700)
    b.add_argument("--online", type=int, default=DEFAULT_BUDGET[1])
    b.add_argument("--preset", choices=PRESETS, default="cpu")
    b.add_argument("--data-dir", help="default: a fresh temporary folder")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--pretrain", type=int, help="pre-training updates m (default: n_expert)")
    add_method_options(b)
    b.add_argument("--depth", choices=["oracle", "learned"], default="learned")
    b.add_argument("--lr", type=float)
    b.add_argument("--utd", type=float, help="learner updates per online data point (default 1, the paper's)")
    b.add_argument("--lockstep", action="store_true", help="train in lock-step: the same seed gives the same network")
    add_trunk_options(b)
    b.set_defaults(func=bench_train)


def bench_train(args) -> int:
    from server.runtime.policies import GreedyQ, RewardGreedy, ScriptedExpert, StraightLine
    from server.rl.learner import Learner
    from server.cli.train import train_session

    data_dir = Path(args.data_dir or tempfile.mkdtemp(prefix="navren-bench-train-"))
    t0 = time.perf_counter()
    rc = train_session(args.arena, data_dir, "bench", args.seed, args.expert, args.online, args.depth,
                       pretrain=args.pretrain, preset=args.preset, method=args.method, gamma=args.gamma,
                       turn_cost=args.turn_cost, crash_windows=args.crash_windows,
                       recover_forward=args.recover_forward, expert_margin=args.expert_margin,
                       no_reversal=args.no_reversal, lr=args.lr, utd=args.utd,
                       trunk=args.trunk, freeze_trunk=args.freeze_trunk,
                       frozen_convs=args.frozen_convs, lockstep=args.lockstep)
    wall = time.perf_counter() - t0
    if rc:
        return rc
    learner = Learner.load(data_dir / "checkpoints" / "bench" / "learner")

    def expert(link):
        return ScriptedExpert(link.info.hfov_deg, link.info.vfov_deg)

    results = {name: evaluate(args.arena, make, seed=1000 + args.seed)
               for name, make in (("navren", lambda link: GreedyQ(learner)), ("expert", expert),
                                  ("sl", lambda link: StraightLine()), ("reward-greedy", RewardGreedy))}
    out = {"wall_s": round(wall, 1), "arena": args.arena, "budget": {"expert": args.expert, "online": args.online},
           "preset": args.preset, "method": args.method, "lockstep": args.lockstep,
           "safe_flight_m": {k: v["safe_flight_mean"] for k, v in results.items()},
           "per_start_m": {k: [f["distance_m"] for f in v["per_start"]] for k, v in results.items()},
           "end": {k: [f["end"] for f in v["per_start"]] for k, v in results.items()},
           "data_dir": str(data_dir), "machine": machine()}
    print(f"{'':14}{'safe flight m':>15}  per start")
    for k in results:
        print(f"{k:14}{out['safe_flight_m'][k]:>15.2f}  {out['per_start_m'][k]}")
    print(f"training wall time {wall:.0f} s ({args.expert} expert + {args.online} online, preset {args.preset})")
    write_json(args.json, out)
    return 0
