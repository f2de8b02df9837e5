"""Faults a night of training meets: the sim killed, the router killed. The session waits, goes on,
and loses no committed transition."""

import json
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

import navren_testing
from navren_testing import wait_until
from server.runtime.procs import free_port, stop_all, wait_port

pytestmark = [pytest.mark.process, pytest.mark.bus, pytest.mark.slow]  # training through outages

PREFIX = "tfault"


def start(tmp_path, name, *args):
    return navren_testing.start(tmp_path, name, *args, append=True)  # a restarted sim keeps its log


def start_router(tmp_path, port):
    proc = start(tmp_path, "router", "server", "router", "--listen", f"tcp/127.0.0.1:{port}")
    wait_port("127.0.0.1", port, proc=proc)
    return proc


def start_sim(tmp_path, router):
    return start(tmp_path, "sim", "sim_client", "--arena", "sc_room", "--router", router, "--prefix", PREFIX)


def train(tmp_path, router, data):
    return subprocess.Popen([sys.executable, "-m", "server", "train", "--attach", "--router", router, "--prefix",
                             PREFIX, "--data-dir", str(data), "--no-progress", "--checkpoint-every", "20", "--depth",
                             "oracle", "--expert", "20", "--online", "100", "--pretrain", "10", "--lockstep"],
                            stdout=open(tmp_path / "train.out", "wb"), stderr=open(tmp_path / "train.log", "wb"))


def rows(data):
    with sqlite3.connect(data / "replay.sqlite") as db:
        return db.execute("SELECT id, s_id, action, reward, s2_id FROM transitions ORDER BY id").fetchall()


def online(data) -> int:
    try:
        with sqlite3.connect(data / "replay.sqlite") as db:
            return db.execute("SELECT COUNT(*) FROM transitions WHERE aggregated=0 AND expert=0").fetchone()[0]
    except sqlite3.OperationalError:
        return 0  # not created yet



def finish(tmp_path, proc, data, before):
    assert proc.wait(240) == 0, (tmp_path / "train.log").read_text()[-3000:]
    after = rows(data)
    assert after[:len(before)] == before  # every committed transition is still there, unchanged
    assert online(data) == 100
    log = (tmp_path / "train.log").read_text()
    assert '"event": "waiting"' in log and '"event": "vehicle back"' in log
    summary = json.loads((tmp_path / "train.out").read_text().strip().splitlines()[-1])
    assert summary["online"] == 100 and summary["phase"] == "stopped"


def test_the_sim_killed_mid_online_and_restarted(router, tmp_path):
    data = tmp_path / "data"
    sim = start_sim(tmp_path, router)
    proc = train(tmp_path, router, data)
    try:
        wait_until(lambda: online(data) >= 30 or proc.poll() is not None, 180, "30 online data points")
        sim.send_signal(signal.SIGKILL)
        sim.wait()
        before = rows(data)
        wait_until(lambda: '"event": "waiting"' in (tmp_path / "train.log").read_text(), 20,
                   "the session to notice the vehicle is gone")
        assert proc.poll() is None
        sim = start_sim(tmp_path, router)
        finish(tmp_path, proc, data, before)
    finally:
        stop_all([proc, sim])


def test_the_router_killed_mid_online_and_restarted(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    data = tmp_path / "data"
    router = start_router(tmp_path, port)
    sim = start_sim(tmp_path, endpoint)
    proc = train(tmp_path, endpoint, data)
    try:
        wait_until(lambda: online(data) >= 30 or proc.poll() is not None, 180, "30 online data points")
        router.send_signal(signal.SIGKILL)
        router.wait()
        before = rows(data)
        time.sleep(3.0)  # deliberate: an outage longer than one command's resend budget
        assert proc.poll() is None and sim.poll() is None
        router = start_router(tmp_path, port)
        finish(tmp_path, proc, data, before)
    finally:
        stop_all([proc, sim, router])


def flight(tmp_path, steps: int):
    """A router, a sim and a `navren server` flight of `steps` on a free port: (port, endpoint, procs)."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = start_router(tmp_path, port)
    sim = start_sim(tmp_path, endpoint)
    server = start(tmp_path, "server", "server", "server", "--router", endpoint, "--prefix", PREFIX, "--policy", "sl",
                   "--depth", "oracle", "--steps", str(steps), "--summary-json", str(tmp_path / "summary.json"))
    return port, endpoint, router, sim, server


def steps_flown(log) -> int:
    return log.read_text().count('"event": "step"') if log.exists() else 0


def test_a_flight_survives_a_router_restart(tmp_path):
    port, endpoint, router, sim, server = flight(tmp_path, 600)
    summary = tmp_path / "summary.json"
    try:
        log = tmp_path / "server.log"
        wait_until(lambda: steps_flown(log) >= 50, 60, "50 steps flown")
        router.send_signal(signal.SIGKILL)
        router.wait()
        time.sleep(3.0)  # deliberate: an outage longer than one command's resend budget
        assert server.poll() is None
        router = start_router(tmp_path, port)
        assert server.wait(120) == 0, log.read_text()[-3000:]
    finally:
        stop_all([server, sim, router])
    assert json.loads(summary.read_text())["steps"] == 600
    assert '"event": "vehicle back"' in log.read_text()


def test_a_strangers_emergency_pauses_the_flight_until_the_vehicle_comes_back(tmp_path):
    from protocol import Command, encode
    from protocol.bus import BusSettings, open_session

    port, endpoint, router, sim, server = flight(tmp_path, 300)
    summary, log = tmp_path / "summary.json", tmp_path / "server.log"
    try:
        wait_until(lambda: steps_flown(log) >= 20, 60, "20 steps flown")
        bus = BusSettings(router=endpoint, prefix=PREFIX)
        with open_session(bus) as zs:  # anyone on the router may publish on a vehicle's command key
            p, a = encode(Command(vehicle="sim0", seq=10**6, action="emergency"))
            zs.put(bus.keys.cmd("sim0"), p, attachment=a)
        wait_until(lambda: "is not executing" in log.read_text(), 30, "the server to notice the frozen vehicle")
        steps = steps_flown(log)
        time.sleep(2.0)  # deliberate: a window in which a flight that went on would log steps
        assert steps_flown(log) == steps  # paused: no more moves into the void
        sim.send_signal(signal.SIGKILL)
        sim.wait()
        sim = start_sim(tmp_path, endpoint)  # the vehicle comes back anew
        assert server.wait(120) == 0, log.read_text()[-3000:]
    finally:
        stop_all([server, sim, router])
    assert json.loads(summary.read_text())["steps"] == 300
    assert '"event": "vehicle back"' in log.read_text()
