"""The pybullet world: kinematics, noise, swept collisions, glass, and the camera's depth."""

import math

import numpy as np
import pytest

from sim_client.arena import Arena, load_arena
from sim_client.world import CAMERA_X, HULL, SimSettings, World, camera_fov

NOSE = HULL[0] / 2  # 0.26 m ahead of the hull centre
HALF_W = HULL[1] / 2
EXACT = dict(noise_dist_m=0.0, noise_yaw_deg=0.0, noise_drift_m=0.0)
WALL_T = 0.12


def make_arena(walls=(), objects=(), starts=({"xy": [0.0, 0.0]},), flight_height=1.0) -> Arena:
    return Arena.model_validate({"name": "test", "flight_height": flight_height, "walls": list(walls),
                                 "objects": list(objects), "starts": list(starts)})


def wall(x0, y0, x1, y1, glass=False, height=2.5, frames=True):
    w = {"from": [x0, y0], "to": [x1, y1], "height": height, "thickness": WALL_T, "glass": glass}
    return w if frames else {**w, "glass_frames": False}


@pytest.fixture
def worlds():
    made = []

    def make(arena, seed=0, **settings):
        w = World(arena, SimSettings(**settings), seed=seed)
        made.append(w)
        return w

    yield make
    for w in made:
        w.close()


def along(w, heading_deg) -> float:
    h = math.radians(heading_deg)
    return w.x * math.cos(h) + w.y * math.sin(h)


# -- kinematics, noise off ------------------------------------------------------------


@pytest.mark.parametrize("heading", [0.0, 90.0, 45.0, -135.0, 180.0])
def test_forward_and_backward_are_exact_along_heading(worlds, heading):
    w = worlds(make_arena(), **EXACT)
    w.reset(pose=(1.0, -0.5, heading))
    r = w.move("forward")
    assert not r.collided and r.moved_m == pytest.approx(0.25)
    h = math.radians(heading)
    x, y, z, yaw = w.pose()
    assert (x, y) == pytest.approx((1.0 + 0.25 * math.cos(h), -0.5 + 0.25 * math.sin(h)), abs=1e-12)
    assert z == 1.0
    assert (yaw - heading + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)
    assert -180.0 <= yaw < 180.0
    r = w.move("backward")
    assert not r.collided and r.moved_m == pytest.approx(0.25)
    assert w.pose()[:2] == pytest.approx((1.0, -0.5), abs=1e-12)
    w.move("backward")
    assert w.pose()[:2] == pytest.approx((1.0 - 0.25 * math.cos(h), -0.5 - 0.25 * math.sin(h)), abs=1e-12)


def test_turns_are_exact_and_do_not_move(worlds):
    w = worlds(make_arena(), **EXACT)
    w.reset(pose=(0.3, 0.4, 10.0))
    r = w.move("left")
    assert not r.collided and r.moved_m == 0.0
    assert w.pose() == pytest.approx((0.3, 0.4, 1.0, 55.0), abs=1e-9)
    w.move("right")
    w.move("right")
    assert w.pose() == pytest.approx((0.3, 0.4, 1.0, -35.0), abs=1e-9)
    assert w.distance_m == 0.0


def test_eight_lefts_return_to_start_yaw(worlds):
    w = worlds(make_arena(), **EXACT)
    w.reset(pose=(0.0, 0.0, 30.0))
    yaws = []
    for _ in range(8):
        w.move("left")
        yaws.append(w.pose()[3])
    assert w.pose() == pytest.approx((0.0, 0.0, 1.0, 30.0), abs=1e-9)
    # pose() wraps the yaw into [-180, 180)
    assert all(-180.0 <= y < 180.0 for y in yaws)
    assert yaws[3] == pytest.approx(-150.0)


@pytest.mark.parametrize("action", ["hover", "observe", "land", ""])
def test_non_motion_actions_do_nothing(worlds, action):
    w = worlds(make_arena(), **EXACT)
    w.reset(pose=(0.5, 0.5, 20.0))
    r = w.move(action)
    assert not r.collided and r.moved_m == 0.0
    assert w.pose() == pytest.approx((0.5, 0.5, 1.0, 20.0))
    assert w.distance_m == 0.0


