"""Kill -9 one of 4 sims mid-session (a local fleet), and separately the remote actor of 4 sims behind a
second router: each session must finish its budget with nothing committed lost, and the vehicle (the
actor) must rejoin. `python reports/fleet_kill.py DIR` writes DIR/result.json (reports/fleet-kill.json)."""
import json
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "support"))
from navren_testing import SMALL_ROOM, arena_file  # noqa: E402
from server.runtime.procs import free_port, stop_all, wait_port  # noqa: E402

T = Path(sys.argv[1] if len(sys.argv) > 1 else "fleet-kill")
T.mkdir(parents=True, exist_ok=True)
PY = sys.executable
EXPERT, ONLINE = 20, 200

def spawn(name, *args):
    return subprocess.Popen([PY, "-m", *args], stdout=open(T / f"{name}.log", "ab"), stderr=subprocess.STDOUT)

def online(metrics, event):
    recs = [json.loads(x) for x in metrics.read_text().splitlines() if x.strip()] if metrics.exists() else []
    key = "online_points"
    return max([r.get(key, 0) for r in recs if r.get("event") == event], default=0)

def flown(data):
    with sqlite3.connect(data / "replay.sqlite") as db:
        return db.execute("SELECT SUM(expert), SUM(1 - expert) FROM transitions WHERE aggregated=0").fetchone()

def wait(pred, t=300):
    end = time.time() + t
    while time.time() < end:
        if pred():
            return True
        time.sleep(0.2)
    raise SystemExit("timeout")

arena = arena_file(T, {**SMALL_ROOM, "starts": SMALL_ROOM["starts"] * 2})
out = {}
# (a) a local fleet of 4 sims, one killed -9 mid-online
r = f"tcp/127.0.0.1:{free_port()}"
procs = [spawn("routerA", "server", "router", "--listen", r)]
wait_port("127.0.0.1", int(r.rsplit(":", 1)[1]), proc=procs[0])
sims = {i: spawn(f"a-sim{i}", "sim_client", "--arena", arena, "--router", r, "--prefix", "k4", "--vehicle", f"sim{i}",
                 "--seed", str(i), "--start", str(i)) for i in range(4)}
data = T / "a-data"
t0 = time.time()
train = spawn("a-train", "server", "train", "--attach", "--vehicle-ids", "sim0,sim1,sim2,sim3", "--router", r, "--prefix",
              "k4", "--session", "f4", "--expert", str(EXPERT), "--online", str(ONLINE), "--depth", "oracle",
              "--data-dir", str(data), "--no-progress")
m = data / "sessions" / "f4" / "metrics.jsonl"
wait(lambda: online(m, "step") >= 50)
sims[2].send_signal(signal.SIGKILL)
sims[2].wait()
killed_at = online(m, "step")
time.sleep(12)
during = online(m, "step") - killed_at
sims[2] = spawn("a-sim2", "sim_client", "--arena", arena, "--router", r, "--prefix", "k4", "--vehicle", "sim2",
                "--seed", "2", "--start", "2")
rc = train.wait(600)
log = (T / "a-train.log").read_text()
steps = [json.loads(x) for x in m.read_text().splitlines() if '"event": "step"' in x]
after = [s["vehicle"] for s in steps if s["online_points"] > killed_at + during]
out["sim"] = {"rc": rc, "wall_s": round(time.time() - t0, 1), "killed_at_online": killed_at,
              "online_points_flown_while_away_12s": during, "flown_expert_online": flown(data),
              "vehicle_back": '"vehicle back"' in log, "sim2_steps_after_back": after.count("sim2"),
              "summary": json.loads(log.strip().splitlines()[-1])}
stop_all([train, *sims.values(), *procs])
print(json.dumps(out["sim"]), flush=True)

# (b) a learner behind router A, an actor of 4 sims behind router B; the actor killed -9 mid-online
a, b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
data = T / "b-data"
t0 = time.time()
learner = spawn("b-learner", "server", "train", "--actor-ids", "lab", "--router", a, "--prefix", "k4b", "--session", "f4",
                "--expert", str(EXPERT), "--online", str(ONLINE), "--depth", "oracle", "--data-dir", str(data),
                "--no-progress")
wait_port("127.0.0.1", int(a.rsplit(":", 1)[1]), timeout_s=60)
rb = spawn("b-routerB", "server", "router", "--listen", b, "--connect", a)
wait_port("127.0.0.1", int(b.rsplit(":", 1)[1]), proc=rb)
sims = [spawn(f"b-sim{i}", "sim_client", "--arena", arena, "--router", b, "--prefix", "k4b", "--vehicle", f"sim{i}",
              "--seed", str(i), "--start", str(i)) for i in range(4)]
actor_args = ("server", "actor", "--session", "f4", "--actor", "lab", "--vehicle-ids", "sim0,sim1,sim2,sim3", "--router",
              b, "--prefix", "k4b", "--data-dir", str(T / "b-act"))
actor = spawn("b-actor", *actor_args)
m = data / "sessions" / "f4" / "metrics.jsonl"
wait(lambda: online(m, "batch") >= 50)
actor.send_signal(signal.SIGKILL)
actor.wait()
killed_at = online(m, "batch")
time.sleep(3)
actor = spawn("b-actor", *actor_args)
rc = learner.wait(600)
actor_rc = actor.wait(60)
log = (T / "b-learner.log").read_text()
out["actor"] = {"rc": rc, "actor_rc": actor_rc, "wall_s": round(time.time() - t0, 1), "killed_at_online": killed_at,
                "flown_expert_online": flown(data), "summary": json.loads(log.strip().splitlines()[-1]),
                "actor_joins": (T / "b-actor.log").read_text().count('"first": true')}
stop_all([*sims, rb, actor, learner])
print(json.dumps(out["actor"]), flush=True)
(T / "result.json").write_text(json.dumps(out, indent=1))
