"""Expert demonstrations in the LeRobot dataset format, v3.0 (Hugging Face's robot-learning
tool chain): export a session's D_E, and import such a folder as D_E.

Layout written (LeRobot's own paths and column names):
    meta/info.json                                   features, fps, path templates
    meta/stats.json                                  per-feature mean/std/min/max/count
    meta/tasks.parquet                               the one task, by index
    meta/episodes/chunk-000/file-000.parquet         per-episode lengths and offsets
    data/chunk-000/file-000.parquet                  one row per frame
    videos/observation.images.front/chunk-000/file-000.mp4   every episode's frames, H.264

A LeRobot episode is a chain of flown expert transitions, each one's s' the next one's s; a
break in the chain (a recovery, a restart) starts the next episode. The chain's last s' is a
frame of its own with `navren.observation_only` true: it ends the episode and was not acted
from. The §IV-D.b aggregated points are derived from recoveries and are not exported.
"""

import json
from pathlib import Path

import cv2
import numpy as np

CODEBASE_VERSION = "v3.0"
IMAGE_KEY = "observation.images.front"
FPS = 10  # frames per second of the timestamps: the sim's and the drone's command rate, about
TASK = "fly forward through the building without touching anything"
DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
VIDEO = f"videos/{IMAGE_KEY}/chunk-000/file-000.mp4"
ACTIONS = ["forward", "left", "right"]


class LeRobotError(ValueError):
    pass


def _features(h: int, w: int) -> dict:
    scalar = {"shape": [1], "names": None}
    return {
        IMAGE_KEY: {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                    "info": {"video.height": h, "video.width": w, "video.codec": "h264", "video.pix_fmt": "yuv420p",
                             "video.is_depth_map": False, "video.fps": FPS, "video.channels": 3, "has_audio": False}},
        "observation.state": {"dtype": "float32", "shape": [3], "names": ["d_l", "d_c", "d_r"]},
        "action": {"dtype": "int64", "shape": [1], "names": ACTIONS},
        "next.reward": {"dtype": "float32", **scalar},
        "next.done": {"dtype": "bool", **scalar},
        "navren.observation_only": {"dtype": "bool", **scalar},
        **{k: {"dtype": t, **scalar} for k, t in (("timestamp", "float32"), ("frame_index", "int64"),
                                                   ("episode_index", "int64"), ("index", "int64"),
                                                   ("task_index", "int64"))}}


def _chains(obs: dict, trs: list) -> list[list]:
    """The flown (not aggregated) transitions, cut into chains where s' is the next one's s."""
    flown = [t for t in trs if not t[9]]
    chains: list[list] = []
    for t in flown:
        if chains and chains[-1][-1][6] == t[3] and not chains[-1][-1][7]:
            chains[-1].append(t)
        else:
            chains.append([t])
    return chains


def export_lerobot(store, session: str, out: Path) -> dict:
    """Writes the session's D_E as a LeRobot v3.0 dataset in `out` (which must be empty or absent)."""
    import tempfile

    import pyarrow as pa
    import pyarrow.parquet as pq

    from server.rl.replay import _read_dataset

    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise LeRobotError(f"{out} is not empty: a LeRobot dataset is written into a new folder")
    with tempfile.TemporaryDirectory() as tmp:
        store.export_expert(Path(tmp) / "d.sqlite", session)
        obs_rows, trs = _read_dataset(Path(tmp) / "d.sqlite")
    obs = {o[0]: o for o in obs_rows}
    chains = _chains(obs, trs)
    if not chains:
        raise LeRobotError(f"session {session!r} has no expert transitions to export")
    frames, rows, episodes = [], [], []
    for ep, chain in enumerate(chains):
        start = len(rows)
        for i, t in enumerate(chain + [None]):
            o = obs[chain[-1][6]] if t is None else obs[t[3]]
            frames.append(o[4])
            rows.append({"observation.state": [float(x) for x in o[5:8]], "action": 0 if t is None else t[4],
                         "next.reward": 0.0 if t is None else t[5], "next.done": t is None or bool(t[7]),
                         "navren.observation_only": t is None, "timestamp": i / FPS, "frame_index": i,
                         "episode_index": ep, "index": len(rows), "task_index": 0})
        episodes.append({"episode_index": ep, "tasks": [TASK], "length": len(rows) - start, "data/chunk_index": 0,
                         "data/file_index": 0, "dataset_from_index": start, "dataset_to_index": len(rows),
                         f"videos/{IMAGE_KEY}/chunk_index": 0, f"videos/{IMAGE_KEY}/file_index": 0,
                         f"videos/{IMAGE_KEY}/from_timestamp": start / FPS,
                         f"videos/{IMAGE_KEY}/to_timestamp": len(rows) / FPS,
                         "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
    images = [cv2.cvtColor(cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
              for j in frames]
    h, w = images[0].shape[:2]
    for sub in (DATA, EPISODES, VIDEO):
        (out / sub).parent.mkdir(parents=True, exist_ok=True)
    _write_video(out / VIDEO, images)
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    types = {"observation.state": pa.list_(pa.float32(), 3), "action": pa.int64(), "next.reward": pa.float32(),
             "next.done": pa.bool_(), "navren.observation_only": pa.bool_(), "timestamp": pa.float32(),
             "frame_index": pa.int64(), "episode_index": pa.int64(), "index": pa.int64(), "task_index": pa.int64()}
    pq.write_table(pa.table({k: pa.array(v, types[k]) for k, v in cols.items()}), out / DATA)
    pq.write_table(pa.Table.from_pylist(episodes), out / EPISODES)
    _write_tasks(out / "meta" / "tasks.parquet")
    features = _features(h, w)
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": "parrot_ardrone2", "total_episodes": len(episodes),
            "total_frames": len(rows), "total_tasks": 1, "chunks_size": 1000, "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 500, "fps": FPS, "splits": {"train": f"0:{len(episodes)}"},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
            "features": features, "navren": {"session": session, "transitions": sum(map(len, chains))}}
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=2) + "\n")
    (out / "meta" / "stats.json").write_text(json.dumps(_stats(cols, images), indent=2) + "\n")
    return info


