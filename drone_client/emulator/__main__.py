"""`python -m drone_client.emulator --host ADDR`: an AR.Drone 2.0 on the network."""

import argparse
import logging
import sys
import threading

from drone_client.emulator.flight import EmulatedDrone
from drone_client.emulator.server import Emulator, EmulatorPorts
from protocol.lifecycle import stop_on_signals, wait_for_stop


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m drone_client.emulator",
                                 description="AR.Drone 2.0 emulator: AT, navdata and H.264 video on the drone's ports")
    ap.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    ap.add_argument("--navdata-port", type=int, default=5554)
    ap.add_argument("--video-port", type=int, default=5555)
    ap.add_argument("--at-port", type=int, default=5556)
    ap.add_argument("--battery", type=float, default=100.0, help="battery at start, %%")
    ap.add_argument("--drain", type=float, default=8.0, help="battery drain in flight, %% per minute")
    ap.add_argument("--takeoff-s", type=float, default=1.5, help="how long a takeoff takes")
    ap.add_argument("--pave-header", type=int, choices=[64, 68], default=64, help="PaVE header size")
    ap.add_argument("--stamp", action="store_true",
                    help="paint each frame's capture time into its bottom rows (for latency benchmarks)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    stop = threading.Event()
    stop_on_signals(stop.set)
    drone = EmulatedDrone(battery_pct=args.battery, drain_pct_per_min=args.drain, takeoff_s=args.takeoff_s)
    try:
        emu = Emulator(args.host, EmulatorPorts(args.navdata_port, args.video_port, args.at_port), drone,
                       stamp=args.stamp, header_size=args.pave_header).start()
    except OSError as e:
        print(f"navren drone-emulator: cannot bind {args.host}: {e}", file=sys.stderr)
        return 2
    wait_for_stop(stop)
    emu.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
