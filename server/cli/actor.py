"""`navren actor`: fly a group of vehicles for a learner's session, from another machine.

The learner is `navren train --actor-ids A,B,...`; this machine's router meshes with the learner's
(`navren router --connect`), and the vehicles are on this machine's bus. The actor waits for the
learner's weights (which bring the session's config), flies what it is granted and streams what it
stored (server/runtime/actor.py).
"""

import logging
import sys
import time

from protocol.bus import BusSettings, add_bus_args, open_session
from protocol.lifecycle import SAVE_GRACE_S, stop_on_signals
from server.defaults import SIM_DEPTH

log = logging.getLogger("navren.actor")


def run_actor(args) -> int:
    import threading

    from server.runtime.actor import Actor, apex_epsilon
    from server.runtime.fleet_hub import wait_weights
    from server.runtime.link import FlightError, VehicleLink, query_info, wait_for_vehicle

    bus = BusSettings.from_cli(args)
    if not 0 <= args.actor_index < max(1, args.actor_count):
        print(f"navren actor: --actor-index {args.actor_index} is not below --actor-count {args.actor_count}",
              file=sys.stderr)
        return 2
    eps = apex_epsilon(args.actor_index, args.actor_count) if args.exploration == "apex" else None
    stop = threading.Event()
    stop_on_signals(stop.set, SAVE_GRACE_S)
    with open_session(bus) as zs:
        t0 = time.monotonic()
        w = wait_weights(zs, bus, args.session, args.wait_s, stop)
        if w is None:
            print(f"navren actor: no learner of session {args.session!r} answered on {bus.router} within "
                  f"{args.wait_s:.0f} s (is `navren train --actor-ids ...{args.actor}...` running, and are the "
                  "routers meshed?)", file=sys.stderr)
            return 2
        log.info("actor %s: weights from the learner's queryable after %.2f s (learner run %s, %d updates)",
                 args.actor, time.monotonic() - t0, w.learner_run, w.updates)
        links = []
        try:
            for want in args.vehicle_ids:
                vid = wait_for_vehicle(zs, bus, want, args.wait_s, stop)
                links.append(VehicleLink(zs, bus, vid, args.session, need_depth=w.config.get("depth_estimator") in SIM_DEPTH,
                                         info=query_info(zs, bus, vid)))
            actor = Actor(links, w, args.data_dir, zs, bus, args.actor, seed=args.seed, epsilon=eps)
        except (FlightError, ValueError) as e:
            for link in links:
                link.close()
            print(f"navren actor: {e}", file=sys.stderr)
            return 2
        stop_on_signals(actor.stop, SAVE_GRACE_S)
        st = actor.run()
    print(f"navren actor {args.actor}: {st.steps} steps, {st.crashes} virtual crashes, {st.collisions} collisions "
          f"on {', '.join(args.vehicle_ids)}", file=sys.stderr)
    return 0


def add_actor_parser(sub):
    p = sub.add_parser("actor", help="fly vehicles for a learner's session on another machine (a fleet)")
    p.add_argument("--session", required=True, help="the learner's session id")
    p.add_argument("--actor", required=True, help="this actor's id (one of the learner's --actor-ids)")
    p.add_argument("--vehicle-ids", required=True, type=lambda v: [x for x in v.split(",") if x], metavar="A,B",
                   help="the vehicles on this machine's bus that this actor flies")
    p.add_argument("--exploration", choices=["paper", "apex"], default="paper",
                   help="paper: the session's ε schedule (default); apex: a fixed ε_i per actor (Ape-X)")
    p.add_argument("--actor-index", type=int, default=0, help="this actor's i of Ape-X's ε_i (default 0)")
    p.add_argument("--actor-count", type=int, default=1, help="the N of Ape-X's ε_i (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of this actor's exploration")
    p.add_argument("--data-dir", default="data", help="this actor's metrics go to DIR/actors/<actor>/")
    p.add_argument("--wait-s", type=float, default=60.0, help="how long to wait for the learner and the vehicles")
    add_bus_args(p)
    p.set_defaults(func=run_actor)
    return p
