"""Depth dataset: RGB + metric planar depth from procedural, domain-randomised indoor scenes.

    python -m sim_client.depth_dataset --out data/depth --n 20000 --seed 0
    python -m sim_client.depth_dataset --out data/depth-hallway --n 500 --seed 1 --arena hallway --eval

Shards `shard-NNNNN.npz` hold `rgb` uint8 [n,H,W,3], `depth_mm` uint16 [n,H,W] (planar depth,
clipped to 20 m) and `camera` float32 [n,6] (x, y, z, yaw_deg, pitch_deg, diag_fov_deg);
`manifest.json` lists them with their sha256. The same seed gives byte-identical shards (with the
same pybullet, OpenCV, numpy and zlib builds).
"""

import argparse
import math
import sys
from pathlib import Path

import cv2
import numpy as np
import pybullet as p
from tqdm import tqdm

from protocol.depth_shards import write_manifest, write_shard
from sim_client.arena import Arena, ArenaError, load_arena
from sim_client.materials import PATTERNS, TILE_M
from sim_client.world import AR_DRONE_DIAG_FOV_DEG, CAMERA_X, HULL, SimSettings, World, camera_fov

MAX_DEPTH_M = 20.0
# TinyRenderer's defaults (checked: passing these explicitly renders byte-identically). Light
# settings persist in a client once set, so every render passes all of them.
DEFAULT_LIGHT = dict(shadow=0, lightDirection=[0.4, 0.3, 1.0], lightColor=[1.0, 1.0, 1.0],
                     lightAmbientCoeff=0.6, lightDiffuseCoeff=0.35, lightSpecularCoeff=0.05)
RANGES = {  # the randomisation, recorded in the manifest
    "wall_height_m": [2.2, 3.5], "corridor_width_m": [1.2, 3.5], "room_side_m": [4.0, 14.0],
    "camera_height_m": [0.7, 1.0], "pitch_deg": [-3.0, 3.0], "diag_fov_deg": [89.0, 95.0],
    "min_center_depth_m": 0.15, "light_ambient": [0.45, 0.85], "light_diffuse": [0.2, 0.6],
    "light_specular": [0.0, 0.3], "light_color": [0.7, 1.0], "shadow_p": 0.3, "textured_p": [0.6, 1.0],
    "tile_m": {k: list(v) for k, v in TILE_M.items()}, "flight_yaw_p": 0.35, "approach_p": 0.3, "approach_m": [0.15, 0.9],
    "noise_sigma": [0.0, 6.0], "blur_p": 0.25, "jpeg_quality": [40, 95], "gain": [0.75, 1.25],
    "channel_gain": [0.9, 1.1], "offset": [-15, 15], "depth_clip_m": [0.0, MAX_DEPTH_M]}


# -- procedural scenes ------------------------------------------------------------------
def _color(rng) -> list[float]:
    v, sat = rng.uniform(0.3, 1.0), rng.uniform(0.0, 0.7) ** 2
    return [round(float(c), 3) for c in np.clip(v * (1 - sat + sat * rng.uniform(0, 1, 3)), 0, 1)]


def _texture_spec(rng, color, patterns=PATTERNS) -> dict | None:
    """A world-scale texture for a surface of this colour (sim_client/materials.py)."""
    c2 = [round(float(c), 3) for c in np.clip(np.asarray(color) * rng.uniform(0.55, 0.9), 0, 1)]
    if rng.random() < 0.2:
        c2 = _color(rng)
    pattern = str(rng.choice(patterns))
    lo, hi = RANGES["tile_m"][pattern]
    tile = math.exp(rng.uniform(math.log(lo), math.log(hi)))
    return {"pattern": pattern, "tile_m": round(tile, 3), "color2": c2,
            "seed": int(rng.integers(1000))}


def _ring(pts):  # closed polygon -> edges
    return [(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))]


