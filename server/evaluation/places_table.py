"""The generalisation table (docs/architecture.md, "Places") from the runs of reports/places_run.py.

A run is one training seed. On each held-out arena its score is the mean of its flights, each
normalised on that arena's scale (always-forward 0, the scripted expert 1: server/evaluation/places.py);
the pooled IQM and its stratified-bootstrap 95 % CI take the arenas as tasks and the seeds as runs.
Ratios are of the IQMs of the raw mean distances, arena by arena. reports/places.md prints it alone;
REPORT.md carries it as a section (server/evaluation/report_figures.py).
"""

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from server.evaluation.places import normalised
from server.evaluation.stats import iqm_ci, iqm_of_tasks, iqm_ratio, iqm_ratio_ci, p_improvement, p_improvement_ci

NAMES = {"navren": "NAVREN-RL", "navren-oracle": "NAVREN-RL (oracle depth)", "paper": "NAVREN-RL as written (`paper`)",
         "ss": "SS", "lrs": "LRS", "sb3-dqn": "SB3 DQN"}
TRAINED = {"hallway": "the hallway", "places": "procedural places",
           "mix": "places and the home arenas"}  # every other episode in the hallway or sc_room
# reports/REPORT.md's NAVREN-RL (camera, trained in the arena itself): IQM of its runs' safe flight, m
IN_ARENA = {"hallway": 25.0, "sc_room": 4.1}


def load(root: Path):
    refs = {r["arena_seed"]: r for r in json.loads((root / "references.json").read_text())["rows"]}
    runs = defaultdict(list)
    for p in sorted((root / "runs").glob("*.json")):
        r = json.loads(p.read_text())
        runs[(r["condition"], r["method"])].append(r)
    return refs, runs


def tasks(runs: list[dict], refs: dict, raw: bool) -> list[list[float]]:
    """Per arena, one score per run."""
    seeds = sorted(refs)
    out = []
    for s in seeds:
        f, e = np.mean(refs[s]["sl"]), np.mean(refs[s]["expert"])
        scores = []
        for r in runs:
            d = next(x for x in r["rows"] if x["arena_seed"] == s)[r["method"]]
            scores.append(float(np.mean(d)) if raw else float(np.mean([normalised(x, f, e) for x in d])))
        out.append(scores)
    return out


