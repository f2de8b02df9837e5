"""Expert demonstrations in the LeRobot v3.0 layout, written with pyarrow and PyAV (issue 20):
export, the files LeRobot reads, import back as D_E, and a dataset recorded elsewhere."""

import json
import subprocess
import sys

import av
import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from server.rl.replay import ReplayStore
from server.runtime.lerobot_dataset import IMAGE_KEY, LeRobotError, export_lerobot, import_lerobot


def frame(i: int) -> bytes:
    """A smooth, distinct 160x90 image (video codecs keep those well)."""
    y, x = np.mgrid[0:90, 0:160]
    img = np.stack([(x * 1.5 + 7 * i) % 256, (y * 2.5 + 11 * i) % 256, np.full_like(x, (40 * i) % 256)], -1)
    return cv2.imencode(".jpg", img.astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()


@pytest.fixture
def store(tmp_path):
    """Session `demo`: a chain of 4 flown expert moves ending in a crash, an aggregated point, then
    a restart and a chain of 2; and an online transition that is not D_E."""
    s = ReplayStore(tmp_path / "replay.sqlite")
    o = [s.add_observation("demo", frame(i), (0.1 * i, 0.2, 0.05 * i), 1 if i < 5 else 2, i) for i in range(8)]
    rows = [(o[0], 0, 0.5, o[1], 0, 1, 0, 1, 0), (o[1], 1, 0.25, o[2], 0, 1, 0, 1, 1), (o[2], 0, 0.125, o[3], 0, 1, 0, 1, 2),
            (o[3], 2, -1.0, o[4], 1, 1, 0, 1, 3), (o[3], 0, -1.0, o[3], 1, 1, 1, 1, 3),  # the aggregated point
            (o[5], 0, 0.75, o[6], 0, 1, 0, 2, 5), (o[6], 1, 0.375, o[7], 0, 1, 0, 2, 6),
            (o[6], 0, 0.3, o[7], 0, 0, 0, 2, 6)]  # online
    s.add_transitions("demo", rows)
    yield s
    s.close()


def flown(store, session):
    with store._lock:
        return store._db.execute(
            "SELECT t.action, t.reward, t.terminal, a.d_l, a.d_c, a.d_r, a.jpeg, b.jpeg FROM transitions t "
            "JOIN observations a ON a.id=t.s_id JOIN observations b ON b.id=t.s2_id "
            "WHERE t.session=? AND t.expert=1 AND t.aggregated=0 ORDER BY t.id", (session,)).fetchall()


def test_export_writes_the_v3_layout_lerobot_reads(store, tmp_path):
    out = tmp_path / "ds"
    info = export_lerobot(store, "demo", out)
    meta = json.loads((out / "meta" / "info.json").read_text())
    assert meta["codebase_version"] == "v3.0" and meta == json.loads(json.dumps(info))
    assert (meta["total_episodes"], meta["total_frames"], meta["navren"]["transitions"]) == (2, 4 + 1 + 2 + 1, 6)
    assert meta["features"][IMAGE_KEY]["shape"] == [90, 160, 3] and meta["splits"] == {"train": "0:2"}
    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [r["action"] for r in data] == [0, 1, 0, 2, 0, 0, 1, 0]
    assert [r["navren.observation_only"] for r in data] == [False] * 4 + [True] + [False] * 2 + [True]
    assert [r["next.done"] for r in data] == [False, False, False, True, True, False, False, True]
    assert [r["index"] for r in data] == list(range(8)) and [r["frame_index"] for r in data][:5] == [0, 1, 2, 3, 4]
    assert data[1]["observation.state"] == pytest.approx([0.1, 0.2, 0.05])
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [(e["dataset_from_index"], e["dataset_to_index"], e["length"]) for e in eps] == [(0, 5, 5), (5, 8, 3)]
    assert eps[1][f"videos/{IMAGE_KEY}/from_timestamp"] == pytest.approx(0.5)
    tasks = pq.read_table(out / "meta" / "tasks.parquet")
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["__index_level_0__"]
    with av.open(str(out / "videos" / IMAGE_KEY / "chunk-000" / "file-000.mp4")) as box:
        assert box.streams.video[0].codec_context.name == "h264"
        assert sum(1 for _ in box.decode(video=0)) == 8
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert stats["action"]["max"] == [2.0] and np.array(stats[IMAGE_KEY]["mean"]).shape == (3, 1, 1)


def test_export_then_import_gives_the_same_flown_transitions(store, tmp_path):
    export_lerobot(store, "demo", tmp_path / "ds")
    with ReplayStore(tmp_path / "other.sqlite") as other:
        assert import_lerobot(tmp_path / "ds", other, "again") == 6
        back, before = flown(other, "again"), flown(store, "demo")
    assert len(back) == len(before) == 6
    for b, a in zip(back, before):
        assert b[0] == a[0] and b[1] == pytest.approx(a[1], abs=1e-6) and b[2] == a[2]
        assert b[3:6] == pytest.approx(a[3:6], abs=1e-6)
        for jb, ja in ((b[6], a[6]), (b[7], a[7])):  # s and s': through H.264 and JPEG, close
            ib, ia = (cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR).astype(float) for j in (jb, ja))
            assert np.abs(ib - ia).mean() < 6.0


