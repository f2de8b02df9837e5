"""The report's figures (Fig. 4, Fig. 5) and REPORT.md."""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from server.runtime.curves import read_metrics  # noqa: E402


def _smooth(v, k: int):
    v = np.asarray(v, np.float64)
    if len(v) < 2 or k <= 1:
        return v
    k = min(k, len(v))
    return np.convolve(v, np.ones(k) / k, mode="valid")


def plot_convergence(curves: dict[str, str], out: Path, arena: str) -> Path:
    """Fig. 4: mean max-Q (divergence shows here first), loss and return per episode, per variant."""
    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    for name, path in curves.items():
        steps, episodes = read_metrics(path)
        learn = [s for s in steps if s.get("loss") is not None]
        if learn:
            k = max(1, len(learn) // 40)
            u = [s["updates"] for s in learn]
            q = _smooth([s["mean_max_q"] for s in learn], k)
            ax[0].plot(u[len(u) - len(q):], q, lw=1.2, label=name)
            loss = _smooth([s["loss"] for s in learn], k)
            ax[1].plot(u[len(u) - len(loss):], loss, lw=1.2, label=name)
        if episodes:
            ret = _smooth([e["return"] for e in episodes], max(1, len(episodes) // 15))
            ax[2].plot(np.arange(len(ret)) + len(episodes) - len(ret) + 1, ret, lw=1.2, label=name)
    ax[0].set(title="mean max-Q of the mini-batch", xlabel="updates")
    ax[1].set(title="loss (eq. 5)", xlabel="updates", yscale="log")
    ax[2].set(title="return per episode (moving mean)", xlabel="episode")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f"Fig. 4 analogue: convergence with and without DDQN and clipping ({arena})")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def convergence_summary(curves: dict[str, str]) -> list[str]:
    """What Fig. 4 shows, from the curves: peak and final mean max-Q of each variant (smoothed as drawn)."""
    stats = {}
    for name, path in curves.items():
        learn = [s for s in read_metrics(path)[0] if s.get("mean_max_q") is not None]
        if learn:
            q = _smooth([s["mean_max_q"] for s in learn], max(1, len(learn) // 40))
            stats[name] = (float(np.max(q)), float(q[-1]))
    if not stats:
        return []
    L = ["| variant | peak mean max-Q | final mean max-Q |", "|---|---|---|"]
    L += [f"| {n} | {pk:.2f} | {fin:.2f} |" for n, (pk, fin) in stats.items()]
    clipped = [pk for n, (pk, _) in stats.items() if "no clip" not in n]
    free = [pk for n, (pk, _) in stats.items() if "no clip" in n]
    if clipped and free:
        L += ["", f"With the clipped target (eq. 4) max-Q peaks at {max(clipped):.2f}; without it at "
                  f"{max(free):.2f}. " + ("Clipping bounds the estimate, as the paper's Fig. 4 claims; "
                                          "a bound near 1 for every action also means the actions' values "
                                          "saturate together." if max(free) > max(clipped) else
                                          "Here clipping did not lower the peak, unlike the paper's Fig. 4.")]
    return L


def plot_trajectories(arena: str, panels: dict, out: Path) -> Path:
    """Fig. 5: the floor plan is the sim's, so the sim package draws it (as a process)."""
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(panels, f)
    try:
        subprocess.run([sys.executable, "-m", "sim_client.floorplan", "--arena", arena, "--out", str(out),
                        "--panels", f.name], check=True, capture_output=True, text=True)
    except subprocess.CalledProcessError as e:
        raise RuntimeError(f"drawing Fig. 5 for {arena} failed: {e.stderr.strip()[-500:]}") from e
    finally:
        Path(f.name).unlink(missing_ok=True)
    return out


def _fmt(r: dict) -> str:
    return f"{r['safe_flight_mean']:.1f} ± {r['safe_flight_std']:.1f}"


CLAIMS = (  # (ours, theirs, the goal's ratio): the goals, on oracle depth for the learner comparisons
    ("navren-oracle", "ss", 1.5), ("navren-oracle", "sb3-dqn-oracle", 2.0),
    ("navren", "paper", 3.0), ("navren-oracle", "paper-oracle", 3.0),
    ("navren", "ss", 1.5), ("navren", "sb3-dqn", 2.0))


def claims(ms: dict, labels: dict) -> list[str]:
    """The paper's claims (the issue's goals) checked on one arena's results: the ordering and the ratios."""
    sf = {m: r["safe_flight_mean"] for m, r in ms.items()}
    order = [m for m in ("sl", "lrs", "ss", "navren") if m in sf]
    L = []
    if len(order) == 4:
        holds = all(sf[a] < sf[b] for a, b in zip(order, order[1:]))
        found = " < ".join(labels.get(m, m) for m in sorted(order, key=sf.get))
        L.append(f"- SL < LRS < SS < NAVREN-RL: {'holds' if holds else 'does not hold'} (found {found})")
    for ours, other, goal in CLAIMS:
        if ours in sf and sf.get(other):
            ratio = sf[ours] / sf[other]
            L.append(f"- {labels.get(ours, ours)} / {labels.get(other, other)} = {ratio:.2f} (claim ≥ {goal}: "
                     f"{'met' if ratio >= goal else 'not met'})")
    if sf.get("reward-greedy") is not None and sf.get("ss"):
        L.append(f"- reward-greedy / SS = {sf['reward-greedy'] / sf['ss']:.2f}: maximising the paper's one-step "
                 "reward with true depth and foresight flies this fraction of SS's distance")
    return L + [""] if L else []


def ablation_table(arena: str, ms: dict, abl: dict) -> list[str]:
    """`navren` against itself with one departure turned back to the paper's value, and against `paper`."""
    from server.rl.method import BY_NAME

    if not abl or "navren" not in ms:
        return []
    full = ms["navren"]["safe_flight_mean"]
    L = [f"Ablation of the `navren` departures in {arena} (learned depth; each row turns one back to the paper's "
         "value; share = the safe flight it costs, over what `navren` gains on `paper`):", "",
         "| variant | safe flight (m) | seeds | share of the gain |", "|---|---|---|---|",
         f"| `navren` (all departures) | {_fmt(ms['navren'])} | {ms['navren']['seeds']} | – |"]
    gain = full - ms["paper"]["safe_flight_mean"] if "paper" in ms else None
    for name, r in abl.items():
        d = BY_NAME[name]
        share = f"{(full - r['safe_flight_mean']) / gain:.0%}" if gain and gain > 0 else "–"
        L.append(f"| without `{name}` ({d.navren!r} → the paper's {d.paper!r}) | {_fmt(r)} | {r['seeds']} | {share} |")
    if "paper" in ms:
        L.append(f"| `paper` (none) | {_fmt(ms['paper'])} | {ms['paper']['seeds']} | 100% |")
    return L + [""]


# Long on purpose: REPORT.md written section by section, in the order it reads.
def write_markdown(path: Path, results: dict, runs: dict, rec: dict, figures: dict, curves: dict,
                   paper: dict, labels: dict) -> Path:
    L = ["# NAVREN-RL reproduction report", ""]
    if rec["quick"]:
        L += ["**Quick smoke run** (`--quick`): tiny budgets, one seed. The numbers say nothing about the methods.", ""]
    elif rec["seeds"] < 5 or len(rec["arenas"]) < 2:
        L += [f"**Partial run**: {', '.join(rec['arenas'])}, {rec['seeds']} seed(s); the full protocol is both "
              "arenas with at least 5 seeds (`navren report`).", ""]
    L += ["Table II analogue: greedy flights from each arena start (docs/architecture.md, Evaluation), ending at "
          "a collision, 10 actions without a forward move, or the step cap. Safe flight = mean distance over the "
          "starts; mean ± spread "
          f"(standard deviation) over {rec['seeds']} training seed(s); total = sum over the starts, mean over seeds. "
          "Improvement = NAVREN-RL's safe flight / the method's, as in the paper's last column."
          + (" *reward-greedy* is not a method a drone can fly: it tries each action in the sim (true depth, "
             "collisions scored as crashes) and takes the best one-step reward of Algorithm 1, so it shows "
             "what maximising the paper's reward itself flies here." if "reward-greedy" in rec["methods"] else ""),
          ""]
    for arena, ms in results.items():
        ne, no = rec["budgets"][arena]
        L += [f"## {arena} ({ne} expert + {no} online data points)", "",
              "| method | safe flight (m) | total (m) | improvement | paper safe flight (m) | paper improvement |",
              "|---|---|---|---|---|---|"]
        ours = ms.get("navren", {}).get("safe_flight_mean")
        p_ours = paper.get(arena, {}).get("navren")
        for m, r in ms.items():
            imp = f"{ours / r['safe_flight_mean']:.2f}x" if ours and r["safe_flight_mean"] > 0 and m != "navren" else "–"
            p = paper.get(arena, {}).get(m)
            p_imp = f"{p_ours / p:.2f}x" if p and p_ours and m != "navren" else "–"
            L.append(f"| {labels.get(m, m)} | {_fmt(r)} | {r['total_mean']:.1f} | {imp} | {p if p else '–'} | {p_imp} |")
        L.append("")
        L += claims(ms, labels)
        L += ablation_table(arena, ms, rec.get("ablation", {}).get(arena, {}))
        ends = {m: _ends(rs) for m, rs in runs[arena].items()}
        L += ["Flight ends (collision / stuck / cap) per method: " +
              "; ".join(f"{labels.get(m, m)} {e}" for m, e in ends.items()), ""]
        if f"fig5-{arena}" in figures:
            L += [f"![Fig. 5 {arena}]({Path(figures[f'fig5-{arena}']).name})", ""]
    if "fig4" in figures:
        L += ["## Fig. 4: convergence with and without DDQN and clipping", "",
              f"![Fig. 4]({Path(figures['fig4']).name})", "",
              "Variants: " + ", ".join(curves) + ". All learn from the learned depth estimator, seed 0.", "",
              *convergence_summary(curves), ""]
    L += ["## Settings", "", f"- commit `{rec['commit']}`" + (f" (code `{rec['code']}`: the files that can change a run)"
                                          if rec.get("code") else "") + f"; command `{rec['command']}`"
          + (f"; rendered again by `{rec['rendered']['command']}` at commit `{rec['rendered']['commit']}`"
             if rec.get("rendered") else ""),
          f"- wall time {rec['wall_s'] / 60:.1f} min on {rec['machine']}"
          + (f", {rec['jobs']} runs at once (`--jobs`), one torch thread each" if rec.get("jobs") else "")
          + (f"; {rec['kept']} of {rec['runs']} runs kept from earlier invocations of this code, the {rec['runs']} "
             f"runs took {rec['run_s'] / 60:.1f} min in all ({rec['run_s'] / 60 / max(1, rec['jobs']):.1f} min "
             f"at {rec['jobs']} at once)" if rec.get("kept") else ""),
          *_sittings(rec),
          f"- ablation of the departures: {rec['ablation_seeds']} seed(s) per arena" if rec.get("ablation_seeds")
          else "- no ablation of the departures",
          f"- seeds: training 0..{rec['seeds'] - 1}; evaluation base seed {rec['eval_seed']} "
          f"(flight of start i uses seed {rec['eval_seed']} + i) for every method",
          f"- step cap {rec['max_steps']}, stuck after {rec['stuck_after']} actions"
          + ("; NAVREN-RL trained in lock-step (`--lockstep`: the same seed gives the same network)"
             if rec.get("lockstep") else ""),
          f"- methods {', '.join(rec['methods'])}" + (f"; not run: {', '.join(rec['skipped'])} "
                                                      "(stable-baselines3 not installed: `pip install -e '.[peers]'`)"
                                                      if rec["skipped"] else ""), "",
          "## Run log", "", "```", *rec["log"], "```", ""]
    path.write_text("\n".join(L))
    return path


def _sittings(rec: dict) -> list[str]:
    """The report's wall time over every sitting it took, and the boxes its runs were made on."""
    sittings, machines = rec.get("sittings", []), rec.get("run_machines", {})
    lines = []
    if len(sittings) > 1:
        lines.append(f"- {len(sittings)} sittings of this code took {sum(s['wall_s'] for s in sittings) / 60:.1f} "
                     "min of wall time in all (" + "; ".join(f"{s['wall_s'] / 60:.1f} min, {s['runs_made']} runs, "
                                                             f"{s['machine']}" for s in sittings) + ")")
    if len(machines) > 1:
        lines.append("- runs made on more than one box (lock-step repeats on one CPU kind only): "
                     + "; ".join(f"{n} on {m}" for m, n in machines.items()))
    return lines


def _ends(rs: list[dict]) -> str:
    ends = [f["end"] for r in rs for f in r["per_start"]]
    return "/".join(str(ends.count(k)) for k in ("collision", "stuck", "cap"))
