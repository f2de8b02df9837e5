"""`navren bench fleet`: one session's throughput against the number of vehicles feeding it.

For each N: a router and N sim processes on loopback, and one free-running session (the default:
the learner overlaps acting) on the learned depth, in a temporary folder. Its online phase is timed:
data points/s, learner updates/s, the replay ratio reached (updates per data point), each vehicle's
step period (one command to the next) at p50 and p99, and where the acting thread's time goes
(choosing the action, depth, waiting on the vehicles, waiting on the learner to keep the replay
ratio, the rest: storing and bookkeeping) beside the
learner thread's ms per update. Each N is measured again with its vehicles behind a second router, meshed with the learner's,
flown by an actor process (`via`). `learner_bound_ratio` is the wall time of a paper-budget run (3000 data
points) at this rate over 3000 × the learner's ms per update: near 1 the learner is the bound, above 1
acting is. A second table gives the per-frame cost of batched inference (depth, Q) against N on real
renders (server/runtime/fleet.py).
"""

import argparse
import logging
import statistics
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from protocol import Action
from protocol.bus import BusSettings, open_session
from server.evaluation.benchio import machine, write_json
from server.runtime.procs import free_port, spawn, stop_all, wait_port

PAPER_BUDGET = 3000  # data points of a paper-budget session (n_expert + n_online, Table I)


class Timers:
    """Seconds spent in wrapped methods, by name (instrumentation of the real objects, nothing replaced)."""

    def __init__(self):
        self.total: dict[str, float] = defaultdict(float)
        self.count: dict[str, int] = defaultdict(int)
        self.lock = threading.Lock()

    def wrap(self, obj, method: str, name: str, on_call=None) -> None:
        fn = getattr(obj, method)

        def timed(*a, **kw):
            if on_call is not None:
                on_call()
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                with self.lock:
                    self.total[name] += time.perf_counter() - t0
                    self.count[name] += 1
        setattr(obj, method, timed)

    def reset(self) -> None:
        with self.lock:
            self.total.clear()
            self.count.clear()


def _pct(xs: list[float], q: float) -> float | None:
    return round(float(np.percentile(xs, q)), 1) if xs else None


def run_fleet(n: int, online_per_vehicle: int, expert: int, depth: str, seed: int, work: Path,
              utd: float = 1.0) -> dict:
    """One session of `n` sims over the bus; its online phase measured."""
    from server.runtime.session import TrainingSession, bus_link
    from server.runtime.link import query_info, wait_for_vehicle
    from server.runtime.session_config import SessionConfig

    port = free_port()
    bus = BusSettings(router=f"tcp/127.0.0.1:{port}", prefix=f"fleet{n}")
    logs = work / f"logs-{n}"
    logs.mkdir(parents=True, exist_ok=True)
    procs = [spawn("server", "router", "--listen", bus.router, log_path=logs / "router.log")]
    try:
        wait_port("127.0.0.1", port, proc=procs[0])
        for i in range(n):
            procs.append(spawn("sim_client", "--arena", "hallway", "--router", bus.router, "--prefix", bus.prefix,
                               "--vehicle", f"sim{i}", "--seed", str(seed + i), "--start", str(i % 2),
                               log_path=logs / f"sim{i}.log"))
        cfg = SessionConfig(session=f"fleet{n}", arena="hallway", n_expert=expert, m_pretrain=expert,
                            n_online=online_per_vehicle * n, depth_estimator=depth, device="cpu",
                            checkpoint_every=10**6, seed=seed, utd=utd)
        with open_session(bus) as zs:
            links = []
            for i in range(n):
                vid = wait_for_vehicle(zs, bus, f"sim{i}", 60.0)
                links.append(bus_link(zs, bus, cfg, vid, query_info(zs, bus, vid)))
            ts = TrainingSession(links, cfg, work / f"data-{n}")
            return _measure(ts, n)
    finally:
        stop_all(procs)


