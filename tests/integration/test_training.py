"""A real training session over the bus: aggregation in the store, crash mask, kill -9 and resume."""

import json
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from server.runtime.procs import free_port, stop_all

from navren_testing import tensorboard_scalars
from procs_util import start, wait_until

PREFIX = "ttrain"
ROOM = {  # a small room with a pillar: random flight crashes often
    "name": "small_room", "flight_height": 0.8,
    "walls": [{"from": a, "to": b, "height": 2.6} for a, b in
              [[[0, 0], [4, 0]], [[4, 0], [4, 3]], [[4, 3], [0, 3]], [[0, 3], [0, 0]]]],
    "objects": [{"kind": "box", "label": "pillar", "center": [2.6, 1.5, 1.3], "size": [0.4, 0.4, 2.6]}],
    "starts": [{"xy": [1.0, 1.5], "yaw_deg": 0}, {"xy": [3.3, 0.7], "yaw_deg": 90}],
}
# The room with a pane of invisible glass across the first start's way: depth does not see it,
# so flights collide with it (physical collisions, not only virtual crashes).
GLASS_ROOM = {**ROOM, "walls": ROOM["walls"] + [{"from": [1.9, 1.1], "to": [1.9, 1.9], "height": 2.6, "glass": True,
                                                 "glass_frames": False}]}

pytestmark = [pytest.mark.process, pytest.mark.slow]  # each test trains in `python -m server train`


def sim_and_arena(router, tmp_path, room=ROOM):
    arena = tmp_path / "small_room.json"
    arena.write_text(json.dumps(room))
    return start(tmp_path, "sim", "sim_client", "--arena", str(arena), "--router", router, "--prefix", PREFIX)


def train_cmd(router, data_dir, *extra):
    return [sys.executable, "-m", "server", "train", "--attach", "--router", router, "--prefix", PREFIX,
            "--data-dir", str(data_dir), "--no-progress", "--checkpoint-every", "20", "--depth", "oracle", *extra]


def metrics(data_dir):
    lines = (data_dir / "sessions" / "train" / "metrics.jsonl").read_text().splitlines()
    return [json.loads(x) for x in lines if x.strip()]


def test_session_stores_the_papers_tuples_and_masks_the_crash_action(router, tmp_path):
    sim = sim_and_arena(router, tmp_path, GLASS_ROOM)
    data = tmp_path / "data"
    try:
        r = subprocess.run(train_cmd(router, data, "--expert", "20", "--online", "80", "--pretrain", "10",
                                     "--learn-collisions", "--method", "paper"),
                           capture_output=True, text=True, timeout=240)
    finally:
        stop_all([sim])
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert (summary["expert"], summary["online"], summary["phase"]) == (20, 80, "stopped")
    assert summary["outcome"] == "finished" and "quick_eval" not in summary  # attached: not our sim to fly
    assert r.stderr.startswith("navren train: session 'train': NAVREN-RL (paper method, cpu preset, oracle depth)")
    assert "expert 20 steps -> pretrain 10 updates -> online 80 steps" in r.stderr
    assert summary["updates"] == 10 + 80  # m pre-training updates, then one per online data point
    tb = tensorboard_scalars(data / "sessions" / "train")  # tensorboard --logdir data/sessions
    assert {"rollout/ep_rew_mean", "rollout/ep_len_mean", "train/loss", "train/q_mean", "time/fps",
            "navren/virtual_crashes", "navren/collisions", "navren/safe_flight_m", "navren/epsilon_greedy"} <= set(tb)
    assert tb["navren/virtual_crashes"][-1][1] == summary["crashes"]
    assert summary["crashes"] >= 1
    # The learner learned: a finite loss that changes from update to update, and Q estimates that moved.
    loss = [v for _, v in tb["train/loss"]]
    assert len(loss) >= 10 and np.isfinite(loss).all() and len(set(loss)) > 1
    q = [v for _, v in tb["train/q_mean"]]
    assert q[0] != q[-1]

    db = sqlite3.connect(data / "replay.sqlite")
    rows = db.execute("SELECT id, s_id, action, reward, s2_id, terminal, expert, aggregated, step FROM transitions "
                      "ORDER BY id").fetchall()
    flown = [r for r in rows if not r[7]]
    assert sum(1 for r in flown if r[6]) == 20 and sum(1 for r in flown if not r[6]) == 80
    # --learn-collisions: a physical collision is (s, a, s, r_crash), terminal, with no aggregation after it.
    hits = [r for r in flown if r[5] and r[1] == r[4]]
    assert hits and all(r[3] == -1.0 for r in hits)  # the glass was hit
    for h in hits:
        assert not any(r[7] for r in rows if r[0] == h[0] + 1)
    crashes = [r for r in flown if r[5] and r[1] != r[4]]  # virtual crashes
    assert crashes and all(r[3] == -1.0 for r in crashes)
    # A recovery that ends in a collision stores no hit: the vehicle restarts, and the next flight
    # starts from a pose of the next episode instead of the crash episode's last recovery state.
    episode_of = dict(db.execute("SELECT id, episode FROM observations").fetchall())
    restarted = set()  # the steps of the crashes whose recovery ended in a restart
    for c in crashes:
        nxt = next((r for r in flown if r[0] > c[0]), None)
        if episode_of[nxt[1] if nxt else max(episode_of)] != episode_of[c[4]]:
            restarted.add(c[8])
    assert len(hits) + len(restarted) == summary["collisions"]
    for c in crashes:
        after = [r for r in rows if r[0] > c[0]]
        agg = []
        for r in after:
            if not r[7]:
                break
            agg.append(r)
        crash_state = c[4]
        # Always (s'_t, a_F, s'_t, r_crash), terminal.
        assert agg[0][1:6] == (crash_state, 0, -1.0, crash_state, 1)
        if c[2] == 0:
            assert len(agg) == 1  # nothing more after a forward crash
        else:
            # Turn crash: per recovery state r_i, (r_i, a_t, r_{i-1}) and (r_i, F, r_i).
            prev = crash_state
            pairs = agg[1:]
            assert len(pairs) % 2 == 0
            for back, fwd in zip(pairs[::2], pairs[1::2]):
                assert back[1:6] == (back[1], c[2], -1.0, prev, 1)
                assert fwd[1:6] == (back[1], 0, -1.0, back[1], 1)
                prev = back[1]

    steps = [m for m in metrics(data) if m.get("event") == "step"]
    # A restart is a new pose, so nothing is masked there.
    after_crash = [(a, b) for a, b in zip(steps, steps[1:])
                   if a["crash"] and a["phase"] == b["phase"] == "online" and a["step"] not in restarted]
    assert after_crash, "no recovered online crash was followed by an online step"
    for a, b in after_crash:
        assert b["action"] != a["action"], "the first state of the next episode masks the crash action"
    online = [m for m in steps if m["phase"] == "online"]
    assert online[0]["p_greedy"] < online[-1]["p_greedy"] <= 0.9  # the paper's ε rises toward 0.9
    assert (data / "sessions" / "train" / "curves.png").stat().st_size > 10_000


