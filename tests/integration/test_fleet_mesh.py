"""A fleet across machines, on loopback: the learner behind router A, an actor and its sims behind
router B, the routers meshed (`navren router --connect`), every part a real process. Budgets and the
replay ratio hold over the actor's vehicles; an actor killed mid-flight loses nothing committed and
rejoins; a learner restart leaves the actor hovering until the resumed session answers; a stranger's
batch is refused."""

import json
import signal
import sqlite3
import subprocess
import time

import pytest

from navren_testing import SMALL_ROOM, arena_file
from procs_util import start, wait_until
from server.runtime.procs import free_port, stop_all, wait_port

pytestmark = [pytest.mark.process, pytest.mark.bus, pytest.mark.slow]
EXPERT, PRETRAIN, ONLINE = 10, 10, 40


class Mesh:
    def __init__(self, tmp_path):
        self.tmp, self.procs = tmp_path, []
        self.a, self.b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
        self.arena = arena_file(tmp_path, {**SMALL_ROOM, "starts": SMALL_ROOM["starts"] * 2})

    def spawn(self, name, *args, append=False):
        p = start(self.tmp, name, "server", *args, append=append)
        self.procs.append(p)
        return p

    def learner(self, *extra, append=False):
        return self.spawn("learner", "train", "--actor-ids", "a1", "--router", self.a, "--prefix", "mesh",
                          "--session", "fleet", "--expert", str(EXPERT), "--pretrain", str(PRETRAIN), "--online",
                          str(ONLINE), "--depth", "oracle", "--data-dir", str(self.tmp / "learn"), "--no-progress",
                          "--weights-every", "5", *extra, append=append)

    def router_b_and_sims(self):
        port = int(self.b.rsplit(":", 1)[1])
        wait_port("127.0.0.1", port, proc=self.spawn("routerB", "router", "--listen", self.b, "--connect", self.a))
        for i in (0, 1):
            self.procs.append(start(self.tmp, f"sim{i}", "sim_client", "--arena", self.arena, "--router", self.b,
                                    "--prefix", "mesh", "--vehicle", f"sim{i}", "--seed", str(i), "--start", str(i)))

    def actor(self, append=False):
        return self.spawn("actor", "actor", "--session", "fleet", "--actor", "a1", "--vehicle-ids", "sim0,sim1",
                          "--router", self.b, "--prefix", "mesh", "--data-dir", str(self.tmp / "act"), append=append)

    def log(self, name) -> str:
        return (self.tmp / f"{name}.log").read_text(errors="replace")

    def online_points(self) -> int:
        m = self.tmp / "learn" / "sessions" / "fleet" / "metrics.jsonl"
        recs = [json.loads(x) for x in m.read_text().splitlines() if x.strip()] if m.is_file() else []
        return max([r.get("online_points", 0) for r in recs if r.get("event") == "batch"], default=0)

    def rows(self) -> list[tuple]:
        with sqlite3.connect(self.tmp / "learn" / "replay.sqlite") as db:
            return db.execute("SELECT action, reward, terminal, expert, aggregated, episode, step, s_id, s2_id "
                              "FROM transitions ORDER BY id").fetchall()

    def summary(self) -> dict:
        return json.loads(self.log("learner").strip().splitlines()[-1])


@pytest.fixture
def mesh(tmp_path):
    m = Mesh(tmp_path)
    yield m
    stop_all(m.procs)


def wait_exit(proc, timeout_s=240):
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"{proc.args[2:5]} still running after {timeout_s} s") from None


def check_store(m: Mesh) -> None:
    rows = m.rows()
    flown = [r for r in rows if not r[4]]
    assert sum(r[3] for r in flown) == EXPERT and sum(1 - r[3] for r in flown) == ONLINE  # nothing lost or twice
    by_episode: dict[int, list] = {}
    for r in flown:
        by_episode.setdefault(r[5], []).append(r)
    chained = [(a, b) for rs in by_episode.values() for a, b in zip(rs, rs[1:]) if not a[2]]
    assert chained and all(a[8] == b[7] for a, b in chained)  # each episode one vehicle's unbroken chain
    with sqlite3.connect(m.tmp / "learn" / "replay.sqlite") as db:
        prev = dict(db.execute("SELECT id, prev FROM observations"))
    assert all(prev[r[8]] == r[7] for r in flown)  # each view's path link crossed the wire, in the learner's ids