def _write_video(path: Path, images: list[np.ndarray]) -> None:
    import av

    with av.open(str(path), "w") as box:
        stream = box.add_stream("libx264", rate=FPS)
        stream.height, stream.width = images[0].shape[:2]
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": "18", "g": "2"}  # near-lossless; a key frame every 2 for random access
        for img in images:
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                box.mux(packet)
        for packet in stream.encode():
            box.mux(packet)


def _write_tasks(path: Path) -> None:
    """tasks.parquet as pandas writes it (LeRobot reads it with pandas: the task string is the index)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    pandas_meta = {"index_columns": ["__index_level_0__"], "column_indexes": [], "columns": [
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
        {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object",
         "metadata": None}], "pandas_version": "2.2.0", "creator": {"library": "pyarrow", "version": pa.__version__}}
    table = pa.table({"task_index": pa.array([0], pa.int64()), "__index_level_0__": pa.array([TASK])})
    pq.write_table(table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()}), path)


def _stats(cols: dict, images: list[np.ndarray]) -> dict:
    def of(x: np.ndarray) -> dict:
        return {"mean": x.mean(0).tolist(), "std": x.std(0).tolist(), "min": x.min(0).tolist(),
                "max": x.max(0).tolist(), "count": [len(x)]}

    out = {k: of(np.asarray(v, np.float64).reshape(len(v), -1)) for k, v in cols.items()}
    px = np.stack(images)[::max(1, len(images) // 100)].astype(np.float64) / 255.0  # ≤ 100 frames, as LeRobot samples
    per = px.reshape(-1, 3)
    out[IMAGE_KEY] = {k: [[[v]] for v in vals] for k, vals in
                      (("mean", per.mean(0)), ("std", per.std(0)), ("min", per.min(0)), ("max", per.max(0)))}
    out[IMAGE_KEY]["count"] = [len(px)]
    return out


# -- import ---------------------------------------------------------------------------------
def read_info(folder: Path) -> dict:
    """meta/info.json of a LeRobot v3.0 dataset, checked for what an import needs."""
    p = Path(folder) / "meta" / "info.json"
    if not p.is_file():
        raise LeRobotError(f"{folder}: no meta/info.json, not a LeRobot dataset folder")
    try:
        info = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise LeRobotError(f"{p}: unreadable ({e})") from None
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise LeRobotError(f"{p}: codebase_version {info.get('codebase_version')!r}; this reads {CODEBASE_VERSION!r} "
                           "(LeRobot converts older datasets with its convert_dataset_v21_to_v30 script)")
    features = info.get("features") or {}
    if "action" not in features:
        raise LeRobotError(f"{p}: no 'action' feature")
    if not _image_key(features):
        raise LeRobotError(f"{p}: no camera feature (observation.images.*, stored as video)")
    return info


def _image_key(features: dict) -> str | None:
    keys = [k for k, f in features.items() if k.startswith("observation.images.") and f.get("dtype") == "video"]
    return IMAGE_KEY if IMAGE_KEY in keys else (keys[0] if keys else None)


def import_lerobot(folder: Path, store, session: str, estimator=None) -> int:
    """Adds a LeRobot v3.0 dataset's episodes to `session` as expert transitions D_E.

    Actions must be ours (0 forward, 1 left, 2 right). The reward windows come from
    `observation.state` when it holds d_l, d_c, d_r, else from `estimator` (learned depth by default)
    on the frames; the reward from `next.reward`, else Algorithm 1 on those windows.
    """
    import pyarrow.parquet as pq

    folder = Path(folder)
    info = read_info(folder)
    features, key = info["features"], _image_key(info["features"])
    try:
        data = pq.ParquetDataset(sorted((folder / "data").glob("chunk-*/file-*.parquet"))).read().to_pylist()
        episodes = pq.ParquetDataset(sorted((folder / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
                                     ).read().to_pylist()
    except (OSError, ValueError) as e:
        raise LeRobotError(f"{folder}: unreadable parquet ({e})") from None
    if not data or not episodes:
        raise LeRobotError(f"{folder}: no frames or no episodes")
    bad = sorted({r["action"] for r in data if _action(r["action"]) not in (0, 1, 2)}, key=str)
    if bad:
        raise LeRobotError(f"{folder}: actions {bad[:5]} are not ours (0 forward, 1 left, 2 right)")
    frames = _episode_frames(folder, info, key, episodes)
    by_ep: dict[int, list] = {}
    for r in sorted(data, key=lambda r: (r["episode_index"], r["frame_index"])):
        by_ep.setdefault(r["episode_index"], []).append(r)
    state_names = (features.get("observation.state") or {}).get("names")
    windows = _window_source(state_names, estimator)
    obs, trs = [], []
    for ep in sorted(by_ep):
        rows, imgs = by_ep[ep], frames.get(ep)
        if imgs is None or len(imgs) != len(rows):
            raise LeRobotError(f"{folder}: episode {ep} has {len(rows)} rows and {0 if imgs is None else len(imgs)} "
                               "video frames")
        ids = []
        for r, img in zip(rows, imgs):
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])
            ids.append(len(obs))
            obs.append((len(obs), session, ep, r["frame_index"], jpeg.tobytes(), *windows(r, img)))
        for i, r in enumerate(rows):
            if r.get("navren.observation_only"):
                continue
            done = bool(_scalar(r.get("next.done", False)))
            if i + 1 < len(rows):
                s2 = ids[i + 1]
            elif done:
                s2 = ids[i]  # the episode ends here: a terminal transition's s' is never read
            else:
                continue  # no s' to learn from
            a = _action(r["action"])
            rew = _scalar(r["next.reward"]) if r.get("next.reward") is not None else _reward(obs[ids[i]], a, obs[s2])
            trs.append((len(trs), session, f"lerobot:{folder.name}", ids[i], a, float(np.clip(rew, -1.0, 1.0)),
                        s2, int(done), 1, 0, ep, int(r["frame_index"])))
    if not trs:
        raise LeRobotError(f"{folder}: no transition with a next frame to import")
    return store.import_rows(obs, trs, session)


def _scalar(x):
    return x[0] if isinstance(x, list) else x


def _action(x) -> int | None:
    x = _scalar(x)
    return int(x) if isinstance(x, (int, np.integer)) and not isinstance(x, bool) else None


def _window_source(names, estimator):
    if names == ["d_l", "d_c", "d_r"]:
        return lambda r, img: tuple(float(v) for v in r["observation.state"])
    from server.depth.estimator import make_estimator
    from server.rl.reward import RewardSettings, depth_values

    est, settings = estimator or make_estimator("learned"), RewardSettings()
    return lambda r, img: depth_values(est.estimate(img), settings).scaled


def _reward(o, a: int, o2) -> float:
    """Algorithm 1 from the scaled windows of s and s' (the metric distances are not needed)."""
    from types import SimpleNamespace

    from protocol import Action
    from server.rl.reward import RewardSettings, reward_from_windows

    def w(row):
        return SimpleNamespace(scaled=tuple(row[5:8]), d_l=None, d_c=None, d_r=None)

    return reward_from_windows(w(o), [Action.forward, Action.left, Action.right][a], w(o2), RewardSettings()).value