def test_kill_9_mid_online_then_resume_loses_nothing(router, tmp_path):
    sim = sim_and_arena(router, tmp_path)
    data = tmp_path / "data"
    try:
        proc = subprocess.Popen(train_cmd(router, data, "--expert", "20", "--online", "120", "--pretrain", "10"),
                                stdout=subprocess.DEVNULL, stderr=open(tmp_path / "train1.log", "wb"))
        metrics_file = data / "sessions" / "train" / "metrics.jsonl"

        def online_points():
            if not metrics_file.exists():
                return 0
            pts = [m.get("online_points", 0) for m in metrics(data)[-5:] if m.get("event") == "step"]
            return max(pts, default=0)

        wait_until(lambda: online_points() >= 50 or proc.poll() is not None, 180, "50 online data points")
        assert proc.poll() is None, (tmp_path / "train1.log").read_text()[-2000:]
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        db = sqlite3.connect(data / "replay.sqlite")
        before = db.execute("SELECT id, s_id, action, reward, s2_id FROM transitions ORDER BY id").fetchall()
        flown_before = db.execute("SELECT COUNT(*) FROM transitions WHERE aggregated=0 AND expert=0").fetchone()[0]
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        db.close()
        assert flown_before >= 50
        last_step = max(m["step"] for m in metrics(data) if m.get("event") == "step")

        r = subprocess.run(train_cmd(router, data, "--expert", "20", "--online", "120", "--pretrain", "10",
                                     "--resume"), capture_output=True, text=True, timeout=240)
    finally:
        stop_all([sim])
    assert r.returncode == 0, r.stderr[-3000:]
    db = sqlite3.connect(data / "replay.sqlite")
    after = db.execute("SELECT id, s_id, action, reward, s2_id FROM transitions ORDER BY id").fetchall()
    assert after[:len(before)] == before  # every committed transition is still there
    assert db.execute("SELECT COUNT(*) FROM transitions WHERE aggregated=0 AND expert=0").fetchone()[0] == 120
    assert db.execute("SELECT COUNT(*) FROM transitions WHERE aggregated=0 AND expert=1").fetchone()[0] == 20
    resumed = [m for m in metrics(data) if m.get("event") == "step"]
    tail = resumed[[m["step"] for m in resumed].index(last_step) + 1:]
    assert tail and tail[0]["step"] > last_step  # the step count continues
    assert tail[0]["online_points"] == flown_before + 1
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["online"] == 120 and summary["phase"] == "stopped"


