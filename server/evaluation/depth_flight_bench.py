"""Depth scored on the flight-pose set (server/depth/flight_set.py, rendered by server/evaluation/flight_poses.py),
by what the flight reads.

Per arena: the virtual-crash call's recall and precision against the oracle's call (the navren
method's clearance() < d_thresh), the AbsRel of the three window distances (the reward's inputs,
in metres up to the cap), AbsRel and δ1 of the full map (server/depth/metrics.py), and ms per
frame of the estimator (median and p90). The call is a threshold on a continuous clearance, and most
crash states lie just under it, so the bench also scores the clearance itself: its log error on the
near views, how well it ranks crash states (AUC), and the call's recall and precision had the
threshold been elsewhere (`crash_curve`, docs/architecture.md "Depth"). An estimator with a motion
cue (`moved`) is shown the view before the move first and told the move, as the stepper does in flight.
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
CURVE_M = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8)  # thresholds of crash_curve, metres


def clearance_m(w, rs) -> float:
    """clearance() in metres (the scale is linear below the cap)."""
    return clearance(w, rs) * rs.depth_cap_m * (1 + rs.alpha)


def crash_auc(pred_m, true_crash) -> float | None:
    """P(a crash state's estimated clearance < a safe state's), ties counted half; None without both."""
    pred_m, truth = np.asarray(pred_m, float), np.asarray(true_crash, bool)
    pos, neg = pred_m[truth], pred_m[~truth]
    if not len(pos) or not len(neg):
        return None
    lower = (pos[:, None] < neg[None, :]).mean() + 0.5 * (pos[:, None] == neg[None, :]).mean()
    return float(lower)


def operating_curve(pred_m, true_m, d_thresh_m: float, at=CURVE_M) -> list[dict]:
    """The call's recall and precision against the true call (true clearance < d_thresh) had the call
    read the estimate at each threshold in `at` instead."""
    pred_m, truth = np.asarray(pred_m, float), np.asarray(true_m, float) < d_thresh_m
    out = []
    for t in at:
        called = pred_m < t
        tp = int((called & truth).sum())
        out.append({"threshold_m": t, "recall": round(tp / int(truth.sum()), 4) if truth.any() else None,
                    "precision": round(tp / int(called.sum()), 4) if called.any() else None})
    return out


class _Scores:
    def __init__(self, rs):
        self.rs, self.d_thresh_m = rs, rs.d_thresh * rs.depth_cap_m * (1 + rs.alpha)
        self.acc, self.win_err = MetricAccumulator(), {w: [] for w in WINDOWS}
        self.calls, self.ms, self.plain, self.clear_m = [], [], [], []

    def add(self, pred: np.ndarray, gt: np.ndarray, ms: float, cue: bool) -> None:
        rs = self.rs
        self.acc.update(pred, gt)
        wp, wg = depth_values(pred, rs), depth_values(gt, rs)
        for w, p, g in zip(WINDOWS, (wp.d_l, wp.d_c, wp.d_r), (wg.d_l, wg.d_c, wg.d_r)):
            self.win_err[w].append(abs(p - g) / max(g, 1e-6))
        self.calls.append((clearance(wp, rs) < rs.d_thresh, clearance(wg, rs) < rs.d_thresh))
        self.clear_m.append((clearance_m(wp, rs), clearance_m(wg, rs)))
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
        pm, tm = (np.array(x, float) for x in zip(*self.clear_m)) if self.clear_m else (np.zeros(0),) * 2
        near = tm < 2 * self.d_thresh_m  # the views a virtual crash is called on
        log_err = np.log(np.maximum(pm[near], 1e-3) / np.maximum(tm[near], 1e-3))
        auc = crash_auc(pm, truth)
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
                "crash_auc": None if auc is None else round(auc, 4),
                "near_frames": int(near.sum()),
                "near_clearance_log_rmse": round(float(np.sqrt(np.mean(log_err ** 2))), 4) if near.any() else None,
                "near_clearance_log_bias": round(float(np.mean(log_err)), 4) if near.any() else None,
                "crash_curve": operating_curve(pm, tm, self.d_thresh_m),
                "crash_states": int(truth.sum()), "frames": len(self.calls)}


def score_flight_set(estimator, arenas: list[ArenaPoses], method: str = "navren", per_frame: bool = False) -> dict:
    """{"arenas": {name: scores}, "unseen": scores of the unseen arenas pooled, "shipped": likewise}; with
    `per_frame`, each arena's scores also list every frame's [estimated, true] clearance in metres."""
    rs = reward_settings(method)
    moved = getattr(estimator, "moved", None)
    per, pooled = {}, {"unseen": _Scores(rs), "shipped": _Scores(rs)}
    for arena in arenas:
        sc = _Scores(rs)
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
                s.add(np.asarray(pred, np.float32), np.asarray(after.depth, np.float32), ms, cue)
        per[arena.name] = sc.result()
        if per_frame:
            per[arena.name]["clearances_m"] = [[round(p, 4), round(t, 4)] for p, t in sc.clear_m]
    return {"arenas": per, **{k: v.result() for k, v in pooled.items() if v.calls}}


def print_table(r: dict, title: str) -> None:
    cols = ("crash_recall", "crash_precision", "crash_auc", "near_clearance_log_rmse", "centre_abs_rel", "abs_rel",
            "delta1", "ms_per_frame", "crash_states", "frames")
    heads = ("recall", "prec.", "AUC", "near log", "c.AbsRel", "AbsRel", "δ1", "ms", "crashes", "frames")
    print(title)
    print(f"{'arena':<18}" + "".join(f"{h:>10}" for h in heads))
    rows = [*r["arenas"].items(), *((f"[{k}]", r[k]) for k in ("shipped", "unseen") if k in r)]
    for name, m in rows:
        print(f"{name:<18}" + "".join(f"{m[c]:>10.3f}" if isinstance(m[c], float) else f"{str(m[c]):>10}" for c in cols))
