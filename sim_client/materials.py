"""Surface textures at world scale: a procedural tile image and meshes whose UVs are in tiles.

Plain colours leave a camera near a wall with no depth cue at all (a flat wall looks the same
at 0.3 m and at 1.5 m). Real walls and floors have texture of a roughly known size, so arena
surfaces may name a pattern and the size of one tile in metres. pybullet's own box UVs do not
follow the box's size, so textured bodies get a mesh with UVs = position / tile size; TinyRenderer
repeats the texture past 1.
"""

import hashlib
import math

import cv2
import numpy as np

PATTERNS = ("plaster", "tiles", "planks", "checker", "stripes", "fabric")
# Typical size of one tile of each pattern in metres (min, max), as real materials have: plaster
# mottle, 30-60 cm floor tiles, four 10-20 cm boards, a weave. A monocular network reads distance
# from texture scale only if the scale is known to within this much.
TILE_M = {"plaster": (0.4, 1.0), "tiles": (0.3, 0.6), "planks": (0.4, 0.8), "checker": (0.3, 0.8),
          "stripes": (0.2, 0.4), "fabric": (0.25, 0.5)}
TILE_PX = 64


def _periodic_noise(rng: np.random.Generator, px: int, freqs: tuple[int, ...]) -> np.ndarray:
    """Seamless noise in [0, 1]: a sum of cosines with whole numbers of periods per tile."""
    u, v = np.meshgrid(np.arange(px) / px, np.arange(px) / px)
    t = np.zeros((px, px), np.float64)
    for f in freqs:
        for _ in range(4):
            fx, fy = rng.integers(-f, f + 1, 2)
            t += math.sqrt(1.0 / f) * np.cos(2 * math.pi * (fx * u + fy * v) + rng.uniform(0, 2 * math.pi))
    return (t - t.min()) / max(float(np.ptp(t)), 1e-9)


def tile_image(pattern: str, color: tuple, color2: tuple | None, seed: int = 0, px: int = TILE_PX) -> np.ndarray:
    """One seamless tile (px × px RGB uint8) blending `color` into `color2` by the pattern."""
    if pattern not in PATTERNS:
        raise ValueError(f"unknown texture pattern {pattern!r}: expected one of {PATTERNS}")
    rng = np.random.default_rng(seed)
    c0 = np.asarray(color, np.float64)
    c1 = np.asarray(color2, np.float64) if color2 is not None else c0 * 0.7
    u, v = np.meshgrid(np.arange(px) / px, np.arange(px) / px)
    if pattern == "plaster":  # mottled paint
        t = 0.5 * _periodic_noise(rng, px, (2, 4, 8, 16))
    elif pattern == "tiles":  # one tile with grout at its edges
        edge = np.minimum(np.minimum(u, 1 - u), np.minimum(v, 1 - v))
        t = (edge < 0.04).astype(np.float64) + 0.25 * _periodic_noise(rng, px, (4, 8))
    elif pattern == "planks":  # four boards with grain
        board = np.floor(v * 4)
        grain = np.sin(2 * math.pi * (u * 3 + 0.3 * np.sin(2 * math.pi * (board / 4 + u)))) * 0.5 + 0.5
        t = 0.35 * grain + (np.abs(v * 4 - np.round(v * 4)) < 0.05) + 0.15 * (board % 2)
    elif pattern == "checker":
        t = ((np.floor(u * 2) + np.floor(v * 2)) % 2).astype(np.float64)
    elif pattern == "stripes":
        t = (np.sin(2 * math.pi * 2 * u) > 0).astype(np.float64)
    else:  # fabric: a fine weave
        t = 0.5 + 0.25 * np.sin(2 * math.pi * 8 * u) * np.sin(2 * math.pi * 8 * v) + 0.25 * _periodic_noise(rng, px, (8,))
    t = np.clip(t, 0.0, 1.0)[..., None]
    return (np.clip(c0 + t * (c1 - c0), 0, 1) * 255).astype(np.uint8)


def texture_key(pattern: str, color, color2, seed: int) -> str:
    return hashlib.sha1(repr((pattern, tuple(color), tuple(color2 or ()), seed)).encode()).hexdigest()[:16]


def write_tile(path, image: np.ndarray) -> None:
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))


def _quad(verts, normals, uvs, idx, corners, normal, uv):
    base = len(verts)
    verts += corners
    normals += [normal] * 4
    uvs += uv
    # Both windings: TinyRenderer then draws the face whichever way it is seen.
    idx += [base, base + 1, base + 2, base, base + 2, base + 3, base, base + 2, base + 1, base, base + 3, base + 2]


def box_mesh(half: tuple[float, float, float], tile_m: float):
    """(vertices, normals, uvs, indices) of a box centred at the origin, UVs in tiles."""
    hx, hy, hz = half
    V, N, U, Ix = [], [], [], []
    s = 1.0 / tile_m
    for sx in (-1, 1):  # ±x faces: (y, z)
        x = sx * hx
        _quad(V, N, U, Ix, [[x, -hy, -hz], [x, hy, -hz], [x, hy, hz], [x, -hy, hz]], [sx, 0, 0],
              [[-hy * s, -hz * s], [hy * s, -hz * s], [hy * s, hz * s], [-hy * s, hz * s]])
    for sy in (-1, 1):  # ±y faces: (x, z)
        y = sy * hy
        _quad(V, N, U, Ix, [[-hx, y, -hz], [hx, y, -hz], [hx, y, hz], [-hx, y, hz]], [0, sy, 0],
              [[-hx * s, -hz * s], [hx * s, -hz * s], [hx * s, hz * s], [-hx * s, hz * s]])
    for sz in (-1, 1):  # ±z faces: (x, y)
        z = sz * hz
        _quad(V, N, U, Ix, [[-hx, -hy, z], [hx, -hy, z], [hx, hy, z], [-hx, hy, z]], [0, 0, sz],
              [[-hx * s, -hy * s], [hx * s, -hy * s], [hx * s, hy * s], [-hx * s, hy * s]])
    return V, N, U, Ix


def cylinder_mesh(radius: float, height: float, tile_m: float, segments: int = 16):
    """(vertices, normals, uvs, indices) of a z-axis cylinder centred at the origin, UVs in tiles."""
    V, N, U, Ix = [], [], [], []
    s, hz = 1.0 / tile_m, height / 2
    for k in range(segments):
        a0, a1 = 2 * math.pi * k / segments, 2 * math.pi * (k + 1) / segments
        p0, p1 = [radius * math.cos(a0), radius * math.sin(a0)], [radius * math.cos(a1), radius * math.sin(a1)]
        am = (a0 + a1) / 2
        u0, u1 = a0 * radius * s, a1 * radius * s
        _quad(V, N, U, Ix, [[*p0, -hz], [*p1, -hz], [*p1, hz], [*p0, hz]], [math.cos(am), math.sin(am), 0],
              [[u0, -hz * s], [u1, -hz * s], [u1, hz * s], [u0, hz * s]])
        for z, sz in ((-hz, -1), (hz, 1)):  # cap wedge as a degenerate quad
            _quad(V, N, U, Ix, [[0, 0, z], [*p0, z], [*p1, z], [0, 0, z]], [0, 0, sz],
                  [[0, 0], [p0[0] * s, p0[1] * s], [p1[0] * s, p1[1] * s], [0, 0]])
    return V, N, U, Ix
