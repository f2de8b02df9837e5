"""The report's numbers over runs (docs/architecture.md, "Evaluation"): each method's aggregate in an
arena, each claim the report states (reports/claims.json) and the ablation's comparisons.

A run is one training seed of a method; its score is its checkpoint's safe flight, the mean
distance over its flights. REPORT.md's claim lines render these entries and compute nothing of
their own, so a line cannot disagree with claims.json; `mismatches` checks claims.json against
results.json.
"""

import math
from dataclasses import dataclass

import numpy as np

from server.evaluation.stats import iqm, iqm_ci, iqm_ratio, iqm_ratio_ci, p_improvement, p_improvement_ci


def _num(v: float) -> float | None:
    """JSON has no inf or nan: null stands for no finite value (a ratio over an IQM of 0, or of 0 over 0;
    a claim's `unbounded` tells the two apart)."""
    return round(float(v), 3) if math.isfinite(v) else None


def scores(runs: list[dict]) -> list[float]:
    return [r["safe_flight_mean"] for r in runs]


def aggregate(runs: list[dict]) -> dict:
    """A method's runs in one arena: mean ± std and the IQM with its 95 % interval over the runs.
    `flights` counts every flight of every run (flights per run × runs)."""
    if not runs:
        raise ValueError("aggregate: no runs")
    sf = np.array(scores(runs))
    return {"safe_flight_mean": round(float(sf.mean()), 3), "safe_flight_std": round(float(sf.std()), 3),
            "total_mean": round(float(np.mean([r["total_mean"] for r in runs])), 3), "seeds": len(runs),
            "iqm": _num(iqm(sf)), "iqm_ci95": [_num(v) for v in iqm_ci([sf])],
            "flights": sum(r.get("flights", len(r.get("per_start", []))) for r in runs),
            "random_poses": max(r.get("random_poses", 0) for r in runs)}


@dataclass(frozen=True)
class Claim:
    ours: str
    theirs: str
    goal: float  # the IQM ratio ours / theirs the claim states
    strict: bool = False  # an ordering: ours flies further (ratio > goal), not "at least goal ×"

    def text(self, labels: dict) -> str:
        a, b = labels.get(self.ours, self.ours), labels.get(self.theirs, self.theirs)
        return f"{a} > {b}" if self.strict else f"{a} ≥ {self.goal:g}× {b}"


# The paper's ordering SL < LRS < SS < NAVREN-RL, one claim per neighbouring pair.
ORDER = ("sl", "lrs", "ss", "navren")
CLAIMS = tuple(Claim(b, a, 1.0, strict=True) for a, b in zip(ORDER, ORDER[1:])) + (
    Claim("navren", "paper", 3.0), Claim("navren-oracle", "paper-oracle", 3.0),  # navren's departures
    Claim("navren-oracle", "ss", 1.5), Claim("navren", "ss", 1.5),  # the learner against the best baseline
    Claim("navren-oracle", "sb3-dqn-oracle", 2.0), Claim("navren", "sb3-dqn", 2.0))  # and against SB3's DQN


def check(claim: Claim, arena: str, ours: list[dict], theirs: list[dict], labels: dict) -> dict:
    """One claim on one arena's runs. Met when the whole 95 % interval of the IQM ratio clears the goal;
    `verdict` says "not shown" for a ratio that clears it with an interval that does not."""
    x, y = [scores(ours)], [scores(theirs)]
    ratio, (low, high) = iqm_ratio(x, y), iqm_ratio_ci(x, y)
    def clears(v: float) -> bool:  # False for nan: an undefined ratio shows nothing
        return bool(v > claim.goal if claim.strict else v >= claim.goal)

    met = clears(low)
    verdict = "met" if met else "not shown" if clears(ratio) else "not met"
    return {"claim": claim.text(labels), "arena": arena, "ours": claim.ours, "theirs": claim.theirs,
            "goal": claim.goal, "strict": claim.strict, "ratio": _num(ratio), "ci95": [_num(low), _num(high)],
            "p_improvement": _num(p_improvement(x, y)), "p_improvement_ci95": [_num(v) for v in p_improvement_ci(x, y)],
            "seeds": [len(ours), len(theirs)], "met": met, "verdict": verdict,
            "unbounded": math.isinf(ratio)}  # their IQM 0 and ours not: the ratio is null, and infinite


def arena_claims(arena: str, runs: dict[str, list[dict]], labels: dict) -> list[dict]:
    """Every claim whose two methods were run in the arena."""
    return [check(c, arena, runs[c.ours], runs[c.theirs], labels) for c in CLAIMS if runs.get(c.ours) and runs.get(c.theirs)]


def on_seeds(runs: list[dict], seeds: set[int]) -> list[dict]:
    return [r for r in runs if r["train_seed"] in seeds]


def ablation_rows(runs: dict[str, list[dict]], ablation: dict[str, list[dict]]) -> list[dict]:
    """Each departure turned back to the paper's value, against `navren` (and `paper`) on the same
    training seeds: the seeds they share are the only fair comparison.

    `share`: the IQM the departure costs, over what `navren` gains on `paper` on those seeds."""
    full = runs.get("navren") or []
    rows = []
    for name, rs in ablation.items():
        seeds = {r["train_seed"] for r in rs} & {r["train_seed"] for r in full}
        if not seeds:
            continue
        variant, navren, paper = on_seeds(rs, seeds), on_seeds(full, seeds), on_seeds(runs.get("paper") or [], seeds)
        v, n = aggregate(variant), aggregate(navren)
        p = aggregate(paper) if len(paper) == len(seeds) else None  # `paper` on every one of those seeds
        gain = n["iqm"] - p["iqm"] if p else None
        rows.append({"name": name, "seeds": sorted(seeds), "variant": v, "navren": n, "paper": p,
                     "share": (n["iqm"] - v["iqm"]) / gain if gain and gain > 0 else None,
                     "p_improvement": _num(p_improvement([scores(navren)], [scores(variant)]))})
    return rows


def mismatches(claims: list[dict], results: dict) -> list[str]:
    """Where claims.json and results.json disagree: a claim on methods results.json lacks, a ratio that is
    not the ratio of their IQMs (to its rounding), or a verdict its interval does not give."""
    bad = []
    for c in claims:
        ms = results.get(c["arena"], {})
        ours, theirs = ms.get(c["ours"], {}).get("iqm"), ms.get(c["theirs"], {}).get("iqm")
        if ours is None or theirs is None:
            bad.append(f"{c['arena']}: {c['claim']}: results.json has no IQM of both methods")
            continue
        if theirs and c["ratio"] is not None:
            slack = 5e-4 + (ours / theirs) * 5e-4 * (1 / max(ours, 1e-9) + 1 / theirs)  # both IQMs rounded to 3 places
            if abs(c["ratio"] - ours / theirs) > slack:
                bad.append(f"{c['arena']}: {c['claim']}: ratio {c['ratio']} but the IQMs give {ours / theirs:.3f}")
        low = c["ci95"][0]
        if low is not None and c["met"] != bool(low > c["goal"] if c["strict"] else low >= c["goal"]):
            bad.append(f"{c['arena']}: {c['claim']}: met={c['met']} but the interval starts at {low}")
    return bad
