"""The README's results and reports/claims.json say what reports/results.json says, and cannot go stale."""

import json
from pathlib import Path

import pytest

from server.evaluation.claims import aggregate, arena_claims, mismatches
from server.evaluation.report import LABELS
from server.evaluation.report_figures import (README_BEGIN, README_END, readme_block, readme_block_in,
                                              write_readme_block)

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "reports" / "results.json"


def test_the_readme_block_is_what_the_committed_results_render():
    block = readme_block_in((ROOT / "README.md").read_text())
    assert block is not None, f"README.md has no results block ({README_BEGIN} … {README_END})"
    assert block == readme_block(json.loads(RESULTS.read_text())), \
        "README.md's results are stale: render them again (server/evaluation/report_figures.py write_readme_block)"


def test_the_committed_claims_agree_with_the_committed_results():
    claims = ROOT / "reports" / "claims.json"
    if not claims.is_file():
        pytest.skip("no reports/claims.json yet: the committed report predates it")
    assert mismatches(json.loads(claims.read_text()), json.loads(RESULTS.read_text())) == []


def runs(*sf):
    return [{"safe_flight_mean": v, "total_mean": 5 * v, "flights": 20, "train_seed": i} for i, v in enumerate(sf)]


def test_the_block_shows_iqms_and_their_ratios_when_results_have_them():
    ms = {"sl": runs(11, 11), "ss": runs(10, 20), "navren": runs(30, 30), "navren-oracle": runs(40, 60)}
    results = {"hallway": {m: aggregate(rs) for m, rs in ms.items()}}
    block = readme_block(results).replace("\n", " ")  # the prose is wrapped
    assert "each checkpoint over its 20 flights" in block and "IQM of the seeds with its 95 % interval" in block
    assert "| hallway | 30.0 m; IQM 30.0 [30.0, 30.0] | 50.0 ± 10.0 m; IQM 50.0 [40.0, 60.0] | – |" in block
    assert "3.33× in hallway on the sim's true depth; 2.00× in hallway on depth learned" in block
    assert "ratios of the IQMs" in block
    claims = arena_claims("hallway", ms, LABELS)
    assert claims and mismatches(claims, results) == []
    bad = [dict(claims[0], ratio=claims[0]["ratio"] + 0.1)]
    assert "but the IQMs give" in mismatches(bad, results)[0]


def test_the_block_without_iqms_is_mean_and_spread():
    results = {"sc_room": {"sl": {"safe_flight_mean": 6.372, "safe_flight_std": 0.0, "total_mean": 31.9, "seeds": 5},
                           "ss": {"safe_flight_mean": 13.631, "safe_flight_std": 3.033, "total_mean": 68.2, "seeds": 5},
                           "navren": {"safe_flight_mean": 6.2, "safe_flight_std": 3.5, "total_mean": 31.2, "seeds": 5}}}
    block = readme_block(results).replace("\n", " ")  # the prose is wrapped
    assert "| sc_room | 6.2 ± 3.5 m | – | – | 13.6 ± 3.0 m | 6.4 m |" in block
    assert "0.45× in sc_room on depth learned from the camera (ratios of the means over the seeds)" in block
    assert "IQM" not in block and "from the arena's starts" in block
    with pytest.raises(ValueError, match="none of the README's methods"):
        readme_block({"hallway": {"lrs": results["sc_room"]["sl"]}})


def test_write_readme_block_replaces_only_what_stands_between_the_markers(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# Title\n\nbefore\n{README_BEGIN}\nold numbers\n{README_END}\n\nafter\n")
    results = json.loads(RESULTS.read_text())
    assert write_readme_block(readme, results)
    text = readme.read_text()
    assert text.startswith("# Title\n\nbefore\n") and text.endswith(f"{README_END}\n\nafter\n")
    assert readme_block_in(text) == readme_block(results) and "old numbers" not in text
    assert write_readme_block(readme, results) and readme.read_text() == text  # idempotent
    plain = tmp_path / "other.md"
    plain.write_text("no markers\n")
    assert not write_readme_block(plain, results) and plain.read_text() == "no markers\n"
    assert not write_readme_block(tmp_path / "missing.md", results)
