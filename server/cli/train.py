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
from types import UnionType
from typing import Literal, Union, get_args, get_origin

from protocol.bus import BusSettings, open_session
from protocol.lifecycle import SAVE_GRACE_S, stop_on_signals
from server.runtime.procs import endpoint_port, interrupt_on_sigterm, port_taken, spawn, stop_all, wait_port
from server.runtime.session_config import SessionConfig


# SessionConfig fields a `navren train` flag sets: (field, flag). Each flag's type, choices and help come from
# the field, and its default is None: unset, the config's own default holds (one place for each).
FLAGS = [("session", "session"), ("n_expert", "expert"), ("n_online", "online"), ("m_pretrain", "pretrain"),
         ("expert_from", "expert_from"), ("preset", "preset"), ("device", "device"), ("seed", "seed"),
         ("depth_estimator", "depth"), ("depth_model", "depth_model"), ("lr", "lr"), ("utd", "utd"),
         ("b_eps", "b_eps"), ("checkpoint_every", "checkpoint_every"), ("max_recover_steps", "max_recover_steps"),
         ("d_recover", "d_recover"), ("online_capacity", "online_capacity"), ("learn_collisions", "learn_collisions"),
         ("lockstep", "lockstep"), ("arenas", "arenas")]
METHOD_FLAGS = [("method", "method"), ("gamma", "gamma"), ("recover_forward", "recover_forward"),
                ("expert_margin", "expert_margin"), ("no_reversal", "no_reversal"), ("frame_stack", "frame_stack")]
TRUNK_FLAGS = [("trunk", "trunk"), ("freeze_trunk", "freeze_trunk"), ("frozen_convs", "frozen_convs")]
ABLATION_FIELDS = ("double", "clip", "target_net")
ALIASES = {"utd": ("--replay-ratio",)}  # the name fleets know it by (Ape-X, SB3's gradient_steps/train_freq)
DEFAULT_ARENA = "hallway"  # the report's Fig. 4 variants: set by code, not flags


def config_option(p, field: str, flag: str, model=SessionConfig, help: str | None = None) -> None:
    """`--flag` for a config field: its type, choices and help from the field; default None (unset)."""
    f = model.model_fields[field]
    t = next(a for a in (get_args(f.annotation) if get_origin(f.annotation) in (Union, UnionType) else
                         (f.annotation,)) if a is not type(None))
    kw: dict = {}
    if get_origin(t) is Literal:
        kw = {"choices": get_args(t), "type": type(get_args(t)[0])}
    elif t is bool:
        kw = {"action": argparse.BooleanOptionalAction}
    elif get_origin(t) is list:
        kw = {"type": lambda v: [x for x in v.split(",") if x], "metavar": "A,B"}
    else:
        kw = {"type": t}
    default = f.get_default(call_default_factory=True)
    shown = "" if help or default in (None, [], False) else f" (default {default})"
    p.add_argument(f"--{flag.replace('_', '-')}", *ALIASES.get(flag, ()), dest=flag, default=None,
                   help=(help or f.description or field) + shown, **kw)


def add_train_parser(sub) -> argparse.ArgumentParser:
    from server.panel.settings import SHIPPED_ARENAS  # the sim's files, read as data

    shipped = ", ".join(sorted(f.stem for f in SHIPPED_ARENAS.glob("*.json")))
    p = sub.add_parser("train", help="train NAVREN-RL on a sim vehicle (expert, pretrain, online)")
    p.add_argument("--arena", help=f"a shipped arena ({shipped}) or an arena JSON file (default {DEFAULT_ARENA}; "
                                   "a resume: the session's); its budgets are the defaults. A fleet: A,B,... "
                                   "(vehicle i flies the i-th, round the list; the budgets are the first's)")
    p.add_argument("--vehicles", type=int, default=1,
                   help="sims to fly, each at its own start and seed, all feeding the one replay (default 1)")
    p.add_argument("--vehicle-ids", type=lambda v: [x for x in v.split(",") if x], metavar="A,B",
                   help="the vehicles on the bus to fly as one fleet (with --attach)")
    p.add_argument("--actor-ids", type=lambda v: [x for x in v.split(",") if x], metavar="A,B",
                   help="learn from these actors (`navren actor`, on this bus or a meshed router) instead of "
                        "flying vehicles here")
    p.add_argument("--weights-every", type=int, default=50,
                   help="with --actor-ids: publish the weights every K updates (default 50)")
    for field, flag in FLAGS:
        config_option(p, field, flag)
    add_method_options(p)
    add_trunk_options(p)
    p.add_argument("--data-dir", default="data", help="replay store, checkpoints and metrics (default data)")
    p.add_argument("--resume", action="store_true", help="continue the session from its last checkpoint")
    p.add_argument("--router", help="router endpoint (default tcp/127.0.0.1:7447)")
    p.add_argument("--prefix", help="key prefix")
    p.add_argument("--attach", action="store_true", help="use a running router and vehicle, start nothing")
    p.add_argument("--inprocess", action="store_true",
                   help="fly the sim in this process, no bus (the same session for a seed, without its cost)")
    p.add_argument("--vehicle", help="vehicle id (default: the first one alive)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (logs and the summary only)")
    p.add_argument("--eval-steps", type=int, default=300,
                   help="cap of the quick greedy evaluation at the end, per start (0: none; default 300)")
    p.set_defaults(func=run_train)
    return p


