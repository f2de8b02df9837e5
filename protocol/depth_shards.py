"""The depth dataset format both sides share: the sim writes it, the server trains on it.

A folder with `manifest.json` and shards `shard-NNNNN.npz` (np.savez_compressed): `rgb`
uint8 [n, H, W, 3] and `depth_mm` uint16 [n, H, W] millimetres (0 = no return).
manifest: {"format": "navren-depth-dataset", "version": 1, "seed", "n", "width", "height",
           "shards": [{"file", "n", "sha256"}], "settings": {...}}
"""

import hashlib
import json
import zipfile
from pathlib import Path

import numpy as np

FORMAT, VERSION = "navren-depth-dataset", 1


def save_npz(path: Path, **arrays) -> str:
    """Like np.savez_compressed, but with fixed zip timestamps so equal data gives equal bytes; → sha256."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for key, a in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(a), allow_pickle=False)
    return hashlib.sha256(path.read_bytes()).hexdigest()



def write_shard(out_dir: str | Path, index: int, rgb: np.ndarray, depth_m: np.ndarray, **extra) -> dict:
    """Writes one shard; returns its manifest entry."""
    if rgb.dtype != np.uint8 or rgb.ndim != 4 or rgb.shape[3] != 3 or depth_m.shape != rgb.shape[:3]:
        raise ValueError(f"shard needs rgb uint8 [n,H,W,3] and depth [n,H,W], got {rgb.shape} {depth_m.shape}")
    mm = np.round(np.clip(np.nan_to_num(depth_m, nan=0.0), 0.0, 65.535) * 1000.0).astype(np.uint16)
    path = Path(out_dir) / f"shard-{index:05d}.npz"
    return {"file": path.name, "n": int(len(rgb)), "sha256": save_npz(path, rgb=rgb, depth_mm=mm, **extra)}


def write_manifest(out_dir: str | Path, shards: list[dict], seed: int, width: int, height: int,
                   settings: dict) -> Path:
    manifest = {"format": FORMAT, "version": VERSION, "seed": seed, "n": sum(s["n"] for s in shards),
                "width": width, "height": height, "shards": shards, "settings": settings}
    path = Path(out_dir) / "manifest.json"
    path.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    return path


def read_manifest(directory) -> dict:
    """The folder's manifest, checked for format, version and the fields the readers need."""
    d = Path(directory)
    try:
        m = json.loads((d / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{d}: no readable manifest.json ({e})") from None
    if not isinstance(m, dict) or m.get("format") != FORMAT or m.get("version") != VERSION:
        raise ValueError(f"{d}/manifest.json: not a {FORMAT} version {VERSION} manifest")
    try:
        int(m["n"]), int(m["height"]), int(m["width"]), list(m["shards"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{d}/manifest.json: missing or bad field ({e})") from None
    return m


def read_shards(directory) -> tuple[np.ndarray, np.ndarray]:
    """(rgb [n,H,W,3] uint8, depth [n,H,W] float32 metres); ValueError on any mismatch with the manifest."""
    d = Path(directory)
    m = read_manifest(d)
    n, h, w, shards = int(m["n"]), int(m["height"]), int(m["width"]), list(m["shards"])
    rgbs, depths = [], []
    for s in shards:
        s = s if isinstance(s, dict) else {}
        path, k = d / str(s.get("file", "")), s.get("n")
        try:
            if hashlib.sha256(path.read_bytes()).hexdigest() != s.get("sha256"):
                raise ValueError(f"{path}: sha256 does not match the manifest (corrupt or replaced shard)")
            with np.load(path, allow_pickle=False) as z:
                rgb, mm = z["rgb"], z["depth_mm"]
        except (OSError, KeyError, zipfile.BadZipFile) as e:
            raise ValueError(f"{path}: cannot read shard ({e})") from None
        if rgb.dtype != np.uint8 or rgb.shape != (k, h, w, 3) or mm.dtype != np.uint16 or mm.shape != (k, h, w):
            raise ValueError(f"{path}: rgb {rgb.dtype}{rgb.shape} / depth_mm {mm.dtype}{mm.shape}, "
                             f"expected uint8({k}, {h}, {w}, 3) / uint16({k}, {h}, {w})")
        rgbs.append(rgb), depths.append(mm)
    if sum(len(r) for r in rgbs) != n:
        raise ValueError(f"{d}: shards hold {sum(len(r) for r in rgbs)} samples, manifest says {n}")
    return np.concatenate(rgbs), (np.concatenate(depths).astype(np.float32) / 1000.0)


def read_previous(directory) -> tuple[np.ndarray, np.ndarray] | None:
    """(prev_rgb [n,H,W,3] uint8, step_m [n] float32) where every shard holds the view before each
    sample's move and its step (flight data: server/evaluation/flight_data.py), else None."""
    d = Path(directory)
    prevs, steps = [], []
    for s in read_manifest(d)["shards"]:
        path = d / str(s.get("file", "") if isinstance(s, dict) else "")
        try:
            with np.load(path, allow_pickle=False) as z:
                if "prev_rgb" not in z.files or "step_m" not in z.files:
                    return None
                prevs.append(z["prev_rgb"]), steps.append(z["step_m"].astype(np.float32))
        except (OSError, zipfile.BadZipFile) as e:
            raise ValueError(f"{path}: cannot read shard ({e})") from None
    return np.concatenate(prevs), np.concatenate(steps)

