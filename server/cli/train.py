"""`navren train`: a headless NAVREN-RL training session on a sim vehicle.

It starts a router and a sim client as processes (unless `--attach` to a running bus),
then runs the session in this process, the server: progress bars, a JSONL metrics log,
checkpoints, and PNG learning curves at the end.
"""

import argparse
import json
import sys
import threading
from pathlib import Path

from protocol.bus import BusSettings, open_session
from protocol.lifecycle import SAVE_GRACE_S, stop_on_signals
from server.runtime.procs import endpoint_port, interrupt_on_sigterm, port_taken, spawn, stop_all, wait_port
from server.runtime.session_config import SessionConfig
from server.defaults import CHECKPOINT_EVERY, DEFAULT_BUDGET, ESTIMATORS, PRESETS


def add_train_parser(sub) -> argparse.ArgumentParser:
    from server.panel.settings import SHIPPED_ARENAS  # the sim's files, read as data

    shipped = ", ".join(sorted(f.stem for f in SHIPPED_ARENAS.glob("*.json")))
    p = sub.add_parser("train", help="train NAVREN-RL on a sim vehicle (expert, pretrain, online)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--arena", default="hallway", help=f"a shipped arena ({shipped}) or an arena JSON file")
    p.add_argument("--expert", type=int, default=DEFAULT_BUDGET[0], help="expert data points n_expert")
    p.add_argument("--online", type=int, default=DEFAULT_BUDGET[1], help="online data points")
    p.add_argument("--pretrain", type=int, help="pre-training updates m (default: n_expert)")
    p.add_argument("--preset", choices=PRESETS, default="cpu",
                   help="Q-network size: cpu (fits a CPU session) or paper (227x227, the paper's)")
    p.add_argument("--data-dir", default="data", help="replay store, checkpoints and metrics")
    p.add_argument("--session", default="train", help="session id")
    p.add_argument("--resume", action="store_true", help="continue the session from its last checkpoint")
    p.add_argument("--seed", type=int, default=0, help="seed of the learner, exploration and the sim's noise")
    p.add_argument("--depth", choices=ESTIMATORS, default="learned",
                   help="depth estimator for the reward")
    p.add_argument("--depth-model", help="depth checkpoint (learned) or TorchScript file (file)")
    add_method_options(p)
    p.add_argument("--lr", type=float, help="learning rate (default: the preset's)")
    add_trunk_options(p)
    p.add_argument("--learn-collisions", action="store_true",
                   help="store a physical collision as a crash transition (the paper does not)")
    p.add_argument("--lockstep", action="store_true",
                   help="wait for each data point's updates before acting: the same seed gives the same session")
    p.add_argument("--router", help="router endpoint (default tcp/127.0.0.1:7447)")
    p.add_argument("--prefix", help="key prefix")
    p.add_argument("--attach", action="store_true", help="use a running router and vehicle, start nothing")
    p.add_argument("--inprocess", action="store_true",
                   help="fly the sim in this process, no bus (the same session for a seed, without its cost)")
    p.add_argument("--vehicle", help="vehicle id (default: the first one alive)")
    p.add_argument("--checkpoint-every", type=int, default=CHECKPOINT_EVERY, help="data points between checkpoints")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (logs and the summary only)")
    p.add_argument("--eval-steps", type=int, default=300,
                   help="cap of the quick greedy evaluation at the end, per start (0: none)")
    p.set_defaults(func=run_train)
    return p


def add_method_options(p) -> None:
    from server.rl.method import DEFAULT_METHOD, METHODS

    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                   help="paper: the method as written; navren: plus the measured departures (server/rl/method.py)")
    p.add_argument("--gamma", type=float, help="discount (default: the method's)")
    p.add_argument("--turn-cost", type=float, help="scaled reward charged per turn (default: the method's)")
    p.add_argument("--crash-windows", choices=["centre", "all"],
                   help="the windows a virtual crash reads (default: the method's)")
    p.add_argument("--recover-forward", choices=["every", "crashing"],
                   help="recovery states labelled forward = crash (default: the method's)")
    p.add_argument("--expert-margin", type=float, help="DQfD margin on the expert's actions (default: the method's)")
    p.add_argument("--no-reversal", action=argparse.BooleanOptionalAction, default=None,
                   help="mask the turn straight back after a turn (default: the method's)")


def add_trunk_options(p) -> None:
    p.add_argument("--trunk", help="Q-network conv trunk: shipped, a path (navren trunk) or none (default: the preset's)")
    p.add_argument("--freeze-trunk", action=argparse.BooleanOptionalAction, default=None,
                   help="keep the conv trunk fixed during RL (default: the preset's)")
    p.add_argument("--frozen-convs", type=int, choices=range(6), metavar="K",
                   help="keep the first K conv layers fixed, train the rest (default: the preset's)")


