"""Router, server and sim client as three OS processes on loopback."""

import json
import queue

import pytest

from protocol import Command, Observation, decode
from protocol.bus import BusSettings, open_session
from server.runtime.procs import stop_all

from procs_util import json_lines, start, wait_until

pytestmark = [pytest.mark.process, pytest.mark.bus]  # router, server and sim processes

PREFIX = "itest"


def test_lock_step_crash_recovery_and_garbage(router, tmp_path):
    bus = BusSettings(router=router, prefix=PREFIX)
    k = bus.keys
    seen: queue.Queue = queue.Queue()
    with open_session(bus) as session:
        def record(kind):
            return lambda s: seen.put((kind, s.payload.to_bytes(), s.attachment.to_bytes() if s.attachment else None))

        subs = [session.declare_subscriber(k.cmd("sim0"), record("cmd")),
                session.declare_subscriber(k.obs("sim0"), record("obs"))]
        sim = start(tmp_path, "sim", "sim_client", "--arena", "hallway", "--router", router, "--prefix", PREFIX,
                    "--no-noise", "--start", "0")
        summary = tmp_path / "summary.json"
        server = start(tmp_path, "server", "server", "server", "--router", router, "--prefix", PREFIX,
                       "--policy", "sl", "--depth", "oracle", "--steps", "100", "--summary-json", str(summary))
        try:
            events = []
            wait_until(lambda: any(e[0] == "obs" for e in _drain(seen, events)) or False, 30, "first observation")
            garbage = session.declare_publisher(k.obs("sim0"))
            for payload, att in [(b"\x00\x01garbage", None), (b"", b"not json"), (b"", b'{"v":2,"type":"Observation"}'),
                                 (b"xx", b'{"v":1,"type":"Observation","body":{},"parts":[]}')]:
                garbage.put(payload, attachment=att)
            assert server.wait(60) == 0, (tmp_path / "server.log").read_text()[-3000:]
            _drain(seen, events)
        finally:
            stop_all([server, sim])
            for s in subs:
                s.undeclare()

    # Lock-step: commands 1, 2, 3, ... and observations answering them in the same order, each
    # command echoing the observation it answers (arrival order across the two keys is not
    # ordered by the bus, so each stream is checked on its own and linked by the echo).
    cmds = [decode(p, a, Command) for kind, p, a in events if kind == "cmd"]
    obs = []
    for kind, payload, att in events:
        if kind == "obs":
            try:
                obs.append(decode(payload, att, Observation))
            except Exception:
                pass  # our own garbage
    assert [c.seq for c in cmds] == list(range(1, 102))  # one initial observe + 100 steps
    assert [o.cmd_seq for o in obs] == list(range(1, 102))
    answered = {o.cmd_seq: o for o in obs}
    for c in cmds[1:]:
        assert c.obs_seq == answered[c.seq - 1].seq, "each command answers the previous command's observation"
        assert c.obs_t_send_ns == answered[c.seq - 1].t_send_ns

    steps = json_lines(tmp_path / "server.log", "step")
    assert [s["step"] for s in steps] == list(range(1, 101))
    crash_at = next(i for i, s in enumerate(steps) if s["crash"])
    assert steps[crash_at]["action"] == "forward"
    recovering = steps[crash_at + 1:]
    assert recovering[0]["phase"] == "recover" and recovering[0]["action"] == "backward"
    back = next(i for i, s in enumerate(recovering) if s["phase"] == "fly")
    assert all(s["action"] == "backward" for s in recovering[:back])
    assert recovering[back]["action"] != "forward", "the crash action is masked at the new episode's first state"

    result = json.loads(summary.read_text())
    assert result["steps"] == 100
    assert result["virtual_crashes"] >= 1 and result["recoveries_failed"] == 0
    assert result["rejects"] == 4
    log = (tmp_path / "server.log").read_text()
    for reason in ("header: no header", "header: header is not JSON", "version: unknown protocol version 2",
                   "parts: part lengths add up to 0 bytes but the payload has 2"):
        assert reason in log


def _drain(q, into):
    while True:
        try:
            into.append(q.get_nowait())
        except queue.Empty:
            return into


def test_collision_with_invisible_glass_restarts_the_vehicle(router, tmp_path):
    arena = tmp_path / "glass_box.json"
    walls = [[[0, 0], [8, 0]], [[8, 0], [8, 2]], [[8, 2], [0, 2]], [[0, 2], [0, 0]]]
    arena.write_text(json.dumps({
        "name": "glass_box", "flight_height": 0.8,
        "walls": [{"from": a, "to": b, "height": 2.6} for a, b in walls]
                 + [{"from": [3, 0], "to": [3, 2], "height": 2.6, "glass": True, "glass_frames": False}],
        "starts": [{"xy": [1.0, 1.0], "yaw_deg": 0}, {"xy": [6.0, 1.0], "yaw_deg": 180}]}))
    sim = start(tmp_path, "sim", "sim_client", "--arena", str(arena), "--router", router, "--prefix", PREFIX,
                "--no-noise")
    summary = tmp_path / "summary.json"
    server = start(tmp_path, "server", "server", "server", "--router", router, "--prefix", PREFIX,
                   "--policy", "sl", "--depth", "oracle", "--steps", "12", "--summary-json", str(summary))
    try:
        assert server.wait(60) == 0, (tmp_path / "server.log").read_text()[-3000:]
    finally:
        stop_all([server, sim])
    steps = json_lines(tmp_path / "server.log", "step")
    hit = next(i for i, s in enumerate(steps) if s["collided"])
    # The glass is 1.74 m from the nose: the 7th forward step reaches it, unseen (no virtual crash before).
    assert hit == 6 and not any(s["crash"] for s in steps[:hit])
    assert all(s["phase"] == "fly" for s in steps)  # restarted by the sim, so no recovery
    result = json.loads(summary.read_text())
    assert result["collisions"] == 1 and result["episodes"] == 2
    assert 1.4 < result["distance_m"] < 1.8 + 5 * 0.25 + 0.01  # the restart jump is not counted