def run_actor_fleet(n: int, online_per_vehicle: int, expert: int, depth: str, seed: int, work: Path,
                    utd: float = 1.0) -> dict:
    """The same session with its vehicles behind a second router: an actor process flies them and the
    learner (here) stores its batches (docs/architecture.md, "A fleet across machines")."""
    import json

    from server.runtime.fleet_hub import FleetHub
    from server.runtime.session import TrainingSession
    from server.runtime.session_config import SessionConfig

    (pa, pb), sid = (free_port(), free_port()), f"actor{n}"
    a, b = f"tcp/127.0.0.1:{pa}", f"tcp/127.0.0.1:{pb}"
    logs = work / f"logs-actor-{n}"
    logs.mkdir(parents=True, exist_ok=True)
    procs = [spawn("server", "router", "--listen", a, log_path=logs / "routerA.log")]
    try:
        wait_port("127.0.0.1", pa, proc=procs[0])
        procs.append(spawn("server", "router", "--listen", b, "--connect", a, log_path=logs / "routerB.log"))
        wait_port("127.0.0.1", pb, proc=procs[1])
        for i in range(n):
            procs.append(spawn("sim_client", "--arena", "hallway", "--router", b, "--prefix", "fleetA",
                               "--vehicle", f"sim{i}", "--seed", str(seed + i), "--start", str(i % 2),
                               log_path=logs / f"sim{i}.log"))
        cfg = SessionConfig(session=sid, arena="hallway", n_expert=expert, m_pretrain=expert,
                            n_online=online_per_vehicle * n, depth_estimator=depth, device="cpu",
                            checkpoint_every=10**6, seed=seed, utd=utd)
        bus = BusSettings(router=a, prefix="fleetA")
        with open_session(bus) as zs:
            ts = TrainingSession([], cfg, work / f"data-actor-{n}", hub=FleetHub(zs, bus, sid, ["a1"]))
            procs.append(spawn("server", "actor", "--session", sid, "--actor", "a1", "--vehicle-ids",
                               ",".join(f"sim{i}" for i in range(n)), "--router", b, "--prefix", "fleetA",
                               "--data-dir", str(work / f"act-{n}"), log_path=logs / "actor.log"))
            timers, mark = Timers(), {}
            timers.wrap(ts.learner, "update", "learner")

            def on_record(s, rec):
                if rec.get("event") == "batch" and rec.get("phase") == "online" and "t0" not in mark:
                    timers.reset()
                    mark.update(t0=time.perf_counter(), points=s.state.n_online_done, updates=s.learner.updates)
            ts.on_record = on_record
            st = ts.run()
        wall = time.perf_counter() - mark["t0"]
    finally:
        stop_all(procs)
    points, updates = st.n_online_done - mark["points"], ts.learner.updates - mark["updates"]
    ms_update = 1e3 * timers.total["learner"] / max(1, timers.count["learner"])
    steps = [json.loads(x) for x in (work / f"act-{n}" / "actors" / "a1" / "metrics.jsonl").read_text().splitlines()]
    periods = defaultdict(list)
    for v in {r["vehicle"] for r in steps if r.get("event") == "step"}:
        ts_ = [r["t"] for r in steps if r.get("event") == "step" and r.get("vehicle") == v and r["phase"] == "online"]
        periods[v] = [1e3 * (y - x) for x, y in zip(ts_, ts_[1:])]
    all_periods = [p for ps in periods.values() for p in ps]
    return {"vehicles": n, "via": "an actor behind a second router", "replay_ratio_set": utd,
            "data_points_per_s": round(points / wall, 3),
            "updates_per_s": round(updates / wall, 3), "replay_ratio": round(updates / max(1, points), 3),
            "learner_bound_ratio": round((wall / max(1, points)) / (ms_update / 1e3), 2) if ms_update else None,
            "ms_per_update": round(ms_update, 1), "online_points": points, "wall_s": round(wall, 1),
            "step_period_ms": {"p50": _pct(all_periods, 50), "p99": _pct(all_periods, 99),
                               "per_vehicle_p50": {v: _pct(ps, 50) for v, ps in sorted(periods.items())}},
            "depth_estimator": depth, "crashes": st.crashes, "collisions": st.collisions}


