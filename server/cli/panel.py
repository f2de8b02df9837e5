"""`navren panel`, `navren teleop` and `navren bench panel`: their options, registered by server/cli/main.py."""

import os

DEFAULT_PANEL = "http://127.0.0.1:8000"


def add_panel_parsers(sub, bsub) -> None:
    p = sub.add_parser("panel", help="the control panel: REST, live status, teleop, web page")
    p.add_argument("--host", help="bind address (default 127.0.0.1; anything else requires a bearer token)")
    p.add_argument("--port", type=int, help="port (default 8000)")
    p.add_argument("--token", help="bearer token for mutating calls (default NAVREN_PANEL_TOKEN, or generated)")
    p.add_argument("--data-dir", help="replay store, checkpoints and metrics (default data)")
    p.add_argument("--cors-origin", action="append", help="an origin allowed cross-origin (repeatable)")
    p.add_argument("--arena-dir", action="append", help="a folder of arena JSON files for the floor plan (repeatable)")
    from protocol.bus import add_bus_args  # here: importing this module stays light

    add_bus_args(p)
    p.set_defaults(func=cmd_panel)

    p = sub.add_parser("teleop", help="fly a panel session from the keyboard (a terminal, no X server)")
    p.add_argument("--session", required=True, help="session id")
    p.add_argument("--panel", default=os.environ.get("NAVREN_PANEL_URL", DEFAULT_PANEL),
                   help=f"panel URL (default NAVREN_PANEL_URL or {DEFAULT_PANEL})")
    p.add_argument("--token", default=os.environ.get("NAVREN_PANEL_TOKEN"), help="bearer token of an exposed panel")
    p.set_defaults(func=cmd_teleop)

    b = bsub.add_parser("panel", help="latency from a step on the server to its event in the browser")
    b.add_argument("--json", required=True, help="write the results here")
    b.add_argument("--arena", default="hallway")
    b.add_argument("--events", type=int, default=300, help="status events to time")
    b.add_argument("--chromium", help="chromium binary (default: found on PATH)")
    b.set_defaults(func=cmd_bench_panel)


def cmd_panel(args) -> int:
    from protocol.bus import BusSettings
    from server.panel.app import run_panel
    from server.panel.settings import PanelSettings

    over = {k: v for k, v in (("host", args.host), ("port", args.port), ("token", args.token),
                              ("data_dir", args.data_dir), ("cors_origins", args.cors_origin),
                              ("arena_dirs", args.arena_dir)) if v}
    bus = BusSettings.from_cli(args)
    return run_panel(PanelSettings(**over), bus)


def cmd_teleop(args) -> int:
    from server.panel.teleop_client import run_teleop

    return run_teleop(args.panel, args.session, args.token)


def cmd_bench_panel(args) -> int:
    from server.cli.bench_panel import bench_panel

    return bench_panel(args)