def _episode_frames(folder: Path, info: dict, key: str, episodes: list[dict]) -> dict[int, list[np.ndarray]]:
    """Each episode's frames, cut from its video file by the episode's timestamps."""
    import av

    template, fps = info.get("video_path") or "", float(info.get("fps") or FPS)
    decoded: dict[Path, list[tuple[float, np.ndarray]]] = {}
    out = {}
    for e in episodes:
        path = folder / template.format(video_key=key, chunk_index=e[f"videos/{key}/chunk_index"],
                                        file_index=e[f"videos/{key}/file_index"])
        if path not in decoded:
            if not path.is_file():
                raise LeRobotError(f"{folder}: episode {e['episode_index']}'s video {path} is missing")
            try:
                with av.open(str(path)) as box:
                    decoded[path] = [(float(f.pts * f.time_base), f.to_ndarray(format="rgb24"))
                                     for f in box.decode(video=0)]
            except av.error.FFmpegError as err:
                raise LeRobotError(f"{path}: undecodable video ({err})") from None
        t0, t1 = e[f"videos/{key}/from_timestamp"], e[f"videos/{key}/to_timestamp"]
        half = 0.5 / fps  # a frame belongs to the episode whose span holds its time
        out[e["episode_index"]] = [img for t, img in decoded[path] if t0 - half <= t < t1 - half]
    return out