def test_distance_accumulates_and_reset_clears_it(worlds):
    w = worlds(make_arena(), **EXACT)
    w.reset(pose=(0.0, 0.0, 0.0))
    for a in ("forward", "forward", "left", "forward", "hover", "backward", "right"):
        w.move(a)
    assert w.distance_m == pytest.approx(1.0)
    w.reset(pose=(0.0, 0.0, 0.0))
    assert w.distance_m == 0.0


def test_reset_at_starts(worlds):
    a = make_arena(starts=[{"xy": [0.0, 0.0]}, {"xy": [1.0, 2.0], "yaw_deg": 90.0}])
    w = worlds(a, **EXACT)
    w.reset(start=1)
    assert w.pose() == pytest.approx((1.0, 2.0, 1.0, 90.0))
    with pytest.raises(ValueError, match="out of range"):
        w.reset(start=2)
    seen = set()
    for _ in range(20):
        w.reset()
        seen.add(w.pose()[:2])
    assert seen == {(0.0, 0.0), (1.0, 2.0)}


# -- noise on ----------------------------------------------------------------------


def test_noise_scatters_moves(worlds):
    s = SimSettings()
    assert s.noise_dist_m > 0 and s.noise_yaw_deg > 0 and s.noise_drift_m > 0
    w = worlds(make_arena(), seed=123)
    fwd, lat = [], []
    for _ in range(200):
        w.reset(pose=(0.0, 0.0, 0.0))
        assert not w.move("forward").collided
        fwd.append(w.x)
        lat.append(w.y)
        assert w.pose()[3] == pytest.approx(0.0)  # forward does not turn
    fwd, lat = np.array(fwd), np.array(lat)
    assert abs(fwd.mean() - s.step_m) < 0.01
    assert s.noise_dist_m / 1.5 < fwd.std() < s.noise_dist_m * 1.5
    assert s.noise_drift_m / 1.5 < lat.std() < s.noise_drift_m * 1.5
    assert np.abs(lat).max() > 0.0
    yaws = []
    for _ in range(200):
        w.reset(pose=(0.0, 0.0, 0.0))
        w.move("left")
        yaws.append(w.pose()[3])
    yaws = np.array(yaws)
    assert abs(yaws.mean() - s.yaw_step_deg) < 1.0
    assert s.noise_yaw_deg / 1.5 < yaws.std() < s.noise_yaw_deg * 1.5


def run_sequence(w, n=40):
    w.reset(pose=(0.0, 0.0, 0.0))
    poses = []
    for i in range(n):
        w.move(("forward", "left", "forward", "right", "backward")[i % 5])
        poses.append(w.pose())
    return poses


def test_same_seed_reproduces_poses(worlds):
    a = make_arena()
    p1 = run_sequence(worlds(a, seed=7))
    p2 = run_sequence(worlds(a, seed=7))
    p3 = run_sequence(worlds(a, seed=8))
    assert p1 == p2  # exactly
    assert p1 != p3


# -- swept collisions ------------------------------------------------------------


@pytest.mark.parametrize("glass", [False, True])
@pytest.mark.parametrize("heading", [0.0, 90.0, 180.0, -90.0])
def test_forward_stops_at_wall_surface(worlds, heading, glass):
    h = math.radians(heading)
    c, s = math.cos(h), math.sin(h)
    d = 2.0  # wall centre line 2 m ahead; its near surface at 1.94 m
    cx, cy = d * c, d * s
    a = make_arena(walls=[wall(cx - 3 * s, cy + 3 * c, cx + 3 * s, cy - 3 * c, glass=glass)])
    w = worlds(a, **EXACT)
    w.reset(pose=(0.0, 0.0, heading))
    surface = d - WALL_T / 2
    for step in range(1, 20):
        before = along(w, heading)
        r = w.move("forward")
        nose = along(w, heading) + NOSE
        assert nose <= surface + 1e-6, f"step {step}: nose {nose:.4f} past the wall surface {surface}"
        if r.collided:
            break
        assert r.moved_m == pytest.approx(0.25)
        assert along(w, heading) - before == pytest.approx(0.25)
    else:
        pytest.fail("never collided")
    assert step == 7  # 6 free steps bring the nose to 1.76 m; the 7th reaches the wall
    assert 0.0 <= surface - nose < 0.01
    last = r.moved_m
    assert last == pytest.approx(nose - 1.76, abs=1e-9)
    assert not w.in_contact(w.x, w.y, w.yaw)  # stopped just short of contact
    # lateral position is untouched
    assert -s * w.x + c * w.y == pytest.approx(0.0, abs=1e-9)
    # pushing on is refused, backing off is free
    r = w.move("forward")
    assert r.collided and r.moved_m == pytest.approx(0.0, abs=1e-3)
    r = w.move("backward")
    assert not r.collided and r.moved_m == pytest.approx(0.25)
    assert w.distance_m == pytest.approx(6 * 0.25 + last + 0.0 + 0.25, abs=1e-3)


