"""Start the system's parts as OS processes on loopback and stop them cleanly."""

import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import time

try:  # Linux: a child asks the kernel for SIGTERM when its parent dies, even by kill -9
    _prctl = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):
    _prctl = None
PR_SET_PDEATHSIG = 1


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(host: str, port: int, timeout_s: float = 15.0, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"{proc.args[2:4]} exited with {proc.returncode} before listening on {port}")
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"nothing listening on {host}:{port} after {timeout_s} s")


def _die_with_parent() -> None:
    _prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """This process gets `sig` when its parent dies (a pool worker of a report killed outright)."""
    if _prctl is None:
        return
    parent = os.getppid()
    _prctl(PR_SET_PDEATHSIG, sig)
    if os.getppid() != parent:  # it died before the call: nobody will send the signal
        os.kill(os.getpid(), sig)


def spawn(module: str, *args: str, log_path=None, env: dict | None = None) -> subprocess.Popen:
    """`python -m module args`, its output to log_path (or inherited). The child gets SIGTERM when
    the thread that spawned it dies, so call this from a thread that lives as long as the child."""
    out = open(log_path, "wb") if log_path else None
    proc = subprocess.Popen([sys.executable, "-m", module, *args], stdout=out, stderr=subprocess.STDOUT if out else None,
                            env={**os.environ, **(env or {})}, start_new_session=True,
                            preexec_fn=_die_with_parent if _prctl else None)
    proc.log_path = log_path  # where to look when it fails
    return proc


def interrupt_on_sigterm() -> None:
    """SIGTERM (a supervisor, `kill PID`) unwinds like Ctrl-C, so every `finally` that stops children runs."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _interrupt)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be."""


def _interrupt(signum, frame):
    raise Terminated(f"signal {signum}")


def port_taken(endpoint: str) -> str | None:
    """Why a router of ours cannot listen on `endpoint`: something already answers there (another
    router, whose server and sims we would otherwise join). None when the port is free."""
    host, port = endpoint_port(endpoint)
    probe = {"0.0.0.0": "127.0.0.1", "::": "::1", "localhost": "127.0.0.1"}.get(host, host)
    if not (probe.startswith("127.") or probe == "::1"):
        return None  # not a loopback address: only its own bind can tell (and its log says why)
    try:
        with socket.create_connection((probe, port), timeout=0.3):
            pass
    except OSError:
        return None
    return (f"port {port} on {host} is taken (another navren router?): stop it, or choose a free port "
            f"with --router tcp/{host}:{free_port()}")


def stop_all(procs: list[subprocess.Popen], timeout_s: float = 5.0) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for p in reversed(procs):
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def endpoint_port(endpoint: str) -> tuple[str, int]:
    """('127.0.0.1', 7447) from 'tcp/127.0.0.1:7447'."""
    hostport = endpoint.split("/", 1)[1]
    host, port = hostport.rsplit(":", 1)
    return host.strip("[]"), int(port)
