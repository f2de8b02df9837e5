"""`navren`: one entry point, one subcommand per job (docs/architecture.md, Layout)."""

import argparse
import json
import logging
import os
import sys
import threading
from pathlib import Path

from protocol.bus import BusSettings, add_bus_args
from protocol.lifecycle import stop_on_signals
from server.defaults import ESTIMATORS


def _stop_event() -> threading.Event:
    stop = threading.Event()
    stop_on_signals(stop.set)
    return stop


def cmd_router(args) -> int:
    from server.runtime.router import run_router

    bus = BusSettings(**({"prefix": args.prefix} if args.prefix else {}))
    vehicles = [v for v in (args.vehicles or "").split(",") if v]
    try:
        run_router([args.listen or bus.router], _stop_event(), Path(args.access) if args.access else None, bus.prefix,
                   vehicles, Path(args.config) if args.config else None,
                   [c for c in (args.connect or "").split(",") if c])
    except ValueError as e:
        print(f"navren router: {e}", file=sys.stderr)
        return 2
    return 0


def cmd_access(args) -> int:
    from server.access import write_router_config

    prefix = args.prefix or BusSettings().prefix
    out = write_router_config(Path(args.dir), prefix, [v for v in args.vehicles.split(",") if v], [args.listen],
                              args.dictionary_path)
    print(f"navren access: credentials and {out} written (users: server, sims"
          + "".join(f", vehicle-{v}" for v in args.vehicles.split(",") if v) + ")")
    return 0


def cmd_server(args) -> int:
    from protocol.bus import open_session
    from server.runtime.policy_flight import Flight, FlightError, query_info, wait_for_vehicle
    from server.runtime.settings import FlightSettings

    over = {k: v for k, v in (("vehicle", args.vehicle), ("policy", args.policy), ("checkpoint", args.checkpoint),
                              ("depth_estimator", args.depth), ("depth_model", args.depth_model),
                              ("flight_guard", args.guard), ("method", args.method)) if v}
    settings, bus = FlightSettings(**over), BusSettings.from_cli(args)
    stop = _stop_event()
    log = logging.getLogger("navren.server")
    with open_session(bus) as session:
        try:
            vid = wait_for_vehicle(session, bus, settings.vehicle, settings.vehicle_wait_s, stop)
            info = query_info(session, bus, vid)
            flight = Flight(session, bus, settings, vid, info)
        except (FlightError, ValueError, FileNotFoundError) as e:
            log.error("%s", e)
            return 1
        try:
            log.info("flying %s (%s, arena %s) with policy %s, depth estimator %s%s", vid, info.kind, info.arena,
                     settings.policy + (" behind the flight guard" if settings.flight_guard else ""), flight.depth.name,
                     " (camera-only)" if flight.depth.camera_only else "")
            stats = flight.run(args.steps, stop)
        except FlightError as e:
            log.error("%s", e)
            return 1
        summary = {"vehicle": vid, "arena": info.arena, "policy": settings.policy, "depth_estimator": flight.depth.name,
                   **stats.summary()}
        log.info(json.dumps({"event": "summary", **summary}))
        if args.summary_json:
            Path(args.summary_json).write_text(json.dumps(summary, indent=2))
        flight.close()
    return 0


def exec_sim(argv: list[str]) -> None:
    # The CLI starts clients as processes, never by importing them (docs/architecture.md, Layout).
    os.execv(sys.executable, [sys.executable, "-m", "sim_client", *argv])


# Drone verbs and the client module each one runs; their options are the module's own.
DRONE_VERBS = {("drone",): "drone_client", ("drone-emulator",): "drone_client.emulator",
               ("bench", "drone"): "drone_client.bench"}


def exec_drone(argv: list[str]) -> None:
    for verb, module in DRONE_VERBS.items():
        if tuple(argv[:len(verb)]) == verb:
            os.execv(sys.executable, [sys.executable, "-m", module, *argv[len(verb):]])


