"""Procedural arenas by family (docs/architecture.md, "Places"): offices off a corridor, lounges,
corridors with doors to side rooms, open rooms and cluttered rooms, each skinned with random
colours, textures and glass as the depth data's scenes are (sim_client/depth_dataset.py). A seed
gives one arena, the same every time; `protocol/arena_seeds.py` says which seeds train and which
judge.
"""

import math

import numpy as np

from sim_client.arena import Arena
from sim_client.depth_dataset import RANGES, _color, _furniture, _texture_spec

FAMILIES = ("office", "lounge", "corridor", "open", "cluttered")
DOOR_M = (0.9, 1.4)


class _Plan:
    """Walls (a, b, glass), free rectangles with a furniture palette and density, and starts."""

    def __init__(self, rng):
        self.rng, self.walls, self.rooms, self.starts = rng, [], [], []

    def wall(self, a, b, glass=False):
        self.walls.append((a, b, glass))

    def door_wall(self, a, b, doors):
        """A wall from a to b with openings: `doors` as (t0, t1) fractions along it."""
        t = 0.0
        for t0, t1 in sorted(doors):
            self.wall(_at(a, b, t), _at(a, b, t0))
            t = t1
        self.wall(_at(a, b, t), b)

    def room(self, rect, density, kinds=None):
        self.rooms.append((rect, density, kinds))

    def start(self, x, y, yaw):
        self.starts.append({"xy": [round(float(x), 3), round(float(y), 3)], "yaw_deg": float(yaw)})


def _at(a, b, t):
    return (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]))


def _door(rng, length: float, at: float | None = None) -> tuple[float, float]:
    """An opening of a door's width on a wall of `length`, centred at `at` (a fraction) or anywhere."""
    w = min(rng.uniform(*DOOR_M), 0.6 * length)
    c = at * length if at is not None else rng.uniform(0.3 + w / 2, length - 0.3 - w / 2)
    return (c - w / 2) / length, (c + w / 2) / length


def _box(plan, x0, y0, x1, y1, glass_p=0.0):
    for a, b in ((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0)):
        plan.wall(a, b, plan.rng.random() < glass_p)


def _office(plan):
    """Offices in a row along a corridor, a door from the corridor into each."""
    rng = plan.rng
    k, cw = int(rng.integers(2, 5)), rng.uniform(1.4, 2.4)
    widths, depth = rng.uniform(3.0, 5.0, k), rng.uniform(3.5, 6.0)
    a, b = float(widths.sum()), cw + depth
    _box(plan, 0, 0, a, b)
    xs = np.concatenate([[0.0], np.cumsum(widths)])
    doors = [_door(rng, a, at=(xs[i] + xs[i + 1]) / 2 / a + rng.uniform(-0.25, 0.25) * widths[i] / a) for i in range(k)]
    plan.door_wall((0, cw), (a, cw), doors)  # the corridor's inner wall
    for x in xs[1:-1]:
        plan.wall((x, cw), (x, b), rng.random() < 0.15)
    plan.room((0, 0, a, cw), 0.03, ("bin", "high", "column"))
    plan.start(0.6, cw / 2, 0.0)
    for i in range(k):
        plan.room((xs[i], cw, xs[i + 1], b), rng.uniform(0.15, 0.3), ("table", "cabinet", "low", "stool", "bin"))
        plan.start((xs[i] + xs[i + 1]) / 2, cw + depth / 2, 270.0)


def _lounge(plan):
    rng = plan.rng
    a, b = rng.uniform(6, 12), rng.uniform(5, 10)
    _box(plan, 0, 0, a, b, glass_p=0.25)
    plan.room((0, 0, a, b), rng.uniform(0.08, 0.18), ("low", "table", "stool", "bin", "pillar", "high"))
    plan.start(a / 2, b / 2, float(rng.uniform(0, 360)))


