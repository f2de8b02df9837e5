"""The wheel that `pip install .` builds (the server image's install) carries every file the code
loads at run time, and each loads from it (issue 20, item 6)."""

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.process, pytest.mark.slow]  # pip builds the wheel; a fresh interpreter loads it

LOAD_EACH = r"""
import sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import server, sim_client
assert server.__file__.startswith(sys.argv[1]), server.__file__  # the wheel's copy, not the checkout
from safetensors.torch import load_file
from server.rl.trunk import FORMAT, SHIPPED, read_pair_json
info, st = read_pair_json(SHIPPED, FORMAT, "trunk")
assert load_file(str(st)), "empty trunk"
from server.depth.estimator import LearnedDepth
learned = LearnedDepth()
depth = learned.estimate(np.zeros((90, 160, 3), np.uint8))
assert depth.shape == (90, 160) and np.isfinite(depth).all()
assert learned.runtime == "onnxruntime", "the shipped ONNX twin did not load from the wheel"
from sim_client.arena import arena_names, load_arena
from server.depth.flight_set import load_set
fset = load_set()
assert len(fset) == 5 and all(load_arena(a.arena) for a in fset)
names = arena_names()
assert {"hallway", "sc_room"} <= set(names), names
for n in names:
    load_arena(n)
from server.panel.settings import SHIPPED_ARENAS
assert sorted(f.stem for f in SHIPPED_ARENAS.glob("*.json")) == sorted(names)
from server.panel.app import STATIC
assert "NAVREN panel" in (STATIC / "index.html").read_text()
assert (STATIC / "app.js").is_file() and (STATIC / "style.css").is_file()
print("loaded:", info["input_size"], depth.shape, names)
"""


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """Built from a copy of what the server image copies (no build/ or egg-info left from another build)."""
    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("wheel")
    for name in ("pyproject.toml", "README.md", "protocol", "server", "sim_client", "drone_client"):
        (shutil.copytree if (ROOT / name).is_dir() else shutil.copy)(
            ROOT / name, src / name, **({"ignore": shutil.ignore_patterns("__pycache__")} if (ROOT / name).is_dir() else {}))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "-w", str(out), str(src)], check=True, timeout=240, cwd=out)
    (whl,) = out.glob("navren-*.whl")
    return whl


def test_the_wheel_holds_every_tracked_data_file_the_code_loads(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    tracked = subprocess.run(["git", "ls-files", "protocol", "server", "sim_client", "drone_client"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.split()
    loaded = [f for f in tracked if not f.endswith(".py") and not f.endswith(".png")]  # figures are docs
    assert loaded and {"server/rl/weights/trunk-cpu.safetensors", "server/rl/weights/trunk-cpu.json"} <= set(loaded)
    assert not [f for f in loaded if f not in names]


def test_each_shipped_file_loads_from_the_installed_wheel(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-compile", "--target",
                    str(site), str(wheel)], check=True, timeout=240)
    r = subprocess.run([sys.executable, "-c", LOAD_EACH, str(site)], cwd=tmp_path, capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "loaded:" in r.stdout
