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
from server.runtime.lerobot_dataset import ENDS, IMAGE_KEY, LeRobotError, export_lerobot, import_lerobot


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
    assert (meta["total_episodes"], meta["total_frames"], meta["navren"]["transitions"]) == (2, 4 + 2, 6)
    assert meta["navren"]["part"] == "expert"
    assert meta["features"][IMAGE_KEY]["shape"] == [90, 160, 3] and meta["splits"] == {"train": "0:2"}
    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [r["action"] for r in data] == [0, 1, 0, 2, 0, 1]
    assert [r["next.done"] for r in data] == [False, False, False, True, False, False]  # s' terminal: the crash
    assert [r["navren.expert"] for r in data] == [True] * 6
    assert [r["index"] for r in data] == list(range(6)) and [r["frame_index"] for r in data] == [0, 1, 2, 3, 0, 1]
    assert data[1]["observation.state"] == pytest.approx([0.1, 0.2, 0.05])
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [(e["dataset_from_index"], e["dataset_to_index"], e["length"]) for e in eps] == [(0, 4, 4), (4, 6, 2)]
    assert eps[1][f"videos/{IMAGE_KEY}/from_timestamp"] == pytest.approx(0.4)
    tasks = pq.read_table(out / "meta" / "tasks.parquet")
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["__index_level_0__"]
    with av.open(str(out / "videos" / IMAGE_KEY / "chunk-000" / "file-000.mp4")) as box:
        assert box.streams.video[0].codec_context.name == "h264"
        assert sum(1 for _ in box.decode(video=0)) == 6


def test_every_row_is_an_acted_frame_and_the_last_s2_is_kept_apart(store, tmp_path):
    """A behaviour-cloning loader trains on every row's action: no row may be a frame nothing was done
    from. Each episode's last s' is in meta/navren/episode_ends.parquet, with its windows."""
    out = tmp_path / "ds"
    export_lerobot(store, "demo", out)
    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    assert "navren.observation_only" not in data.column_names
    assert len(data) == json.loads((out / "meta" / "info.json").read_text())["navren"]["transitions"]
    ends = pq.read_table(out / ENDS).to_pylist()
    assert [(e["episode_index"], e["frame_index"]) for e in ends] == [(0, 4), (1, 2)]
    assert ends[0]["observation.state"] == pytest.approx([0.4, 0.2, 0.2])  # o[4], the crash's s'
    png = cv2.imdecode(np.frombuffer(ends[1][IMAGE_KEY], np.uint8), cv2.IMREAD_COLOR)
    want = cv2.imdecode(np.frombuffer(frame(7), np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(png, want)  # PNG: the stored frame, losslessly


def test_the_action_is_one_discrete_value_named_once_with_its_labels(store, tmp_path):
    export_lerobot(store, "demo", tmp_path / "ds")
    features = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())["features"]
    for k, f in features.items():
        if f["names"] is not None and f["dtype"] != "video":
            assert len(f["names"]) == f["shape"][0], k  # names match the shape, as LeRobot reads them
    assert features["action"] == {"dtype": "int64", "shape": [1], "names": ["action"],
                                  "info": {"labels": ["forward", "left", "right"]}}


def test_stats_have_lerobots_keys_and_quantiles(store, tmp_path):
    export_lerobot(store, "demo", tmp_path / "ds")
    stats = json.loads((tmp_path / "ds" / "meta" / "stats.json").read_text())
    keys = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
    features = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())["features"]
    assert set(stats) == set(features)
    for k, st in stats.items():
        assert set(st) == keys, k
        assert st["count"] == [6], k  # every row; the camera: every frame of 6 (LeRobot samples 100 at most)
        lo, q01, q50, q99, hi = (np.array(st[q]) for q in ("min", "q01", "q50", "q99", "max"))
        assert np.all(lo <= q01) and np.all(q01 <= q50) and np.all(q50 <= q99) and np.all(q99 <= hi), k
    assert stats["action"]["max"] == [2.0] and stats["action"]["q50"] == [0.5]  # actions 0 1 0 2 0 1
    assert stats["observation.state"]["q50"] == pytest.approx([0.25, 0.2, 0.125])
    img = {s: np.array(v) for s, v in stats[IMAGE_KEY].items() if s != "count"}
    assert all(v.shape == (3, 1, 1) and np.all((0 <= v) & (v <= 1)) for v in img.values())


def test_the_online_part_and_both_parts_export(store, tmp_path):
    info = export_lerobot(store, "demo", tmp_path / "online", part="online")
    data = pq.read_table(tmp_path / "online" / "data" / "chunk-000" / "file-000.parquet").to_pylist()
    assert info["navren"]["part"] == "online" and info["total_episodes"] == 1
    assert [(r["action"], r["navren.expert"]) for r in data] == [(0, False)]
    assert data[0]["next.reward"] == pytest.approx(0.3)
    info = export_lerobot(store, "demo", tmp_path / "all", part="all")
    data = pq.read_table(tmp_path / "all" / "data" / "chunk-000" / "file-000.parquet").to_pylist()
    assert (info["total_episodes"], info["total_frames"]) == (3, 7)
    assert [r["navren.expert"] for r in data] == [True] * 6 + [False]  # an episode is one part
    with ReplayStore(tmp_path / "other.sqlite") as other:  # an import adds D_E: the online episode stays out
        assert import_lerobot(tmp_path / "all", other, "again") == 6
        with pytest.raises(LeRobotError, match="no expert transition"):
            import_lerobot(tmp_path / "online", other, "again")
    with pytest.raises(LeRobotError, match="unknown part 'bogus'"):
        export_lerobot(store, "demo", tmp_path / "x", part="bogus")
    with pytest.raises(LeRobotError, match="no online transitions"):
        export_lerobot(store, "nobody", tmp_path / "y", part="online")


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