def test_a_dataset_from_elsewhere_gets_windows_and_rewards_computed(store, tmp_path):
    """No observation.state, no next.reward, no observation-only frames: a camera and actions only."""
    import pyarrow as pa

    out = tmp_path / "ds"
    export_lerobot(store, "demo", out)
    path = out / "data" / "chunk-000" / "file-000.parquet"
    t = pq.read_table(path).drop_columns(["observation.state", "next.reward", "navren.observation_only"])
    pq.write_table(t.set_column(t.schema.get_field_index("next.done"), "next.done",
                                pa.array([False] * 4 + [True] + [False] * 2 + [True])), path)
    meta = json.loads((out / "meta" / "info.json").read_text())
    for k in ("observation.state", "next.reward", "navren.observation_only"):
        del meta["features"][k]
    (out / "meta" / "info.json").write_text(json.dumps(meta))

    class Wall:  # every frame 0.5 m from a wall
        def estimate(self, img):
            return np.full(img.shape[:2], 0.5)

    with ReplayStore(tmp_path / "other.sqlite") as other:
        n = import_lerobot(out, other, "elsewhere", estimator=Wall())
        rows = flown(other, "elsewhere")
    assert n == 8 and len(rows) == 8  # every row acts; each episode's last (done) row is terminal
    assert [r[2] for r in rows] == [0, 0, 0, 0, 1, 0, 0, 1]
    assert all(-1.0 <= r[1] <= 1.0 for r in rows) and len({round(r[4], 6) for r in rows}) == 1


@pytest.mark.parametrize("damage, says", [
    (lambda d: (d / "meta" / "info.json").unlink(), "no meta/info.json"),
    (lambda d: (d / "meta" / "info.json").write_text('{"codebase_version": "v2.1"}'), "codebase_version 'v2.1'"),
    (lambda d: (d / "videos" / IMAGE_KEY / "chunk-000" / "file-000.mp4").write_bytes(b"not a video"), "undecodable video"),
])
def test_a_broken_dataset_is_refused_with_what_is_wrong(store, tmp_path, damage, says):
    export_lerobot(store, "demo", tmp_path / "ds")
    damage(tmp_path / "ds")
    with ReplayStore(tmp_path / "other.sqlite") as other:
        with pytest.raises(LeRobotError, match=says):
            import_lerobot(tmp_path / "ds", other, "x")
        assert other.counts("x")["transitions"] == 0  # nothing half-imported


def test_the_cli_exports_and_imports_a_lerobot_folder(store, tmp_path):
    store.close()
    run = [sys.executable, "-m", "server", "data"]
    r = subprocess.run(run + ["export", "--data-dir", str(tmp_path), "--session", "demo", "--format", "lerobot",
                              "--out", str(tmp_path / "ds")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "as a LeRobot v3.0 dataset" in r.stdout, r.stderr
    r = subprocess.run(run + ["import", "--data-dir", str(tmp_path), "--session", "copy", str(tmp_path / "ds")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "imported 6 expert transitions" in r.stdout, r.stderr
    r = subprocess.run(run + ["import", "--data-dir", str(tmp_path), "--session", "x", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "no meta/info.json" in r.stderr
