"""Depth scored on the flight-pose set (server/depth/flight_set.py, rendered by server/evaluation/flight_poses.py),
by what the flight reads.

Per arena: the virtual-crash call's recall and precision against the oracle's call (the navren
method's clearance() < d_thresh), the AbsRel of the three window distances (the reward's inputs,
in metres up to the cap), AbsRel and δ1 of the full map (server/depth/metrics.py), and ms per
frame of the estimator (median and p90). An estimator with a motion cue (`moved`) is shown the view before the
move first and told the move, as the stepper does in flight.
"""

import time

import numpy as np

from protocol.messages import axis_step_m
from server.depth.flight_set import ArenaPoses
from server.evaluation.flight_poses import render_pairs
from server.depth.metrics import MetricAccumulator
from server.rl.method import reward_settings
from server.rl.reward import clearance, depth_values

WINDOWS = ("left", "centre", "right")


class _Scores:
    def __init__(self):
        self.acc, self.win_err = MetricAccumulator(), {w: [] for w in WINDOWS}
        self.calls, self.ms, self.plain = [], [], []

    def add(self, pred: np.ndarray, gt: np.ndarray, rs, ms: float, cue: bool) -> None:
        self.acc.update(pred, gt)
        wp, wg = depth_values(pred, rs), depth_values(gt, rs)
        for w, p, g in zip(WINDOWS, (wp.d_l, wp.d_c, wp.d_r), (wg.d_l, wg.d_c, wg.d_r)):
            self.win_err[w].append(abs(p - g) / max(g, 1e-6))
        self.calls.append((clearance(wp, rs) < rs.d_thresh, clearance(wg, rs) < rs.d_thresh))
        self.ms.append(ms)
        # A plain-wall view: the centre window's true depth is nearly flat (std < 5 % of its mean).
        c = gt[wg.centre]
        self.plain.append((bool(c.std() < 0.05 * c.mean()), cue, self.win_err["centre"][-1]))

    def result(self) -> dict:
        called, truth = (np.array(x, bool) for x in zip(*self.calls)) if self.calls else (np.zeros(0, bool),) * 2
        tp = int((called & truth).sum())
        m = self.acc.result()
        plain = [(c, e) for p, c, e in self.plain if p]
        cued = [e for _, c, e in self.plain if c]
        # None where undefined: no crash state to recall, or no call to be precise about.
        return {"crash_recall": round(tp / int(truth.sum()), 4) if truth.any() else None,
                "crash_precision": round(tp / int(called.sum()), 4) if called.any() else None,
                "centre_abs_rel": round(float(np.mean(self.win_err["centre"])), 4),
                "left_abs_rel": round(float(np.mean(self.win_err["left"])), 4),
                "right_abs_rel": round(float(np.mean(self.win_err["right"])), 4),
                "abs_rel": round(m["abs_rel"], 4), "rmse": round(m["rmse"], 4), "delta1": round(m["delta1"], 4),
                "ms_per_frame": round(float(np.median(self.ms)), 2), "ms_p90": round(float(np.percentile(self.ms, 90)), 2),
                "plain_wall_frames": len(plain),
                "plain_wall_centre_abs_rel": round(float(np.mean([e for _, e in plain])), 4) if plain else None,
                "cue_applied": round(len(cued) / max(1, len(self.plain)), 4),
                "plain_wall_cue_applied": round(sum(c for c, _ in plain) / len(plain), 4) if plain else None,
                "crash_states": int(truth.sum()), "frames": len(self.calls)}


def score_flight_set(estimator, arenas: list[ArenaPoses], method: str = "navren") -> dict:
    """{"arenas": {name: scores}, "unseen": scores of the unseen arenas pooled, "shipped": likewise}."""
    rs = reward_settings(method)
    moved = getattr(estimator, "moved", None)
    per, pooled = {}, {"unseen": _Scores(), "shipped": _Scores()}
    for arena in arenas:
        sc = _Scores()
        for pair, before, after in render_pairs(arena):
            if moved is not None:
                moved(None)
                estimator.estimate(before.frame, before.depth)
                moved(axis_step_m(pair.action))
            t0 = time.perf_counter()
            pred = estimator.estimate(after.frame, after.depth)
            ms = (time.perf_counter() - t0) * 1e3
            cue = "scale" in getattr(estimator, "last", {})  # the motion cue changed this map
            for s in (sc, pooled["unseen" if arena.unseen else "shipped"]):
                s.add(np.asarray(pred, np.float32), np.asarray(after.depth, np.float32), rs, ms, cue)
        per[arena.name] = sc.result()
    return {"arenas": per, **{k: v.result() for k, v in pooled.items() if v.calls}}


def print_table(r: dict, title: str) -> None:
    cols = ("crash_recall", "crash_precision", "centre_abs_rel", "abs_rel", "delta1", "ms_per_frame", "frames")
    heads = ("recall", "prec.", "c.AbsRel", "AbsRel", "δ1", "ms", "frames")
    print(title)
    print(f"{'arena':<18}" + "".join(f"{h:>10}" for h in heads))
    rows = [*r["arenas"].items(), *((f"[{k}]", r[k]) for k in ("shipped", "unseen") if k in r)]
    for name, m in rows:
        print(f"{name:<18}" + "".join(f"{m[c]:>10.3f}" if isinstance(m[c], float) else f"{str(m[c]):>10}" for c in cols))
