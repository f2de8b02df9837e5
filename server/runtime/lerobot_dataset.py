"""A session's flights in the LeRobot dataset format, v3.0 (Hugging Face's robot-learning tool
chain): export its D_E, its online data or both, and import such a folder as D_E.

Layout written (LeRobot's own paths and column names, then one file of ours):
    meta/info.json                                   features, fps, path templates
    meta/stats.json                                  per-feature min/max/mean/std/count, q01…q99
    meta/tasks.parquet                               the one task, by index
    meta/episodes/chunk-000/file-000.parquet         per-episode lengths and offsets
    data/chunk-000/file-000.parquet                  one row per acted frame
    videos/observation.images.front/chunk-000/file-000.mp4   every episode's frames, H.264
    meta/navren/episode_ends.parquet                 each episode's last s' (PNG and windows)

A LeRobot episode is a chain of flown transitions of one part (expert or online), each one's s'
the next one's s; a break in the chain (a recovery, a restart) starts the next episode. Every
row was acted from: the chain's last s' is no row of the dataset (a row needs an action, and a
behaviour-cloning loader trains on every row's), so it is kept in episode_ends.parquet, which
LeRobot does not read and our import does. `next.done` is true where s' is terminal (a crash),
as LeRobot's offline RL buffer reads it; a chain cut without a crash ends with it false. The
§IV-D.b aggregated points are derived from recoveries and are not exported.
"""

import json
import sqlite3
from collections import namedtuple
from pathlib import Path

import cv2
import numpy as np

from server.rl.method import DEFAULT_METHOD, reward_settings

CODEBASE_VERSION = "v3.0"
IMAGE_KEY = "observation.images.front"
FPS = 10  # frames per second of the timestamps: the sim's and the drone's command rate, about
TASK = "fly forward through the building without touching anything"
DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
VIDEO = f"videos/{IMAGE_KEY}/chunk-000/file-000.mp4"
ENDS = "meta/navren/episode_ends.parquet"
ACTIONS = ["forward", "left", "right"]  # the action's labels: its value is the index
PARTS = {"expert": (1,), "online": (0,), "all": (0, 1)}  # --part: the transitions' `expert` values
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}  # LeRobot's keys and levels

Tr = namedtuple("Tr", "s a r s2 terminal expert")


class LeRobotError(ValueError):
    pass


def _features(h: int, w: int) -> dict:
    scalar = {"shape": [1], "names": None}
    return {
        IMAGE_KEY: {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                    "info": {"video.height": h, "video.width": w, "video.codec": "h264", "video.pix_fmt": "yuv420p",
                             "video.is_depth_map": False, "video.fps": FPS, "video.channels": 3, "has_audio": False}},
        "observation.state": {"dtype": "float32", "shape": [3], "names": ["d_l", "d_c", "d_r"]},
        # One discrete value, so one name (LeRobot names a vector's dimensions); the classes are labels.
        "action": {"dtype": "int64", "shape": [1], "names": ["action"], "info": {"labels": ACTIONS}},
        "next.reward": {"dtype": "float32", **scalar},
        "next.done": {"dtype": "bool", **scalar},
        "navren.expert": {"dtype": "bool", **scalar},  # D_E (true) or online flight (false)
        **{k: {"dtype": t, **scalar} for k, t in (("timestamp", "float32"), ("frame_index", "int64"),
                                                   ("episode_index", "int64"), ("index", "int64"),
                                                   ("task_index", "int64"))}}


def _read_part(store, session: str, part: str) -> tuple[dict, list[Tr]]:
    """The session's flown (not aggregated) transitions of `part`, oldest first, and their frames
    (bytes, encoding, windows), read from the store's tables through a read-only connection."""
    if part not in PARTS:
        raise LeRobotError(f"unknown part {part!r}; choose one of {', '.join(PARTS)}")
    which = f"session=? AND aggregated=0 AND expert IN ({','.join('?' * len(PARTS[part]))})"
    args = (session, *PARTS[part])
    db = sqlite3.connect(f"{Path(store.path).resolve().as_uri()}?mode=ro", uri=True)
    try:
        trs = [Tr(*r) for r in db.execute("SELECT s_id, action, reward, s2_id, terminal, expert FROM transitions "
                                          f"WHERE {which} ORDER BY id", args)]
        enc = "encoding" if any(r[1] == "encoding" for r in db.execute("PRAGMA table_info(observations)")) \
            else "'jpeg'"  # a store older than the frame encodings holds JPEG
        obs = {i: (data, e, (dl, dc, dr)) for i, data, e, dl, dc, dr in db.execute(
            f"SELECT id, jpeg, {enc}, d_l, d_c, d_r FROM observations WHERE id IN (SELECT s_id FROM transitions "
            f"WHERE {which} UNION SELECT s2_id FROM transitions WHERE {which})", args * 2)}
    finally:
        db.close()
    return obs, trs