def test_train_says_its_plan_first_and_ends_with_a_safe_flight_and_what_to_run_next(tmp_path):
    """Issue 20, item 7: the plan before anything starts, the outcome, a quick greedy evaluation."""
    r = subprocess.run([sys.executable, "-m", "server", "train", "--router", f"tcp/127.0.0.1:{free_port()}",
                        "--data-dir", str(tmp_path / "d"), "--session", "first", "--expert", "10", "--online", "10",
                        "--pretrain", "5", "--depth", "oracle", "--eval-steps", "20", "--no-progress"],
                       capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert len(r.stdout.strip().splitlines()) == 1  # stdout is the JSON line alone: no pybullet banner
    lines = r.stderr.splitlines()
    assert lines[0].startswith("navren train: session 'first'") and "under a minute" in lines[3]
    assert summary["outcome"] == "finished"
    assert (summary["expert"], summary["online"], summary["updates"]) == (10, 10, 5 + 10)
    q = summary["quick_eval"]
    assert q["flights"] == 5 and q["max_steps"] == 20 and q["safe_flight_mean"] > 0
    assert f"greedy safe flight {q['safe_flight_mean']:.1f} ± " in r.stderr
    ckpt = tmp_path / "d" / "checkpoints" / "first" / "learner"
    assert json.loads(ckpt.with_suffix(".json").read_text())["updates"] == 5 + 10  # what eval would load
    assert f"navren eval --arena hallway --method navren --checkpoint {ckpt}" in r.stderr
    assert "navren up --arena hallway --policy navren --checkpoint" in r.stderr


def test_lockstep_sessions_are_the_same_for_a_seed_over_the_bus_and_in_process(tmp_path):
    """Issue 19: the in-process link gives the very session the bus gives (and lock-step repeats it)."""
    from safetensors.numpy import load_file

    from server.cli.train import train_session

    arena = tmp_path / "small_room.json"
    arena.write_text(json.dumps(ROOM))
    runs = []
    for k, inprocess in enumerate((False, True)):
        d = tmp_path / f"run{k}"
        rc = train_session(str(arena), d, "lock", seed=3, expert=15, online=45, depth="oracle", progress=False,
                           pretrain=10, lockstep=True, inprocess=inprocess)
        assert rc == 0
        with sqlite3.connect(d / "replay.sqlite") as db:
            rows = db.execute("SELECT action, reward, terminal, expert, aggregated, s_id, s2_id FROM transitions "
                              "ORDER BY id").fetchall()
            frames = db.execute("SELECT jpeg, d_l, d_c, d_r FROM observations ORDER BY id").fetchall()
        ckpt = d / "checkpoints" / "lock" / "learner"
        assert json.loads(ckpt.with_suffix(".json").read_text())["updates"] == 10 + 45
        weights = load_file(str(ckpt.with_suffix(".safetensors")))
        head = [k for k in weights if k.startswith("online.head.")]
        # The net learned: 55 updates moved its head off the target copy (synced only every 200).
        assert head and all((weights[k] != weights["target." + k[len("online."):]]).any() for k in head)
        runs.append((rows, frames, {k: v for k, v in weights.items() if not k.startswith("rng.")}))
    (rows0, frames0, w0), (rows1, frames1, w1) = runs
    assert len(rows0) >= 60 and rows0 == rows1  # the same actions, rewards, crashes and aggregation
    assert len(frames0) >= 60 and frames0 == frames1  # the same stored frames, byte for byte
    assert w0.keys() == w1.keys() and all((w0[k] == w1[k]).all() for k in w0)  # and the same weights


def test_train_inprocess_starts_no_router_or_sim_and_refuses_bus_flags(tmp_path):
    arena = tmp_path / "small_room.json"
    arena.write_text(json.dumps(ROOM))
    base = [sys.executable, "-m", "server", "train", "--inprocess", "--arena", str(arena), "--data-dir",
            str(tmp_path / "d"), "--expert", "5", "--online", "5", "--pretrain", "3", "--depth", "oracle",
            "--eval-steps", "0", "--no-progress"]
    bad = subprocess.run([*base, "--router", "tcp/127.0.0.1:7447"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--inprocess flies no bus: drop --router" in bad.stderr
    proc = subprocess.Popen(base, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    kids, looked = set(), []

    def children_until_it_ends():  # each poll reads the children of each of its threads
        files = list(Path(f"/proc/{proc.pid}/task").glob("*/children"))
        looked.append(len(files))
        for f in files:
            try:
                kids.update(f.read_text().split())
            except FileNotFoundError:  # a thread that ended since the glob
                pass
        return proc.poll() is not None

    wait_until(children_until_it_ends, 120, "train --inprocess to end", poll_s=0.1)
    out, err = proc.communicate()
    assert proc.returncode == 0, err[-2000:]
    assert max(looked) > 0, "no /proc children file was read while it ran"
    assert not kids, f"--inprocess started child processes {kids}"
    summary = json.loads(out.strip().splitlines()[-1])
    assert (summary["outcome"], summary["expert"], summary["online"]) == ("finished", 5, 5)
