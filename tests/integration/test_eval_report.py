"""`navren eval` over the bus and in process, the baselines' CLI, and `navren report --quick`."""

import json
import shutil
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from navren_testing import write_places
from server.evaluation.eval_runs import run_eval
from server.evaluation.report import ABLATION_DEPARTURES


pytestmark = pytest.mark.process  # `python -m server eval|baseline|report`, and the report's worker pool


def navren(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "server", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.bus  # the bus flights start a router and a sim
@pytest.mark.parametrize("method", ["sl", "expert"])
def test_bus_and_in_process_give_the_same_flights(method):
    # The same JPEG frames and the same random free poses: the sim draws a pose from its seed either way.
    env = run_eval("hallway", method, seed=7, max_steps=40, progress=False, random_poses=2)
    bus = run_eval("hallway", method, seed=7, max_steps=40, bus=True, progress=False, random_poses=2)
    assert (env["link"], bus["link"]) == ("env", "bus")
    assert env["frame_encoding"] == bus["frame_encoding"] == "jpeg" and env["flights"] == bus["flights"] == 7
    assert [f["pose_seed"] for f in bus["per_start"]] == [None] * 5 + [12, 13]
    assert [(f["distance_m"], f["steps"], f["end"]) for f in env["per_start"]] == \
        [(f["distance_m"], f["steps"], f["end"]) for f in bus["per_start"]]
    assert np.allclose([p for f in env["per_start"] for p in f["trajectory"]],
                       [p for f in bus["per_start"] for p in f["trajectory"]], atol=1e-3)
    assert env["safe_flight_mean"] == bus["safe_flight_mean"] > 0


def test_eval_cli_writes_the_json_keys(tmp_path):
    out = tmp_path / "sl.json"
    r = navren("eval", "--arena", "sc_room", "--method", "sl", "--seeds", "2", "--random-poses", "1",
               "--encoding", "rgb8", "--json", str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    assert {"safe_flight_mean", "safe_flight_std", "total_mean", "per_start"} <= set(d)
    assert len(d["per_start"]) == 12 and {"distance_m", "steps", "end", "pose_seed"} <= set(d["per_start"][0])
    assert [f["start"] for f in d["per_start"]][:6] == [0, 1, 2, 3, 4, None] and d["frame_encoding"] == "rgb8"
    assert "safe flight" in r.stdout and " free " in r.stdout
    r = navren("eval", "--arena", "sc_room", "--method", "sl", "--random-poses", "-1", "--json", str(out))
    assert r.returncode == 2 and "random poses must be ≥ 0" in r.stderr


def test_reward_greedy_flies_in_process_and_refuses_the_bus(tmp_path):
    r = run_eval("hallway", "reward-greedy", seed=7, max_steps=15, progress=False)
    assert len(r["per_start"]) == 5 and r["safe_flight_mean"] > 0
    assert {f["end"] for f in r["per_start"]} <= {"collision", "stuck", "cap"}
    r = navren("eval", "--method", "reward-greedy", "--bus", "--max-steps", "5", "--json", str(tmp_path / "x.json"))
    assert r.returncode == 2 and "in-process env" in r.stderr


def test_eval_cli_refuses_a_missing_checkpoint(tmp_path):
    r = navren("eval", "--method", "navren", "--json", str(tmp_path / "x.json"))
    assert r.returncode == 2 and "needs --checkpoint" in r.stderr
    r = navren("eval", "--method", "lrs", "--checkpoint", str(tmp_path / "none"), "--json", str(tmp_path / "x.json"))
    assert r.returncode == 2 and "none.json" in r.stderr
    r = navren("eval", "--method", "navren", "--checkpoint", str(tmp_path), "--json", str(tmp_path / "x.json"))
    assert r.returncode == 2 and "no learner checkpoint at" in r.stderr and "session id" in r.stderr, r.stderr


@pytest.mark.slow  # renders and trains SS
def test_baseline_cli_trains_a_checkpoint_that_eval_flies(tmp_path):
    ck = tmp_path / "ss"
    r = navren("baseline", "ss", "--arena", "hallway", "--frames", "80", "--epochs", "1", "--out", str(ck))
    assert r.returncode == 0, r.stderr
    meta = json.loads(ck.with_suffix(".json").read_text())["meta"]
    assert meta["method"] == "ss" and meta["labelled"]["crash"] > 0
    r = navren("eval", "--method", "ss", "--checkpoint", str(ck), "--max-steps", "20", "--json", str(tmp_path / "e.json"))
    assert r.returncode == 0, r.stderr


def turn_costs(store) -> float:
    """The turn cost a session's rewards carry: d_c(s') + α(d_l(s) − d_r(s)) − reward on its left turns."""
    with sqlite3.connect(store) as db:
        rows = db.execute("SELECT t.reward, s.d_l, s.d_r, s2.d_c FROM transitions t JOIN observations s ON s.id = t.s_id "
                          "JOIN observations s2 ON s2.id = t.s2_id WHERE t.action = 1 AND t.terminal = 0").fetchall()
    assert rows, f"no left turns stored in {store}"
    costs = {round(c + (dl - dr) / 3 - r, 4) for r, dl, dr, c in rows}
    assert len(costs) == 1, costs
    return costs.pop()


@pytest.mark.slow
@pytest.mark.timeout(1500)  # it trains every method, 7 departure ablations and the Fig. 4 variants
def test_report_quick(tmp_path):
    from server.evaluation.claims import mismatches

    out = tmp_path / "reports"
    r = navren("report", "--quick", "--arena", "hallway", "--out", str(out), timeout=1500)
    assert r.returncode == 0, r.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())
    methods = set(results["hallway"])
    assert {"sl", "lrs", "ss", "sb3-dqn", "sb3-dqn-oracle", "navren", "navren-oracle", "paper", "paper-oracle",
            "reward-greedy"} == methods
    for m in methods:
        r = results["hallway"][m]
        assert set(r) == {"safe_flight_mean", "safe_flight_std", "total_mean", "seeds", "iqm", "iqm_ci95", "flights",
                          "random_poses"}
        assert r["flights"] == 7 and r["iqm"] == r["safe_flight_mean"]  # 1 run × (5 starts + 2 random poses)
        assert r["random_poses"] == 2
    claims = json.loads((out / "claims.json").read_text())
    assert {c["claim"] for c in claims} >= {"LRS > SL", "SS > LRS", "NAVREN-RL > SS", "NAVREN-RL ≥ 1.5× SS",
                                            "NAVREN-RL ≥ 3× NAVREN-RL as written (`paper`)"}
    assert mismatches(claims, results) == []
    md = (out / "REPORT.md").read_text()
    assert "| SL |" in md and "| NAVREN-RL |" in md and "commit `" in md and "wall time" in md
    from server.evaluation.report_figures import claim_line

    assert all(claim_line(c) in md for c in claims)  # REPORT.md states the claims claims.json holds
    assert not (tmp_path / "README.md").exists()  # no README beside the folder: none written
    assert "| reward-greedy (tries each action) |" in md and "lock-step" in md
    for png in ("fig4-convergence.png", "fig5-hallway.png"):
        assert (out / png).stat().st_size > 10_000
    # Every NAVREN-RL run trains on its own replay store (a store samples all the sessions it holds).
    seed0 = out / "work-quick" / "hallway" / "seed0"
    for sid in ("navren-learned", "navren-oracle", "paper-learned", "paper-oracle", "navren-learned-d0c0",
                "navren-learned-no-turn_cost"):
        with sqlite3.connect(seed0 / sid / "replay.sqlite") as db:
            assert {r[0] for r in db.execute("SELECT DISTINCT session FROM transitions")} == {sid}
    runs = json.loads((out / "runs.json").read_text())
    assert runs["settings"]["budgets"]["hallway"] == [24, 40]
    assert len(runs["runs"]["hallway"]["navren"][0]["per_start"]) == 7
    assert runs["settings"]["random_poses"] == 2 and runs["settings"]["frame_encoding"] == "jpeg"
    assert "| DQN, no clip |" in md  # Fig. 4 says in numbers what it shows
    assert "| without `turn_cost` (0.1 → the paper's 0.0) |" in md and "| `paper` (none) |" in md
    assert set(runs["ablation"]["hallway"]) == {d.name for d in ABLATION_DEPARTURES} >= {"turn_cost"}
    assert runs["settings"]["jobs"] >= 1
    # Each method trained with its own reward: Algorithm 1 as written for paper, a turn cost for navren.
    for sid, cost in (("paper-learned", 0.0), ("navren-learned", 0.1), ("navren-learned-no-turn_cost", 0.0)):
        assert turn_costs(seed0 / sid / "replay.sqlite") == pytest.approx(cost, abs=1e-4), sid

    # --render draws it all again from runs.json, without training, and says so; with the places runs beside it.
    write_places(out / "places")
    (out / "REPORT.md").unlink()
    (out / "fig4-convergence.png").unlink()
    r = navren("report", "--render", str(out / "runs.json"), timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    again = (out / "REPORT.md").read_text()
    assert "rendered again by `navren report --render" in again and "| NAVREN-RL |" in again
    assert "## Flight in places never seen" in again and "| NAVREN-RL | procedural places | 2 |" in again
    assert "Flight in places" not in md  # none beside the first report
    assert (out / "fig4-convergence.png").stat().st_size > 10_000
    assert json.loads((out / "results.json").read_text()) == results
    # A moved report folder still draws Fig. 4: runs.json records its curves relative to the folder.
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    shutil.rmtree(out / "work-quick" / "hallway" / "seed0" / "navren-learned-d0c0")  # the original's are gone
    shutil.rmtree(moved / "work-quick" / "hallway")  # and the sessions: the curves are kept with the finished runs
    (moved / "fig4-convergence.png").unlink()
    r = navren("report", "--render", str(moved / "runs.json"), timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (moved / "fig4-convergence.png").stat().st_size > 10_000 and "| DQN, no clip |" in (moved / "REPORT.md").read_text()
    # A second report over the same folder trains afresh when asked (its sessions existed already).
    r = navren("report", "--quick", "--arena", "hallway", "--method", "navren", "--no-ablation", "--fresh",
               "--out", str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    r = navren("report", "--render", str(tmp_path / "missing.json"))
    assert r.returncode == 2 and "not a report's runs.json" in r.stderr


def test_a_report_cut_short_resumes_with_the_same_code_only(tmp_path, monkeypatch):
    import server.evaluation.report as report
    import server.evaluation.run_store as run_store

    def sl_report(code, commit="c1", **kw):
        monkeypatch.setattr(report, "code_id", lambda out: code)
        monkeypatch.setattr(report, "head_commit", lambda out=None: commit)
        return report.run_report(tmp_path, quick=True, arenas=["sc_room"], methods=["sl"], seeds=2, ablation=False,
                                 progress=False, **kw)["settings"]

    first = sl_report("abc")
    assert (first["kept"], first["runs"]) == (0, 2) and len(list((tmp_path / "work-quick" / "done").glob("*.json"))) == 2
    (tmp_path / "work-quick" / "done" / "run-sc_room-sl-1.json").unlink()  # as if killed before seed 1 finished
    assert [s["runs_made"] for s in first["sittings"]] == [2]
    monkeypatch.setattr(run_store, "machine", lambda: "box B")  # the second sitting on another box
    with open(tmp_path / "work-quick" / "done" / "sittings.jsonl", "a") as f:
        f.write('{"stamp": {"commit": "ab')  # a sitting killed while it wrote its line
    again = sl_report("abc", commit="c2")  # a commit that added the finished runs: the same code
    assert again["kept"] == 1 and sum("kept from an earlier run" in x for x in again["log"]) == 1
    # The wall time is both sittings', and the run made on box B is told apart.
    assert [s["runs_made"] for s in again["sittings"]] == [2, 1] and again["sittings"][1]["machine"] == "box B"
    assert sorted(again["run_machines"].values()) == [1, 1] and again["run_machines"]["box B"] == 1
    md = (tmp_path / "REPORT.md").read_text()
    assert "2 sittings of this code took" in md and "runs made on more than one box" in md and "1 on box B" in md
    assert json.loads((tmp_path / "runs.json").read_text())["runs"]["sc_room"]["sl"][0]["per_start"] == \
        json.loads((tmp_path / "work-quick" / "done" / "run-sc_room-sl-0.json").read_text())["result"]["per_start"]
    assert [s["commit"] for s in again["sittings"]] == ["c1", "c2"]
    other = sl_report("def")
    assert other["kept"] == 0 and len(other["sittings"]) == 1  # other code: everything runs again, its own sittings
    assert sl_report("def+dirty")["kept"] == 0  # a dirty tree is not the code of any commit
    assert sl_report("def", fresh=True)["kept"] == 0
    assert sl_report("def", max_steps=20)["kept"] == 0  # other settings
    assert sl_report("def", max_steps=20)["kept"] == 2  # the same code and settings again
