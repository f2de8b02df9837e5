"""Geometric facts about the shipped arenas (hallway, sc_room) and the floor-plan plot."""

import numpy as np
import pytest

from sim_client.arena import BoxObject, CylinderObject, load_arena
from sim_client.floorplan import plot_arena

HULL_HALF_HEIGHT = 0.06
CLEARANCE = {"hallway": 0.5, "sc_room": 0.45}  # plane clearance promised for every start


def dist_point_segment(p, a, b) -> float:
    p, a, b = (np.asarray(v, dtype=float) for v in (p, a, b))
    d = b - a
    t = 0.0 if not d.any() else float(np.clip((p - a) @ d / (d @ d), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * d)))


def dist_point_box(p, center, size, yaw_deg) -> float:
    """Distance from p to a rotated rectangle footprint (0 inside)."""
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    q = np.asarray(p, dtype=float) - np.asarray(center[:2], dtype=float)
    local = np.array([c * q[0] + s * q[1], -s * q[0] + c * q[1]])
    return float(np.linalg.norm(np.maximum(np.abs(local) - np.asarray(size[:2]) / 2, 0.0)))


def dist_point_object(p, o) -> float:
    if isinstance(o, BoxObject):
        return dist_point_box(p, o.center, o.size, o.yaw_deg)
    return max(0.0, float(np.linalg.norm(np.asarray(p) - np.asarray(o.center[:2]))) - o.radius)


def test_distance_helpers():
    assert dist_point_segment([0, 1], [-1, 0], [1, 0]) == pytest.approx(1.0)
    assert dist_point_segment([3, 4], [0, 0], [0, 0]) == pytest.approx(5.0)
    assert dist_point_segment([2, 1], [-1, 0], [1, 0]) == pytest.approx(np.sqrt(2))
    assert dist_point_box([0, 0], [0, 0, 0], [2, 1, 1], 0) == 0.0
    assert dist_point_box([2, 0], [0, 0, 0], [2, 1, 1], 0) == pytest.approx(1.0)
    assert dist_point_box([0, 2], [0, 0, 0], [2, 1, 1], 90) == pytest.approx(1.0)  # long side now along y
    assert dist_point_box([2, 0], [0, 0, 0], [1, 1, 1], 45) == pytest.approx(2 - np.sqrt(0.5))


@pytest.fixture(params=sorted(CLEARANCE))
def arena(request):
    return load_arena(request.param)


def labels(arena) -> set[str]:
    return {o.label for o in arena.objects}


def test_loads_with_enough_starts(arena):
    assert len(arena.starts) >= 5
    assert arena.walls and arena.objects


def test_starts_have_clearance(arena):
    need = CLEARANCE[arena.name]
    for i, s in enumerate(arena.starts):
        for j, w in enumerate(arena.walls):
            d = dist_point_segment(s.xy, w.from_, w.to) - w.thickness / 2
            assert d >= need - 1e-9, f"start {i} {s.xy} is {d:.3f} m from wall {j}"
        for j, o in enumerate(arena.objects):
            d = dist_point_object(s.xy, o)
            assert d >= need - 1e-9, f"start {i} {s.xy} is {d:.3f} m from object {j} ({o.label})"


def test_objects_are_at_flight_height(arena):
    lo = arena.flight_height - HULL_HALF_HEIGHT
    for o in arena.objects:
        height = o.size[2] if isinstance(o, BoxObject) else o.height
        assert o.center[2] - height / 2 < lo < o.center[2] + height / 2, o.label


def test_hallway_has_glass_and_hallway_furniture():
    a = load_arena("hallway")
    assert any(w.glass for w in a.walls)
    assert {"bench", "water dispenser", "trash can"} <= labels(a)
    assert all(isinstance(o, CylinderObject) for o in a.objects if o.label == "trash can")


def test_sc_room_has_break_out_furniture():
    a = load_arena("sc_room")
    found = labels(a)
    for word in ("couch", "chair", "table", "bar stool"):
        assert any(word in lab for lab in found), word


def test_plot_arena_writes_png(tmp_path):
    out = plot_arena(load_arena("hallway"), tmp_path / "plan.png",
                     trajectories={"demo": [(6.5, 1.06), (10.0, 1.06), (12.0, 1.5)]}, title="test")
    data = out.read_bytes()
    assert out == tmp_path / "plan.png"
    assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"
