"""The depth flight-pose set (server/depth/flight_set.py, flown by server/evaluation/flight_poses.py) and its
bench (server/evaluation/depth_flight_bench.py): the shipped set is what it says, bad sets are refused by
name, and the scores are the hand-computed
ones for estimators whose every call is known."""

import json
import math
import shutil

import numpy as np
import pytest

from protocol import Action
from server.cli.main import main
from server.depth.flight_set import SET_DIR, SHIPPED_ARENAS, ArenaPoses, load_set
from server.depth.flight_set import PosePair
from server.evaluation.depth_flight_bench import crash_auc, operating_curve, score_flight_set
from server.evaluation.flight_poses import _pick, render_pairs
from sim_client.arena import load_arena


def test_the_shipped_set_holds_flight_moves_in_five_arenas():
    arenas = load_set()
    assert [a.name for a in arenas][:2] == list(SHIPPED_ARENAS) and len(arenas) == 5
    assert [a.unseen for a in arenas] == [False, False, True, True, True]
    doc = json.loads((SET_DIR / "poses.json").read_text())
    for a, entry in zip(arenas, doc["arenas"]):
        load_arena(a.arena)
        assert len(a.pairs) == 300 and {p.source for p in a.pairs} == {"expert", "navren"}
        # At least half are near views (clearance within 2 d_thresh), where the flights had that many.
        assert sum(p.near for p in a.pairs) >= min(150, entry["near_flown"]) > 0
        for p in a.pairs:
            moved = math.hypot(p.pose[0] - p.prev[0], p.pose[1] - p.prev[1])
            turn = (p.pose[2] - p.prev[2] + 180) % 360 - 180
            if p.action in (Action.forward, Action.backward):  # 0.25 m, σ 2 cm, and 2 cm of drift
                assert 0.15 < moved < 0.35 and abs(turn) < 1e-6, p
            else:  # 45°, σ 3°
                assert moved < 0.1 and 35 < abs(turn) < 55 and (turn > 0) == (p.action == Action.left), p