def _image(o) -> np.ndarray:
    """A stored frame as H×W×3 RGB (frames are decoded one at a time: an online part is large)."""
    from server.rl.replay import decode_frame

    return decode_frame(o[0], o[1])


def _chains(trs: list[Tr]) -> list[list[Tr]]:
    """Transitions cut into chains where s' is the next one's s and the part stays the same."""
    chains: list[list[Tr]] = []
    for t in trs:
        last = chains[-1][-1] if chains else None
        if last and last.s2 == t.s and not last.terminal and last.expert == t.expert:
            chains[-1].append(t)
        else:
            chains.append([t])
    return chains


def export_lerobot(store, session: str, out: Path, part: str = "expert") -> dict:
    """Writes the session's `part` (expert: D_E; online: the online flights; all: both, each episode
    one part) as a LeRobot v3.0 dataset in `out` (which must be empty or absent)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise LeRobotError(f"{out} is not empty: a LeRobot dataset is written into a new folder")
    obs, trs = _read_part(store, session, part)
    chains = _chains(trs)
    if not chains:
        raise LeRobotError(f"session {session!r} has no {'' if part == 'all' else part + ' '}transitions to export")
    shown, rows, episodes, ends = [], [], [], []  # shown: the observation id of each row
    for ep, chain in enumerate(chains):
        start = len(rows)
        for i, t in enumerate(chain):
            shown.append(t.s)
            rows.append({"observation.state": list(obs[t.s][2]), "action": t.a, "next.reward": t.r,
                         "next.done": bool(t.terminal), "navren.expert": bool(t.expert), "timestamp": i / FPS,
                         "frame_index": i, "episode_index": ep, "index": len(rows), "task_index": 0})
        last = obs[chain[-1].s2]
        ends.append({"episode_index": ep, "frame_index": len(chain), "observation.state": list(last[2]),
                     IMAGE_KEY: cv2.imencode(".png", cv2.cvtColor(_image(last), cv2.COLOR_RGB2BGR))[1].tobytes()})
        episodes.append({"episode_index": ep, "tasks": [TASK], "length": len(rows) - start, "data/chunk_index": 0,
                         "data/file_index": 0, "dataset_from_index": start, "dataset_to_index": len(rows),
                         f"videos/{IMAGE_KEY}/chunk_index": 0, f"videos/{IMAGE_KEY}/file_index": 0,
                         f"videos/{IMAGE_KEY}/from_timestamp": start / FPS,
                         f"videos/{IMAGE_KEY}/to_timestamp": len(rows) / FPS,
                         "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
    h, w = _image(obs[shown[0]]).shape[:2]
    for sub in (DATA, EPISODES, VIDEO, ENDS):
        (out / sub).parent.mkdir(parents=True, exist_ok=True)
    _write_video(out / VIDEO, (_image(obs[i]) for i in shown), h, w)
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    state = pa.list_(pa.float32(), 3)
    types = {"observation.state": state, "action": pa.int64(), "next.reward": pa.float32(),
             "next.done": pa.bool_(), "navren.expert": pa.bool_(), "timestamp": pa.float32(),
             "frame_index": pa.int64(), "episode_index": pa.int64(), "index": pa.int64(), "task_index": pa.int64()}
    pq.write_table(pa.table({k: pa.array(v, types[k]) for k, v in cols.items()}), out / DATA)
    pq.write_table(pa.Table.from_pylist(episodes), out / EPISODES)
    pq.write_table(pa.Table.from_pylist(ends, pa.schema([("episode_index", pa.int64()), ("frame_index", pa.int64()),
                                                          ("observation.state", state), (IMAGE_KEY, pa.binary())])),
                   out / ENDS)
    _write_tasks(out / "meta" / "tasks.parquet")
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": "parrot_ardrone2", "total_episodes": len(episodes),
            "total_frames": len(rows), "total_tasks": 1, "chunks_size": 1000, "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 500, "fps": FPS, "splits": {"train": f"0:{len(episodes)}"},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
            "features": _features(h, w),
            "navren": {"session": session, "part": part, "transitions": len(rows), "episode_ends": ENDS}}
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=2) + "\n")
    (out / "meta" / "stats.json").write_text(json.dumps(_stats(cols, [obs[i] for i in shown]), indent=2) + "\n")
    return info


def _write_video(path: Path, images, h: int, w: int) -> None:
    import av

    with av.open(str(path), "w") as box:
        stream = box.add_stream("libx264", rate=FPS)
        stream.height, stream.width = h, w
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


def _stats(cols: dict, frames: list) -> dict:
    """stats.json as LeRobot's compute_stats writes it: per dimension over all rows; the camera per
    channel over sampled frames, in [0, 1], each value of shape [3, 1, 1]. LeRobot's quantiles come
    from 5000-bin histograms; these are exact (np.quantile)."""
    def of(x: np.ndarray) -> dict:
        return {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0),
                **{k: np.quantile(x, q, axis=0) for k, q in QUANTILES.items()}}

    out = {k: {s: a.tolist() for s, a in of(np.asarray(v, np.float64).reshape(len(v), -1)).items()}
           | {"count": [len(v)]} for k, v in cols.items()}
    # LeRobot's sampling: 100 frames up to ~500, then n^0.75 (at most 10,000), evenly spaced; an
    # image 300 px or more across is read every int(side / 150)-th pixel.
    n = len(frames)
    picks = np.round(np.linspace(0, n - 1, max(min(100, n), min(int(n ** 0.75), 10_000)))).astype(int)
    side = max(_image(frames[0]).shape[:2])
    step = int(side / 150) if side >= 300 else 1
    px = np.concatenate([_image(frames[i])[::step, ::step].reshape(-1, 3) for i in picks]) / 255.0
    out[IMAGE_KEY] = {s: a.reshape(3, 1, 1).tolist() for s, a in of(px).items()} | {"count": [len(picks)]}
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
    labels = (features["action"].get("info") or {}).get("labels")
    if labels is not None and labels != ACTIONS:
        raise LeRobotError(f"{p}: action labels {labels} are not ours {ACTIONS}")
    if not _image_key(features):
        raise LeRobotError(f"{p}: no camera feature (observation.images.*, stored as video)")
    return info


def _image_key(features: dict) -> str | None:
    keys = [k for k, f in features.items() if k.startswith("observation.images.") and f.get("dtype") == "video"]
    return IMAGE_KEY if IMAGE_KEY in keys else (keys[0] if keys else None)


def import_reward(store, session: str, method: str = DEFAULT_METHOD):
    """(settings, where from) of the reward an import computes: the session's own, when the store
    holds its config (its flights were scored so), else `method`'s."""
    from server.rl.reward import RewardSettings

    config = (store.load_state(session) or {}).get("config") or {}
    if "reward" in config:
        return RewardSettings.model_validate(config["reward"]), f"session {session}'s own ({config.get('method')})"
    if "method" in config:
        return reward_settings(config["method"]), f"session {session}'s method ({config['method']})"
    return reward_settings(method), f"the {method} method"


