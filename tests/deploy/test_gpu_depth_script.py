"""scripts/gpu-depth.sh end to end, on the CPU with tiny sizes: it renders, trains within its time
bound from the shipped checkpoint, and scores both checkpoints on a flight-pose set."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.process, pytest.mark.slow]  # the script renders, trains and scores


@pytest.mark.timeout(400)
def test_the_script_trains_for_a_bounded_time_and_scores_on_flight_poses(tmp_path):
    src = json.loads((ROOT / "server/depth/flight_set/poses.json").read_text())
    for a in src["arenas"]:
        a["pairs"] = a["pairs"][:2]
    fset = tmp_path / "set"
    shutil.copytree(ROOT / "server/depth/flight_set/arenas", fset / "arenas")
    (fset / "poses.json").write_text(json.dumps(src))
    env = {**os.environ, "PYTHON": sys.executable, "NAVREN_GPU_DEVICE": "cpu", "NAVREN_GPU_FRAMES": "24",
           "NAVREN_GPU_MINUTES": "0.01", "NAVREN_FLIGHT_SET": str(fset)}
    out = tmp_path / "out"
    r = subprocess.run(["bash", "scripts/gpu-depth.sh", str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=380)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    meta = json.loads((out / "depthnet.json").read_text())["meta"]
    assert meta["timed_out"] and meta["train"]["device"] == "cpu" and meta["train"]["amp"] == "bfloat16 autocast"
    assert meta["train"]["init"] == "server/depth/weights/depthnet"
    for m in ("shipped", "trained"):
        b = json.loads((out / f"bench-flight-{m}.json").read_text())
        assert b["frames"] == 6 and set(b["arenas"]) == {a["name"] for a in src["arenas"]}
    assert json.loads((out / "bench-flight-trained.json").read_text())["model"] == f"{out}/depthnet"
