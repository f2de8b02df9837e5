"""The emulator's camera: a ray-cast room, so that frames change with the pose.

A 10 m × 6 m room with striped walls of four colours, a checkered floor and a plain
ceiling, seen through a pinhole camera with the AR.Drone 2.0's field of view. Columns
are cast against the four walls; rows then fall on wall, floor or ceiling by height.
Optionally the capture time is painted into the bottom rows (`stamp`) so that a reader
of the decoded frame can measure the latency from capture on the same clock.
"""

import math

import numpy as np

ROOM = (10.0, 6.0)  # x (north) × y (east) extent, metres
WALL_H = 2.6
WALL_COLOURS = np.array([[[200, 60, 50], [240, 230, 210]],  # x = 0
                         [[50, 110, 200], [235, 235, 235]],  # x = max
                         [[60, 170, 80], [225, 225, 200]],  # y = 0
                         [[210, 170, 40], [60, 60, 70]]], dtype=np.float32)  # y = max
SHADES = 8
PALETTE = np.zeros((256, 3), np.uint8)
for _w in range(4):
    for _s in range(2):
        for _k in range(SHADES):
            PALETTE[(_w * 2 + _s) * SHADES + _k] = WALL_COLOURS[_w, _s] * max(0.35, (_k + 1) / SHADES)
FLOOR, CEILING = 64, 66
PALETTE[FLOOR:FLOOR + 2] = [[150, 140, 120], [90, 80, 70]]
PALETTE[CEILING] = [215, 215, 220]
STAMP_BITS = 40  # 32 bits of 0.1 ms ticks, 8 check bits
STAMP_CELL = 12


class RoomCamera:
    def __init__(self, width: int = 640, height: int = 360, diag_fov_deg: float = 92.0):
        self.w, self.h = width, height
        t = math.tan(math.radians(diag_fov_deg) / 2) / math.hypot(width, height)
        self.tan_u = (np.arange(width) + 0.5 - width / 2) * 2 * t  # tan of each column's bearing
        self.tan_v = (height / 2 - np.arange(height) - 0.5) * 2 * t  # tan of each row's elevation

    def render(self, x: float, y: float, z: float, psi_deg: float) -> np.ndarray:
        h = math.radians(psi_deg)
        fwd, right = np.array([math.cos(h), math.sin(h)]), np.array([-math.sin(h), math.cos(h)])
        dirs = fwd[None, :] + self.tan_u[:, None] * right[None, :]  # per column, not unit length
        dist, wall, along = self._cast(np.clip(x, 0.01, ROOM[0] - 0.01), np.clip(y, 0.01, ROOM[1] - 0.01), dirs)
        # A pixel shows the wall where its ray meets the wall between floor and ceiling:
        # 0 <= z + t·tan(elevation) <= WALL_H, t the forward distance to the wall.
        zh = z + dist[None, :] * self.tan_v[:, None]
        wall_mask = (zh >= 0) & (zh <= WALL_H)
        # Each pixel gets a palette index (wall × stripe × shade, floor tiles, ceiling);
        # one table lookup then colours the frame, cheaper than per-channel arithmetic.
        stripes = np.floor(along / 0.5).astype(np.int32) & 1
        shade = np.clip(((1.2 - dist / 12.0) * SHADES).astype(np.int32), 0, SHADES - 1)
        wall_idx = ((wall * 2 + stripes) * SHADES + shade).astype(np.uint8)
        idx = np.full((self.h, self.w), CEILING, np.uint8)
        below = self.tan_v < 0
        # Floor: where each downward ray meets z = 0, in a 1 m checker.
        t_floor = (z / -self.tan_v[below]).astype(np.float32)[:, None]
        fx = np.float32(x) + t_floor * dirs[None, :, 0].astype(np.float32)
        fy = np.float32(y) + t_floor * dirs[None, :, 1].astype(np.float32)
        idx[below] = FLOOR + ((fx.astype(np.int32) + fy.astype(np.int32)) & 1)
        np.copyto(idx, wall_idx[None, :], where=wall_mask)
        return PALETTE[idx]

    @staticmethod
    def _cast(x: float, y: float, d: np.ndarray):
        """Forward distance to the nearest wall per column, which wall, and where along it."""
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(d[:, 0] < 0, -x / d[:, 0], (ROOM[0] - x) / d[:, 0])
            ty = np.where(d[:, 1] < 0, -y / d[:, 1], (ROOM[1] - y) / d[:, 1])
        tx = np.where(np.isfinite(tx) & (tx > 0), tx, np.inf)
        ty = np.where(np.isfinite(ty) & (ty > 0), ty, np.inf)
        hit_x = tx <= ty
        t = np.where(hit_x, tx, ty)
        wall = np.where(hit_x, np.where(d[:, 0] < 0, 0, 1), np.where(d[:, 1] < 0, 2, 3))
        along = np.where(hit_x, y + t * d[:, 1], x + t * d[:, 0])
        return t, wall, along


def _check(v: int) -> int:
    return (v ^ (v >> 8) ^ (v >> 16) ^ (v >> 24) ^ 0xA5) & 0xFF


def paint_stamp(img: np.ndarray, t_ns: int) -> None:
    """Writes t_ns (0.1 ms ticks, mod 2^32) as black/white cells along the bottom-left."""
    ticks = (t_ns // 100_000) & 0xFFFFFFFF
    word = ticks << 8 | _check(ticks)
    c = STAMP_CELL
    y0 = img.shape[0] - c
    for i in range(STAMP_BITS):
        img[y0:, i * c:(i + 1) * c] = 255 if word >> (STAMP_BITS - 1 - i) & 1 else 0


def read_stamp(img: np.ndarray, now_ns: int) -> int | None:
    """The capture time painted by paint_stamp, unwrapped to the epoch nearest `now_ns`;
    None when the cells do not read back with a valid check byte."""
    c = STAMP_CELL
    y = img.shape[0] - c // 2
    word = 0
    for i in range(STAMP_BITS):
        cell = img[y - 2:y + 2, i * c + c // 2 - 2:i * c + c // 2 + 2]
        word = word << 1 | int(cell.mean() > 127)
    ticks, check = word >> 8, word & 0xFF
    if _check(ticks) != check:
        return None
    now_ticks = now_ns // 100_000
    base = now_ticks - (now_ticks & 0xFFFFFFFF)
    t = base + ticks
    if t > now_ticks + 2**31:
        t -= 2**32
    return t * 100_000