def _measure(ts, n: int) -> dict:
    timers, periods = Timers(), defaultdict(list)
    last_send: dict[str, float] = {}
    mark: dict = {}

    def sent(vid: str):
        def on_call():
            now = time.perf_counter()
            if "t0" in mark and vid in last_send:
                periods[vid].append(1e3 * (now - last_send[vid]))
            last_send[vid] = now
        return on_call

    timers.wrap(ts.learner, "q_values", "choose")
    timers.wrap(ts.learner, "update", "learner")
    timers.wrap(ts.worker, "wait_until", "learner_wait")  # acting held back by the replay ratio
    for est in {id(run.stepper.depth): run.stepper.depth for run in ts.runs}.values():
        timers.wrap(est, "estimate", "depth")
        if getattr(est, "estimate_many", None) is not None:
            timers.wrap(est, "estimate_many", "depth")
    for run in ts.runs:
        timers.wrap(run.stepper, "send", "send", on_call=sent(run.vid))
        timers.wrap(run.stepper, "receive", "vehicles")

    def on_step(s):
        if s.state.phase == "online" and "t0" not in mark:
            timers.reset()
            mark.update(t0=time.perf_counter(), points=s.state.n_online_done, updates=s.learner.updates)
    ts.on_step = on_step
    st = ts.run()
    wall = time.perf_counter() - mark["t0"]
    points, updates = st.n_online_done - mark["points"], ts.learner.updates - mark["updates"]
    t = timers.total
    acting = {k: round(t.get(k, 0.0), 2) for k in ("choose", "depth", "vehicles", "learner_wait")}
    acting["other"] = round(max(0.0, wall - sum(acting.values()) - t.get("send", 0.0)), 2)
    ms_update = 1e3 * t["learner"] / max(1, timers.count["learner"])
    per_point_s = wall / max(1, points)
    all_periods = [p for ps in periods.values() for p in ps]
    return {"vehicles": n, "replay_ratio_set": ts.cfg.utd, "data_points_per_s": round(points / wall, 3),
            "updates_per_s": round(updates / wall, 3),
            "replay_ratio": round(updates / max(1, points), 3),
            "learner_bound_ratio": round(per_point_s / (ms_update / 1e3), 2) if ms_update else None,
            "ms_per_update": round(ms_update, 1), "online_points": points, "wall_s": round(wall, 1),
            "step_period_ms": {"p50": _pct(all_periods, 50), "p99": _pct(all_periods, 99),
                               "per_vehicle_p50": {v: _pct(ps, 50) for v, ps in sorted(periods.items())}},
            "acting_s": acting, "learner_busy_s": round(t.get("learner", 0.0), 2),
            "depth_estimator": ts.depth.name, "crashes": st.crashes, "collisions": st.collisions}


def inference_costs(sizes: list[int], reps: int = 20) -> list[dict]:
    """ms per frame of depth (the shipped estimator: ONNX twin per frame, and one torch batch) and of Q
    (cpu preset, one batch) for N real renders at once."""
    from server.depth.estimator import make_estimator
    from server.rl.learner import PRESETS, Learner
    from server.runtime.sim_link import SimLink

    link = SimLink("hallway", seed=0)
    moves = ("forward", "left", "forward", "right", "forward", "left", "left", "forward")
    frames = [link.request(Action(a)).frame for a in moves]
    link.close()
    depth, learner = make_estimator("learned"), Learner(PRESETS["cpu"], device="cpu")
    out = []
    for n in sizes:
        fs = [frames[i % len(frames)] for i in range(n)]
        twin = depth.twin
        row = {"vehicles": n, "depth_onnx_each_ms": _per_frame(lambda fs=fs: [depth.estimate(f) for f in fs], n, reps)}
        depth.twin = None  # the same network on torch, all frames in one batch
        row["depth_torch_batch_ms"] = _per_frame(lambda fs=fs: depth.estimate_many(fs), n, reps)
        depth.twin = twin
        batch = np.stack(fs)
        row["q_batch_ms"] = _per_frame(lambda b=batch: learner.q_values(b), n, reps)
        row["q_each_ms"] = _per_frame(lambda fs=fs: [learner.q_values(f) for f in fs], n, reps)
        out.append(row)
    return out