def add_method_options(p) -> None:
    from server.rl.method import REWARD_DEPARTURES
    from server.rl.reward import RewardSettings

    for field, flag in METHOD_FLAGS:
        config_option(p, field, flag)
    for name in REWARD_DEPARTURES:  # reward departures: RewardSettings fields, the method's when unset
        config_option(p, name, name, model=RewardSettings, help=f"{name.replace('_', ' ')} (default: the method's)")


def add_trunk_options(p) -> None:
    for field, flag in TRUNK_FLAGS:
        config_option(p, field, flag)


def config_from_args(args) -> SessionConfig:
    """The session a command line asks for: the flags given, every other field the config's default."""
    from server.rl.method import DEFAULT_METHOD, REWARD_DEPARTURES, reward_settings

    values = {field: getattr(args, flag, None) for field, flag in FLAGS + METHOD_FLAGS + TRUNK_FLAGS}
    values.update({f: getattr(args, f, None) for f in ABLATION_FIELDS})
    method = values["method"] or DEFAULT_METHOD
    values["reward"] = reward_settings(method, **{n: getattr(args, n, None) for n in REWARD_DEPARTURES})
    return SessionConfig(arena=None if getattr(args, "attach", False) else str(args.arena or DEFAULT_ARENA), **values)


# Long on purpose: the command's checks in the order a user meets them, then the run.
def run_train(args) -> int:
    bus = BusSettings.from_cli(args)
    data_dir = Path(args.data_dir)
    (data_dir / "logs").mkdir(parents=True, exist_ok=True)
    try:
        cfg = config_from_args(args)
    except ValueError as e:
        print(f"navren train: {e}", file=sys.stderr)
        return 2
    if getattr(args, "resume", False):
        try:
            cfg = _stored_config(args, cfg, data_dir)
        except ValueError as e:
            print(f"navren train: {e}", file=sys.stderr)
            return 2
    args.arena = args.arena or DEFAULT_ARENA
    if bad := _fleet_problem(args):
        print(f"navren train: {bad}", file=sys.stderr)
        return 2
    if not args.attach and (bad := next(filter(None, map(_arena_problem, _arenas(args))), None)):
        print(f"navren train: {bad}", file=sys.stderr)
        return 2
    if not args.attach and not getattr(args, "inprocess", False) and (taken := port_taken(bus.router)):
        print(f"navren train: {taken}", file=sys.stderr)
        return 2
    from server.cli.train_progress import plan

    inprocess = getattr(args, "inprocess", False)
    if inprocess and (clash := [f for f, v in (("--attach", args.attach), ("--router", args.router),
                                               ("--prefix", args.prefix), ("--vehicle", args.vehicle),
                                               ("--vehicle-ids", args.vehicle_ids)) if v]):
        print(f"navren train: --inprocess flies no bus: drop {', '.join(clash)}", file=sys.stderr)
        return 2
    print(plan(cfg, args.arena, data_dir, getattr(args, "resume", False), _fleet_size(args)), file=sys.stderr,
          flush=True)
    interrupt_on_sigterm()  # until the session takes SIGTERM as its stop
    if inprocess:
        return _train_inprocess(cfg, args, data_dir)
    procs = []
    try:
        if getattr(args, "actor_ids", None):
            if not args.attach:  # the actors' routers mesh with this one
                host, port = endpoint_port(bus.router)
                procs.append(spawn("server", "router", "--listen", bus.router, log_path=data_dir / "logs" / "router.log"))
                wait_port(host, port, proc=procs[0])
            return _train(bus, cfg, args, data_dir, procs)
        if not args.attach:
            host, port = endpoint_port(bus.router)
            procs.append(spawn("server", "router", "--listen", bus.router, log_path=data_dir / "logs" / "router.log"))
            try:
                wait_port(host, port, proc=procs[0])
            except RuntimeError as e:  # it could not bind, or died
                print(f"navren train: {_child_failure(procs[0]) if procs[0].poll() is not None else e}",
                      file=sys.stderr)
                return 2
            for i, (vid, arena, start) in enumerate(_sims(args)):  # one sim: as it always was (sim0, seed, start 0)
                procs.append(spawn("sim_client", "--arena", arena, "--router", bus.router, "--prefix", bus.prefix,
                                   "--vehicle", vid, "--seed", str(cfg.seed + i), "--start", str(start),
                                   log_path=data_dir / "logs" / ("sim.log" if i == 0 else f"{vid}.log")))
        return _train(bus, cfg, args, data_dir, procs)
    finally:
        stop_all(procs)


