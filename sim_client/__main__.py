"""`python -m sim_client --arena NAME|PATH`: one sim vehicle on the bus."""

import argparse
import logging
import os
import re
import socket
import sys
import threading

from protocol.bus import BusSettings, add_bus_args
from protocol.codec import WIRE_JPEG_QUALITY
from protocol.lifecycle import stop_on_signals
from sim_client.arena import ArenaError, arena_names, load_arena


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="navren sim", description="pybullet sim vehicle on the Zenoh bus",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--arena", default="hallway",
                    help=f"a shipped arena ({', '.join(arena_names())}) or an arena JSON file")
    ap.add_argument("--vehicle", default="sim0",
                    help="vehicle id on the bus; {hostname} stands for this host's name (distinct per container)")
    add_bus_args(ap)
    ap.add_argument("--width", type=int, help="camera width (default 160)")
    ap.add_argument("--height", type=int, help="camera height (default 90)")
    ap.add_argument("--encoding", choices=["jpeg", "rgb8"], default="jpeg", help="frame encoding on the wire")
    ap.add_argument("--jpeg-quality", type=int, default=WIRE_JPEG_QUALITY)
    ap.add_argument("--seed", type=int, default=0, help="seed of the primitives' noise and the start choice")
    ap.add_argument("--start", type=int, default=0, help="arena start index to begin at")
    ap.add_argument("--no-noise", action="store_true", help="exact kinematics")
    ap.add_argument("--randomize-colors", action="store_true", help="new colours every episode")
    ap.add_argument("--no-depth", action="store_true", help="do not send the evaluation-only depth part")
    ap.add_argument("--stay-on-collision", action="store_true",
                    help="stay in contact after a collision instead of restarting at the next start")
    return ap


def vehicle_id(template: str) -> str:
    """`sim-{hostname}` -> `sim-3f2a9c1b7d20`: each replica of a scaled compose service has its own hostname."""
    host = re.sub(r"[^A-Za-z0-9_.\-]", "-", os.environ.get("HOSTNAME") or socket.gethostname())
    vid = template.replace("{hostname}", host)
    if not re.fullmatch(r"[A-Za-z0-9_.\-]{1,64}", vid):
        raise ValueError(f"vehicle id {vid!r}: use 1-64 letters, digits, '_', '.' or '-'")
    return vid


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    # pybullet prints its banner on import: only once there is something to run.
    from sim_client.bridge import SimBridge
    from sim_client.world import SimSettings, World

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    bus = BusSettings.from_cli(args)
    overrides = {k: v for k, v in (("width", args.width), ("height", args.height)) if v}
    if args.no_noise:
        overrides.update(noise_dist_m=0.0, noise_yaw_deg=0.0, noise_drift_m=0.0)
    if args.randomize_colors:
        overrides["randomize_colors"] = True
    try:
        vid = vehicle_id(args.vehicle)
        world = World(load_arena(args.arena), SimSettings(**overrides), seed=args.seed)
        world.reset(start=args.start)
    except (ArenaError, ValueError) as e:
        print(f"navren sim: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()
    stop_on_signals(stop.set)
    SimBridge(world, bus, vid, args.encoding, args.jpeg_quality, send_depth=not args.no_depth,
              reset_on_collision=not args.stay_on_collision).run(stop)
    world.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