@pytest.mark.parametrize("glass", [False, True])
def test_turn_stops_when_a_hull_corner_hits(worlds, glass):
    # A wall along y = 1 (surface 0.94) ahead-left of the drone, starting at x = 0.15, so that
    # only the front-left corner can reach it (turning left); the back-left corner, which swings
    # out when turning right, stays behind the wall's end.
    surface = 1.0 - WALL_T / 2
    y0 = surface - HALF_W - 0.05
    w = worlds(make_arena(walls=[wall(0.15, 1.0, 3.0, 1.0, glass=glass)]), **EXACT)
    w.reset(pose=(0.0, y0, 0.0))
    assert not w.in_contact(w.x, w.y, w.yaw)
    r = w.move("left")
    assert r.collided and r.moved_m == 0.0
    x, y, _, yaw = w.pose()
    assert (x, y) == pytest.approx((0.0, y0))  # a turn never translates
    assert 0.0 < yaw < 45.0
    t = math.radians(yaw)
    corner_y = y0 + NOSE * math.sin(t) + HALF_W * math.cos(t)
    assert 0.0 <= surface - corner_y < 0.01
    assert not w.in_contact(w.x, w.y, w.yaw)
    r = w.move("right")
    assert not r.collided
    assert w.pose()[3] == pytest.approx(yaw - 45.0)


def test_turn_collision_geometry_without_wall_is_free(worlds):
    # The same pose with the wall 10 cm further away: the corner (radius 0.344 m) clears it.
    y0 = 0.94 - HALF_W - 0.05
    w = worlds(make_arena(walls=[wall(0.15, 1.2, 3.0, 1.2)]), **EXACT)
    w.reset(pose=(0.0, y0, 0.0))
    assert not w.move("left").collided
    assert w.pose()[3] == pytest.approx(45.0)


def test_objects_collide(worlds):
    box = {"kind": "box", "center": [2.0, 0.0, 1.0], "size": [0.4, 0.4, 2.0]}
    cyl = {"kind": "cylinder", "center": [0.0, 2.0, 1.0], "radius": 0.2, "height": 2.0}
    w = worlds(make_arena(objects=[box, cyl]), **EXACT)
    for heading, surface in ((0.0, 1.8), (90.0, 1.8)):
        w.reset(pose=(0.0, 0.0, heading))
        for _ in range(20):
            if w.move("forward").collided:
                break
        else:
            pytest.fail("never collided")
        assert 0.0 <= surface - (along(w, heading) + NOSE) < 0.01


def test_walls_below_flight_height_do_not_collide(worlds):
    w = worlds(make_arena(walls=[wall(1.0, -2.0, 1.0, 2.0, height=0.5)]), **EXACT)
    w.reset(pose=(0.0, 0.0, 0.0))
    for _ in range(8):
        assert not w.move("forward").collided
    assert w.x == pytest.approx(2.0)


# -- camera ------------------------------------------------------------------------


def test_camera_fov():
    h, v = camera_fov(16, 9, 92)
    assert h == pytest.approx(84.1, abs=0.05)
    assert v == pytest.approx(53.8, abs=0.05)
    diag = 2 * math.degrees(math.atan(math.hypot(math.tan(math.radians(h / 2)), math.tan(math.radians(v / 2)))))
    assert diag == pytest.approx(92.0)
    hs, vs = camera_fov(100, 100, 92)
    assert hs == pytest.approx(vs)
    assert camera_fov(160, 90, 92) == pytest.approx((h, v))


def test_camera_pose_and_render_shapes(worlds):
    w = worlds(make_arena(walls=[wall(3.0, -3.0, 3.0, 3.0)]), **EXACT)
    w.reset(pose=(1.0, 2.0, 90.0))
    eye, fwd = w.camera_pose()
    assert eye == pytest.approx([1.0, 2.0 + CAMERA_X, 1.0])
    assert fwd == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
    rgb, depth = w.render()
    assert rgb.shape == (90, 160, 3) and rgb.dtype == np.uint8
    assert depth.shape == (90, 160) and depth.dtype == np.float32
    assert np.all(depth >= w.s.near_m - 1e-4) and np.all(depth <= w.s.far_m + 1e-3)