def small_set(tmp_path, n: int = 4):
    """The shipped set cut to its first `n` pairs per arena, as a folder."""
    doc = json.loads((SET_DIR / "poses.json").read_text())
    for a in doc["arenas"]:
        a["pairs"] = [p for p in a["pairs"] if p[-1]][:n // 2] + [p for p in a["pairs"] if not p[-1]][:n - n // 2]
    shutil.copytree(SET_DIR / "arenas", tmp_path / "arenas")
    (tmp_path / "poses.json").write_text(json.dumps(doc))
    return tmp_path


@pytest.mark.parametrize("mangle, message", [
    (lambda d: {**d, "version": 99}, "expected version 1, got 99"),
    (lambda d: [1, 2], "expected version 1, got 'list'"),
    (lambda d: {**d, "arenas": [{**d["arenas"][0], "pairs": [["expert", 1, 2]]}]},
     "arena entry 'hallway' is malformed: pair 0 is"),
    (lambda d: {**d, "arenas": [{**d["arenas"][0], "pairs": [["expert", 0, 0, 0, "sideways", 0, 0, 0, False]]}]},
     "'sideways' is not a valid Action"),
    (lambda d: {**d, "arenas": []}, "lists no arenas"),
])
def test_a_malformed_set_is_refused_by_name(tmp_path, mangle, message):
    doc = json.loads((SET_DIR / "poses.json").read_text())
    (tmp_path / "poses.json").write_text(json.dumps(mangle(doc)))
    with pytest.raises(ValueError, match=message):
        load_set(tmp_path)
    (tmp_path / "poses.json").write_text("{not json")
    with pytest.raises(ValueError, match="poses.json"):
        load_set(tmp_path)


def test_each_pair_is_rendered_from_its_two_poses(tmp_path):
    (hallway, *_) = load_set(small_set(tmp_path))
    for p, before, after in render_pairs(hallway):
        assert (before.pose.x, before.pose.y) == pytest.approx(p.prev[:2], abs=1e-3)
        assert (after.pose.x, after.pose.y) == pytest.approx(p.pose[:2], abs=1e-3)
        assert after.frame.shape == (90, 160, 3) and after.depth.shape == (90, 160)
        assert not np.array_equal(before.frame, after.frame)


class Constant:
    """Depth `m` metres everywhere: every view a crash (m below d_thresh) or none (m far)."""

    camera_only = True

    def __init__(self, m: float):
        self.m = m

    def estimate(self, frame, oracle_depth=None):
        return np.full(frame.shape[:2], self.m, np.float32)


class Oracle:
    camera_only = False

    def estimate(self, frame, oracle_depth=None):
        return oracle_depth


@pytest.mark.slow  # renders the set's pairs in six arenas, three times: ~3 s on 2 cores
def test_the_scores_of_estimators_whose_calls_are_known(tmp_path):
    arenas = load_set(small_set(tmp_path))
    exact = score_flight_set(Oracle(), arenas)
    for m in [*exact["arenas"].values(), exact["unseen"], exact["shipped"]]:
        assert m["centre_abs_rel"] == 0 and m["abs_rel"] == 0 and m["delta1"] == 1
        assert (m["crash_precision"], m["crash_recall"]) == ((1, 1) if m["crash_states"] else (None, None))
    assert exact["unseen"]["frames"] == 12 and exact["shipped"]["frames"] == 8
    n_crash = exact["unseen"]["crash_states"]
    assert n_crash > 0  # the near views hold crash states
    always = score_flight_set(Constant(0.2), arenas)["unseen"]  # 0.2 m < d_thresh's 0.4 m: every view a crash
    assert always["crash_recall"] == 1 and always["crash_precision"] == pytest.approx(n_crash / 12, abs=1e-4)
    never = score_flight_set(Constant(10.0), arenas)["unseen"]
    assert never["crash_recall"] == 0 and never["crash_precision"] is None  # no call made
    # The clearance itself: exact on the oracle, a constant ranks nothing (every pair a tie).
    u = exact["unseen"]
    assert u["crash_auc"] == 1 and u["near_clearance_log_rmse"] == 0 and u["near_clearance_log_bias"] == 0
    assert {(c["recall"], c["precision"]) for c in u["crash_curve"] if c["threshold_m"] == 0.4} == {(1, 1)}
    assert always["crash_auc"] == 0.5 and never["crash_auc"] == 0.5
    assert all(c["recall"] == 1 for c in always["crash_curve"])  # 0.2 m is under every threshold
    assert always["near_clearance_log_bias"] < 0 < never["near_clearance_log_bias"]


def test_the_clearance_scores_on_hand_computed_cases():
    # Crash states read 0.3 and 0.5 m, safe ones 0.4, 0.6 and 0.5: of 6 pairs 0.3 is lower than all three,
    # 0.5 is lower than 0.6, ties 0.5, and is above 0.4: (3 + 1 + 0.5) / 6.
    assert crash_auc([0.3, 0.5, 0.4, 0.6, 0.5], [True, True, False, False, False]) == pytest.approx(4.5 / 6)
    assert crash_auc([0.3, 0.4], [True, True]) is None and crash_auc([], []) is None
    # True clearance 0.35 and 0.38 (crash states below 0.40), 0.45 and 0.9 (safe); read 0.36, 0.55, 0.42, 0.7.
    curve = {c["threshold_m"]: (c["recall"], c["precision"])
             for c in operating_curve([0.36, 0.55, 0.42, 0.7], [0.35, 0.38, 0.45, 0.9], 0.4)}
    assert curve[0.3] == (0, None) and curve[0.4] == (0.5, 1) and curve[0.5] == (0.5, 0.5)
    assert curve[0.6] == (1, 0.6667) and curve[0.8] == (1, 0.5)
    assert operating_curve([0.5], [0.9], 0.4)[0]["recall"] is None  # no crash state to recall


def _pair(near: bool, crash: bool) -> PosePair:
    return PosePair("expert", (0, 0, 0), Action.forward, (0, 0.25, 0), near, crash)


@pytest.mark.parametrize("share, crashes", [(0.0, None), (0.25, 5), (0.5, 6), (1.0, 6)])
def test_the_recording_keeps_its_crash_share_and_half_near(share, crashes):
    pairs = [_pair(True, True)] * 6 + [_pair(True, False)] * 30 + [_pair(False, False)] * 64
    pick = _pick(pairs, 20, share, np.random.default_rng(0))
    assert len(pick) == len(set(pick)) == 20 and pick == sorted(pick)
    assert sum(pairs[i].near for i in pick) >= 10  # half near
    if crashes is not None:  # the share, where flown (6 crash states)
        assert sum(pairs[i].crash for i in pick) >= min(crashes, 6)
    few = _pick(pairs[:8], 20, share, np.random.default_rng(0))  # fewer flown than asked: all kept
    assert few == list(range(8))


@pytest.mark.slow  # renders the set's pairs in six arenas: ~3 s on 2 cores
def test_bench_depth_on_flight_poses_writes_the_issue_keys(tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = main(["bench", "depth", "--poses", "flight", "--set", str(small_set(tmp_path / "set", n=2)), "--json", str(out)])
    assert rc == 0 and "[unseen]" in capsys.readouterr().out
    r = json.loads(out.read_text())
    for k in ("crash_recall", "crash_precision", "centre_abs_rel", "abs_rel", "delta1", "ms_per_frame"):
        assert k in r and all(k in a for a in r["arenas"].values()), k
    assert all(isinstance(r[k], float) for k in ("centre_abs_rel", "abs_rel", "delta1", "ms_per_frame"))
    assert set(r["arenas"]) == {a.name for a in load_set()} and r["frames"] == 6
    assert main(["bench", "depth", "--poses", "flight", "--set", str(tmp_path), "--json", str(out)]) == 2
    assert "poses.json" in capsys.readouterr().err
    assert main(["bench", "depth", "--poses", "random", "--per-frame", "--json", str(out)]) == 2
    assert "per frame only on flight poses" in capsys.readouterr().err


@pytest.mark.slow  # renders two pairs in five arenas: ~2 s
def test_bench_depth_per_frame_writes_each_frames_clearances(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["bench", "depth", "--set", str(small_set(tmp_path / "set", n=2)), "--per-frame",
                 "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    for a in r["arenas"].values():
        got = np.array(a["clearances_m"])
        assert got.shape == (a["frames"], 2) and (got > 0).all()
        assert int((got[:, 1] < 0.4).sum()) == a["crash_states"]  # the true clearance makes the true call
    import importlib.util

    spec = importlib.util.spec_from_file_location("noise", SET_DIR.parents[2] / "reports" / "crash_call_noise.py")
    noise = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(noise)
    true = np.array([0.3, 0.33, 0.36, 0.45, 0.6, 1.2, 3.0])  # each > 5 σ of 0.02 from 0.40 m
    exact, loose = noise.noise_table(true, draws=50)[0], noise.noise_table(true, draws=50)[-1]
    assert exact[1:] == (1.0, 1.0)  # σ 0.02 moves none across 0.40 m
    assert loose[1] < 1 or loose[2] < 1  # σ 0.3 flips some


def test_an_arena_missing_from_the_set_folder_is_named(tmp_path):
    broken = ArenaPoses("gone", str(tmp_path / "gone.json"), True, [])
    with pytest.raises(Exception, match="gone"):
        next(render_pairs(broken))


@pytest.mark.process  # git, and `python -m sim_client.random_arenas` for the unseen arena
def test_a_set_is_recorded_from_flights_and_loads_back(tmp_path):
    from server.evaluation.flight_poses import record_set

    doc = record_set(tmp_path, {}, per_arena=4, flights=1, steps=5, unseen=1, seed=3)
    arenas = load_set(tmp_path)
    assert [a.name for a in arenas] == [*SHIPPED_ARENAS, "unseen-9001-0"] and [a["name"] for a in doc["arenas"]] == [
        a.name for a in arenas]
    assert all(0 < len(a.pairs) <= 4 and {p.source for p in a.pairs} == {"expert"} for a in arenas)
    made, shipped = (f / "arenas" / "unseen-9001-0.json" for f in (tmp_path, SET_DIR))
    assert made.read_bytes() == shipped.read_bytes()
    assert doc["pair"] == ["source", "x0", "y0", "yaw0_deg", "action", "x", "y", "yaw_deg", "near"]