def _arenas(args) -> list[str]:
    return [a for a in str(args.arena).split(",") if a]


def _fleet_size(args) -> int:
    return len(args.vehicle_ids) if getattr(args, "vehicle_ids", None) else getattr(args, "vehicles", 1)


def _sims(args) -> list[tuple[str, str, int]]:
    """(vehicle id, arena, start) of each sim this command flies: vehicle i in the i-th arena (round the
    list), at its i-th start (round the arena's starts)."""
    arenas = _arenas(args)
    sims = [(f"sim{i}", arenas[i % len(arenas)]) for i in range(_fleet_size(args))]
    return [(vid, arena, i % _starts(arena) if i else 0) for i, (vid, arena) in enumerate(sims)]


def _starts(arena: str) -> int:
    from server.panel.settings import SHIPPED_ARENAS  # the sim's files, read as data

    p = Path(arena) if Path(arena).suffix == ".json" or Path(arena).exists() else SHIPPED_ARENAS / f"{arena}.json"
    try:
        return max(1, len(json.loads(p.read_text())["starts"]))
    except (OSError, ValueError, KeyError, TypeError):
        return 1  # the sim names what is wrong with the file when it loads it


def _fleet_problem(args) -> str | None:
    n, ids = getattr(args, "vehicles", 1), getattr(args, "vehicle_ids", None)
    if n < 1:
        return f"--vehicles must be at least 1, got {n}"
    if ids and n != 1:
        return "--vehicles starts sims, --vehicle-ids names vehicles on the bus: give one of them"
    if ids and not args.attach:
        return "--vehicle-ids flies vehicles already on the bus: add --attach"
    if ids and args.vehicle:
        return "--vehicle names one vehicle, --vehicle-ids a fleet: give one of them"
    if ids and len(set(ids)) != len(ids):
        return f"--vehicle-ids names a vehicle twice: {ids}"
    if getattr(args, "actor_ids", None) and (ids or n != 1 or args.vehicle or getattr(args, "inprocess", False)):
        return "--actor-ids learns from actors' vehicles: drop --vehicles, --vehicle-ids, --vehicle and --inprocess"
    if len(_arenas(args)) > 1 and args.attach:
        return "--arena A,B sets the arenas of the sims this command starts; with --attach they are the vehicles'"
    return None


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
    def value(c: SessionConfig, field: str):
        return getattr(c.reward, field) if field in REWARD_FIELDS else getattr(c, field)

    conflicts = [f"--{flag.replace('_', '-')} {getattr(args, flag)} (stored: {value(stored, field)})"
                 for field, flag in FLAGS + METHOD_FLAGS + TRUNK_FLAGS + [(f, f) for f in REWARD_FIELDS]
                 if getattr(args, flag, None) is not None and value(cfg, field) != value(stored, field)]
    arena = raw.get("arena")
    if arena and not args.attach and args.arena is None:  # the sim this command starts flies the session's arena
        from server.panel.settings import SHIPPED_ARENAS  # the sim's files, read as data (no client import)

        if not (SHIPPED_ARENAS / f"{arena}.json").is_file():
            raise ValueError(f"session {cfg.session!r} flew arena {arena!r}, which is not shipped: pass --arena PATH")
        args.arena = arena
    if conflicts:
        raise ValueError(f"session {cfg.session!r} was made with other settings: {'; '.join(conflicts)}. "
                         "Resume without those flags, or train a new --session")
    return stored


def train_session(arena: str, data_dir: str | Path, session: str, seed: int = 0, expert: int | None = None,
                  online: int | None = None, depth: str | None = None, progress: bool = True, **over) -> int:
    """One headless session on its own router and sim (a free loopback port), parsed as `navren train`
    parses its command line; the checkpoint lands in data_dir/checkpoints/<session>/learner. `over`: any
    other train flag by its name (pretrain, method, gamma, lockstep, ...), the report's ablation fields
    (double, clip, target_net), and inprocess (no router or sim process: the same session for a seed)."""
    from server.runtime.procs import free_port

    args = add_train_parser(argparse.ArgumentParser().add_subparsers()).parse_args(
        ["--arena", str(arena), "--data-dir", str(data_dir), "--session", session, "--seed", str(seed),
         "--eval-steps", "0", *(["--no-progress"] if not progress else [])])
    known = set(vars(args)) | set(ABLATION_FIELDS)
    if unknown := sorted(set(over) - known):
        raise ValueError(f"unknown training options {unknown}")
    vars(args).update(expert=expert, online=online, depth=depth, **over)
    if not args.inprocess:
        args.router, args.prefix = f"tcp/127.0.0.1:{free_port()}", f"t{seed}"
    return run_train(args)


