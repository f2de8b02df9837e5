"""`navren report --cluster local`: the report's runs as Ray tasks on a local cluster of 2 workers give
the same lock-step runs as `--jobs 2` (server/evaluation/report_pool.py)."""

import json
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.process, pytest.mark.slow]  # the report's workers, and a Ray cluster's processes


def report(out, *extra):
    r = subprocess.run([sys.executable, "-m", "server", "report", "--quick", "--arena", "hallway", "--method", "sl",
                        "--method", "navren", "--seeds", "2", "--no-ablation", "--jobs", "2", "--out", str(out),
                        *extra], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    runs = json.loads((out / "runs.json").read_text())
    return runs, [(m, s["seed"], s["safe_flight_mean"], [(f["distance_m"], f["steps"], f["end"]) for f in s["per_start"]])
                  for m, seeds in runs["runs"]["hallway"].items() for s in seeds]


def test_a_local_ray_cluster_flies_the_runs_of_jobs_2(tmp_path):
    _, pool = report(tmp_path / "pool")
    runs, ray = report(tmp_path / "ray", "--cluster", "local")
    assert ray == pool and len(ray) == 4  # sl and navren, 2 seeds each: the same flights, step for step
    assert runs["settings"]["runs"] == 4 and runs["settings"]["kept"] == 0  # all four ran on the cluster