def _layout(rng):
    """(kind, outer edges, inner edges, free rectangles (x0, y0, x1, y1)); polygons are CCW."""

    def cw():
        return rng.uniform(*RANGES["corridor_width_m"])

    kind = str(rng.choice(["room", "straight", "L", "loop"], p=[0.35, 0.2, 0.2, 0.25]))
    if kind == "room":
        a, b = rng.uniform(*RANGES["room_side_m"], 2)
        return kind, _ring([(0, 0), (a, 0), (a, b), (0, b)]), [], [(0, 0, a, b)]
    if kind == "straight":
        length, w = rng.uniform(8, 25), cw()
        return kind, _ring([(0, 0), (length, 0), (length, w), (0, w)]), [], [(0, 0, length, w)]
    if kind == "L":
        l1, l2, w1, w2 = rng.uniform(5, 18), rng.uniform(5, 18), cw(), cw()
        pts = [(0, 0), (l1, 0), (l1, w1), (w2, w1), (w2, l2), (0, l2)]
        return kind, _ring(pts), [], [(0, 0, l1, w1), (0, 0, w2, l2)]
    wl, wr, wb, wt = (cw() for _ in range(4))
    a, b = wl + wr + rng.uniform(2, 14), wb + wt + rng.uniform(2, 14)
    inner = [(wl, wb), (a - wr, wb), (a - wr, b - wt), (wl, b - wt)]
    rects = [(0, 0, a, wb), (0, b - wt, a, b), (0, 0, wl, b), (a - wr, 0, a, b)]
    return kind, _ring([(0, 0), (a, 0), (a, b), (0, b)]), _ring(inner), rects


# kind: (shape, footprint x (diameter for cylinders), footprint y (None: square), height (None: to
# the ceiling), bottom z (None: the floor))
FURNITURE = {
    "cabinet": ("box", (0.4, 1.6), (0.3, 0.7), (1.0, 2.2), None),
    "low": ("box", (0.3, 2.0), (0.3, 1.0), (0.2, 0.8), None),  # crates, sofas, beds
    "table": ("box", (0.6, 1.8), (0.5, 1.0), (0.03, 0.06), (0.45, 1.1)),  # a top on four legs
    "high": ("box", (0.3, 2.0), (0.2, 0.6), (0.05, 0.4), (1.3, 1.7)),  # shelves, ducts, lamps
    "column": ("box", (0.2, 0.6), None, None, None),
    "pillar": ("cylinder", (0.24, 0.8), None, None, None),
    "bin": ("cylinder", (0.24, 0.6), None, (0.3, 0.9), None),
    "stool": ("cylinder", (0.3, 0.5), None, (0.4, 0.75), None),
}


def _furniture(rng, rect, wall_h, kinds: tuple[str, ...] | None = None) -> list[dict]:
    """One furniture-like object (a table is a top and four legs) of `kinds` (default: any) inside rect,
    or none if it does not fit."""
    x0, y0, x1, y1 = rect
    kind = str(rng.choice(list(kinds or FURNITURE)))
    shape, rx, ry, rh, rz = FURNITURE[kind]
    sx = rng.uniform(*rx)
    sy = rng.uniform(*ry) if ry else sx
    z0 = rng.uniform(*rz) if rz else 0.0
    h = min(rng.uniform(*rh), wall_h - z0 - 0.05) if rh else wall_h
    m = math.hypot(sx, sy) / 2 + 0.15  # clear of the walls
    if x1 - x0 < 2 * m or y1 - y0 < 2 * m:
        return []
    cx, cy, yaw, col = rng.uniform(x0 + m, x1 - m), rng.uniform(y0 + m, y1 - m), rng.uniform(0, 360), _color(rng)
    if shape == "cylinder":
        return [dict(kind="cylinder", label=kind, center=[cx, cy, h / 2], radius=sx / 2, height=h, color=col)]
    obj = [dict(kind="box", label=kind, center=[cx, cy, z0 + h / 2], size=[sx, sy, h], yaw_deg=yaw, color=col)]
    if kind == "table":
        c, s, lr = math.cos(math.radians(yaw)), math.sin(math.radians(yaw)), rng.uniform(0.015, 0.04)
        for ex, ey in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            lx, ly = ex * (sx / 2 - 2 * lr), ey * (sy / 2 - 2 * lr)
            obj.append(dict(kind="cylinder", label="table leg", center=[cx + c * lx - s * ly, cy + s * lx + c * ly,
                                                                          z0 / 2], radius=lr, height=z0, color=col))
    return obj


