"""Evaluation runs as the CLI, the panel and the report ask for them: a method's greedy flights
from every start of an arena and from seeded random free poses, in process or over a bus of their
own (server/evaluation/greedy_flights.py)."""

from contextlib import closing, contextmanager
from pathlib import Path

from protocol.codec import WIRE_JPEG_QUALITY
from server.defaults import EVAL_SEED, MAX_STEPS, STUCK_AFTER


@contextmanager
def bus_link(arena: str, seed: int = 0, frame_encoding: str = "jpeg"):
    """A router and a sim client on a free loopback port, and a VehicleLink to the vehicle."""
    import tempfile
    import uuid

    from protocol.bus import BusSettings, open_session
    from server.evaluation.greedy_flights import FRAME_ENCODINGS
    from server.runtime.link import VehicleLink, wait_for_vehicle
    from server.runtime.procs import endpoint_port, free_port, spawn, stop_all, wait_port

    if frame_encoding not in FRAME_ENCODINGS:
        raise ValueError(f"frame encoding {frame_encoding!r}: choose one of {', '.join(FRAME_ENCODINGS)}")
    bus = BusSettings(router=f"tcp/127.0.0.1:{free_port()}", prefix="eval")
    logs = Path(tempfile.mkdtemp(prefix="navren-eval-"))
    procs = [spawn("server", "router", "--listen", bus.router, log_path=logs / "router.log")]
    try:
        wait_port(*endpoint_port(bus.router), proc=procs[0])
        procs.append(spawn("sim_client", "--arena", arena, "--router", bus.router, "--prefix", bus.prefix,
                           "--encoding", frame_encoding, "--jpeg-quality", str(WIRE_JPEG_QUALITY),
                           "--stay-on-collision", "--seed", str(seed), log_path=logs / "sim.log"))
        with open_session(bus) as zs:
            link = VehicleLink(zs, bus, wait_for_vehicle(zs, bus, None, 60.0), f"eval-{uuid.uuid4().hex[:8]}")
            try:
                yield link
            finally:
                link.close()
    finally:
        stop_all(procs)


def run_eval(arena: str, method: str, checkpoint: str | None = None, seeds: int = 1, seed: int = EVAL_SEED,
             max_steps: int = MAX_STEPS, stuck_after: int = STUCK_AFTER, bus: bool = False, progress: bool = True,
             guard: bool = False, depth: str = "learned", depth_model: str | None = None,
             random_poses: int = 0, frame_encoding: str = "jpeg") -> dict:
    """`random_poses`: free poses flown beside the starts per repeat (0: the starts alone, as a training
    summary flies them; `navren eval` and the report fly RANDOM_POSES)."""
    from tqdm import tqdm

    from server.evaluation.greedy_flights import eval_link, evaluate_link, flight_plan
    from server.evaluation.methods import policy_factory

    make = policy_factory(method, checkpoint, guard, depth, depth_model)
    link_cm = bus_link(arena, frame_encoding=frame_encoding) if bus else closing(eval_link(arena, None, frame_encoding))
    with link_cm as link:
        total = len(flight_plan(link.info.starts, random_poses, seeds, seed))
        bar = tqdm(total=total, desc=f"eval {method} {Path(arena).stem}", unit="flight", disable=not progress,
                   leave=False)
        try:
            r = evaluate_link(link, make, seeds, seed, max_steps, stuck_after, progress=lambda f: bar.update(1),
                              random_poses=random_poses)
        finally:
            bar.close()
    return {"arena": Path(arena).stem, "method": method, "checkpoint": checkpoint, "link": "bus" if bus else "env",
            "max_steps": max_steps, "stuck_after": stuck_after, "seed": seed, "frame_encoding": frame_encoding,
            **({"guard": depth} if guard else {}), **r}