def fmt(x: float, ci: tuple[float, float], digits: int = 2) -> str:
    return f"{x:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def places_section(root: Path, heading: str = "#") -> list[str]:
    """The section's Markdown lines from the runs under `root` (references.json, runs/*.json)."""
    out: list[str] = []
    print = out.append  # noqa: A001 - the table is written line by line
    refs, runs = load(root)
    seeds = sorted(refs)
    fwd = [[float(np.mean(refs[s]["sl"]))] for s in seeds]
    exp = [[float(np.mean(refs[s]["expert"]))] for s in seeds]
    print(f"{heading} Flight in places never seen\n")
    print(f"Each method trained at the hallway's budget (700 expert + 2300 online data points; 3,000 frames for "
          f"SS and SB3 DQN, LRS from the 700 expert ones), in the hallway or across procedural training arenas "
          f"(a new one each episode; "
          f"NAVREN-RL also with every other episode in the hallway or sc_room, `--arenas "
          f"procedural,hallway,procedural,sc_room`), then flown greedily "
          f"from {len(refs[seeds[0]]['sl'])} free poses in each of {len(seeds)} held-out arenas "
          f"(seeds {seeds[0]}-{seeds[-1]}, {', '.join(sorted({refs[s]['arena'].split('-')[0] for s in seeds}))}). "
          "A flight is scored on its arena's scale: always-forward 0, the scripted expert on the sim's depth 1. "
          "IQM over runs (training seeds) pooled over the arenas, with its 95 % stratified-bootstrap interval; "
          "the ratio is of the IQMs of the raw distances. Built by `reports/places_run.py`, rendered by "
          "`reports/places_table.py`.\n")
    machines = sorted({r.get("machine", "?") for rs in runs.values() for r in rs})
    print(f"Trained and flown on: {'; '.join(machines)} (one thread a run).\n")
    print(f"Always-forward flies an IQM of {iqm_of_tasks(fwd):.2f} m on these arenas, the expert "
          f"{iqm_of_tasks(exp):.2f} m.\n")
    print("| method | trained in | runs | normalised IQM [95 % CI] | IQM (m) [95 % CI] | × always-forward [95 % CI] |")
    print("|---|---|---|---|---|---|")
    cells = {}
    for (cond, method), rs in sorted(runs.items(), key=lambda kv: (list(NAMES).index(kv[0][1]), kv[0][0])):
        n, r = tasks(rs, refs, raw=False), tasks(rs, refs, raw=True)
        cells[(cond, method)] = r
        print(f"| {NAMES[method]} | {TRAINED[cond]} | {len(rs)} | {fmt(iqm_of_tasks(n), iqm_ci(n), 3)} | "
              f"{fmt(iqm_of_tasks(r), iqm_ci(r))} | {fmt(iqm_ratio(r, fwd), iqm_ratio_ci(r, fwd))} |")
    print("\nPer arena (mean distance in m over runs and flights):\n")
    cols = sorted(cells, key=lambda k: (list(NAMES).index(k[1]), k[0]))
    print("| arena | always-forward | expert | " + " | ".join(f"{NAMES[m]} ({c})" for c, m in cols) + " |")
    print("|---" * (3 + len(cols)) + "|")
    for i, s in enumerate(seeds):
        print(f"| {refs[s]['arena']} | {fwd[i][0]:.2f} | {exp[i][0]:.2f} | "
              + " | ".join(f"{np.mean(cells[k][i]):.2f}" for k in cols) + " |")
    out += goals(cells, fwd)
    in_arena = [(k, rs) for k, rs in sorted(runs.items()) if rs[0].get("in_arena")]
    if in_arena:
        print("\nIn-arena flights of the runs trained across places (safe flight, mean over each run's flights; "
              "IQM over runs):\n")
        print("| method | trained in | hallway (m) | sc_room (m) |")
        print("|---|---|---|---|")
        for (cond, method), rs in in_arena:
            row = []
            for arena in ("hallway", "sc_room"):
                t = [[r["in_arena"][arena]["safe_flight_mean"] for r in rs]]
                row.append(fmt(iqm_of_tasks(t), iqm_ci(t)))
            print(f"| {NAMES[method]} | {TRAINED[cond]} | {' | '.join(row)} |")
        for cond in ("places", "mix"):
            nav = runs.get((cond, "navren"))
            for arena, ref in IN_ARENA.items() if nav else ():
                got = iqm_of_tasks([[r["in_arena"][arena]["safe_flight_mean"] for r in nav]])
                print(f"\n- NAVREN-RL trained in {TRAINED[cond]}, in {arena}: {got:.2f} m against {ref} m for "
                      f"NAVREN-RL trained there (reports/REPORT.md): {got / ref:.2f}x, goal ≥ 1x: "
                      + ("met" if got >= ref else "not met"))
    return out


def goals(cells: dict, fwd) -> list[str]:
    """The first goal of training across places, with its intervals: met when the whole interval clears it."""
    out: list[str] = []
    print = out.append  # noqa: A001
    nav, ss = cells.get(("places", "navren")), cells.get(("places", "ss"))
    if not nav:
        return out
    print("\nGoals on the held-out arenas (camera-only NAVREN-RL trained across places):\n")
    lo, hi = iqm_ratio_ci(nav, fwd)
    print(f"- ≥ 1.5x always-forward: IQM ratio {iqm_ratio(nav, fwd):.2f} [{lo:.2f}, {hi:.2f}]: "
          + ("met" if lo >= 1.5 else "not shown" if iqm_ratio(nav, fwd) >= 1.5 else "not met"))
    if ss:
        lo, hi = iqm_ratio_ci(nav, ss)
        plo, phi = p_improvement_ci(nav, ss)
        r = iqm_ratio(nav, ss)
        print(f"- ≥ SS trained the same way: IQM ratio {r:.2f} [{lo:.2f}, {hi:.2f}], P(improvement) "
              f"{p_improvement(nav, ss):.2f} [{plo:.2f}, {phi:.2f}]: "
              + ("met" if lo >= 1.0 else "not shown (the ratio clears 1, its interval does not)" if r >= 1.0 else "not met"))
    return out
