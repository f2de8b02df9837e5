"""Top-down floor plan of an arena as a PNG (walls, obstacles, starts, optional trajectories).

    python -m sim_client.floorplan --arena hallway --out docs/hallway.png
"""

import argparse
import json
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


def _extent(arena: Arena):
    xs = [p[0] for w in arena.walls for p in (w.from_, w.to)] + [s.xy[0] for s in arena.starts]
    ys = [p[1] for w in arena.walls for p in (w.from_, w.to)] + [s.xy[1] for s in arena.starts]
    return min(xs), max(xs), min(ys), max(ys)


def draw_arena(ax, arena: Arena, trajectories: Mapping[str, Sequence[Sequence[float]]] | None = None,
               title: str | None = None, legend: bool = True, grid_m: float = 1.0) -> None:
    """Draws the floor plan of `arena` (and trajectories, one line each) into matplotlib axes."""
    x0_, x1_, y0_, y1_ = _extent(arena)
    ax.set_aspect("equal")
    ax.set_xlim(x0_ - 0.5, x1_ + 0.5)
    ax.set_ylim(y0_ - 0.5, y1_ + 0.5)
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

    ax.xaxis.set_major_locator(matplotlib.ticker.MultipleLocator(grid_m))
    ax.yaxis.set_major_locator(matplotlib.ticker.MultipleLocator(grid_m))
    ax.tick_params(labelsize=7)
    ax.grid(True, color="white", lw=0.5, alpha=0.8, zorder=0)
    ax.set_axisbelow(True)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"{arena.name} (flight height {arena.flight_height:g} m)")
    if legend:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)


def _save(fig, path) -> Path:
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_arena(
    arena: Arena,
    path: str | Path,
    trajectories: Mapping[str, Sequence[Sequence[float]]] | None = None,
    title: str | None = None,
) -> Path:
    """Draws the floor plan of `arena` into the PNG `path` and returns that path."""
    x0, x1, y0, y1 = _extent(arena)
    span_x, span_y = x1 - x0 + 1.0, y1 - y0 + 1.0
    scale = 12.0 / max(span_x, span_y)
    fig, ax = plt.subplots(figsize=(max(4.0, span_x * scale) + 3.0, max(4.0, span_y * scale) + 0.8), dpi=110)
    draw_arena(ax, arena, trajectories, title)
    return _save(fig, path)


def plot_panels(arena: Arena, path: str | Path, panels: Mapping[str, Mapping[str, Sequence[Sequence[float]]]],
                cols: int = 3) -> Path:
    """One floor-plan panel per entry of `panels` ({title: {label: trajectory}}), e.g. per method."""
    x0, x1, y0, y1 = _extent(arena)
    span_x, span_y = x1 - x0 + 1.0, y1 - y0 + 1.0
    cols = max(1, min(cols, len(panels)))
    rows = math.ceil(len(panels) / cols)
    w = 5.0
    fig, axes = plt.subplots(rows, cols, figsize=(w * cols, w * span_y / span_x * rows + 0.6 * rows), dpi=100,
                             squeeze=False)
    for ax, (title, trajs) in zip(axes.flat, panels.items()):
        draw_arena(ax, arena, trajs, title, legend=False, grid_m=2.0)
        if trajs:
            ax.legend(fontsize=6, loc="best", frameon=True)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    return _save(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Draw an arena's top-down floor plan as a PNG.")
    ap.add_argument("--arena", required=True, help="shipped arena name or path to an arena JSON file")
    ap.add_argument("--out", required=True, help="PNG file to write")
    ap.add_argument("--title", default=None)
    ap.add_argument("--panels", help='JSON file {"panel title": {"label": [[x, y], ...]}}: one panel each')
    args = ap.parse_args(argv)
    arena = load_arena(args.arena)
    if args.panels:
        try:
            panels = json.loads(Path(args.panels).read_text())
            if not isinstance(panels, dict) or not all(isinstance(v, dict) for v in panels.values()):
                raise ValueError("expected an object of panel title -> {label: [[x, y], ...]}")
        except (OSError, ValueError) as e:
            ap.error(f"--panels {args.panels}: {e}")
        print(plot_panels(arena, args.out, panels))
    else:
        print(plot_arena(arena, args.out, title=args.title))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
