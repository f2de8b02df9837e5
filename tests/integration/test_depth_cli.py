"""`navren depth dataset|train|eval` and `navren bench depth`, as a user runs them."""

import json
import subprocess
import sys

import pytest

from protocol.depth_shards import read_manifest

pytestmark = [pytest.mark.process, pytest.mark.slow]  # `navren depth ...` processes that render and train


def navren(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "server", *args], capture_output=True, text=True, timeout=timeout)


def test_dataset_then_a_tiny_training_run(tmp_path):
    data = tmp_path / "ds"
    r = navren("depth", "dataset", "--out", str(data), "--n", "24", "--seed", "3", "--width", "64", "--height", "36",
               "--approach-m", "0.2", "2.5")
    assert r.returncode == 0, r.stderr[-2000:]
    m = read_manifest(data)
    assert (m["n"], m["width"], m["height"], m["seed"]) == (24, 64, 36, 3)
    assert m["settings"]["approach_m"] == [0.2, 2.5]
    out = tmp_path / "net"
    r = navren("depth", "train", "--data", str(data), "--epochs", "1", "--batch", "8", "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    assert out.with_suffix(".safetensors").stat().st_size > 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert "depth train" in json.dumps(meta)  # the command that made it is recorded
    assert (tmp_path / "net-loss.png").stat().st_size > 0


def test_train_refuses_a_folder_that_is_not_a_dataset(tmp_path):
    r = navren("depth", "train", "--data", str(tmp_path), "--epochs", "1", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "manifest" in r.stderr


def test_eval_and_bench_write_the_metrics(tmp_path):
    r = navren("depth", "eval", "--arena", "hallway", "--n", "12", "--json", str(tmp_path / "e.json"))
    assert r.returncode == 0, r.stderr[-2000:]
    e = json.loads((tmp_path / "e.json").read_text())
    assert e["frames"] == 12 and 0 <= e["abs_rel"] < 1 and 0 <= e["delta1"] <= 1 and "hallway" in e["per_arena"]
    # The distance bins split the scored pixels (a pixel exactly on a bin edge is in none).
    binned = sum(b["n"] for b in e["by_range"].values())
    assert 0.97 * e["n"] < binned <= e["n"] and len(e["by_range"]) == 5
    r = navren("bench", "depth", "--arena", "sc_room", "--n", "8", "--json", str(tmp_path / "b.json"))
    assert r.returncode == 2 and "add --poses random" in r.stderr  # the default is the flight-pose set
    r = navren("bench", "depth", "--poses", "random", "--arena", "sc_room", "--n", "8", "--json", str(tmp_path / "b.json"))
    assert r.returncode == 0, r.stderr[-2000:]
    b = json.loads((tmp_path / "b.json").read_text())
    for key in ("ms_per_frame", "abs_rel", "rmse", "delta1", "crash_recall", "crash_precision"):
        assert key in b
    assert b["ms_per_frame"] > 0
