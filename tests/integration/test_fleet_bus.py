"""A fleet of sims over one loopback router: a vehicle killed mid-flight costs its pending move, the
other flies on, and the killed one rejoins in a new episode when it is back (its liveliness token)."""

import json
import signal
import sqlite3

import pytest

from navren_testing import SMALL_ROOM, arena_file
from procs_util import start, wait_until
from server.runtime.procs import stop_all

pytestmark = [pytest.mark.process, pytest.mark.bus, pytest.mark.slow]
EXPERT, ONLINE = 10, 60


def steps(data) -> list[dict]:
    m = data / "sessions" / "fleet" / "metrics.jsonl"
    recs = [json.loads(x) for x in m.read_text().splitlines() if x.strip()] if m.is_file() else []
    return [r for r in recs if r["event"] == "step"]


def test_a_vehicle_killed_mid_flight_leaves_the_others_flying_and_rejoins(router, tmp_path):
    arena = arena_file(tmp_path, {**SMALL_ROOM, "starts": SMALL_ROOM["starts"] * 2})
    sim = lambda i, append=False: start(tmp_path, f"sim{i}", "sim_client", "--arena", arena, "--router", router,  # noqa: E731
                                        "--prefix", "tfleet", "--vehicle", f"sim{i}", "--seed", str(i), "--start",
                                        str(i), append=append)
    procs = [sim(0), sim(1)]
    data = tmp_path / "data"
    train = start(tmp_path, "train", "server", "train", "--attach", "--vehicle-ids", "sim0,sim1", "--router", router,
                  "--prefix", "tfleet", "--session", "fleet", "--expert", str(EXPERT), "--online", str(ONLINE),
                  "--depth", "oracle", "--data-dir", str(data), "--no-progress")
    procs.append(train)
    try:
        wait_until(lambda: sum(r["phase"] == "online" for r in steps(data)) >= 6, 120, "online steps")
        procs[1].send_signal(signal.SIGKILL)
        procs[1].wait()
        killed_at = len(steps(data))
        wait_until(lambda: "vehicle away" in (tmp_path / "train.log").read_text(), 30, "sim1 marked away")
        wait_until(lambda: sum(r["vehicle"] == "sim0" for r in steps(data)[killed_at:]) >= 8, 60, "sim0 flying on")
        assert all(r["vehicle"] == "sim0" for r in steps(data)[killed_at + 2:])  # sim1 is skipped meanwhile
        back_at = len(steps(data))
        procs[1] = sim(1, append=True)
        assert train.wait(timeout=240) == 0, (tmp_path / "train.log").read_text()[-3000:]
    finally:
        stop_all(procs)
    log = (tmp_path / "train.log").read_text()
    assert '"vehicle back"' in log and '"vehicle": "sim1"' in log
    after = steps(data)[back_at:]
    assert any(r["vehicle"] == "sim1" for r in after)  # it rejoined
    summary = json.loads(log.strip().splitlines()[-1])
    assert (summary["expert"], summary["online"]) == (EXPERT, ONLINE)
    with sqlite3.connect(data / "replay.sqlite") as db:  # nothing committed lost or flown twice
        flown = db.execute("SELECT expert FROM transitions WHERE aggregated=0").fetchall()
    assert len(flown) == EXPERT + ONLINE


def test_bench_fleet_writes_one_row_per_fleet_size_with_the_issue_keys(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "fleet.json"
    r = subprocess.run([sys.executable, "-m", "server", "bench", "fleet", "--vehicles", "1,2", "--online", "6",
                        "--expert", "2", "--depth", "oracle", "--json", str(out)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = json.loads(out.read_text())
    assert [row["vehicles"] for row in rows] == [1, 2]
    for row in rows:
        for key in ("data_points_per_s", "updates_per_s", "replay_ratio", "learner_bound_ratio"):
            assert row[key] > 0, (key, row)
        assert row["step_period_ms"]["p99"] >= row["step_period_ms"]["p50"] > 0
        assert set(row["acting_s"]) == {"choose", "depth", "vehicles", "learner_wait", "other"}
        assert row["actor"]["vehicles"] == row["vehicles"] and row["actor"]["data_points_per_s"] > 0
        assert set(row["inference_ms_per_frame"]) >= {"depth_onnx_each_ms", "depth_torch_batch_ms", "q_batch_ms"}
    assert "points/s" in r.stdout and "via an actor behind a second router" in r.stdout