def cmd_up(args) -> int:
    from server.cli.up import run_up

    return run_up(args)


def cmd_bench(args) -> int:
    from server.cli.bench import bench_loop

    return bench_loop(args)


def build_parser() -> argparse.ArgumentParser:
    """Every verb, in `navren --help` order; each verb's module adds its own parser."""
    from server.cli.actor import add_actor_parser
    from server.cli.autotrain import add_autotrain_parser
    from server.cli.bench_fleet import add_bench_fleet_parser
    from server.cli.bench_learner import add_bench_learner_parser
    from server.cli.bench_replay import add_bench_replay_parser
    from server.cli.bench_train import add_bench_train_parser
    from server.cli.data import add_data_parser
    from server.cli.depth import add_depth_parser
    from server.cli.eval import add_eval_parser
    from server.cli.panel import add_panel_parsers
    from server.cli.probe import add_probe_parser
    from server.cli.train import add_train_parser
    from server.cli.trunk import add_trunk_parser
    from server.evaluation.report import add_report_parser

    ap = argparse.ArgumentParser(prog="navren", description="NAVREN-RL flight service")
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = ap.add_subparsers(dest="command", required=True)
    add_bus_verbs(sub)  # router, access, server, sim, drone, drone-emulator, up
    add_train_parser(sub)
    add_actor_parser(sub)
    bench = add_bench_parser(sub)
    add_panel_parsers(sub, bench)  # panel, teleop; bench panel
    add_bench_learner_parser(bench)
    add_bench_train_parser(bench)
    add_bench_fleet_parser(bench)
    add_bench_replay_parser(bench)
    add_depth_parser(sub, bench)  # depth; bench depth
    add_data_parser(sub)
    add_eval_parser(sub)  # eval, baseline
    add_report_parser(sub)
    add_autotrain_parser(sub)
    add_trunk_parser(sub)
    add_probe_parser(sub)
    return ap


def _depth_opts(p) -> None:
    p.add_argument("--depth", choices=ESTIMATORS, help="depth estimator for the reward")
    p.add_argument("--depth-model", help="depth checkpoint (learned), TorchScript file (file) or ONNX file (onnx)")


