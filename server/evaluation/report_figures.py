"""The report's figures (Fig. 4, Fig. 5) and REPORT.md."""

import json
import subprocess
import sys
import tempfile
import textwrap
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


def _v(x: float | None, spec: str = ".1f", none: str = "–") -> str:
    return none if x is None else format(x, spec)  # null in the JSON: no finite value


def _iqm(r: dict) -> str:
    """IQM [95 % CI], or – for results from before the IQM was recorded."""
    if r.get("iqm") is None:
        return "–"
    return f"{_v(r['iqm'])} [{_v(r['iqm_ci95'][0])}, {_v(r['iqm_ci95'][1])}]"


def claim_line(c: dict) -> str:
    """A claims.json entry as REPORT.md states it."""
    lo, hi = c["ci95"]
    pl, ph = c["p_improvement_ci95"]
    verdict = c["verdict"] + (" (the ratio clears the goal, its interval does not)" if c["verdict"] == "not shown" else "")
    # No finite value: ∞ over an IQM of 0 (an upper bound is never undefined: those resamples are left out).
    inf = "∞" if c.get("unbounded") else "–"
    hi_none = "∞" if lo is not None or c.get("unbounded") else "–"
    return (f"- {c['claim']}: IQM ratio {_v(c['ratio'], '.2f', inf)} [{_v(lo, '.2f', inf)}, {_v(hi, '.2f', hi_none)}], "
            f"P(improvement) {_v(c['p_improvement'], '.2f')} [{_v(pl, '.2f')}, {_v(ph, '.2f')}] "
            f"over {c['seeds'][0]} and {c['seeds'][1]} runs: {verdict}")


def claims_block(claims: list[dict], ms: dict, greedy_reward: str = "paper") -> list[str]:
    """The arena's claims (rendered from claims.json's entries) and the reward-greedy reference line."""
    L = []
    if claims:
        L += ["Claims (`claims.json`; ratio of the IQMs, ours over theirs, with its 95 % interval; P(improvement) "
              "= the chance a run of ours flies further than one of theirs; met when the whole interval clears "
              "the goal):", "", *map(claim_line, claims)]
    rg, ss = ms.get("reward-greedy", {}).get("iqm"), ms.get("ss", {}).get("iqm")
    if rg is not None and ss:
        L.append(f"- reward-greedy / SS = {rg / ss:.2f} (IQMs): maximising the `{greedy_reward}` method's one-step "
                 "reward with true depth and foresight flies this fraction of SS's distance")
    return L + [""] if L else []