# Long on purpose: the command's checks in the order a user meets them, then the run.
def run_train(args) -> int:
    bus = BusSettings.from_cli(args)
    data_dir = Path(args.data_dir)
    (data_dir / "logs").mkdir(parents=True, exist_ok=True)
    from server.rl.method import DEFAULT_METHOD, REWARD_DEPARTURES, reward_settings

    method = getattr(args, "method", None) or DEFAULT_METHOD
    reward = reward_settings(method, **{n: getattr(args, n, None) for n in REWARD_DEPARTURES})
    cfg = SessionConfig(session=args.session, preset=args.preset, n_expert=args.expert, n_online=args.online,
                        method=method, reward=reward,
                        recover_forward=getattr(args, "recover_forward", None),
                        expert_margin=getattr(args, "expert_margin", None),
                        no_reversal=getattr(args, "no_reversal", None),
                        m_pretrain=args.expert if args.pretrain is None else args.pretrain, seed=args.seed,
                        checkpoint_every=args.checkpoint_every, gamma=args.gamma, lr=args.lr,
                        depth_estimator=args.depth, depth_model=args.depth_model,
                        double=getattr(args, "double", None), clip=getattr(args, "clip", None),
                        trunk=getattr(args, "trunk", None), freeze_trunk=getattr(args, "freeze_trunk", None),
                        frozen_convs=getattr(args, "frozen_convs", None),
                        learn_collisions=getattr(args, "learn_collisions", False),
                        lockstep=getattr(args, "lockstep", False),
                        **({"utd": args.utd} if getattr(args, "utd", None) else {}))
    if getattr(args, "resume", False):
        try:
            cfg = _stored_config(args, cfg, data_dir)
        except ValueError as e:
            print(f"navren train: {e}", file=sys.stderr)
            return 2
    if not args.attach and (bad := _arena_problem(args.arena)):
        print(f"navren train: {bad}", file=sys.stderr)
        return 2
    if not args.attach and not getattr(args, "inprocess", False) and (taken := port_taken(bus.router)):
        print(f"navren train: {taken}", file=sys.stderr)
        return 2
    from server.cli.train_progress import plan

    inprocess = getattr(args, "inprocess", False)
    if inprocess and (clash := [f for f, v in (("--attach", args.attach), ("--router", args.router),
                                               ("--prefix", args.prefix), ("--vehicle", args.vehicle)) if v]):
        print(f"navren train: --inprocess flies no bus: drop {', '.join(clash)}", file=sys.stderr)
        return 2
    print(plan(cfg, args.arena, data_dir, getattr(args, "resume", False)), file=sys.stderr, flush=True)
    interrupt_on_sigterm()  # until the session takes SIGTERM as its stop
    if inprocess:
        return _train_inprocess(cfg, args, data_dir)
    procs = []
    try:
        if not args.attach:
            host, port = endpoint_port(bus.router)
            procs.append(spawn("server", "router", "--listen", bus.router, log_path=data_dir / "logs" / "router.log"))
            try:
                wait_port(host, port, proc=procs[0])
            except RuntimeError as e:  # it could not bind, or died
                print(f"navren train: {_child_failure(procs[0]) if procs[0].poll() is not None else e}",
                      file=sys.stderr)
                return 2
            procs.append(spawn("sim_client", "--arena", str(args.arena), "--router", bus.router, "--prefix", bus.prefix,
                               "--seed", str(args.seed), log_path=data_dir / "logs" / "sim.log"))
        return _train(bus, cfg, args, data_dir, procs)
    finally:
        stop_all(procs)


def _arena_problem(arena: str) -> str | None:
    """Why the sim would refuse `arena`, found before starting it (the sim's files, read as data)."""
    from server.panel.settings import SHIPPED_ARENAS

    p = Path(arena)
    if p.suffix == ".json" or p.exists():
        return None if p.is_file() else f"no such arena file {arena}"
    if (SHIPPED_ARENAS / f"{arena}.json").is_file():
        return None
    names = sorted(f.stem for f in SHIPPED_ARENAS.glob("*.json"))
    return f"unknown arena {arena!r}: not a file, and not one of {names}"


def _watch_children(procs, stop: threading.Event) -> list:
    """Sets `stop` as soon as a child (router, sim) exits; returns the list it fills with them."""
    dead: list = []

    def run():
        while not stop.wait(0.2):
            if gone := [p for p in procs if p.poll() is not None]:
                dead.extend(gone)
                stop.set()
                return
    threading.Thread(target=run, daemon=True).start()
    return dead


