"""Top-down floor plan of an arena as a PNG (walls, obstacles, starts, optional trajectories).

    python -m sim_client.floorplan --arena hallway --out docs/hallway.png
"""

import argparse
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Patch, Polygon  # noqa: E402

from sim_client.arena import Arena, BoxObject, load_arena  # noqa: E402

WALL_COLOR = (0.35, 0.35, 0.35)
GLASS_COLOR = (0.45, 0.7, 1.0)
OBJECT_COLOR = (0.45, 0.45, 0.45)


def box_corners(center: Sequence[float], size: Sequence[float], yaw_deg: float) -> list[tuple[float, float]]:
    """Footprint corners (counter-clockwise) of a box rotated by yaw_deg about its centre."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    hx, hy = size[0] / 2, size[1] / 2
    return [(center[0] + c * x - s * y, center[1] + s * x + c * y) for x, y in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]


def plot_arena(
    arena: Arena,
    path: str | Path,
    trajectories: Mapping[str, Sequence[Sequence[float]]] | None = None,
    title: str | None = None,
) -> Path:
    """Draws the floor plan of `arena` into the PNG `path` and returns that path."""
    xs = [p[0] for w in arena.walls for p in (w.from_, w.to)] + [s.xy[0] for s in arena.starts]
    ys = [p[1] for w in arena.walls for p in (w.from_, w.to)] + [s.xy[1] for s in arena.starts]
    span_x, span_y = max(xs) - min(xs) + 1.0, max(ys) - min(ys) + 1.0
    scale = 12.0 / max(span_x, span_y)
    fig, ax = plt.subplots(figsize=(max(4.0, span_x * scale) + 3.0, max(4.0, span_y * scale) + 0.8), dpi=110)
    ax.set_aspect("equal")
    ax.set_xlim(min(xs) - 0.5, max(xs) + 0.5)
    ax.set_ylim(min(ys) - 0.5, max(ys) + 0.5)
    if arena.floor_color:
        ax.set_facecolor(tuple(0.55 + 0.45 * c for c in arena.floor_color))  # lightened so walls stand out

    for w in arena.walls:
        (x0, y0), (x1, y1) = w.from_, w.to
        if w.glass:
            ax.plot([x0, x1], [y0, y1], color=GLASS_COLOR, lw=3.0, ls=(0, (3, 1.5)), zorder=3)
        else:
            ax.plot([x0, x1], [y0, y1], color=WALL_COLOR, lw=4.0, solid_capstyle="projecting", zorder=3)

    for o in arena.objects:
        color = tuple(o.color) if o.color else OBJECT_COLOR
        if isinstance(o, BoxObject):
            patch = Polygon(box_corners(o.center, o.size, o.yaw_deg), closed=True)
        else:
            patch = Circle((o.center[0], o.center[1]), o.radius)
        patch.set(facecolor=color, edgecolor="black", lw=0.6, zorder=4)
        ax.add_patch(patch)

    for i, s in enumerate(arena.starts):
        dx, dy = 0.5 * math.cos(math.radians(s.yaw_deg)), 0.5 * math.sin(math.radians(s.yaw_deg))
        ax.annotate("", xy=(s.xy[0] + dx, s.xy[1] + dy), xytext=(s.xy[0], s.xy[1]),
                    arrowprops=dict(arrowstyle="-|>", color="red", lw=1.6), zorder=6)
        ax.plot(*s.xy, "o", color="red", ms=4, zorder=6)
        ax.text(s.xy[0] - 0.6 * dx, s.xy[1] - 0.6 * dy, str(i), color="red", ha="center", va="center",
                fontsize=9, fontweight="bold", zorder=6)

    handles = [Line2D([], [], color=WALL_COLOR, lw=4, label="wall")]
    if any(w.glass for w in arena.walls):
        handles.append(Line2D([], [], color=GLASS_COLOR, lw=2, ls="--", label="glass wall"))
    handles.append(Line2D([], [], color="red", marker=">", lw=1.5, label="start (index)"))
    seen: dict[str, tuple] = {}
    for o in arena.objects:
        seen.setdefault(o.label or o.kind, tuple(o.color) if o.color else OBJECT_COLOR)
    handles += [Patch(facecolor=c, edgecolor="black", label=lab) for lab, c in seen.items()]
    for label, pts in (trajectories or {}).items():
        if len(pts):
            (line,) = ax.plot([p[0] for p in pts], [p[1] for p in pts], lw=1.3, zorder=5, label=label)
            handles.append(line)

    ax.xaxis.set_major_locator(matplotlib.ticker.MultipleLocator(1.0))
    ax.yaxis.set_major_locator(matplotlib.ticker.MultipleLocator(1.0))
    ax.tick_params(labelsize=7)
    ax.grid(True, color="white", lw=0.5, alpha=0.8, zorder=0)
    ax.set_axisbelow(True)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"{arena.name} (flight height {arena.flight_height:g} m)")
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Draw an arena's top-down floor plan as a PNG.")
    ap.add_argument("--arena", required=True, help="shipped arena name or path to an arena JSON file")
    ap.add_argument("--out", required=True, help="PNG file to write")
    ap.add_argument("--title", default=None)
    args = ap.parse_args(argv)
    print(plot_arena(load_arena(args.arena), args.out, title=args.title))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