def import_lerobot(folder: Path, store, session: str, estimator=None, method: str = DEFAULT_METHOD) -> int:
    """Adds a LeRobot v3.0 dataset's expert episodes to `session` as D_E; returns the transitions added.

    Actions must be ours (0 forward, 1 left, 2 right). Episodes marked `navren.expert` false (an
    export's online part) are left out: D_E is never evicted and its actions are taught as the
    expert's, which ε-greedy flights are not. The reward windows come from `observation.state` when
    it holds d_l, d_c, d_r, else from `estimator` (learned depth by default) on the frames; the
    reward from `next.reward`, else Algorithm 1 with `import_reward`'s settings.
    """
    import pyarrow.parquet as pq

    folder = Path(folder)
    info = read_info(folder)
    features, key = info["features"], _image_key(info["features"])
    try:
        data = pq.ParquetDataset(sorted((folder / "data").glob("chunk-*/file-*.parquet"))).read().to_pylist()
        episodes = pq.ParquetDataset(sorted((folder / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
                                     ).read().to_pylist()
        ends = {e["episode_index"]: e for e in pq.read_table(folder / ENDS).to_pylist()} \
            if (folder / ENDS).is_file() else {}
    except (OSError, ValueError, KeyError) as e:
        raise LeRobotError(f"{folder}: unreadable parquet ({e})") from None
    if not data or not episodes:
        raise LeRobotError(f"{folder}: no frames or no episodes")
    bad = sorted({r["action"] for r in data if _action(r["action"]) not in (0, 1, 2)}, key=str)
    if bad:
        raise LeRobotError(f"{folder}: actions {bad[:5]} are not ours (0 forward, 1 left, 2 right)")
    settings, _ = import_reward(store, session, method)
    frames = _episode_frames(folder, info, key, episodes)
    by_ep: dict[int, list] = {}
    for r in sorted(data, key=lambda r: (r["episode_index"], r["frame_index"])):
        by_ep.setdefault(r["episode_index"], []).append(r)
    windows = _window_source((features.get("observation.state") or {}).get("names"), estimator, settings)
    obs, trs = [], []

    def add(ep, step, img, win) -> int:
        ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])
        obs.append((len(obs), session, ep, step, jpeg.tobytes(), *win))
        return len(obs) - 1

    for ep in sorted(by_ep):
        rows, imgs = by_ep[ep], frames.get(ep)
        if rows[0].get("navren.expert") is False:
            continue
        if imgs is None or len(imgs) != len(rows):
            raise LeRobotError(f"{folder}: episode {ep} has {len(rows)} rows and {0 if imgs is None else len(imgs)} "
                               "video frames")
        ids = [add(ep, r["frame_index"], img, windows(r, img)) for r, img in zip(rows, imgs)]
        if (end := ends.get(ep)) is not None:  # our export's last s', after the episode's rows
            if end["frame_index"] != len(rows):
                raise LeRobotError(f"{folder / ENDS}: episode {ep}'s last s' is frame {end['frame_index']}, "
                                   f"the episode has {len(rows)} rows")
            img = cv2.cvtColor(cv2.imdecode(np.frombuffer(end[IMAGE_KEY], np.uint8), cv2.IMREAD_COLOR),
                               cv2.COLOR_BGR2RGB)
            ids.append(add(ep, len(rows), img, tuple(float(v) for v in end["observation.state"])))
        for i, r in enumerate(rows):
            if r.get("navren.observation_only"):  # older exports wrote the last s' as a row of its own
                continue
            done = bool(_scalar(r.get("next.done", False)))
            if i + 1 < len(ids):
                s2 = ids[i + 1]
            elif done:
                s2 = ids[i]  # the episode ends in a terminal transition whose s' it lacks: never read
            else:
                continue  # no s' to learn from
            a = _action(r["action"])
            rew = (_scalar(r["next.reward"]) if r.get("next.reward") is not None
                   else _reward(obs[ids[i]], a, obs[s2], settings))
            trs.append((len(trs), session, f"lerobot:{folder.name}", ids[i], a, float(np.clip(rew, -1.0, 1.0)),
                        s2, int(done), 1, 0, ep, int(r["frame_index"])))
    if not trs:
        raise LeRobotError(f"{folder}: no expert transition with a next frame to import")
    return store.import_rows(obs, trs, session)


def _scalar(x):
    return x[0] if isinstance(x, list) else x


def _action(x) -> int | None:
    x = _scalar(x)
    return int(x) if isinstance(x, (int, np.integer)) and not isinstance(x, bool) else None


def _window_source(names, estimator, settings):
    if names == ["d_l", "d_c", "d_r"]:
        return lambda r, img: tuple(float(v) for v in r["observation.state"])
    from server.depth.estimator import make_estimator
    from server.rl.reward import depth_values

    est = estimator or make_estimator("learned")
    return lambda r, img: depth_values(est.estimate(img), settings).scaled


def _reward(o, a: int, o2, settings) -> float:
    """Algorithm 1 from the scaled windows of s and s' (the metric distances are not needed)."""
    from types import SimpleNamespace

    from protocol import Action
    from server.rl.reward import reward_from_windows

    def w(row):
        return SimpleNamespace(scaled=tuple(row[5:8]), d_l=None, d_c=None, d_r=None)

    return reward_from_windows(w(o), [Action.forward, Action.left, Action.right][a], w(o2), settings).value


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