def _child_failure(proc) -> str:
    log = getattr(proc, "log_path", None)
    tail = Path(log).read_text(errors="replace").splitlines()[-8:] if log and Path(log).is_file() else []
    name = "the router" if proc.args[3:4] == ["router"] else "the sim" if proc.args[2] == "sim_client" else proc.args[2]
    return (f"{name} exited with code {proc.returncode} before the session started"
            + (f"; the end of {log}:\n  " + "\n  ".join(tail) if tail else ""))


# SessionConfig fields a `navren train` flag sets: (field, flag). A resume keeps the stored values.
FLAGS = [("n_expert", "expert"), ("n_online", "online"), ("m_pretrain", "pretrain"), ("preset", "preset"),
         ("seed", "seed"), ("depth_estimator", "depth"), ("depth_model", "depth_model"), ("lr", "lr"),
         ("checkpoint_every", "checkpoint_every"), ("learn_collisions", "learn_collisions"),
         ("lockstep", "lockstep"), ("method", "method"), ("gamma", "gamma"), ("recover_forward", "recover_forward"),
         ("expert_margin", "expert_margin"), ("no_reversal", "no_reversal"), ("double", "double"), ("clip", "clip"),
         ("utd", "utd"), ("trunk", "trunk"), ("freeze_trunk", "freeze_trunk"), ("frozen_convs", "frozen_convs")]


def _stored_config(args, cfg: SessionConfig, data_dir: Path) -> SessionConfig:
    """The config a resumed session was made with. A flag given now that disagrees with it is refused,
    naming both values: a resume that silently changed the budgets would not be the same session."""
    from server.rl.replay import open_store
    from server.rl.method import REWARD_DEPARTURES as REWARD_FIELDS  # reward departures: flags of their own

    if not (data_dir / "replay.sqlite").is_file():
        raise ValueError(f"nothing to resume: no replay store in {data_dir}")
    with open_store(data_dir) as store:
        raw = store.load_state(cfg.session)
    if raw is None:
        raise ValueError(f"no session {cfg.session!r} to resume in {data_dir}")
    stored = SessionConfig.model_validate(raw["config"])
    given = _given_flags()
    def value(c: SessionConfig, field: str):
        return getattr(c.reward, field) if field in REWARD_FIELDS else getattr(c, field)

    conflicts = [f"--{flag.replace('_', '-')} {getattr(args, flag)} (stored: {value(stored, field)})"
                 for field, flag in FLAGS + [(f, f) for f in REWARD_FIELDS]
                 if flag in given and value(cfg, field) != value(stored, field)]
    arena = raw.get("arena")
    if arena and not args.attach and "arena" not in given:  # the sim this command starts flies the session's arena
        from server.panel.settings import SHIPPED_ARENAS  # the sim's files, read as data (no client import)

        if not (SHIPPED_ARENAS / f"{arena}.json").is_file():
            raise ValueError(f"session {cfg.session!r} flew arena {arena!r}, which is not shipped: pass --arena PATH")
        args.arena = arena
    if conflicts:
        raise ValueError(f"session {cfg.session!r} was made with other settings: {'; '.join(conflicts)}. "
                         "Resume without those flags, or train a new --session")
    return stored


def _given_flags() -> set[str]:
    """The train options on this command line (argparse alone cannot tell a default from a value given)."""
    train = add_train_parser(argparse.ArgumentParser().add_subparsers())
    words = {w.split("=", 1)[0] for w in sys.argv[1:] if w.startswith("--")}
    return {a.dest for a in train._actions if words & set(a.option_strings)}


def train_session(arena: str, data_dir: str | Path, session: str, seed: int = 0, expert: int = 700,
                  online: int = 2300, depth: str = "learned", progress: bool = True, **over) -> int:
    """One headless session on its own router and sim (a free loopback port); the checkpoint
    lands in data_dir/checkpoints/<session>/learner. `over`: pretrain, preset, method, gamma, turn_cost,
    crash_windows, recover_forward, expert_margin, no_reversal, lr, double, clip, utd, trunk, freeze_trunk, lockstep,
    learn_collisions, inprocess (no router or sim process: the same session for a seed)."""
    from server.runtime.procs import free_port

    inprocess = over.pop("inprocess", False)
    args = argparse.Namespace(arena=arena, expert=expert, online=online, pretrain=over.pop("pretrain", None),
                              preset=over.pop("preset", "cpu"), data_dir=str(data_dir), session=session,
                              resume=False, seed=seed, router=None if inprocess else f"tcp/127.0.0.1:{free_port()}",
                              prefix=None if inprocess else f"t{seed}",
                              attach=False, vehicle=None, checkpoint_every=500, no_progress=not progress,
                              depth=depth, depth_model=over.pop("depth_model", None), gamma=over.pop("gamma", None),
                              lr=over.pop("lr", None), double=over.pop("double", None), clip=over.pop("clip", None),
                              utd=over.pop("utd", None), trunk=over.pop("trunk", None),
                              freeze_trunk=over.pop("freeze_trunk", None),
                              frozen_convs=over.pop("frozen_convs", None), lockstep=over.pop("lockstep", False),
                              method=over.pop("method", None), turn_cost=over.pop("turn_cost", None),
                              crash_windows=over.pop("crash_windows", None),
                              recover_forward=over.pop("recover_forward", None),
                              expert_margin=over.pop("expert_margin", None),
                              no_reversal=over.pop("no_reversal", None),
                              learn_collisions=over.pop("learn_collisions", False), inprocess=inprocess)
    if over:
        raise ValueError(f"unknown training options {sorted(over)}")
    return run_train(args)