def _train(bus: BusSettings, cfg, args, data_dir: Path, procs=()) -> int:
    from server.runtime.link import FlightError
    from server.runtime.session import TrainingSession

    with open_session(bus) as zs:
        stop = threading.Event()
        dead = _watch_children(procs, stop)
        try:
            if getattr(args, "actor_ids", None):
                from server.runtime.fleet_hub import FleetHub

                hub = FleetHub(zs, bus, cfg.session, args.actor_ids, args.weights_every)
                ts = TrainingSession([], cfg, data_dir, resume=args.resume, hub=hub)
            else:
                ts = TrainingSession(_bus_links(zs, bus, cfg, args, stop), cfg, data_dir, resume=args.resume)
        except (FlightError, ValueError) as e:
            print(f"navren train: {_child_failure(dead[0]) if dead else e}", file=sys.stderr)
            return 2
        stop.set()  # the watcher's job ends here: the session watches its vehicle itself
        return _run_session(ts, cfg, args, data_dir)


def _bus_links(zs, bus: BusSettings, cfg, args, stop: threading.Event) -> list:
    """A link to each vehicle the session flies, once it is alive (the ones made are closed if one is not)."""
    from server.runtime.link import query_info, wait_for_vehicle
    from server.runtime.session import bus_link

    wanted = args.vehicle_ids or ([vid for vid, _, _ in _sims(args)] if not args.attach else [args.vehicle])
    links = []
    try:
        for want in wanted:
            vid = wait_for_vehicle(zs, bus, want, 60.0, stop)
            links.append(bus_link(zs, bus, cfg, vid, query_info(zs, bus, vid)))
    except BaseException:
        for link in links:
            link.close()
        raise
    return links


def _train_inprocess(cfg, args, data_dir: Path) -> int:
    """The sim in this process (server/runtime/sim_link.py), seeded as `navren sim --seed` would be."""
    from server.runtime.session import TrainingSession
    from server.runtime.sim_link import SimLink

    links = [SimLink(arena, seed=cfg.seed + i, start=start, vehicle=vid)
             for i, (vid, arena, start) in enumerate(_sims(args))]
    try:
        ts = TrainingSession(links, cfg, data_dir, resume=args.resume)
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
    arena = ts.info.arena if ts.info else "the actors' arenas"
    sdir = data_dir / "sessions" / cfg.session
    png = plot_curves(sdir / "metrics.jsonl", sdir / "curves.png", f"{cfg.session} ({arena})")
    ended = outcome(st, cfg, ts.stop_event.is_set())
    summary = {"session": cfg.session, "arena": arena, "phase": st.phase, "outcome": ended,
               "expert": st.n_expert_done, "online": st.n_online_done, "episodes": st.episode, "crashes": st.crashes,
               "collisions": st.collisions, "updates": ts.learner.updates, "checkpoint": str(ts.ckpt),
               "curves": str(png)}
    # Attached, or learning from actors: not this command's sim to fly.
    eval_steps = 0 if args.attach or getattr(args, "actor_ids", None) else getattr(args, "eval_steps", 0)
    if eval_steps and ended == "finished":
        summary["quick_eval"] = _quick_eval(_arenas(args)[0], ts.ckpt, eval_steps, not args.no_progress)
    print(f"navren train: {ended}: {st.n_expert_done} expert + {st.n_online_done} online steps, "
          f"{ts.learner.updates} updates, {st.crashes} virtual crashes, {st.collisions} collisions", file=sys.stderr)
    if q := summary.get("quick_eval"):
        print(f"  greedy safe flight {q['safe_flight_mean']:.1f} ± {q['safe_flight_std']:.1f} m from the arena's "
              f"{q['flights']} starts ({eval_steps}-step cap)", file=sys.stderr)
    print(f"  checkpoint {ts.ckpt}.*, curves {png}", file=sys.stderr)
    print("  next:\n    " + "\n    ".join(next_steps(arena if args.attach else _arenas(args)[0], ts.ckpt)),
          file=sys.stderr)
    print(json.dumps(summary))
    return 0


def _quick_eval(arena: str, ckpt, max_steps: int, progress: bool) -> dict:
    """The final checkpoint's greedy safe flight from each of the arena's starts (in process)."""
    from server.evaluation.eval_runs import run_eval

    r = run_eval(arena, "navren", str(ckpt), seeds=1, max_steps=max_steps, progress=progress)
    return {k: r[k] for k in ("safe_flight_mean", "safe_flight_std", "total_mean", "flights", "max_steps")}
