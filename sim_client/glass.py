"""What a camera sees of a glass wall (docs/architecture.md, Arenas): its frame, not its pane.

A real glass wall is framed: mullions about every metre, top and bottom rails, and the
marking band that building codes require at about 0.85-1.0 m so that people do not walk
into it. The pane itself stays see-through; the wall's own body still collides.
"""

import math

MULLION_SPACING_M = 1.0  # panels of about a metre
MULLION_WIDTH_M = 0.05
RAIL_HEIGHT_M = 0.08  # top and bottom rails
BAND_M = (0.85, 1.0)  # the marking band, heights above the floor
FRAME_COLOR = (0.32, 0.33, 0.35)  # anodised aluminium
BAND_COLOR = (0.88, 0.9, 0.92)  # a frosted strip

# (half extents along the wall, across it, up), centre (x, y, z), yaw (rad), rgb
Part = tuple[tuple[float, float, float], tuple[float, float, float], float, tuple[float, float, float]]


def frame_parts(start: tuple[float, float], end: tuple[float, float], height: float, thickness: float) -> list[Part]:
    """The visible members of a glass wall from `start` to `end`, as boxes.

    Each box spans the wall's thickness plus 1 cm, so it shows on both faces of the pane.
    """
    (x0, y0), (x1, y1) = start, end
    length = math.hypot(x1 - x0, y1 - y0)
    if length <= 0.0:
        return []
    ux, uy, yaw = (x1 - x0) / length, (y1 - y0) / length, math.atan2(y1 - y0, x1 - x0)
    across = thickness / 2 + 0.005
    parts: list[Part] = []

    def along(t: float, half_len: float, z0: float, z1: float, rgb) -> None:
        parts.append(((half_len, across, (z1 - z0) / 2), (x0 + ux * t, y0 + uy * t, (z0 + z1) / 2), yaw, rgb))

    panels = max(1, round(length / MULLION_SPACING_M))
    for i in range(panels + 1):  # both ends and the mullions between panels
        t = min(max(length * i / panels, MULLION_WIDTH_M / 2), length - MULLION_WIDTH_M / 2)
        along(t, MULLION_WIDTH_M / 2, 0.0, height, FRAME_COLOR)
    along(length / 2, length / 2, 0.0, min(RAIL_HEIGHT_M, height), FRAME_COLOR)
    if height > 2 * RAIL_HEIGHT_M:
        along(length / 2, length / 2, height - RAIL_HEIGHT_M, height, FRAME_COLOR)
    if height > BAND_M[1]:
        along(length / 2, length / 2, BAND_M[0], BAND_M[1], BAND_COLOR)
    return parts
