"""`navren train --session S --resume` keeps its word: the stored settings, the update-to-data ratio
after kill -9 in any phase, and a clear message when a file is damaged or a flag disagrees."""

import json
import shutil
import signal
import subprocess
import sys

import pytest

from navren_testing import wait_until
from protocol import SessionStatus, decode
from protocol.bus import BusSettings, open_session
from server.runtime.procs import stop_all

pytestmark = [pytest.mark.process, pytest.mark.bus, pytest.mark.slow]  # training killed and resumed

PREFIX = "tresume"
ROOM = {"name": "small_room", "flight_height": 0.8,  # a small room with a pillar: crashes come often
        "walls": [{"from": a, "to": b, "height": 2.6} for a, b in
                  [[[0, 0], [4, 0]], [[4, 0], [4, 3]], [[4, 3], [0, 3]], [[0, 3], [0, 0]]]],
        "objects": [{"kind": "box", "label": "pillar", "center": [2.6, 1.5, 1.3], "size": [0.4, 0.4, 2.6]}],
        "starts": [{"xy": [1.0, 1.5], "yaw_deg": 0}, {"xy": [3.3, 0.7], "yaw_deg": 90}]}


def sim(router, tmp_path):
    arena = tmp_path / "room.json"
    arena.write_text(json.dumps(ROOM))
    return subprocess.Popen([sys.executable, "-m", "sim_client", "--arena", str(arena), "--router", router,
                             "--prefix", PREFIX], stdout=open(tmp_path / "sim.log", "ab"), stderr=subprocess.STDOUT)


def train(router, data, *extra, log=None, **kw):
    cmd = [sys.executable, "-m", "server", "train", "--attach", "--router", router, "--prefix", PREFIX,
           "--data-dir", str(data), "--session", "night", "--no-progress", "--depth", "oracle", *extra]
    if log is None:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=300, **kw)
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(log, "wb"))


BUDGET = ("--expert", "20", "--online", "60", "--pretrain", "150", "--checkpoint-every", "10")


@pytest.mark.timeout(600)
@pytest.mark.parametrize("phase", ["expert", "pretrain", "online", "recover"])
def test_kill_9_in_any_phase_then_resume_as_stored(router, tmp_path, phase):
    data, vehicle = tmp_path / "data", sim(router, tmp_path)
    seen: list[str] = []
    bus = BusSettings(router=router, prefix=PREFIX)
    try:
        with open_session(bus) as zs:
            sub = zs.declare_subscriber(bus.keys.session_status("night"), lambda s: seen.append(
                decode(s.payload.to_bytes(), s.attachment.to_bytes(), SessionStatus).phase))
            proc = train(router, data, *BUDGET, log=tmp_path / "train1.log")
            wait_until(lambda: seen.count(phase) >= (1 if phase in ("pretrain", "recover") else 5)
                       or proc.poll() is not None, 240, f"the {phase} phase")
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            sub.undeclare()
        assert proc.returncode == -signal.SIGKILL, (tmp_path / "train1.log").read_text()[-2000:]
        r = train(router, data, "--resume")  # the README's form: no budgets given
    finally:
        stop_all([vehicle])
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert (summary["expert"], summary["online"]) == (20, 60)  # the stored budgets, not the defaults
    assert summary["updates"] == 150 + 60  # m pre-training updates, then one per online data point


def test_resume_refuses_flags_that_disagree_and_names_damaged_files(router, tmp_path):
    data, vehicle = tmp_path / "data", sim(router, tmp_path)
    try:
        r = train(router, data, "--expert", "10", "--online", "20", "--pretrain", "5", "--checkpoint-every", "5")
        assert r.returncode == 0, r.stderr[-3000:]
        r = train(router, data, "--resume", "--expert", "700", "--gamma", "0.9")
        assert r.returncode == 2 and "--expert 700 (stored: 10)" in r.stderr and "--gamma 0.9 (stored: None)" in r.stderr
        ckpt = data / "checkpoints" / "night"
        assert (ckpt / "learner.prev.safetensors").is_file()  # the save before the last is kept
        (ckpt / "learner.safetensors").write_bytes(b"\0" * 100)
        r = train(router, data, "--resume")
        assert r.returncode == 2 and "learner" in r.stderr and "navren data check" in r.stderr, r.stderr[-2000:]
        check = subprocess.run([sys.executable, "-m", "server", "data", "check", "--data-dir", str(data)],
                               capture_output=True, text=True, timeout=120)
        assert check.returncode == 2 and "BAD" in check.stdout and "learner.prev" in check.stdout
        assert "ok   " in check.stdout and "replay.sqlite" in check.stdout
        for suffix in (".safetensors", ".json"):  # restore the previous save, as the message says
            shutil.copy(ckpt / f"learner.prev{suffix}", ckpt / f"learner{suffix}")
        r = train(router, data, "--resume")
        assert r.returncode == 0, r.stderr[-3000:]
        (data / "replay.sqlite").write_bytes(b"SQLite format 3\0" + b"\xff" * 5000)
        r = train(router, data, "--resume")
        assert r.returncode == 2 and "replay.sqlite is damaged" in r.stderr and "Traceback" not in r.stderr, r.stderr
    finally:
        stop_all([vehicle])


def test_resume_without_attach_flies_the_sessions_own_arena(tmp_path):
    data = tmp_path / "data"
    common = ["--data-dir", str(data), "--session", "room", "--no-progress", "--depth", "oracle"]
    r = subprocess.run([sys.executable, "-m", "server", "train", "--arena", "sc_room", "--expert", "6", "--online",
                        "0", "--pretrain", "2", *common], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    r = subprocess.run([sys.executable, "-m", "server", "train", "--resume", "--online", "0", *common],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout.strip().splitlines()[-1])["arena"] == "sc_room"  # not the default hallway
