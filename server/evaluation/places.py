"""Flight in places never seen (docs/architecture.md, "Places"): a policy flown on held-out procedural
arenas (protocol/arena_seeds.py), each flight scored against the same arena's always-forward (0) and
scripted-expert (1) flights from the same free poses, so that arenas of different difficulty pool.

    navren eval --places 10 --flights 20 --method navren --checkpoint data/checkpoints/train/learner
"""

from collections.abc import Callable

import numpy as np

from protocol.arena_seeds import EVAL_ARENA_SEEDS, evaluation_arena_seed
from server.defaults import EVAL_SEED, MAX_STEPS, STUCK_AFTER
from server.evaluation.stats import iqm, iqm_ci, iqm_ratio, iqm_ratio_ci

REFERENCES = ("sl", "expert")  # always-forward (0) and the scripted expert on the sim's depth (1)
MIN_SPAN_M = 0.25  # an arena where the expert flies no further than always-forward (one step) scores nothing apart


def normalised(distance_m: float, forward_m: float, expert_m: float) -> float:
    """A flight's distance on its arena's scale: 0 at always-forward's mean, 1 at the expert's."""
    return (distance_m - forward_m) / max(expert_m - forward_m, MIN_SPAN_M)


def fly_places(make_policies: dict[str, Callable], places: int, flights: int, first: int = EVAL_ARENA_SEEDS.start,
               max_steps: int = MAX_STEPS, stuck_after: int = STUCK_AFTER, progress=None,
               known: list[dict] | None = None) -> list[dict]:
    """Per held-out arena, every policy's distances over the same `flights` free poses and noise seeds.
    `known`: rows flown before under the same plan (`plan_of`); the policies they hold are not flown again."""
    from server.evaluation.greedy_flights import eval_link, fly

    if places < 1 or flights < 1:
        raise ValueError(f"fly at least one place and one flight each (got {places} places, {flights} flights)")
    seeds = [evaluation_arena_seed(first + k) for k in range(places)]  # held out, or refused
    link = eval_link("hallway")  # moved to each place in turn
    out = []
    try:
        for seed in seeds:
            link.reset(arena_seed=seed, free_pose_seed=seed)
            row = {"arena": link.info.arena, "arena_seed": seed}
            row.update({k: v for r in known or () if r["arena_seed"] == seed for k, v in r.items() if k in make_policies})
            for name, make in make_policies.items():
                if name in row:
                    continue
                row[name] = [fly(link, make(link), None, EVAL_SEED + j, max_steps, stuck_after,
                                 pose_seed=EVAL_SEED + j).distance_m for j in range(flights)]
                if progress is not None:
                    progress(name, seed)
            out.append(row)
    finally:
        link.close()
    return out


def plan_of(flights: int, max_steps: int, stuck_after: int) -> dict:
    """What makes two place evaluations' flights the same flights (besides the arena seed)."""
    return {"flights": flights, "max_steps": max_steps, "stuck_after": stuck_after, "eval_seed": EVAL_SEED}


def load_references(path, plan: dict) -> list[dict]:
    """The reference rows of a file written under the same plan; none if it is absent or differs."""
    import json
    from pathlib import Path

    p = Path(path)
    if not p.is_file():
        return []
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"references file {p}: not readable JSON ({e})") from e
    if not isinstance(data, dict) or data.get("plan") != plan or not isinstance(data.get("rows"), list):
        return []
    return [{k: r[k] for k in ("arena", "arena_seed", *REFERENCES) if k in r} for r in data["rows"]]


def place_summary(rows: list[dict], method: str) -> dict:
    """Per arena the means; pooled over arenas the IQM of the normalised flights with its 95 % CI, and
    the IQM of the raw distances against always-forward's (a ratio, with its CI)."""
    tasks, raw, fwd = [], [], []
    per = []
    for r in rows:
        f, e = float(np.mean(r["sl"])), float(np.mean(r["expert"]))
        tasks.append([normalised(d, f, e) for d in r[method]])
        raw.append(r[method])
        fwd.append(r["sl"])
        per.append({"arena": r["arena"], "arena_seed": r["arena_seed"], "mean_m": round(float(np.mean(r[method])), 3),
                    "forward_m": round(f, 3), "expert_m": round(e, 3), "normalised": round(float(np.mean(tasks[-1])), 3)})
    lo, hi = iqm_ci(tasks)
    rlo, rhi = iqm_ratio_ci(raw, fwd)
    return {"method": method, "places": per, "flights": sum(len(t) for t in tasks),
            "normalised_iqm": round(iqm(np.concatenate(tasks)), 3), "normalised_ci": [round(lo, 3), round(hi, 3)],
            "iqm_m": round(iqm(np.concatenate(raw)), 3), "forward_iqm_m": round(iqm(np.concatenate(fwd)), 3),
            "ratio_to_forward": round(iqm_ratio(raw, fwd), 3), "ratio_ci": [round(rlo, 3), round(rhi, 3)]}
