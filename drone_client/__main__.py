"""`python -m drone_client --host ADDR`: one AR.Drone 2.0 on the bus."""

import argparse
import logging
import math
import sys
import threading

from drone_client.bridge import DroneBridge
from drone_client.drone import Drone, DroneError, Ports
from drone_client.primitives import PrimitiveSettings
from drone_client.safety import SafetySettings
from protocol.bus import BusSettings, add_bus_args
from protocol.codec import WIRE_JPEG_QUALITY
from protocol.lifecycle import LAND_GRACE_S, stop_on_signals


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m drone_client", description="AR.Drone 2.0 vehicle on the Zenoh bus")
    ap.add_argument("--host", default="192.168.1.1", help="the drone's address (default 192.168.1.1)")
    ap.add_argument("--at-port", type=int, default=5556)
    ap.add_argument("--navdata-port", type=int, default=5554)
    ap.add_argument("--video-port", type=int, default=5555)
    ap.add_argument("--vehicle", default="drone0", help="vehicle id on the bus")
    add_bus_args(ap)
    ap.add_argument("--width", type=int, default=640, help="published frame width (frames are resized)")
    ap.add_argument("--height", type=int, default=360, help="published frame height")
    ap.add_argument("--encoding", choices=["jpeg", "rgb8"], default="jpeg", help="frame encoding on the wire")
    ap.add_argument("--jpeg-quality", type=int, default=WIRE_JPEG_QUALITY)
    ap.add_argument("--no-auto-takeoff", action="store_true", help="a move while landed does not take off")
    safe = SafetySettings.model_fields  # the timers' defaults are the settings' own
    ap.add_argument("--hover-after-s", type=float, default=safe["hover_after_s"].default,
                    help="hover when no command came for this long (s)")
    ap.add_argument("--land-after-s", type=float, default=safe["land_after_s"].default,
                    help="land when no command came for this long (s)")
    ap.add_argument("--euler-max-deg", type=float, help="max tilt (control:euler_angle_max; the drone's default 12)")
    ap.add_argument("--control-yaw-deg", type=float, help="max yaw rate, deg/s (control:control_yaw; default 100)")
    ap.add_argument("--settle-s", type=float, default=PrimitiveSettings.model_fields["settle_s"].default,
                    help="hover this long after a move before the frame (s)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    bus = BusSettings.from_cli(args)
    try:
        prim = PrimitiveSettings(settle_s=args.settle_s)
        safety = SafetySettings(hover_after_s=args.hover_after_s, land_after_s=args.land_after_s)
    except ValueError as e:
        print(f"navren drone: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()
    stop_on_signals(stop.set, LAND_GRACE_S)
    drone = Drone(args.host, Ports(navdata=args.navdata_port, video=args.video_port, at=args.at_port))
    try:
        user = {}
        if args.euler_max_deg:
            user["control:euler_angle_max"] = f"{math.radians(args.euler_max_deg):.6f}"
        if args.control_yaw_deg:
            user["control:control_yaw"] = f"{math.radians(args.control_yaw_deg):.6f}"
        drone.start(user_config=user)
    except DroneError as e:
        logging.getLogger("navren.drone").error("%s", e)
        drone.close()
        return 1
    try:
        DroneBridge(drone, bus, args.vehicle, args.encoding, args.jpeg_quality, (args.width, args.height),
                    auto_takeoff=not args.no_auto_takeoff, primitives=prim, safety=safety).run(stop)
    finally:
        drone.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