def strip(out, columns, done=None, ends=False):
    """An export without `columns` (and their features); with `ends` false, without our own file too,
    as if recorded elsewhere."""
    import pyarrow as pa

    path = out / "data" / "chunk-000" / "file-000.parquet"
    t = pq.read_table(path).drop_columns(columns)
    if done is not None:
        t = t.set_column(t.schema.get_field_index("next.done"), "next.done", pa.array(done))
    pq.write_table(t, path)
    if not ends:
        (out / ENDS).unlink()
    meta = json.loads((out / "meta" / "info.json").read_text())
    for k in columns:
        del meta["features"][k]
    del meta["navren"]
    (out / "meta" / "info.json").write_text(json.dumps(meta))


def test_a_dataset_from_elsewhere_gets_windows_and_rewards_computed(store, tmp_path):
    """No observation.state, no next.reward, no files of ours: a camera and actions only."""
    out = tmp_path / "ds"
    export_lerobot(store, "demo", out)
    strip(out, ["observation.state", "next.reward", "navren.expert"], done=[False] * 3 + [True] + [False, True])

    class Wall:  # every frame 0.5 m from a wall
        def estimate(self, img):
            return np.full(img.shape[:2], 0.5)

    with ReplayStore(tmp_path / "other.sqlite") as other:
        n = import_lerobot(out, other, "elsewhere", estimator=Wall())
        rows = flown(other, "elsewhere")
    assert n == 6 and len(rows) == 6  # every row acts; each episode's last (done) row is terminal
    assert [r[2] for r in rows] == [0, 0, 0, 1, 0, 1]
    assert all(-1.0 <= r[1] <= 1.0 for r in rows) and len({round(r[4], 6) for r in rows}) == 1


def test_computed_rewards_are_the_methods_and_a_stored_session_keeps_its_own(store, tmp_path):
    """navren charges reward_settings("navren").turn_cost (0.1) per turn; the paper charges nothing."""
    from server.rl.method import reward_settings
    from server.runtime.session_config import SessionConfig

    out = tmp_path / "ds"
    export_lerobot(store, "demo", out)
    strip(out, ["next.reward"], ends=True)
    with ReplayStore(tmp_path / "other.sqlite") as other:
        for session, method in (("p", "paper"), ("n", "navren")):
            import_lerobot(out, other, session, method=method)
        other.save_state("kept", {"config": SessionConfig(session="kept", method="paper").model_dump(mode="json")})
        import_lerobot(out, other, "kept", method="navren")  # the stored config wins over the flag
        paper, navren, kept = (flown(other, s) for s in ("p", "n", "kept"))
    cost = reward_settings("navren").turn_cost
    assert cost == pytest.approx(0.1) and reward_settings("paper").turn_cost == 0.0
    turns = [i for i, r in enumerate(paper) if r[0] in (1, 2)]
    assert turns == [1, 3, 5]
    for i, (p, n, k) in enumerate(zip(paper, navren, kept)):
        assert n[1] == pytest.approx(p[1] - (cost if i in turns else 0.0)) and k[1] == pytest.approx(p[1])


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


@pytest.mark.process  # `python -m server data export|import`
def test_the_cli_exports_and_imports_a_lerobot_folder(store, tmp_path):
    store.close()
    run = [sys.executable, "-m", "server", "data"]
    r = subprocess.run(run + ["export", "--data-dir", str(tmp_path), "--session", "demo", "--format", "lerobot",
                              "--out", str(tmp_path / "ds")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "as a LeRobot v3.0 dataset" in r.stdout, r.stderr
    r = subprocess.run(run + ["import", "--data-dir", str(tmp_path), "--session", "copy", "--method", "paper",
                              str(tmp_path / "ds")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "imported 6 expert transitions" in r.stdout, r.stderr
    assert "the paper method" in r.stdout
    r = subprocess.run(run + ["export", "--data-dir", str(tmp_path), "--session", "demo", "--format", "lerobot",
                              "--part", "online", "--out", str(tmp_path / "on")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and "exported 1 online transitions" in r.stdout, r.stderr
    r = subprocess.run(run + ["export", "--data-dir", str(tmp_path), "--session", "demo", "--part", "online",
                              "--out", str(tmp_path / "on.sqlite")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "holds the expert set only" in r.stderr
    r = subprocess.run(run + ["export", "--help"], capture_output=True, text=True, timeout=120)
    assert all(w in " ".join(r.stdout.split()) for w in ("expert: the expert set D_E", "online: the online flights"))
    r = subprocess.run(run + ["import", "--data-dir", str(tmp_path), "--session", "x", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "no meta/info.json" in r.stderr
