"""`navren bench loop`: the scripted-expert loop in process vs over the bus, side by side.

(a) in process: the Gymnasium env (reached through the registry), expert and reward in one
    process; (b) over the bus: router and sim client as separate processes, this process
    acting as the server. Runs alternate a/b/a/b so that machine noise hits both alike.
"""

import logging
import sys
import time

import gymnasium as gym
import numpy as np

from protocol import Action
from protocol.bus import BusSettings, open_session
from server.runtime.policy_flight import Flight
from server.runtime.link import query_info, reset_vehicle, wait_for_vehicle
from server.runtime.policies import ScriptedExpert
from server.runtime.procs import free_port, spawn, stop_all, wait_port
from server.rl.method import reward_settings
from server.rl.reward import depth_values, reward_from_windows
from server.runtime.settings import FlightSettings
from server.evaluation.benchio import machine, write_json

ENV_ID = "sim_client:navren/Arena-v0"
INDEX = {Action.forward: 0, Action.left: 1, Action.right: 2}


def run_inproc(env, steps: int, warmup: int, seed: int = 0) -> list[int]:
    world = env.unwrapped.world
    expert = ScriptedExpert(world.hfov_deg, world.vfov_deg)
    _, info = env.reset(seed=seed, options={"start": 0})
    rs = reward_settings()  # the default method's, as a session's
    w = depth_values(info["depth"], rs)
    times = []
    for i in range(warmup + steps):
        t0 = time.perf_counter_ns()
        a = expert.act(None, info["depth"])
        _, _, terminated, truncated, info = env.step(INDEX[a])
        w_next = depth_values(info["depth"], rs)
        reward_from_windows(w, a, w_next, rs)
        w = w_next
        if terminated or truncated:
            _, info = env.reset(options={"start": 0})
            w = depth_values(info["depth"], rs)
        if i >= warmup:
            times.append(time.perf_counter_ns() - t0)
    return times


def run_bus(session, bus: BusSettings, vid: str, info, steps: int, warmup: int, seed: int = 0):
    reset_vehicle(session, bus, vid, start=0, seed=seed)
    # Oracle depth, as in process: the benchmark measures the bus, not the estimator.
    flight = Flight(session, bus, FlightSettings(policy="expert", depth_estimator="oracle"), vid, info)
    try:
        stats = flight.run(warmup + steps)
    finally:
        flight.close()
    return stats.step_ns[warmup:], stats.rtt_ns[warmup:]


def _pct(xs, q) -> float:
    return float(np.percentile(np.asarray(xs) / 1e6, q))


def bench_loop(args) -> int:
    logging.getLogger("navren.server").setLevel(logging.WARNING)  # no per-step lines while timing
    port = free_port()
    bus = BusSettings(router=f"tcp/127.0.0.1:{port}", prefix="bench")
    env = gym.make(ENV_ID, arena=args.arena, max_steps=10**9)
    frame = f"{env.unwrapped.world.s.width}x{env.unwrapped.world.s.height} {args.encoding}"
    procs = [spawn("server", "router", "--listen", bus.router)]
    try:
        wait_port("127.0.0.1", port, proc=procs[0])
        procs.append(spawn("sim_client", "--arena", args.arena, "--router", bus.router, "--prefix", bus.prefix,
                           "--vehicle", "bench0", "--encoding", args.encoding))
        inproc, bus_steps, rtts = [], [], []
        with open_session(bus) as session:
            vid = wait_for_vehicle(session, bus, "bench0", 30.0)
            info = query_info(session, bus, vid)
            for r in range(args.repeats):
                print(f"repeat {r + 1}/{args.repeats}: in process ...", file=sys.stderr, flush=True)
                inproc.append(run_inproc(env, args.steps, args.warmup))
                print(f"repeat {r + 1}/{args.repeats}: over the bus ...", file=sys.stderr, flush=True)
                steps, rtt = run_bus(session, bus, vid, info, args.steps, args.warmup)
                bus_steps.append(steps)
                rtts += rtt
    finally:
        stop_all(procs)
        env.close()
    # Steps per second of each run from its own step times; the median run of each kind.
    in_rate = float(np.median([1e9 * len(t) / sum(t) for t in inproc]))
    bus_rate = float(np.median([1e9 * len(t) / sum(t) for t in bus_steps]))
    all_in, all_bus = sum(inproc, []), sum(bus_steps, [])
    result = {
        "inproc_steps_per_s": round(in_rate, 2),
        "bus_steps_per_s": round(bus_rate, 2),
        "ratio": round(bus_rate / in_rate, 4),
        "rtt_p50_ms": round(_pct(rtts, 50), 3),
        "rtt_p99_ms": round(_pct(rtts, 99), 3),
        "inproc_step_p50_ms": round(_pct(all_in, 50), 3),
        "inproc_step_p99_ms": round(_pct(all_in, 99), 3),
        "bus_step_p50_ms": round(_pct(all_bus, 50), 3),
        "bus_step_p99_ms": round(_pct(all_bus, 99), 3),
        "added_p99_ms": round(_pct(all_bus, 99) - _pct(all_in, 99), 3),
        "frame": frame,
        "arena": args.arena,
        "steps": args.steps,
        "repeats": args.repeats,
        "machine": machine(),
    }
    _print_table(result)
    write_json(args.json, result)
    return 0


def _print_table(r: dict) -> None:
    rows = [
        ("", "in process", "over the bus"),
        ("steps/s", f"{r['inproc_steps_per_s']:.1f}", f"{r['bus_steps_per_s']:.1f}"),
        ("step p50 ms", f"{r['inproc_step_p50_ms']:.2f}", f"{r['bus_step_p50_ms']:.2f}"),
        ("step p99 ms", f"{r['inproc_step_p99_ms']:.2f}", f"{r['bus_step_p99_ms']:.2f}"),
    ]
    for a, b, c in rows:
        print(f"{a:<14}{b:>12}{c:>14}")
    print(f"ratio {r['ratio']:.3f} (goal >= 0.95); bus rtt p50 {r['rtt_p50_ms']:.2f} ms, p99 {r['rtt_p99_ms']:.2f} ms; "
          f"added step p99 {r['added_p99_ms']:.2f} ms (goal <= 2); frame {r['frame']}")
