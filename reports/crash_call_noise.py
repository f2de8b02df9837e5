"""How exact the near-range clearance must be for the crash-call goal (recall >= 0.85 at precision
>= 0.75), against how exact a network's is, from `navren bench depth --per-frame` JSON.

The call is a threshold (d_thresh, 0.40 m) on a continuous clearance, and flight meets most crash
states just under it. An estimate that is the true clearance times exp(N(0, sigma)) is drawn many
times over the set's own true clearances; the table gives the call's mean recall and precision
for each sigma, beside the network's measured log error on the near views.

    .venv/bin/python reports/crash_call_noise.py BENCH.json [--draws 200]
"""

import argparse
import json

import numpy as np

SIGMAS = (0.02, 0.04, 0.06, 0.08, 0.10, 0.15, 0.20, 0.30)
D_THRESH_M = 0.40  # navren's d_thresh, 0.03 scaled (server/rl/reward.py)
GOAL = (0.85, 0.75)


def call_scores(true_m: np.ndarray, est_m: np.ndarray) -> tuple[float, float]:
    called, truth = est_m < D_THRESH_M, true_m < D_THRESH_M
    tp = (called & truth).sum()
    return tp / max(1, truth.sum()), tp / max(1, called.sum())


def noise_table(true_m: np.ndarray, draws: int, seed: int = 0) -> list[tuple[float, float, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for s in SIGMAS:
        got = [call_scores(true_m, true_m * np.exp(rng.normal(0.0, s, len(true_m)))) for _ in range(draws)]
        r, p = np.mean(got, axis=0)
        out.append((s, float(r), float(p)))
    return out


def pools(bench: dict) -> dict[str, np.ndarray]:
    """[estimated, true] clearances per pool: the set's unseen arenas and its shipped ones."""
    shipped = {"hallway", "sc_room"}
    out: dict[str, list] = {"unseen": [], "shipped": []}
    for name, a in bench["arenas"].items():
        if "clearances_m" not in a:
            raise SystemExit(f"{name}: no per-frame clearances; run `navren bench depth --per-frame`")
        out["shipped" if name in shipped else "unseen"] += a["clearances_m"]
    return {k: np.asarray(v, float) for k, v in out.items() if v}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("bench")
    ap.add_argument("--draws", type=int, default=200)
    args = ap.parse_args()
    bench = json.loads(open(args.bench).read())
    by_pool = pools(bench)
    tables = {k: noise_table(v[:, 1], args.draws) for k, v in by_pool.items()}
    print("| log error σ of the clearance | " + " | ".join(f"{k}: recall / precision" for k in tables) + " |")
    print("|---|" + "---|" * len(tables))
    for i, s in enumerate(SIGMAS):
        cells = []
        for t in tables.values():
            r, p = t[i][1:]
            met = r >= GOAL[0] and p >= GOAL[1]
            cells.append(f"{'**' if met else ''}{r:.2f} / {p:.2f}{'**' if met else ''}")
        print(f"| {s:.2f} | " + " | ".join(cells) + " |")
    print()
    print("| pool | frames | crash states | near views | network: recall / precision | near log error: RMS, bias |")
    print("|---|---|---|---|---|---|")
    for k, v in by_pool.items():
        est, true = v[:, 0], v[:, 1]
        near = true < 2 * D_THRESH_M
        le = np.log(np.maximum(est[near], 1e-3) / np.maximum(true[near], 1e-3))
        r, p = call_scores(true, est)
        print(f"| {k} | {len(v)} | {int((true < D_THRESH_M).sum())} | {int(near.sum())} | {r:.2f} / {p:.2f} | "
              f"{np.sqrt(np.mean(le ** 2)):.3f}, {np.mean(le):+.3f} |")


if __name__ == "__main__":
    main()