def _train(bus: BusSettings, cfg, args, data_dir: Path, procs=()) -> int:
    from server.runtime.link import FlightError, query_info, wait_for_vehicle
    from server.runtime.session import TrainingSession, bus_link

    with open_session(bus) as zs:
        stop = threading.Event()
        dead = _watch_children(procs, stop)
        try:
            vid = wait_for_vehicle(zs, bus, args.vehicle, 60.0, stop)
            info = query_info(zs, bus, vid)
            ts = TrainingSession(bus_link(zs, bus, cfg, vid, info), cfg, data_dir, resume=args.resume)
        except (FlightError, ValueError) as e:
            print(f"navren train: {_child_failure(dead[0]) if dead else e}", file=sys.stderr)
            return 2
        stop.set()  # the watcher's job ends here: the session watches its vehicle itself
        return _run_session(ts, cfg, args, data_dir)


def _train_inprocess(cfg, args, data_dir: Path) -> int:
    """The sim in this process (server/runtime/sim_link.py), seeded as `navren sim --seed` would be."""
    from server.runtime.session import TrainingSession
    from server.runtime.sim_link import SimLink

    link = SimLink(str(args.arena), seed=args.seed)
    try:
        ts = TrainingSession(link, cfg, data_dir, resume=args.resume)
    except ValueError as e:
        print(f"navren train: {e}", file=sys.stderr)
        return 2
    return _run_session(ts, cfg, args, data_dir)


def _run_session(ts, cfg, args, data_dir: Path) -> int:
    from server.runtime.curves import plot_curves
    from server.cli.train_progress import PhaseBars, next_steps, outcome

    stop_on_signals(ts.stop, SAVE_GRACE_S)
    bars = PhaseBars(ts, enabled=not args.no_progress).start()
    try:
        st = ts.run()
    finally:
        bars.close()
    arena = ts.info.arena
    sdir = data_dir / "sessions" / cfg.session
    png = plot_curves(sdir / "metrics.jsonl", sdir / "curves.png", f"{cfg.session} ({arena})")
    ended = outcome(st, cfg, ts.stop_event.is_set())
    summary = {"session": cfg.session, "arena": arena, "phase": st.phase, "outcome": ended,
               "expert": st.n_expert_done, "online": st.n_online_done, "episodes": st.episode, "crashes": st.crashes,
               "collisions": st.collisions, "updates": ts.learner.updates, "checkpoint": str(ts.ckpt),
               "curves": str(png)}
    eval_steps = 0 if args.attach else getattr(args, "eval_steps", 0)  # attached: not our sim's arena to fly
    if eval_steps and ended == "finished":
        summary["quick_eval"] = _quick_eval(args.arena, ts.ckpt, eval_steps, not args.no_progress)
    print(f"navren train: {ended}: {st.n_expert_done} expert + {st.n_online_done} online steps, "
          f"{ts.learner.updates} updates, {st.crashes} virtual crashes, {st.collisions} collisions", file=sys.stderr)
    if q := summary.get("quick_eval"):
        print(f"  greedy safe flight {q['safe_flight_mean']:.1f} ± {q['safe_flight_std']:.1f} m from the arena's "
              f"{q['flights']} starts ({eval_steps}-step cap)", file=sys.stderr)
    print(f"  checkpoint {ts.ckpt}.*, curves {png}", file=sys.stderr)
    print("  next:\n    " + "\n    ".join(next_steps(arena if args.attach else args.arena, ts.ckpt)),
          file=sys.stderr)
    print(json.dumps(summary))
    return 0


def _quick_eval(arena: str, ckpt, max_steps: int, progress: bool) -> dict:
    """The final checkpoint's greedy safe flight from each of the arena's starts (in process)."""
    from server.evaluation.flights import run_eval

    r = run_eval(arena, "navren", str(ckpt), seeds=1, max_steps=max_steps, progress=progress)
    return {k: r[k] for k in ("safe_flight_mean", "safe_flight_std", "total_mean", "flights", "max_steps")}