def _per_frame(fn, n: int, reps: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return round(1e3 * (time.perf_counter() - t0) / reps / n, 2)


def bench_fleet(args) -> int:
    logging.basicConfig(level=logging.WARNING)
    sizes = sorted({int(x) for x in args.vehicles.split(",") if x.strip()})
    if not sizes or sizes[0] < 1:
        print(f"navren bench fleet: --vehicles takes counts >= 1, got {args.vehicles!r}", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="navren-fleet-") as tmp:
        for n in sizes:
            print(f"bench fleet: {n} vehicle(s) ...", file=sys.stderr, flush=True)
            rows.append(run_fleet(n, args.online, args.expert, args.depth, args.seed, Path(tmp), args.replay_ratio))
        actor_rows = [run_actor_fleet(n, args.online, args.expert, args.depth, args.seed, Path(tmp), args.replay_ratio)
                      for n in (sizes if args.actor else [])]
    inference = inference_costs(sizes)
    for r, inf in zip(rows, inference):
        r.update(inference_ms_per_frame=inf, machine=machine())
    for r, a in zip(rows, actor_rows):  # one row per N: the actor's measurement of the same N inside it
        r["actor"] = a
    _print(rows, actor_rows)
    write_json(args.json, rows)
    return 0


def _print(rows: list[dict], actor_rows: list[dict]) -> None:
    print(f"fleet: one session, N sims over a loopback router, {rows[0]['depth_estimator']} depth, replay ratio "
          f"{rows[0]['replay_ratio_set']:g}; {machine()}")
    print(f"{'N':>3}{'points/s':>10}{'updates/s':>11}{'ratio':>7}{'period p50/p99 ms':>19}{'learner-bound':>15}"
          f"{'ms/update':>11}  acting s (choose/depth/vehicles/learner wait/other)")
    for r in rows:
        a, p = r["acting_s"], r["step_period_ms"]
        period = f"{p['p50']}/{p['p99']}"
        print(f"{r['vehicles']:>3}{r['data_points_per_s']:>10.2f}{r['updates_per_s']:>11.2f}{r['replay_ratio']:>7.2f}"
              f"{period:>19}{r['learner_bound_ratio']:>15.2f}{r['ms_per_update']:>11.1f}  "
              f"{a['choose']}/{a['depth']}/{a['vehicles']}/{a['learner_wait']}/{a['other']}")
    print(f"\n{'N':>3}  ms per frame: depth ONNX each / depth torch batch / Q batch / Q each")
    for r in rows:
        i = r["inference_ms_per_frame"]
        print(f"{r['vehicles']:>3}  {i['depth_onnx_each_ms']} / {i['depth_torch_batch_ms']} / {i['q_batch_ms']} / "
              f"{i['q_each_ms']}")
    for r in actor_rows:
        p = r["step_period_ms"]
        print(f"{r['vehicles']:>3} via {r['via']}: {r['data_points_per_s']:.2f} points/s, {r['updates_per_s']:.2f} "
              f"updates/s, ratio {r['replay_ratio']:.2f}, period p50/p99 {p['p50']}/{p['p99']} ms, learner-bound "
              f"{r['learner_bound_ratio']}, {r['ms_per_update']} ms/update")
    print(f"\nmedian points/s per vehicle: {statistics.median(r['data_points_per_s'] / r['vehicles'] for r in rows):.2f}")


def add_bench_fleet_parser(bench_subparsers):
    b = bench_subparsers.add_parser("fleet", help="a session's data points/s, updates/s and replay ratio against "
                                                  "the number of vehicles (N sims on a loopback router)")
    b.add_argument("--vehicles", default="1,2,4", help="fleet sizes to measure (default 1,2,4)")
    b.add_argument("--online", type=int, default=40, help="online data points per vehicle (default 40)")
    b.add_argument("--expert", type=int, default=10, help="expert data points (and pre-training updates) first")
    b.add_argument("--depth", default="learned", choices=["learned", "oracle"], help="the session's depth")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--replay-ratio", type=float, default=1.0,
                   help="learner updates per data point (default 1, the paper's; 0.25 is SB3's DQN default)")
    b.add_argument("--actor", action=argparse.BooleanOptionalAction, default=True,
                   help="also each N behind a second router, flown by `navren actor` (default on)")
    b.add_argument("--json", required=True, help="write the rows here (a list, one per N)")
    b.set_defaults(func=bench_fleet)
    return b
