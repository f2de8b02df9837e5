"""Strangers on the bus: a router with Zenoh's authentication and access control refuses clients
without credentials, and lets each role say only its own things."""

import json
import os
import subprocess
import sys

import pytest
import zenoh

from protocol.bus import zenoh_config
from navren_testing import wait_until
from server.runtime.procs import free_port, stop_all, wait_port

pytestmark = [pytest.mark.process, pytest.mark.bus]  # a guarded router process and sessions on it

PREFIX = "navren"


@pytest.fixture
def guarded(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = subprocess.Popen([sys.executable, "-m", "server", "router", "--listen", endpoint, "--access",
                             str(tmp_path / "bus"), "--vehicles", "drone0"],
                            stdout=open(tmp_path / "router.log", "wb"), stderr=subprocess.STDOUT)
    wait_port("127.0.0.1", port, proc=proc)
    yield endpoint, tmp_path / "bus"
    stop_all([proc])


def client(endpoint, folder=None, user=None, password=None):
    creds = (user, password if password is not None else (folder / f"{user}.password").read_text().strip()) \
        if user else None
    conf = zenoh_config("client", connect=[endpoint], credentials=creds)
    conf.insert_json5("connect/timeout_ms", "3000")
    return zenoh.open(conf)


def test_clients_without_the_right_credentials_are_refused(guarded):
    endpoint, folder = guarded
    assert (folder / "users.txt").stat().st_mode & 0o077 == 0  # owner-only, like the panel token
    for user, password in ((None, None), ("server", "wrong"), ("intruder", "x" * 20)):
        with pytest.raises(zenoh.ZError):
            client(endpoint, folder, user, password).close()
    client(endpoint, folder, "server").close()


def test_each_role_says_only_its_own_things(guarded):
    endpoint, folder = guarded
    got = []
    sim_obs, drone_telemetry = f"{PREFIX}/vehicle/sim-a/obs", f"{PREFIX}/vehicle/drone0/telemetry"

    def heard(session, key, payload):  # puts on the sender's own key until the server hears it
        session.put(key, payload)
        return (key, payload) in got

    with client(endpoint, folder, "server") as srv, client(endpoint, folder, "sims") as sims, \
            client(endpoint, folder, "vehicle-drone0") as drone:
        srv.declare_subscriber(f"{PREFIX}/vehicle/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
        wait_until(lambda: heard(sims, sim_obs, b"probe") and heard(drone, drone_telemetry, b"probe"), 10,
                   "the server's subscription to reach each sender")
        sims.put(sim_obs, b"own")  # allowed
        sims.put(f"{PREFIX}/vehicle/sim-a/cmd", b"a command")  # only the server commands
        sims.put(f"{PREFIX}/vehicle/drone0/obs", b"the drone's")  # not a sim's key
        drone.put(drone_telemetry, b"own")
        drone.put(f"{PREFIX}/vehicle/sim-a/obs", b"a sim's")
        drone.put(f"{PREFIX}/vehicle/drone0/cmd", b"a command")
        # A session's puts arrive in order: once each sender's last put is in, a refused one never comes.
        sims.put(sim_obs, b"last")
        drone.put(drone_telemetry, b"last")
        wait_until(lambda: {(sim_obs, b"last"), (drone_telemetry, b"last")} <= set(got), 10, "each sender's last put")
    assert sorted((k, p) for k, p in got if p not in (b"probe", b"last")) == [(drone_telemetry, b"own"),
                                                                               (sim_obs, b"own")]


def test_a_flight_runs_over_a_guarded_router(guarded, tmp_path):
    endpoint, folder = guarded
    env = {**os.environ, "NAVREN_ROUTER": endpoint}
    sim = subprocess.Popen([sys.executable, "-m", "sim_client", "--arena", "hallway", "--vehicle", "sim-a"],
                           env={**env, "NAVREN_USER": "sims", "NAVREN_PASSWORD_FILE": str(folder / "sims.password")},
                           stdout=open(tmp_path / "sim.log", "wb"), stderr=subprocess.STDOUT)
    summary = tmp_path / "summary.json"
    try:
        r = subprocess.run([sys.executable, "-m", "server", "server", "--policy", "sl", "--depth", "oracle",
                            "--steps", "30", "--summary-json", str(summary)], capture_output=True, text=True,
                           timeout=120, env={**env, "NAVREN_USER": "server",
                                             "NAVREN_PASSWORD_FILE": str(folder / "server.password")})
    finally:
        stop_all([sim])
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(summary.read_text())["steps"] == 30


def test_only_the_server_role_speaks_on_a_fleets_keys(guarded):
    """Actors run as the server role: a vehicle's credentials cannot put a batch or weights into a session."""
    endpoint, folder = guarded
    got = []
    batches, weights = f"{PREFIX}/session/s/fleet/transitions/a1", f"{PREFIX}/session/s/fleet/weights"

    def heard(session, key, payload):
        session.put(key, payload)
        return (key, payload) in got

    with client(endpoint, folder, "server") as learner, client(endpoint, folder, "server") as actor, \
            client(endpoint, folder, "sims") as sims, client(endpoint, folder, "vehicle-drone0") as drone:
        for keys in (f"{PREFIX}/session/s/fleet/**", f"{PREFIX}/vehicle/**"):
            learner.declare_subscriber(keys, lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
        own = {sims: f"{PREFIX}/vehicle/sim-a/obs", drone: f"{PREFIX}/vehicle/drone0/telemetry"}
        wait_until(lambda: heard(actor, batches, b"probe") and all(heard(v, k, b"probe") for v, k in own.items()), 10,
                   "the learner's subscriptions to reach every sender")
        for stranger, key in own.items():
            stranger.put(batches, b"forged batch")
            stranger.put(weights, b"forged weights")
            stranger.put(key, b"last")  # a session's puts arrive in order: after this, a refused one never comes
        actor.put(batches, b"batch")
        wait_until(lambda: {(k, b"last") for k in own.values()} | {(batches, b"batch")} <= set(got), 10,
                   "each sender's last put")
    assert [(k, p) for k, p in got if p not in (b"probe", b"last")] == [(batches, b"batch")]