def random_arena(rng: np.random.Generator) -> Arena:
    """A random indoor scene: a room (maybe split by a wall with a door), or a straight, L or loop corridor."""
    kind, outer, inner, rects = _layout(rng)
    wall_h, thick = rng.uniform(*RANGES["wall_height_m"]), rng.uniform(0.08, 0.25)
    glass_p = rng.choice([0.0, 0.35], p=[0.65, 0.35])
    walls, textured = [], rng.uniform(*RANGES["textured_p"])

    def skin(d: dict) -> dict:
        if rng.random() < textured:
            d["texture"] = _texture_spec(rng, d["color"])
        return d

    def wall(a, b, glass=False):
        walls.append(skin({"from": [float(a[0]), float(a[1])], "to": [float(b[0]), float(b[1])], "height": wall_h,
                           "thickness": thick, "glass": bool(glass), "color": _color(rng),
                           # Frameless, as the shipped checkpoint's renders were: datasets still reproduce.
                           **({"glass_frames": False} if glass else {})}))

    for edges, pocket in ((outer, True), (inner, False)):
        for a, b in edges:
            (ax, ay), (bx, by) = a, b
            length = math.hypot(bx - ax, by - ay)
            d, g = rng.uniform(1.0, 3.0), rng.uniform(1.0, 3.0)
            if rng.random() >= glass_p or length < 2 * (d + 0.3) + g:
                wall(a, b)
                continue
            # A glass pane away from the corners; outside it a closed pocket (a room behind the glass).
            t0 = rng.uniform(d + 0.3, length - d - 0.3 - g) / length
            t1 = t0 + g / length
            ux, uy = (bx - ax) / length, (by - ay) / length
            pa, pb = (ax + t0 * (bx - ax), ay + t0 * (by - ay)), (ax + t1 * (bx - ax), ay + t1 * (by - ay))
            wall(a, pa), wall(pa, pb, glass=True), wall(pb, b)
            if pocket:
                qa, qb = (pa[0] + uy * d, pa[1] - ux * d), (pb[0] + uy * d, pb[1] - ux * d)
                wall(pa, qa), wall(qa, qb), wall(qb, pb)
    if kind == "room" and rects[0][2] >= 5 and rng.random() < 0.4:  # a partition with a door
        a, b = rects[0][2], rects[0][3]
        x, door = rng.uniform(0.3 * a, 0.7 * a), rng.uniform(0.9, 1.6)
        y = rng.uniform(0.3, b - door - 0.3)
        glass = rng.random() < 0.3
        wall((x, 0), (x, y), glass), wall((x, y + door), (x, b), glass)
        rects = [(0, 0, x, b), (x, 0, a, b)]
    objects = []
    density = rng.uniform(0.03, 0.25)
    for r in rects:
        for _ in range(int(rng.poisson(density * (r[2] - r[0]) * (r[3] - r[1])))):
            objects += [skin(o) for o in _furniture(rng, r, wall_h)]
    starts = [{"xy": [(r[0] + r[2]) / 2, (r[1] + r[3]) / 2], "yaw_deg": 0.0} for r in rects]
    floor = _color(rng)
    floor_tex = _texture_spec(rng, floor, ("tiles", "planks", "fabric", "checker", "plaster")) \
        if rng.random() < textured else None
    return Arena.model_validate({"name": f"random-{kind}", "flight_height": round(float(rng.uniform(0.5, 1.3)), 3),
                                 "walls": walls, "objects": objects[:60], "starts": starts, "floor_color": floor,
                                 "floor_texture": floor_tex, "ceiling_color": _color(rng)})