def add_bus_verbs(sub) -> None:
    """The verbs that run one part of the system on the bus, or all of them (`up`)."""
    p = sub.add_parser("router", help="run the Zenoh router (eclipse-zenoh, router mode)")
    p.add_argument("--listen", help="endpoint to listen on (default NAVREN_ROUTER or tcp/127.0.0.1:7447)")
    p.add_argument("--access", metavar="DIR", help="authentication and access control: credentials in DIR "
                   "(made on first use); clients then need NAVREN_USER and NAVREN_PASSWORD(_FILE)")
    p.add_argument("--vehicles", help="named vehicles with their own credentials, comma-separated (e.g. drone0)")
    p.add_argument("--prefix", help="key prefix the access rules cover (default NAVREN_PREFIX or navren)")
    p.add_argument("--config", help="a router.json5 from `navren access`: its authentication and access control")
    p.add_argument("--connect", metavar="ENDPOINTS", help="other routers to mesh with, comma-separated (a fleet "
                   "across machines: tcp/learner-host:7447)")
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("access", help="write credentials and a zenohd configuration with access control")
    p.add_argument("--dir", required=True, help="folder for the credentials and router.json5")
    p.add_argument("--vehicles", default="", help="named vehicles, comma-separated (the sims share one role)")
    p.add_argument("--listen", default="tcp/0.0.0.0:7447")
    p.add_argument("--prefix", help="key prefix (default NAVREN_PREFIX or navren)")
    p.add_argument("--dictionary-path", help="users.txt as the router will see it (another mount point)")
    p.set_defaults(func=cmd_access)

    p = sub.add_parser("server", help="fly a vehicle over the bus with a policy (sl, expert or navren)")
    add_bus_args(p)
    p.add_argument("--vehicle", help="vehicle id (default: the first one alive)")
    p.add_argument("--policy", choices=["expert", "sl", "navren"], help="flight policy (default expert)")
    p.add_argument("--checkpoint", help="learner checkpoint (without suffix) for --policy navren")
    p.add_argument("--method", choices=["paper", "navren"],
                   help="the method whose reward is logged and recovered by (default navren, as training)")
    p.add_argument("--guard", action="store_true", default=None,
                   help="behind the flight guard: actions whose depth window reads a virtual crash are masked")
    _depth_opts(p)
    p.add_argument("--steps", type=int, help="stop after N steps")
    p.add_argument("--summary-json", help="write the final summary here")
    p.set_defaults(func=cmd_server)

    # Its options are the sim client's own (navren sim --help lists them); main() hands them over.
    sub.add_parser("sim", help="run a sim vehicle (python -m sim_client)", add_help=False)
    sub.add_parser("drone", help="run an AR.Drone 2.0 vehicle (python -m drone_client --host ADDR)", add_help=False)
    sub.add_parser("drone-emulator", help="run an AR.Drone 2.0 emulator (python -m drone_client.emulator)",
                   add_help=False)

    p = sub.add_parser("up", help="router, server and sim on loopback, the expert flying (or the panel, which flies)")
    p.add_argument("--arena", default="hallway", help="arena name or JSON path")
    p.add_argument("--steps", type=int, help="exit after N steps with a summary")
    p.add_argument("--policy", choices=["expert", "sl", "navren"], help="what flies (default expert; not with the panel)")
    p.add_argument("--checkpoint", help="learner checkpoint for --policy navren (e.g. data/checkpoints/S/learner)")
    _depth_opts(p)
    p.add_argument("--router", default=None, help="router endpoint (default tcp/127.0.0.1:7447)")
    p.add_argument("--log-dir", default="data/logs", help="where the processes' logs go (navren train's too)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--panel-host", help="serve the control panel, bound here (default 127.0.0.1); it flies the vehicle")
    p.add_argument("--panel-port", type=int, help="serve the control panel on this port (default 8000); it flies the vehicle")
    p.set_defaults(func=cmd_up)


def add_bench_parser(sub):
    """`navren bench`: its sub-verbs, the loop's here; the others' in their modules. Returns them."""
    p = sub.add_parser("bench", help="benchmarks (print a table, write JSON)")
    bsub = p.add_subparsers(dest="bench", required=True)
    b = bsub.add_parser("loop", help="scripted-expert loop in process vs over the bus")
    b.add_argument("--json", required=True, help="write the results here")
    b.add_argument("--arena", default="hallway")
    b.add_argument("--steps", type=int, default=600)
    b.add_argument("--warmup", type=int, default=30)
    b.add_argument("--repeats", type=int, default=3, help="alternating in-process/bus runs")
    b.add_argument("--encoding", choices=["jpeg", "rgb8"], default="jpeg")
    b.set_defaults(func=cmd_bench)
    bsub.add_parser("drone", help="drone client vs emulator: frame latency, decode rate, link-loss landing",
                    add_help=False)
    return bsub


def main(argv=None) -> int:
    from server.runtime.threads import passive_openmp

    passive_openmp()  # before anything imports torch
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["sim"]:
        exec_sim(argv[1:])
    exec_drone(argv)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s", stream=sys.stderr)
    from server.runtime.procs import Terminated, interrupt_on_sigterm

    interrupt_on_sigterm()  # a verb that stops on SIGTERM in its own way sets its own handler
    try:
        return args.func(args) or 0
    except KeyboardInterrupt as e:  # its children are stopped by the `finally` it unwound through
        print(f"navren {argv[0] if argv else ''}: stopped", file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130


if __name__ == "__main__":
    sys.exit(main())
