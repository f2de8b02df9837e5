"""Learning curves from a session's metrics.jsonl: return, loss, mean max-Q, distance."""

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_metrics(path: str | Path) -> tuple[list[dict], list[dict]]:
    steps, episodes = [], []
    for line in Path(path).read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut short by a kill
        (episodes if rec.get("event") == "episode" else steps).append(rec)
    return steps, episodes


def plot_curves(metrics: str | Path, out: str | Path, title: str = "") -> Path:
    steps, episodes = read_metrics(metrics)
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    ep = [e["episode"] for e in episodes]
    ax[0, 0].plot(ep, [e["return"] for e in episodes], ".-", lw=0.8)
    ax[0, 0].set(title="return per episode", xlabel="episode")
    learn = [s for s in steps if s.get("loss") is not None]
    ax[0, 1].plot([s["updates"] for s in learn], [s["loss"] for s in learn], lw=0.8)
    ax[0, 1].set(title="loss (eq. 5)", xlabel="updates", yscale="log")
    ax[1, 0].plot([s["updates"] for s in learn], [s["mean_max_q"] for s in learn], lw=0.8)
    ax[1, 0].set(title="mean max-Q of the mini-batch", xlabel="updates")
    ax[1, 1].plot(ep, [e["distance_m"] for e in episodes], ".-", lw=0.8)
    ax[1, 1].set(title="distance per episode (m)", xlabel="episode")
    for a in ax.flat:
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return Path(out)