def free_cells(arena: Arena, cell: float = 0.1) -> np.ndarray:
    """Centres [k, 2] of the grid cells reachable from the arena's starts without crossing a wall."""
    pts = np.array([w.from_ for w in arena.walls] + [w.to for w in arena.walls] + [s.xy for s in arena.starts])
    lo, hi = pts.min(0) - 1.0, pts.max(0) + 1.0
    xs, ys = np.arange(lo[0], hi[0], cell) + cell / 2, np.arange(lo[1], hi[1], cell) + cell / 2
    gx, gy = np.meshgrid(xs, ys)
    blocked = np.zeros(gx.shape, bool)
    for w in arena.walls:  # distance to the segment, widened so that no wall leaks between cells
        a, b = np.array(w.from_), np.array(w.to)
        ab = b - a
        t = np.clip(((gx - a[0]) * ab[0] + (gy - a[1]) * ab[1]) / max(ab @ ab, 1e-12), 0, 1)
        blocked |= np.hypot(gx - a[0] - t * ab[0], gy - a[1] - t * ab[1]) < w.thickness / 2 + 0.75 * cell
    _, labels = cv2.connectedComponents((~blocked).astype(np.uint8), connectivity=4)
    seeds = {labels[int((s.xy[1] - lo[1]) // cell), int((s.xy[0] - lo[0]) // cell)] for s in arena.starts}
    mask = np.isin(labels, [s for s in seeds if s != 0] or [-1]) & ~blocked
    return np.stack([gx[mask], gy[mask]], 1)


# -- rendering ---------------------------------------------------------------------------
def render_view(world: World, pitch_deg: float = 0.0, diag_fov_deg: float | None = None,
                light: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World.render with camera pitch, a diagonal FOV and lighting: RGB uint8, planar depth float32 (m)."""
    s = world.s
    eye, fwd = world.camera_pose()
    cp, sp = math.cos(math.radians(pitch_deg)), math.sin(math.radians(pitch_deg))
    target = [eye[0] + fwd[0] * cp, eye[1] + fwd[1] * cp, eye[2] + sp]
    view = world.pb.computeViewMatrix(eye, target, [-fwd[0] * sp, -fwd[1] * sp, cp])
    vfov = camera_fov(s.width, s.height, diag_fov_deg or s.diag_fov_deg)[1]
    proj = world.pb.computeProjectionMatrixFOV(fov=vfov, aspect=s.width / s.height, nearVal=s.near_m, farVal=s.far_m)
    _, _, rgba, zbuf, _ = world.pb.getCameraImage(s.width, s.height, view, proj, renderer=p.ER_TINY_RENDERER,
                                                  flags=p.ER_NO_SEGMENTATION_MASK, **(light or DEFAULT_LIGHT))
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(s.height, s.width, 4)[:, :, :3].copy()
    zb = np.asarray(zbuf, dtype=np.float32).reshape(s.height, s.width)
    depth = s.far_m * s.near_m / (s.far_m - (s.far_m - s.near_m) * zb)
    return rgb, depth.astype(np.float32)


def _random_light(rng) -> dict:
    d = rng.normal(size=3)
    d[2] = abs(d[2]) + 0.3  # from above, mostly
    return dict(shadow=int(rng.random() < RANGES["shadow_p"]), lightDirection=(d / np.linalg.norm(d)).tolist(),
                lightColor=rng.uniform(*RANGES["light_color"], 3).tolist(),
                lightAmbientCoeff=float(rng.uniform(*RANGES["light_ambient"])),
                lightDiffuseCoeff=float(rng.uniform(*RANGES["light_diffuse"])),
                lightSpecularCoeff=float(rng.uniform(*RANGES["light_specular"])))


def sensor_effects(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Colour/brightness jitter, sometimes blur, Gaussian noise and a JPEG re-encode (RGB only)."""
    gain = rng.uniform(*RANGES["gain"]) * rng.uniform(*RANGES["channel_gain"], 3)
    img = rgb.astype(np.float32) * gain + rng.uniform(*RANGES["offset"])
    if rng.random() < RANGES["blur_p"]:
        img = cv2.GaussianBlur(img, (5, 5), rng.uniform(0.5, 1.3))
    img += rng.normal(0, rng.uniform(*RANGES["noise_sigma"]), img.shape).astype(np.float32)
    bgr = cv2.cvtColor(np.clip(img + 0.5, 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR)
    q = int(rng.integers(RANGES["jpeg_quality"][0], RANGES["jpeg_quality"][1] + 1))
    buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, q])[1]
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _ahead_m(world: World, x: float, y: float, yaw: float, reach: float = MAX_DEPTH_M) -> float:
    """Level distance from the camera to the first body straight ahead (the ray starts past the nose)."""
    c, sn = math.cos(yaw), math.sin(yaw)
    nose = HULL[0] / 2 + 0.01
    start = [x + c * nose, y + sn * nose, world.z]
    hit = world.pb.rayTest(start, [start[0] + c * reach, start[1] + sn * reach, world.z])[0]
    return (nose - CAMERA_X) + (hit[2] if hit[0] >= 0 else 1.0) * reach


def _pose(world: World, cells: np.ndarray, rng, approach_m=RANGES["approach_m"]) -> tuple[float, float, float]:
    """A random free cell; the yaw looks along free space (flight-like), at a random body from
    approach_m away (approach: the states a virtual crash is about) or anywhere (RANGES flight_yaw_p,
    approach_p)."""
    x, y = cells[rng.integers(len(cells))] + rng.uniform(-0.05, 0.05, 2)
    mode = rng.random()
    if mode < RANGES["flight_yaw_p"]:
        yaws = rng.uniform(-math.pi, math.pi) + np.arange(8) * math.pi / 4
        return float(x), float(y), float(max(yaws, key=lambda a: _ahead_m(world, x, y, a)))
    yaw = rng.uniform(-math.pi, math.pi)
    if mode < RANGES["flight_yaw_p"] + RANGES["approach_p"]:
        gap = _ahead_m(world, x, y, yaw) - rng.uniform(*approach_m)
        if gap > 0:
            x, y = x + math.cos(yaw) * gap, y + math.sin(yaw) * gap
    return float(x), float(y), float(yaw)


def _sample(world: World, cells: np.ndarray, rng, z, pitch=0.0, fov=None, light=None, tries=500,
            approach_m=RANGES["approach_m"]):
    """Renders at a random free pose (`_pose`): the hull clear of everything, the centre depth ≥ 0.15 m."""
    world.z = z
    if not len(cells):
        raise RuntimeError(f"arena {world.arena.name!r} has no free space reachable from its starts")
    for _ in range(tries):
        x, y, yaw = _pose(world, cells, rng, approach_m)
        if world.in_contact(x, y, yaw):
            continue
        world.x, world.y, world.yaw = x, y, yaw
        rgb, depth = render_view(world, pitch, fov, light)
        if depth[depth.shape[0] // 2, depth.shape[1] // 2] >= RANGES["min_center_depth_m"]:
            cam = [x, y, z, math.degrees(yaw), pitch, fov or world.s.diag_fov_deg]
            return rgb, np.clip(depth, 0.0, MAX_DEPTH_M), np.asarray(cam, np.float32)
    raise RuntimeError(f"no free camera pose found in arena {world.arena.name!r} after {tries} tries")


def _iter_random(n, seed, width, height, scenes_every, approach_m):
    kids = np.random.SeedSequence(seed).spawn(math.ceil(n / scenes_every))
    settings = SimSettings(width=width, height=height)
    for i, kid in enumerate(kids):
        rng = np.random.default_rng(kid)
        arena = random_arena(rng)
        world = World(arena, settings, seed=int(rng.integers(2**31)))
        try:
            cells = free_cells(arena)
            for _ in range(min(scenes_every, n - i * scenes_every)):
                z, pitch = rng.uniform(*RANGES["camera_height_m"]), rng.uniform(*RANGES["pitch_deg"])
                fov = rng.uniform(*RANGES["diag_fov_deg"])
                rgb, depth, cam = _sample(world, cells, rng, z, pitch, fov, _random_light(rng), approach_m=approach_m)
                yield sensor_effects(rgb, rng), depth, cam
        finally:
            world.close()


def _iter_arena(arena, n, seed, width, height):
    rng = np.random.default_rng(seed)
    world = World(arena, SimSettings(width=width, height=height), seed=seed)
    try:
        cells = free_cells(arena)
        for _ in range(n):
            yield _sample(world, cells, rng, arena.flight_height)
    finally:
        world.close()


def render_arena_samples(arena: Arena, n: int, seed: int, width: int = 160, height: int = 90):
    """(rgb [n,H,W,3] uint8, depth [n,H,W] float32 m) at random free poses of a given arena, no jitter."""
    rgb, depth = [], []
    for r, d, _ in _iter_arena(arena, n, seed, width, height):
        rgb.append(r), depth.append(d)
    return np.stack(rgb), np.stack(depth)


# -- shards ------------------------------------------------------------------------------
def _write(out_dir, samples, n, seed, width, height, shard_size, settings, desc) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    shards, buf = [], []

    def flush():
        rgb, depth, cam = (np.stack(x) for x in zip(*buf))
        shards.append(write_shard(out, len(shards), rgb, depth, camera=cam))
        buf.clear()

    for sample in tqdm(samples, total=n, desc=desc, unit="img"):
        buf.append(sample)
        if len(buf) == shard_size:
            flush()
    if buf:
        flush()
    return write_manifest(out, shards, seed, width, height, settings)


def generate(out_dir, n: int, seed: int, width: int = 160, height: int = 90, shard_size: int = 500,
             scenes_every: int = 25, approach_m: tuple[float, float] | None = None) -> Path:
    """Writes n randomised samples (a new random scene every `scenes_every`) as shards; → manifest path.
    approach_m: the range of camera-to-body distances of the approach views (default RANGES)."""
    if n < 1 or shard_size < 1 or scenes_every < 1:
        raise ValueError("n, shard_size and scenes_every must be ≥ 1")
    approach_m = tuple(RANGES["approach_m"] if approach_m is None else approach_m)
    if not (len(approach_m) == 2 and 0.0 < approach_m[0] < approach_m[1] <= MAX_DEPTH_M):
        raise ValueError(f"approach_m must be (lo, hi) with 0 < lo < hi <= {MAX_DEPTH_M} m, got {approach_m}")
    settings = {"mode": "random", "scenes_every": scenes_every, "shard_size": shard_size, "depth": "planar, mm, uint16",
                "near_m": SimSettings().near_m, "far_m": SimSettings().far_m, **RANGES, "approach_m": list(approach_m)}
    return _write(out_dir, _iter_random(n, seed, width, height, scenes_every, approach_m), n, seed, width, height,
                  shard_size, settings, "depth dataset")


def write_arena_samples(out_dir, arena: Arena, n: int, seed: int, width: int = 160, height: int = 90,
                        shard_size: int = 500) -> Path:
    """render_arena_samples of one arena, written in the shard format (an evaluation set)."""
    settings = {"mode": "eval", "arena": arena.name, "flight_height_m": arena.flight_height, "pitch_deg": 0.0,
                "diag_fov_deg": AR_DRONE_DIAG_FOV_DEG, "light": DEFAULT_LIGHT, "sensor_effects": False,
                "min_center_depth_m": RANGES["min_center_depth_m"], "depth_clip_m": [0.0, MAX_DEPTH_M]}
    return _write(out_dir, _iter_arena(arena, n, seed, width, height), n, seed, width, height, shard_size,
                  settings, f"eval {arena.name}")


# -- CLI -----------------------------------------------------------------------------------
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_client.depth_dataset",
                                 description="RGB + metric depth pairs from randomised indoor scenes")
    ap.add_argument("--out", required=True, help="output directory (shards + manifest.json)")
    ap.add_argument("--n", type=int, required=True, help="number of samples")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=90)
    ap.add_argument("--shard-size", type=int, default=500)
    ap.add_argument("--scenes-every", type=int, default=25, help="a new random scene every N samples")
    ap.add_argument("--approach-m", type=float, nargs=2, metavar=("LO", "HI"), default=None,
                    help=f"distances of the close-up views of a body (default {RANGES['approach_m'][0]} "
                         f"{RANGES['approach_m'][1]} m)")
    ap.add_argument("--arena", help="with --eval: shipped arena name or arena JSON path")
    ap.add_argument("--eval", action="store_true", help="render the given --arena (no randomisation)")
    try:
        a = ap.parse_args(argv)
    except SystemExit as e:
        return int(e.code or 0)
    problems = [msg for bad, msg in (
        (min(a.n, a.shard_size, a.scenes_every) < 1, "--n, --shard-size and --scenes-every must be ≥ 1"),
        (not (8 <= a.width <= 1280 and 8 <= a.height <= 720), "--width must be in 8..1280, --height in 8..720"),
        (a.eval != bool(a.arena), "--eval and --arena go together"), (a.seed < 0, "--seed must be ≥ 0"),
        (a.approach_m is not None and not 0 < a.approach_m[0] < a.approach_m[1] <= MAX_DEPTH_M,
         f"--approach-m needs 0 < LO < HI <= {MAX_DEPTH_M:g}"),
        (a.eval and a.approach_m is not None, "--approach-m is for random scenes, not --eval")) if bad]
    if problems:
        print(f"{ap.prog}: error: {problems[0]}", file=sys.stderr)
        return 2
    try:
        if a.eval:
            path = write_arena_samples(a.out, load_arena(a.arena), a.n, a.seed, a.width, a.height, a.shard_size)
        else:
            path = generate(a.out, a.n, a.seed, a.width, a.height, a.shard_size, a.scenes_every, a.approach_m)
    except (ArenaError, OSError) as e:
        print(f"{ap.prog}: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {a.n} samples: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
