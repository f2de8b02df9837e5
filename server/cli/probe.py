"""`navren probe panel|vehicle|fresh`: one health check, exit 0 when healthy, 1 with the reason.

Compose healthchecks run these inside the containers (docker/ and compose.yaml); each
check is bounded by its own timeout so that a hung check reads as unhealthy, not as stuck.
"""

import json
import os
import re
import socket
import sys
import time
import urllib.error
import urllib.request


def add_probe_parser(sub) -> None:
    p = sub.add_parser("probe", help="health checks for containers (exit 0 when healthy)")
    psub = p.add_subparsers(dest="probe", required=True)
    b = psub.add_parser("panel", help="the panel answers GET /api/v1/health")
    b.add_argument("url", help="panel URL, e.g. http://127.0.0.1:8000")
    b.add_argument("--timeout", type=float, default=3.0)
    b.set_defaults(func=probe_panel)
    b = psub.add_parser("vehicle", help="the vehicle answers its info query on the bus")
    b.add_argument("vehicle", help="vehicle id; {hostname} stands for this host's name (as in navren sim --vehicle)")
    from protocol.bus import add_bus_args  # here: importing this module stays light

    add_bus_args(b)
    b.add_argument("--timeout", type=float, default=3.0)
    b.set_defaults(func=probe_vehicle)
    b = psub.add_parser("fresh", help="a heartbeat file was touched within --max-age seconds")
    b.add_argument("path")
    b.add_argument("--max-age", type=float, default=30.0)
    b.set_defaults(func=probe_fresh)


def _verdict(problem: str | None) -> int:
    if problem:
        print(f"navren probe: {problem}", file=sys.stderr)
        return 1
    return 0


def probe_panel(args) -> int:
    url = args.url.rstrip("/") + "/api/v1/health"
    try:
        with urllib.request.urlopen(url, timeout=args.timeout) as r:
            ok = json.loads(r.read()).get("ok") is True
    except (OSError, ValueError) as e:
        return _verdict(f"{url}: {e}")
    return _verdict(None if ok else f"{url} does not say ok")


def expand_hostname(template: str) -> str:
    # The same rule as the sim client's --vehicle (Docker sets HOSTNAME to the container's name).
    host = re.sub(r"[^A-Za-z0-9_.\-]", "-", os.environ.get("HOSTNAME") or socket.gethostname())
    return template.replace("{hostname}", host)


def probe_vehicle(args) -> int:
    import threading

    from protocol.bus import BusSettings, open_session
    from server.runtime.link import FlightError, query_info

    bus = BusSettings.from_cli(args)
    vid = expand_hostname(args.vehicle)
    result: list[str | None] = []

    def check() -> None:
        # A client waits for its router without end: the check runs on a thread we can abandon.
        with open_session(bus) as zs:
            try:
                info = query_info(zs, bus, vid, args.timeout)
                result.append(None if info.vehicle == vid else f"{vid} answered as {info.vehicle}")
            except FlightError as e:
                result.append(str(e))

    t = threading.Thread(target=check, daemon=True)
    t.start()
    t.join(args.timeout * 2 + 2.0)
    if not result:
        return _verdict(f"no answer from {vid} via {bus.router} within {args.timeout * 2 + 2.0:.0f} s")
    return _verdict(result[0])


def probe_fresh(args) -> int:
    try:
        age = time.time() - os.path.getmtime(args.path)
    except OSError as e:
        return _verdict(f"{args.path}: {e.strerror}")
    return _verdict(None if age <= args.max_age else f"{args.path} is {age:.0f} s old (max {args.max_age:.0f} s)")