def test_an_actor_behind_a_second_router_feeds_the_learner_at_its_replay_ratio(mesh):
    learner = mesh.learner()
    mesh.router_b_and_sims()
    wait_until(lambda: "session" in mesh.log("learner"), 60, "the learner to start")
    time.sleep(1.0)  # it has published its weights: the actor is late, and asks for them
    actor = mesh.actor()
    assert wait_exit(learner) == 0, mesh.log("learner")[-3000:]
    assert wait_exit(actor, 60) == 0, mesh.log("actor")[-3000:]
    s = mesh.summary()
    assert (s["expert"], s["online"], s["updates"]) == (EXPERT, ONLINE, PRETRAIN + ONLINE)  # utd 1, over the fleet
    check_store(mesh)
    acts = [json.loads(x) for x in (mesh.tmp / "act" / "actors" / "a1" / "metrics.jsonl").read_text().splitlines()]
    assert {r["vehicle"] for r in acts if r["event"] == "step"} == {"sim0", "sim1"}
    assert "weights from" in mesh.log("actor")  # where the first weights came from, and how soon

def test_an_actor_killed_mid_flight_loses_nothing_committed_and_rejoins(mesh):
    learner = mesh.learner()
    mesh.router_b_and_sims()
    actor = mesh.actor()
    wait_until(lambda: mesh.online_points() >= 8, 120, "online data points from the actor")
    actor.send_signal(signal.SIGKILL)
    actor.wait()
    time.sleep(1.5)
    actor = mesh.actor(append=True)  # a new actor process: its ids begin again
    assert wait_exit(learner) == 0, mesh.log("learner")[-3000:]
    assert wait_exit(actor, 60) == 0
    s = mesh.summary()
    assert (s["expert"], s["online"], s["updates"]) == (EXPERT, ONLINE, PRETRAIN + ONLINE)
    check_store(mesh)
    assert mesh.log("actor").count('"first": true') == 2


def test_a_learner_restart_leaves_the_actor_hovering_until_the_session_resumes(mesh):
    learner = mesh.learner()
    mesh.router_b_and_sims()
    actor = mesh.actor()
    wait_until(lambda: mesh.online_points() >= 8, 120, "online data points from the actor")
    learner.send_signal(signal.SIGTERM)  # checkpoints and stops
    assert wait_exit(learner, 60) == 0
    stopped_at = mesh.online_points()
    time.sleep(7.0)  # longer than an actor waits for word from the learner
    assert actor.poll() is None  # hovering: alive, sending nothing
    learner = mesh.learner("--resume", append=True)
    assert wait_exit(learner) == 0, mesh.log("learner")[-3000:]
    assert wait_exit(actor, 60) == 0
    assert mesh.online_points() == ONLINE > stopped_at
    check_store(mesh)
    assert '"first": false' in mesh.log("actor")  # it joined the resumed run: new episodes where it was


def test_the_learner_refuses_batches_that_are_not_its_actors(tmp_path):
    """A stranger's batch: refused by the hub with its reason, the session goes on (the learner alone)."""
    router = f"tcp/127.0.0.1:{free_port()}"
    p = start(tmp_path, "learner", "server", "train", "--actor-ids", "a1", "--router", router, "--prefix", "mesh",
              "--session", "fleet", "--expert", "4", "--online", "4", "--depth", "oracle", "--data-dir",
              str(tmp_path / "learn"), "--no-progress")
    try:
        wait_until(lambda: "session" in (tmp_path / "learner.log").read_text(), 60, "the learner")
        from protocol.bus import BusSettings, open_session, put
        from protocol.fleet import FleetObservation, FleetRow, TransitionBatch

        bus = BusSettings(router=router, prefix="mesh")
        with open_session(bus) as zs:
            pub = zs.declare_publisher(bus.keys.fleet_transitions("fleet", "intruder"))
            o = FleetObservation(local=1, episode=1, step=1, d_l=1, d_c=1, d_r=1, encoding="jpeg", length=3)
            row = FleetRow(s=1, action=0, reward=0.1, s2=1, terminal=False, expert=True, aggregated=False, episode=1,
                           step=1)

            def refused() -> bool:  # put until the route to the learner's subscriber is there
                put(pub, TransitionBatch(session="fleet", actor="intruder", run="x", seq=1, vehicles=1,
                                         observations=[o], rows=[row], blobs={"frames": b"abc"}))
                return "intruder" in (tmp_path / "learner.log").read_text()
            wait_until(refused, 20, "the refusal in the log", poll_s=0.3)
        assert p.poll() is None  # it goes on
        log = (tmp_path / "learner.log").read_text()
        assert "is not one of 'fleet''s actors ['a1']" in log
    finally:
        stop_all([p])
    with sqlite3.connect(tmp_path / "learn" / "replay.sqlite") as db:
        assert db.execute("SELECT COUNT(*) FROM transitions").fetchone()[0] == 0