def ablation_table(arena: str, rows: list[dict]) -> list[str]:
    """`navren` against itself with one departure turned back to the paper's value, each on the seeds
    they share (server/evaluation/claims.py ablation_rows)."""
    from server.rl.method import BY_NAME

    if not rows:
        return []
    L = [f"Ablation of the `navren` departures in {arena} (learned depth; each row turns one back to the paper's "
         "value and is compared with `navren` and `paper` on the same training seeds; share = the IQM it costs, "
         "over what `navren` gains on `paper`; P = P(`navren` flies further than the variant)):", "",
         "| variant | seeds | safe flight (m) | IQM [95 % CI] (m) | `navren` on those seeds: IQM (m) "
         "| share of the gain | P |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        d, v = BY_NAME[row["name"]], row["variant"]
        share = "–" if row["share"] is None else f"{row['share']:.0%}"
        L.append(f"| without `{row['name']}` ({d.navren!r} → the paper's {d.paper!r}) | "
                 f"{', '.join(map(str, row['seeds']))} | {_fmt(v)} | {_iqm(v)} | {_iqm(row['navren'])} | {share} "
                 f"| {_v(row['p_improvement'], '.2f')} |")
    with_paper = next((r for r in rows if r["paper"]), None)
    if with_paper:
        L.append(f"| `paper` (none) | {', '.join(map(str, with_paper['seeds']))} | {_fmt(with_paper['paper'])} | "
                 f"{_iqm(with_paper['paper'])} | | 100% | |")
    return L + [""]


# Long on purpose: REPORT.md written section by section, in the order it reads.
def write_markdown(path: Path, results: dict, runs: dict, rec: dict, figures: dict, curves: dict,
                   paper: dict, labels: dict, claims: list[dict]) -> Path:
    L = ["# NAVREN-RL reproduction report", ""]
    if rec["quick"]:
        L += ["**Quick smoke run** (`--quick`): tiny budgets, one seed. The numbers say nothing about the methods.", ""]
    elif rec["seeds"] < 5 or len(rec["arenas"]) < 2:
        L += [f"**Partial run**: {', '.join(rec['arenas'])}, {rec['seeds']} seed(s); the full protocol is both "
              "arenas with at least 5 seeds (`navren report`).", ""]
    poses = rec.get("random_poses", 0)  # runs.json from before the random poses: the starts alone
    greedy = rec.get("reward_greedy_method", "paper")  # reports from before the one-world change: the paper's
    frames = "the wire's JPEG frames" if rec.get("frame_encoding") == "jpeg" else "raw (rgb8) frames"
    L += ["Table II analogue: each checkpoint's greedy flights from each arena start"
          + (f" and from {poses} seeded random free poses, the same for every method" if poses else "")
          + " (docs/architecture.md, Evaluation), ending at a collision, 10 actions without a forward move, or the "
          f"step cap, on {frames}. A run (one training seed) scores its safe flight, "
          f"the mean distance over its flights; safe flight = mean ± spread (standard deviation) over {rec['seeds']} "
          "run(s); IQM = the interquartile mean of the runs with its 95 % stratified-bootstrap interval "
          "(server/evaluation/stats.py); total = sum over the fixed starts, mean over runs. Improvement = "
          "NAVREN-RL's mean safe flight / the method's, as in the paper's last column."
          + (" *reward-greedy* is not a method a drone can fly: it tries each action in the sim (true depth, "
             f"collisions scored as crashes) and takes the best one-step reward (the `{greedy}` method's), so it "
             "shows what maximising that reward itself flies here." if "reward-greedy" in rec["methods"] else ""),
          ""]
    for arena, ms in results.items():
        ne, no = rec["budgets"][arena]
        L += [f"## {arena} ({ne} expert + {no} online data points)", "",
              "| method | safe flight (m) | IQM [95 % CI] (m) | runs × flights | total (m) | improvement "
              "| paper safe flight (m) | paper improvement |", "|---|---|---|---|---|---|---|---|"]
        ours = ms.get("navren", {}).get("safe_flight_mean")
        p_ours = paper.get(arena, {}).get("navren")
        for m, r in ms.items():
            imp = f"{ours / r['safe_flight_mean']:.2f}x" if ours and r["safe_flight_mean"] > 0 and m != "navren" else "–"
            p = paper.get(arena, {}).get(m)
            p_imp = f"{p_ours / p:.2f}x" if p and p_ours and m != "navren" else "–"
            flights = f"{r['seeds']} × {r['flights'] // r['seeds']}" if r.get("flights") else "–"
            L.append(f"| {labels.get(m, m)} | {_fmt(r)} | {_iqm(r)} | {flights} | {r['total_mean']:.1f} | {imp} "
                     f"| {p if p else '–'} | {p_imp} |")
        L.append("")
        L += claims_block([c for c in claims if c["arena"] == arena], ms, greedy)
        L += ablation_table(arena, rec.get("ablation", {}).get(arena, []))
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
    places = path.parent / "places"  # the generalisation runs (reports/places_run.py), where they were made
    if (places / "references.json").is_file() and any((places / "runs").glob("*.json")):
        from server.evaluation.places_table import places_section

        L += [*places_section(places, "##"), ""]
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
          f"- seeds: training 0..{rec['seeds'] - 1}; evaluation base seed {rec['eval_seed']} for every method "
          f"(flight j uses seed {rec['eval_seed']} + j: start j, then the random free pose the sim draws from it)",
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


# The README's results (README.md, before "make test"): rendered from results.json, never typed.
README_BEGIN = ("<!-- results: rendered from reports/results.json by `navren report` "
                "(server/evaluation/report_figures.py readme_block); do not edit by hand -->")
README_END = "<!-- /results -->"
README_COLUMNS = {"navren": "NAVREN-RL (learned depth)", "navren-oracle": "NAVREN-RL (true depth)",
                  "paper": "`paper` as written", "ss": "SS", "sl": "SL (always forward)"}


def _cell(r: dict | None) -> str:
    if r is None:
        return "–"
    spread = f" ± {r['safe_flight_std']:.1f}" if r["safe_flight_std"] else ""  # 0: a method with no learning
    return f"{r['safe_flight_mean']:.1f}{spread} m" + (f"; IQM {_iqm(r)}" if r.get("iqm") is not None else "")


def _wrap(text: str) -> str:
    return textwrap.fill(text, 95, break_long_words=False, break_on_hyphens=False)  # as the README is wrapped


def _span(values) -> str:
    lo, hi = min(values), max(values)
    return f"{lo}" if lo == hi else f"{lo}–{hi}"


def readme_block(results: dict) -> str:
    """The README's table and its sentence on NAVREN-RL over SS, from a results.json (IQMs where it has them)."""
    rows = [r for ms in results.values() for m, r in ms.items() if m in README_COLUMNS]
    if not rows:
        raise ValueError("results.json holds none of the README's methods (" + ", ".join(README_COLUMNS) + ")")
    with_iqm = all(r.get("iqm") is not None for r in rows)
    per_run = {r["flights"] // r["seeds"] for r in rows if r.get("flights")}
    poses = " and seeded random free poses" if any(r.get("random_poses") for r in rows) else ""
    over = (f"each checkpoint over its {_span(per_run)} flights (the arena's starts{poses})"
            if per_run else "each checkpoint from the arena's starts")
    L = [_wrap(f"Today ([reports/results.json](reports/results.json)), as greedy safe flight, {over}: mean ± std "
               f"over {_span({r['seeds'] for r in rows})} training seeds per method and arena"
               + (", and the IQM of the seeds with its 95 % interval" if with_iqm else "") + ":"), "",
         "| | " + " | ".join(README_COLUMNS.values()) + " |", "|---" * (len(README_COLUMNS) + 1) + "|"]
    L += [f"| {a} | " + " | ".join(_cell(ms.get(m)) for m in README_COLUMNS) + " |" for a, ms in results.items()]
    key = "iqm" if with_iqm else "safe_flight_mean"

    def over_ss(m: str) -> str:
        return " and ".join(f"{ms[m][key] / ms['ss'][key]:.2f}× in {a}" for a, ms in results.items()
                            if m in ms and ms.get("ss", {}).get(key))

    true, learned = over_ss("navren-oracle"), over_ss("navren")
    if true or learned:
        L += ["", _wrap("Over the self-supervised baseline SS, NAVREN-RL flies "
                        + "; ".join(x for x in (f"{true} on the sim's true depth" if true else "",
                                                f"{learned} on depth learned from the camera" if learned else "") if x)
                        + (" (ratios of the IQMs; [reports/claims.json](reports/claims.json) gives their 95 % "
                           "intervals and REPORT.md which claims they meet)" if with_iqm
                           else " (ratios of the means over the seeds)")
                        + ": above 1× it flies further than SS, below it less far.")]
    return "\n".join(L)


def write_readme_block(readme: Path, results: dict) -> bool:
    """Renders the block between the README's markers again; False where the README has none."""
    text = readme.read_text() if readme.is_file() else ""
    if README_BEGIN not in text or README_END not in text:
        return False
    head, rest = text.split(README_BEGIN, 1)
    readme.write_text(f"{head}{README_BEGIN}\n{readme_block(results)}\n{README_END}{rest.split(README_END, 1)[1]}")
    return True


def readme_block_in(text: str) -> str | None:
    """What stands between the README's markers (None without them)."""
    if README_BEGIN not in text or README_END not in text:
        return None
    return text.split(README_BEGIN, 1)[1].split(README_END, 1)[0].strip("\n")
