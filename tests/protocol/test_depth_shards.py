import json

import numpy as np
import pytest

from protocol.depth_shards import read_shards, write_manifest, write_shard


def make(tmp_path, n=4):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (n, 9, 16, 3), dtype=np.uint8)
    depth = rng.uniform(0.1, 30.0, (n, 9, 16)).astype(np.float32)
    shards = [write_shard(tmp_path, 0, rgb[:2], depth[:2]), write_shard(tmp_path, 1, rgb[2:], depth[2:])]
    write_manifest(tmp_path, shards, seed=3, width=16, height=9, settings={"x": 1})
    return rgb, depth


def test_round_trip_within_a_millimetre(tmp_path):
    rgb, depth = make(tmp_path)
    r, d = read_shards(tmp_path)
    assert np.array_equal(r, rgb) and np.abs(d - depth).max() <= 0.0005 + 1e-6
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["n"] == 4 and [s["n"] for s in m["shards"]] == [2, 2]


def test_corrupt_missing_and_foreign_folders_are_refused(tmp_path):
    make(tmp_path)
    (tmp_path / "shard-00001.npz").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="sha256 does not match"):
        read_shards(tmp_path)
    (tmp_path / "shard-00001.npz").unlink()
    with pytest.raises(ValueError, match="cannot read shard"):
        read_shards(tmp_path)
    with pytest.raises(ValueError, match="no readable manifest"):
        read_shards(tmp_path / "nowhere")
    (tmp_path / "manifest.json").write_text('{"format": "other"}')
    with pytest.raises(ValueError, match="not a navren-depth-dataset version 1 manifest"):
        read_shards(tmp_path)
    with pytest.raises(ValueError, match="shard needs rgb uint8"):
        write_shard(tmp_path, 2, np.zeros((2, 9, 16), np.uint8), np.zeros((2, 9, 16)))
