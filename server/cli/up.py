"""`navren up`: the embedded default. Router, server and sim as separate processes on
loopback, the scripted expert flying, progress shown from the session status on the bus."""

import json
import queue
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tqdm import tqdm

from protocol import SessionStatus, decode
from protocol.bus import BusSettings, open_session
from server.runtime.procs import Terminated, endpoint_port, interrupt_on_sigterm, port_taken, spawn, stop_all, wait_port


def run_up(args) -> int:
    bus = BusSettings(**({"router": args.router} if args.router else {}))
    if problem := _problem(args, bus):
        print(f"navren up: {problem}", file=sys.stderr)
        return 2
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    summary_path = Path(tempfile.mkdtemp(prefix="navren-up-")) / "summary.json"
    host, port = endpoint_port(bus.router)
    panel = bool(args.panel_port or args.panel_host)
    interrupt_on_sigterm()
    procs, stopped = [], None
    try:
        procs.append(spawn("server", "router", "--listen", bus.router, log_path=log_dir / "router.log"))
        try:
            wait_port(host, port, proc=procs[0])
        except RuntimeError as e:  # it could not bind, or died
            raise EarlyExit(_exit_message("router", procs[0]) if procs[0].poll() is not None else str(e)) from None
        if not panel:
            procs.append(spawn("server", *_server_args(args, bus, summary_path), log_path=log_dir / "server.log"))
        procs.append(spawn("sim_client", "--arena", str(args.arena), "--router", bus.router, "--prefix", bus.prefix,
                           "--seed", str(args.seed), log_path=log_dir / "sim.log"))
        what = "the panel and sim" if panel else f"server ({args.policy or 'expert'} policy) and sim"
        print(f"navren up: router {bus.router}, {what} (arena {args.arena}); logs in {log_dir}/", file=sys.stderr)
        if panel:
            procs.append(_panel(args, bus, log_dir))
            _watch_panel(procs)
            return 0
        _watch(bus, procs, args.steps, log_dir)
        server_rc = _finish(procs)
    except EarlyExit as e:
        stop_all(procs)
        print(f"navren up: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM: the server stops first and writes its summary
        stopped = e
        print("\nnavren up: stopping", file=sys.stderr)
        server_rc = _finish(procs, stop_server=not panel)
        if panel:
            return 143 if isinstance(e, Terminated) else 0
    except BaseException:
        stop_all(procs)
        raise
    if summary_path.exists():
        s = json.loads(summary_path.read_text())
        print(f"summary: {s['steps']} steps in {s['arena']} with the {s['policy']} policy "
              f"on {s['depth_estimator']} depth: "
              f"distance flown {s['distance_m']:.1f} m, virtual crashes {s['virtual_crashes']} "
              f"({crash_rates(s)}), "
              f"collisions {s['collisions']}, episodes {s['episodes']}, rejected messages {s['rejects']}")
        print(json.dumps(s))
    if isinstance(stopped, Terminated):
        return 143  # a supervisor's stop, as a shell reports it
    return server_rc if args.steps else 0


def _problem(args, bus: BusSettings) -> str | None:
    """What would make a child fail, found before starting any: the flags, the checkpoint, the arena, the port."""
    from server.rl.checkpoint_files import MissingCheckpoint, resolve_learner
    from server.cli.train import _arena_problem

    if args.panel_port or args.panel_host:
        given = [f for f, v in (("--policy", args.policy), ("--steps", args.steps), ("--checkpoint", args.checkpoint))
                 if v]
        if given:
            return (f"{', '.join(given)}: with the panel up, the panel flies the vehicle (start a session there); "
                    "leave out --panel-port/--panel-host to fly a policy from the command line")
    if args.policy == "navren":
        if not args.checkpoint:
            return "--policy navren needs --checkpoint (a trained learner, e.g. data/checkpoints/S/learner)"
        try:
            resolve_learner(args.checkpoint)
        except MissingCheckpoint as e:
            return str(e)
    elif args.checkpoint:
        return f"--checkpoint is for --policy navren, not {args.policy or 'expert'}"
    return _arena_problem(str(args.arena)) or port_taken(bus.router)


def _server_args(args, bus: BusSettings, summary_path: Path) -> list[str]:
    out = ["server", "--router", bus.router, "--prefix", bus.prefix, "--policy", args.policy or "expert",
           "--summary-json", str(summary_path)]
    for flag, value in (("--steps", args.steps), ("--checkpoint", args.checkpoint), ("--depth", args.depth),
                        ("--depth-model", args.depth_model)):
        if value:
            out += [flag, str(value)]
    return out


def crash_rates(s: dict) -> str:
    """Virtual crashes per 1000 steps and per 100 m: the figures to compare two depth estimators by."""
    per_step = 1000 * s["virtual_crashes"] / max(1, s["steps"])
    per_m = f"{100 * s['virtual_crashes'] / s['distance_m']:.1f}" if s["distance_m"] > 0 else "-"
    return f"{per_step:.1f} per 1000 steps, {per_m} per 100 m"


class EarlyExit(RuntimeError):
    pass


NAMES = ("router", "server", "sim")


def _watch_panel(procs) -> None:
    """The panel owns the vehicle: run until Ctrl-C, or fail when a part exits."""
    while True:
        for name, p in zip(("router", "sim", "panel"), procs):
            if p.poll() is not None:
                raise EarlyExit(_exit_message(name, p))
        time.sleep(0.5)


def _exit_message(name: str, p) -> str:
    tail = Path(p.log_path).read_text(errors="replace").strip().splitlines()[-3:] if p.log_path else []
    return f"the {name} exited early (code {p.returncode}); the end of {p.log_path}:\n  " + "\n  ".join(tail)


def _panel(args, bus: BusSettings, log_dir: Path):
    """The control panel beside the rest; an exposed one prints its token into panel.log."""
    host, port = args.panel_host or "127.0.0.1", args.panel_port or 8000
    proc = spawn("server", "panel", "--router", bus.router, "--prefix", bus.prefix, "--host", host, "--port", str(port),
                 log_path=log_dir / "panel.log")
    print(f"navren up: panel on http://{host}:{port}/ (log {log_dir / 'panel.log'})", file=sys.stderr)
    return proc


def _watch(bus: BusSettings, procs, steps: int | None, log_dir: Path) -> None:
    statuses: queue.Queue = queue.Queue()
    with open_session(bus) as session:
        sub = session.declare_subscriber(bus.keys.session_status("*"), lambda s: statuses.put(s))
        bar = tqdm(total=steps, unit="step", desc="flying", dynamic_ncols=True, mininterval=0.5)
        server = procs[1]
        while server.poll() is None:
            for name, p in zip(NAMES, procs):
                if p.poll() is not None and p is not server:
                    raise EarlyExit(_exit_message(name, p))
            try:
                sample = statuses.get(timeout=0.5)
            except queue.Empty:
                continue
            st = decode(sample.payload.to_bytes(), sample.attachment.to_bytes(), SessionStatus)
            bar.update(st.step - bar.n)
            bar.set_postfix_str(f"{st.phase} {st.action.value if st.action else '':8s} d_c={st.d_c or 0:.3f} "
                                f"dist={st.distance_m:.1f}m crashes={st.virtual_crashes}")
        bar.close()
        sub.undeclare()
    if server.returncode:
        raise EarlyExit(_exit_message("server", server))


def _finish(procs, stop_server: bool = False) -> int:
    """Lets the server finish its summary, then stops everything; the server's exit code."""
    if len(procs) < 2:
        stop_all(procs)
        return 1
    server = procs[1]
    if stop_server and server.poll() is None:
        server.terminate()
    try:
        server.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pass
    stop_all(procs)
    return server.returncode if server.returncode is not None else 1