def _corridor(plan):
    """A corridor with doors on both sides into small rooms."""
    rng = plan.rng
    length, w = rng.uniform(12, 24), rng.uniform(1.4, 2.6)
    sides = {}
    for side, y_wall, sign in (("low", 0.0, -1), ("high", w, 1)):
        doors, x = [], rng.uniform(1.5, 4.0)
        while x + 4.0 < length:
            room_w = rng.uniform(2.5, 4.0)
            if rng.random() < 0.6:
                t0, t1 = _door(rng, room_w)
                doors.append((x / length + t0 * room_w / length, x / length + t1 * room_w / length))
                d = rng.uniform(2.0, 3.5)
                y0, y1 = sorted((y_wall, y_wall + sign * d))
                plan.wall((x, y_wall + sign * d), (x + room_w, y_wall + sign * d))
                plan.wall((x, y0), (x, y1)), plan.wall((x + room_w, y0), (x + room_w, y1))
                plan.room((x, y0, x + room_w, y1), rng.uniform(0.1, 0.3))
            x += room_w + rng.uniform(0.5, 2.0)
        sides[side] = doors
    plan.door_wall((0, 0), (length, 0), sides["low"])
    plan.door_wall((0, w), (length, w), sides["high"])
    plan.wall((0, 0), (0, w)), plan.wall((length, 0), (length, w))
    plan.room((0, 0, length, w), 0.02, ("bin", "high"))
    plan.start(0.6, w / 2, 0.0)
    plan.start(length - 0.6, w / 2, 180.0)


def _open(plan):
    rng = plan.rng
    a, b = rng.uniform(10, 16), rng.uniform(9, 15)
    _box(plan, 0, 0, a, b, glass_p=0.2)
    plan.room((0, 0, a, b), rng.uniform(0.01, 0.04), ("pillar", "column", "bin", "table"))
    plan.start(a / 2, b / 2, float(rng.uniform(0, 360)))
    plan.start(1.0, 1.0, 45.0)


def _cluttered(plan):
    rng = plan.rng
    a, b = rng.uniform(5, 10), rng.uniform(5, 9)
    _box(plan, 0, 0, a, b)
    plan.room((0, 0, a, b), rng.uniform(0.3, 0.5))
    plan.start(a / 2, b / 2, float(rng.uniform(0, 360)))


BUILD = {"office": _office, "lounge": _lounge, "corridor": _corridor, "open": _open, "cluttered": _cluttered}


def family_arena(family: str, seed: int) -> Arena:
    """Arena `seed` of a family. Starts inside furniture are left for the caller to drop (it needs a world)."""
    if family not in BUILD:
        raise ValueError(f"unknown arena family {family!r} (one of {', '.join(FAMILIES)})")
    rng = np.random.default_rng([int(seed), FAMILIES.index(family)])
    plan = _Plan(rng)
    BUILD[family](plan)
    wall_h, thick = rng.uniform(*RANGES["wall_height_m"]), rng.uniform(0.08, 0.2)
    textured = rng.uniform(*RANGES["textured_p"])

    def skin(d: dict) -> dict:
        if rng.random() < textured:
            d["texture"] = _texture_spec(rng, d["color"])
        return d
    walls = [skin({"from": [round(float(a[0]), 3), round(float(a[1]), 3)], "to": [round(float(b[0]), 3),
                   round(float(b[1]), 3)], "height": wall_h, "thickness": thick, "glass": bool(g), "color": _color(rng)})
             for a, b, g in plan.walls if math.dist(a, b) > 0.05]
    objects = []
    for rect, density, kinds in plan.rooms:
        for _ in range(int(rng.poisson(density * (rect[2] - rect[0]) * (rect[3] - rect[1])))):
            objects += [skin(o) for o in _furniture(rng, rect, wall_h, kinds)]
    floor = _color(rng)
    floor_tex = _texture_spec(rng, floor, ("tiles", "planks", "fabric", "checker", "plaster")) \
        if rng.random() < textured else None
    return Arena.model_validate({"name": f"{family}-{seed}", "flight_height": round(float(rng.uniform(0.6, 1.2)), 3),
                                 "walls": walls, "objects": objects[:80], "starts": plan.starts,
                                 "floor_color": floor, "floor_texture": floor_tex, "ceiling_color": _color(rng)})
