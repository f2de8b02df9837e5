"""`navren up --steps N` and `navren bench loop` as a user runs them."""

import json
import shutil
import subprocess
import sys

import pytest

from server.runtime.procs import free_port
from sim_client.arena import ARENA_DIR

pytestmark = pytest.mark.process  # `python -m server up|bench`


def run_navren(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "server", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.bus  # up starts a router and a sim
@pytest.mark.parametrize("arena", ["hallway", "sc_room", "path"])
def test_up_steps_prints_summary(arena, tmp_path):
    if arena == "path":
        custom = tmp_path / "my_room.json"
        shutil.copy(ARENA_DIR / "sc_room.json", custom)
        arena = str(custom)
    r = run_navren("up", "--arena", arena, "--steps", "200", "--router", f"tcp/127.0.0.1:{free_port()}",
                   "--log-dir", str(tmp_path / "logs"))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "summary: 200 steps" in r.stdout
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["steps"] == 200 and s["arena"] in ("hallway", "sc_room")
    assert s["distance_m"] > 5.0  # the expert really flies
    assert s["rejects"] == 0
    rate = 1000 * s["virtual_crashes"] / 200
    assert f"virtual crashes {s['virtual_crashes']} ({rate:.1f} per 1000 steps, " in r.stdout
    assert (tmp_path / "logs" / "server.log").read_text().count('"event": "step"') == 200


@pytest.mark.bus
def test_bench_loop_writes_the_table_and_json(tmp_path):
    out = tmp_path / "bench.json"
    r = run_navren("bench", "loop", "--json", str(out), "--steps", "20", "--warmup", "2", "--repeats", "1")
    assert r.returncode == 0, r.stderr[-3000:]
    d = json.loads(out.read_text())
    for key in ("inproc_steps_per_s", "bus_steps_per_s", "ratio", "rtt_p50_ms", "rtt_p99_ms", "frame"):
        assert key in d
    assert d["inproc_steps_per_s"] > 0 and d["bus_steps_per_s"] > 0 and d["rtt_p99_ms"] >= d["rtt_p50_ms"] > 0
    assert d["frame"] == "160x90 jpeg"
    assert "ratio" in r.stdout and "over the bus" in r.stdout


@pytest.mark.bus  # the router is up before the sim fails
def test_up_with_a_bad_arena_says_which_file_and_exits_nonzero(tmp_path):
    bad = tmp_path / "broken.json"
    bad.write_text('{"name": "x", "flight_height": 0.8, "walls": [{"from": [0, 0], "to": [1, 0], "height": -2}], '
                   '"starts": [{"xy": [0.5, 0.5]}]}')
    r = run_navren("up", "--arena", str(bad), "--steps", "10", "--router", f"tcp/127.0.0.1:{free_port()}",
                   "--log-dir", str(tmp_path / "logs"), timeout=60)
    assert r.returncode == 1
    assert "the sim exited early" in r.stderr
    assert "broken.json" in r.stderr and "walls.0.height" in r.stderr


@pytest.mark.parametrize("args, says", [
    (["--policy", "navren"], "--policy navren needs --checkpoint"),
    (["--policy", "navren", "--checkpoint", "nowhere/learner"], "no learner checkpoint at 'nowhere/learner'"),
    (["--checkpoint", "x"], "--checkpoint is for --policy navren, not expert"),
    (["--arena", "hallwy"], "unknown arena 'hallwy'"),
])
def test_up_names_a_bad_flag_before_starting_anything(tmp_path, args, says):
    r = run_navren("up", *args, "--steps", "10", "--router", f"tcp/127.0.0.1:{free_port()}",
                   "--log-dir", str(tmp_path / "logs"), timeout=60)
    assert r.returncode == 2 and says in r.stderr, r.stderr
    assert not (tmp_path / "logs" / "router.log").exists()  # nothing was started
