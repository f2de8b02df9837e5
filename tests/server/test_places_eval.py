"""Flight in places never seen (server/evaluation/places.py, `navren eval --places`): the per-arena scale,
the pooled summary on hand-computed cases, held-out seeds only, and references flown once and reused."""

import json

import numpy as np
import pytest

from server.cli.main import main
from server.evaluation.places import fly_places, normalised, place_summary
from server.evaluation.stats import iqm


def test_a_flight_is_scored_on_its_arenas_scale():
    assert normalised(5.0, 1.0, 9.0) == 0.5  # (5 - 1) / (9 - 1)
    assert normalised(1.0, 1.0, 9.0) == 0.0 and normalised(9.0, 1.0, 9.0) == 1.0
    assert normalised(0.0, 2.0, 10.0) == -0.25  # below always-forward: negative
    assert normalised(2.5, 2.0, 2.1) == 2.0  # the expert no better than forward: a floor of one step (0.25 m)


def test_the_summary_pools_arenas_of_different_difficulty():
    rows = [{"arena": "a", "arena_seed": 1_000_000, "m": [3.0, 5.0], "sl": [1.0, 1.0], "expert": [9.0, 9.0]},
            {"arena": "b", "arena_seed": 1_000_001, "m": [20.0, 30.0], "sl": [10.0, 10.0], "expert": [50.0, 50.0]}]
    r = place_summary(rows, "m")
    # a: (3-1)/8 = 0.25, (5-1)/8 = 0.5; b: (20-10)/40 = 0.25, (30-10)/40 = 0.5
    assert [p["normalised"] for p in r["places"]] == [0.375, 0.375]
    assert r["normalised_iqm"] == 0.375 and r["flights"] == 4  # IQM of [.25, .25, .5, .5]: the middle two
    assert r["iqm_m"] == iqm([3.0, 5.0, 20.0, 30.0]) == 12.5 and r["forward_iqm_m"] == 5.5
    assert r["ratio_to_forward"] == round(12.5 / 5.5, 3)
    lo, hi = r["normalised_ci"]
    assert 0.25 <= lo <= 0.375 <= hi <= 0.5


def test_only_held_out_arenas_are_flown():
    with pytest.raises(ValueError, match="not held out"):
        fly_places({}, 1, 1, first=100_000)
    with pytest.raises(ValueError, match="at least one place"):
        fly_places({}, 0, 1)


@pytest.mark.slow  # flies the sim
def test_the_references_are_flown_once_and_reused_under_the_same_plan(tmp_path, capsys):
    refs, out = tmp_path / "refs.json", tmp_path / "r.json"
    base = ["eval", "--places", "1", "--flights", "2", "--max-steps", "30", "--references", str(refs)]
    assert main([*base, "--method", "sl", "--json", str(out)]) == 0
    first = json.loads(out.read_text())
    kept = json.loads(refs.read_text())
    assert kept["plan"]["max_steps"] == 30 and [r["arena_seed"] for r in kept["rows"]] == [1_000_000]
    assert first["places"][0]["arena"] == "office-1000000" and len(kept["rows"][0]["expert"]) == 2
    kept["rows"][0]["expert"] = [101.0, 101.0]  # a kept reference is read, not flown again
    refs.write_text(json.dumps(kept))
    assert main([*base, "--method", "sl", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["places"][0]["expert_m"] == 101.0
    assert main([*base[:-4], "--max-steps", "31", "--references", str(refs), "--method", "sl", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["places"][0]["expert_m"] != 101.0  # another plan: flown anew
    refs.write_text("{not json")
    assert main([*base, "--method", "sl"]) == 2
    assert "references file" in capsys.readouterr().err
    assert np.isfinite(first["normalised_iqm"])


def test_the_places_table_pools_arenas_on_their_own_scales(tmp_path):
    from navren_testing import write_places
    from server.evaluation.places_table import places_section

    write_places(tmp_path)
    md = "\n".join(places_section(tmp_path, "##"))
    assert md.startswith("## Flight in places never seen")
    # NAVREN-RL: scores 0.5 and 1.0 per arena, two runs each: IQM of [0.5, 0.5, 1, 1] = 0.75; raw IQM of
    # [6, 6, 11, 11] = 8.5 m against always-forward's 1 m.
    assert "| NAVREN-RL | procedural places | 2 | 0.750 [" in md and "| 8.50 [" in md
    assert "| SS | procedural places | 2 | 0.350 [" in md and "| 4.50 [" in md  # [0.2, 0.2, 0.5, 0.5]; [3, 3, 6, 6]
    assert "≥ 1.5x always-forward: IQM ratio 8.50" in md and ": met" in md
    assert "≥ SS trained the same way: IQM ratio 1.89" in md  # 8.5 / 4.5
