"""`navren bench train`: the paper's hallway budget end to end, then greedy safe flight.

Trains one session (700 expert + 2300 online data points by default) over the bus, times
it, and flies the greedy policy from the 5 hallway starts beside the scripted expert, SL and
reward-greedy (the paper's one-step reward maximised by trying each action in the sim).
"""

import tempfile
import time
from pathlib import Path

from server.evaluation.greedy_flights import evaluate
from server.evaluation.benchio import machine, write_json
from server.cli.train import FLAGS, METHOD_FLAGS, TRUNK_FLAGS, add_method_options, add_trunk_options, config_option
from server.rl.method import REWARD_DEPARTURES

BENCH_FLAGS = ("expert", "online", "pretrain", "preset", "depth", "lr", "utd", "lockstep")


def add_bench_train_parser(bsub) -> None:
    b = bsub.add_parser("train", help="paper-budget training run, then greedy safe flight vs expert and SL")
    b.add_argument("--json", required=True)
    b.add_argument("--arena", default="hallway", help="default hallway; its budgets are the defaults")
    b.add_argument("--data-dir", help="default: a fresh temporary folder")
    b.add_argument("--seed", type=int, default=0)
    for field, flag in FLAGS:  # as `navren train` has them: defaults from the session config
        if flag in BENCH_FLAGS:
            config_option(b, field, flag)
    add_method_options(b)
    add_trunk_options(b)
    b.set_defaults(func=bench_train)


def bench_train(args) -> int:
    from server.runtime.policies import GreedyQ, RewardGreedy, ScriptedExpert, StraightLine
    from server.rl.learner import Learner
    from server.cli.train import train_session

    data_dir = Path(args.data_dir or tempfile.mkdtemp(prefix="navren-bench-train-"))
    t0 = time.perf_counter()
    over = {flag: getattr(args, flag) for _, flag in METHOD_FLAGS + TRUNK_FLAGS if getattr(args, flag) is not None}
    over.update({f: getattr(args, f) for f in ("pretrain", "preset", "lr", "utd", "lockstep", *REWARD_DEPARTURES)
                 if getattr(args, f) is not None})
    rc = train_session(args.arena, data_dir, "bench", args.seed, args.expert, args.online, args.depth, **over)
    wall = time.perf_counter() - t0
    if rc:
        return rc
    from server.rl.replay import open_store
    from server.runtime.session_config import SessionConfig

    with open_store(data_dir) as store:  # what the session was given, defaults filled in
        cfg = SessionConfig.model_validate(store.load_state("bench")["config"])
    learner = Learner.load(data_dir / "checkpoints" / "bench" / "learner")

    def expert(link):
        return ScriptedExpert(link.info.hfov_deg, link.info.vfov_deg)

    results = {name: evaluate(args.arena, make, seed=1000 + args.seed)
               for name, make in (("navren", lambda link: GreedyQ(learner)), ("expert", expert),
                                  ("sl", lambda link: StraightLine()), ("reward-greedy", RewardGreedy))}
    out = {"wall_s": round(wall, 1), "arena": args.arena, "budget": {"expert": cfg.n_expert, "online": cfg.n_online},
           "preset": cfg.preset, "method": cfg.method, "lockstep": cfg.lockstep,
           "safe_flight_m": {k: v["safe_flight_mean"] for k, v in results.items()},
           "per_start_m": {k: [f["distance_m"] for f in v["per_start"]] for k, v in results.items()},
           "end": {k: [f["end"] for f in v["per_start"]] for k, v in results.items()},
           "data_dir": str(data_dir), "machine": machine()}
    print(f"{'':14}{'safe flight m':>15}  per start")
    for k in results:
        print(f"{k:14}{out['safe_flight_m'][k]:>15.2f}  {out['per_start_m'][k]}")
    print(f"training wall time {wall:.0f} s ({cfg.n_expert} expert + {cfg.n_online} online, preset {cfg.preset})")
    write_json(args.json, out)
    return 0