def centre_depth(w) -> float:
    _, depth = w.render()
    h, wd = depth.shape
    return float(np.median(depth[h // 2 - 5:h // 2 + 5, wd // 2 - 5:wd // 2 + 5]))


def test_frameless_glass_walls_are_not_rendered(worlds):
    far = wall(6.0, -4.0, 6.0, 4.0)
    plain = worlds(make_arena(walls=[wall(2.0, -3.0, 2.0, 3.0), far]), **EXACT)
    glass = worlds(make_arena(walls=[wall(2.0, -3.0, 2.0, 3.0, glass=True, frames=False), far]), **EXACT)
    for w in (plain, glass):
        w.reset(pose=(0.0, 0.0, 0.0))
    assert centre_depth(plain) == pytest.approx(2.0 - WALL_T / 2 - CAMERA_X, abs=0.02)
    assert centre_depth(glass) == pytest.approx(6.0 - WALL_T / 2 - CAMERA_X, abs=0.02)
    # ... but the glass still stops the hull
    for _ in range(10):
        if glass.move("forward").collided:
            break
    assert glass.x + NOSE == pytest.approx(2.0 - WALL_T / 2, abs=0.01)


def test_wall_touching_the_hull_is_still_seen(worlds):
    # The lens sits 8 cm behind the nose, so a wall at the nose is beyond the near plane.
    w = worlds(make_arena(walls=[wall(2.0, -3.0, 2.0, 3.0)]), **EXACT)
    w.reset(pose=(2.0 - WALL_T / 2 - NOSE - 0.001, 0.0, 0.0))
    _, depth = w.render()
    assert np.median(depth) == pytest.approx(NOSE - CAMERA_X, abs=0.01)


def pixel_rays(w, du: float, dv: float):
    """Unit ray directions through image points (u + du, v + dv), u columns from the camera's left,
    v rows from the top; returns (eye, dirs H×W×3, optical axis)."""
    eye, fwd = w.camera_pose()
    f = np.asarray(fwd, dtype=float)
    left = np.array([-f[1], f[0], 0.0])
    up = np.array([0.0, 0.0, 1.0])
    width, height = w.s.width, w.s.height
    th, tv = math.tan(math.radians(w.hfov_deg) / 2), math.tan(math.radians(w.vfov_deg) / 2)
    sx = (np.arange(width) + du) / width * 2 - 1  # -1 at the left edge
    sy = (np.arange(height) + dv) / height * 2 - 1  # -1 at the top edge
    gx, gy = np.meshgrid(sx, sy)
    d = f + (-gx * th)[..., None] * left + (-gy * tv)[..., None] * up
    return np.asarray(eye, dtype=float), d / np.linalg.norm(d, axis=-1, keepdims=True), f


GLASS_GROUP = 1 << 6


def ray_depth(w, du: float, dv: float):
    """Planar depth along rays through (u + du, v + dv) to the first hit that is not glass
    (glass walls are put in their own collision group and the rays mask it out); NaN where a ray
    hits nothing within far_m."""
    eye, dirs, f = pixel_rays(w, du, dv)
    length = w.s.far_m
    flat = dirs.reshape(-1, 3)
    starts = np.broadcast_to(eye, flat.shape)
    ends = eye + flat * length
    hits = []
    for k in range(0, len(flat), 16000):  # rayTestBatch takes at most 16383 rays
        hits += w.pb.rayTestBatch(starts[k:k + 16000].tolist(), ends[k:k + 16000].tolist(),
                                  collisionFilterMask=~GLASS_GROUP)
    body = np.array([h[0] for h in hits])
    dist = np.array([h[2] for h in hits]) * length
    planar = dist * (flat @ f)  # distance × cos(angle to the optical axis)
    assert not np.any(body == w.hull), "a ray hit the drone's own hull"
    return np.where(body < 0, np.nan, planar).reshape(dirs.shape[:2])


def glass_bodies(w) -> list[int]:
    return [b for b, wl in zip(w.obstacles, w.arena.walls) if wl.glass]


@pytest.mark.parametrize("name", ["hallway", "sc_room"])
def test_depth_matches_ray_casts(worlds, name):
    a = load_arena(name)
    w = worlds(a, **EXACT)
    for b in glass_bodies(w):
        w.pb.setCollisionFilterGroupMask(b, -1, GLASS_GROUP, -1)
    for i in range(len(a.starts)):
        w.reset(start=i)
        _, depth = w.render()
        # Rays through pixel centres, as an ideal pinhole camera.
        rays = ray_depth(w, 0.5, 0.5)
        ok = ~np.isnan(rays)
        assert ok.mean() > 0.7, f"start {i}: only {ok.mean():.0%} of rays hit anything"
        err = np.abs(depth - rays)[ok]
        assert np.median(err) < 0.05, f"{name} start {i}: median |depth - ray| = {np.median(err):.3f} m"
        # TinyRenderer samples each pixel at its left/bottom corner rather than its centre (a
        # half-pixel shift, ~0.3 deg); through those points depth matches rays almost everywhere,
        # which pins the FOV mapping (and glass being see-through) down far tighter than the
        # median above: a 1 % error in either FOV pushes the 90th percentile past 5 cm.
        rays = ray_depth(w, 0.0, 1.0)
        ok = ~np.isnan(rays)
        err = np.abs(depth - rays)[ok]
        assert np.percentile(err, 90) < 0.01, f"{name} start {i}: p90 = {np.percentile(err, 90):.3f} m"


def test_hallway_glass_is_seen_through(worlds):
    """Some hallway start looks through a glass pane: depth there is beyond the pane."""
    a = load_arena("hallway")
    w = worlds(a, **EXACT)
    glass = set(glass_bodies(w))
    assert glass
    through, frame = 0, 0
    for i in range(len(a.starts)):
        w.reset(start=i)
        _, depth = w.render()
        eye, dirs, f = pixel_rays(w, 0.0, 1.0)
        flat = dirs.reshape(-1, 3)
        ends = eye + flat * w.s.far_m
        hits = []
        for k in range(0, len(flat), 16000):
            hits += w.pb.rayTestBatch(np.broadcast_to(eye, flat[k:k + 16000].shape).tolist(),
                                      ends[k:k + 16000].tolist())
        body = np.array([h[0] for h in hits]).reshape(depth.shape)
        glass_depth = (np.array([h[2] for h in hits]) * w.s.far_m * (flat @ f)).reshape(depth.shape)
        on_glass = np.isin(body, sorted(glass))
        if on_glass.any():
            through += int(on_glass.sum())
            beyond = depth[on_glass] - glass_depth[on_glass]
            # In front of the pane only where its frame is drawn (1 cm proud of it, oblique views more) ...
            on_frame = beyond < 0.0
            assert beyond.min() > -0.08
            frame += int(on_frame.sum())
            # ... and elsewhere mostly well beyond it (not where floor meets pane)
            assert np.mean(beyond[~on_frame] > 0.1) > 0.7
    assert through > 100 and 0.02 < frame / through < 0.5


def test_rendered_depth_of_flat_wall_is_planar(worlds):
    # Planar (camera-z) depth, not ray length: a wall square to the axis reads the same everywhere.
    w = worlds(make_arena(walls=[wall(3.0, -6.0, 3.0, 6.0, height=6.0)], flight_height=1.0), **EXACT)
    w.reset(pose=(0.0, 0.0, 0.0))
    _, depth = w.render()
    h = depth.shape[0]
    band = depth[h // 2 - 10:h // 2 + 10]  # rows that see the wall, not floor or ceiling
    assert np.allclose(band, 3.0 - WALL_T / 2 - CAMERA_X, atol=0.01)


def test_colour_randomization(worlds):
    a = load_arena("sc_room")
    fixed = worlds(a, seed=3, **EXACT)
    fixed.reset(start=0)
    rgb1, d1 = fixed.render()
    fixed.reset(start=0)
    rgb2, d2 = fixed.render()
    assert np.array_equal(rgb1, rgb2)

    rand = worlds(a, seed=3, randomize_colors=True, **EXACT)
    frames = []
    for _ in range(3):
        rand.reset(start=0)
        rgb, depth = rand.render()
        frames.append(rgb)
        assert np.array_equal(depth, d1)  # geometry is untouched
    for i in range(len(frames)):
        for j in range(i + 1, len(frames)):
            assert np.abs(frames[i].astype(int) - frames[j].astype(int)).mean() > 5
    assert not np.array_equal(frames[0], rgb1)
