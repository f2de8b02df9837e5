"""The pybullet world: an arena, a kinematic AR.Drone-sized hull and its front camera.

DIRECT mode with TinyRenderer (CPU), so it runs anywhere. The hull is moved by
`resetBasePositionAndOrientation`; each move is swept in small sub-steps and stops at the
first contact (refined by bisection), which sets `collided`.
"""

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from protocol.vehicle import camera_fov  # noqa: F401 - the depth dataset reads it from here too
from sim_client.arena import Arena, BoxObject
from sim_client.glass import frame_parts
from sim_client.materials import box_mesh, cylinder_mesh, texture_key, tile_image, write_tile
from sim_client.quiet import quiet_c_stdout

with quiet_c_stdout():
    import pybullet as p
    from pybullet_utils.bullet_client import BulletClient

HULL = (0.52, 0.45, 0.12)  # AR.Drone 2.0 with indoor hull, metres (length, width, height)
AR_DRONE_DIAG_FOV_DEG = 92.0
# The lens sits 8 cm behind the nose, so a wall touching the hull is still beyond the
# near plane (TinyRenderer clips nearer geometry, and the camera would see through it).
CAMERA_X = HULL[0] / 2 - 0.08


class SimSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="NAVREN_SIM_", extra="ignore")
    width: int = Field(default=160, ge=8, le=1280)
    height: int = Field(default=90, ge=8, le=720)
    diag_fov_deg: float = Field(default=AR_DRONE_DIAG_FOV_DEG, gt=10.0, lt=170.0)
    near_m: float = Field(default=0.05, gt=0.0)
    far_m: float = Field(default=30.0, gt=1.0)
    step_m: float = Field(default=0.25, gt=0.0)
    yaw_step_deg: float = Field(default=45.0, gt=0.0)
    # Noise on the primitives (standard deviations); all zero gives exact kinematics.
    noise_dist_m: float = Field(default=0.02, ge=0.0)
    noise_yaw_deg: float = Field(default=3.0, ge=0.0)
    noise_drift_m: float = Field(default=0.02, ge=0.0)
    substep_m: float = Field(default=0.05, gt=0.0, le=0.05)
    randomize_colors: bool = False


@dataclass
class Look:
    """A place's lighting (pybullet's light arguments, all of them: a client keeps what it was given
    last) and its camera: a gain per channel, an offset, maybe a blur and a JPEG quality, fixed for
    the place, and sensor noise drawn for each frame from `rng` (apart from the flight noise)."""
    light: dict
    gain: np.ndarray
    offset: float
    blur_sigma: float | None
    noise_sigma: float
    jpeg_quality: int
    rng: np.random.Generator

    def camera(self, rgb: np.ndarray) -> np.ndarray:
        img = rgb.astype(np.float32) * self.gain + self.offset
        if self.blur_sigma:
            img = cv2.GaussianBlur(img, (5, 5), self.blur_sigma)
        img += self.rng.normal(0, self.noise_sigma, img.shape).astype(np.float32)
        bgr = cv2.cvtColor(np.clip(img + 0.5, 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR)
        buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])[1]
        return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


@dataclass
class MoveResult:
    collided: bool
    moved_m: float


def _quat(yaw_rad: float):
    return p.getQuaternionFromEuler((0.0, 0.0, yaw_rad))


class World:
    def __init__(self, arena: Arena, settings: SimSettings | None = None, seed: int | None = None):
        self.arena = arena
        self.s = settings or SimSettings()
        self.rng = np.random.default_rng(seed)
        self.hfov_deg, self.vfov_deg = camera_fov(self.s.width, self.s.height, self.s.diag_fov_deg)
        with quiet_c_stdout():
            self.pb = BulletClient(connection_mode=p.DIRECT)
        self.pb.setGravity(0, 0, 0)
        self._visuals: list[tuple[int, tuple]] = []  # (body, default rgba) of rendered bodies
        self._textures: dict[str, int] = {}
        self._tex_dir: tempfile.TemporaryDirectory | None = None
        self.obstacles: list[int] = []
        self._build()
        self.x, self.y, self.yaw = 0.0, 0.0, 0.0
        self.z = arena.flight_height
        self.look: Look | None = None  # a place's lighting and camera effects (training across places)
        self.distance_m = 0.0
        self._proj = self.pb.computeProjectionMatrixFOV(
            fov=self.vfov_deg, aspect=self.s.width / self.s.height, nearVal=self.s.near_m, farVal=self.s.far_m)

    # -- building ------------------------------------------------------------------
    def _body(self, shape, half_or_dims, pos, yaw, rgba, visible=True, texture=None) -> int:
        pb = self.pb
        # A body without a visual shape is drawn from its collision shape, so an invisible
        # body gets a fully transparent one instead (TinyRenderer skips alpha 0).
        vis_rgba = rgba if visible else (*rgba[:3], 0.0)
        if shape == p.GEOM_BOX:
            col = pb.createCollisionShape(p.GEOM_BOX, halfExtents=half_or_dims)
        else:
            r, h = half_or_dims
            col = pb.createCollisionShape(p.GEOM_CYLINDER, radius=r, height=h)
        if visible and texture is not None:
            mesh = (box_mesh(half_or_dims, texture.tile_m) if shape == p.GEOM_BOX
                    else cylinder_mesh(*half_or_dims, texture.tile_m))
            v, n, uv, idx = mesh
            vis = pb.createVisualShape(p.GEOM_MESH, vertices=v, normals=n, uvs=uv, indices=idx,
                                       rgbaColor=[1, 1, 1, 1])
        elif shape == p.GEOM_BOX:
            vis = pb.createVisualShape(p.GEOM_BOX, halfExtents=half_or_dims, rgbaColor=vis_rgba)
        else:
            vis = pb.createVisualShape(p.GEOM_CYLINDER, radius=r, length=h, rgbaColor=vis_rgba)
        body = pb.createMultiBody(0, col, vis, basePosition=pos, baseOrientation=_quat(yaw))
        if visible and texture is not None:
            pb.changeVisualShape(body, -1, textureUniqueId=self._texture(texture, rgba))
        if visible:
            self._visuals.append((body, (1.0, 1.0, 1.0, 1.0) if texture is not None else tuple(rgba)))
        return body

    def _decor(self, half, pos, yaw, rgba) -> int:
        """A box that is drawn but never collides (a glass wall's frame: the wall itself collides)."""
        vis = self.pb.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba)
        body = self.pb.createMultiBody(0, -1, vis, basePosition=pos, baseOrientation=_quat(yaw))
        self._visuals.append((body, tuple(rgba)))
        return body

    def _texture(self, texture, rgba) -> int:
        """The pybullet texture id of a tile, loaded once per (pattern, colours, seed)."""
        key = texture_key(texture.pattern, rgba[:3], texture.color2, texture.seed)
        if key not in self._textures:
            if self._tex_dir is None:
                self._tex_dir = tempfile.TemporaryDirectory(prefix="navren-tex-")
            path = Path(self._tex_dir.name) / f"{key}.png"
            write_tile(path, tile_image(texture.pattern, rgba[:3], texture.color2, texture.seed))
            self._textures[key] = self.pb.loadTexture(str(path))
        return self._textures[key]

    def _build(self):
        a, pb = self.arena, self.pb
        pb.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0)
        pts = [w.from_ for w in a.walls] + [w.to for w in a.walls] + [o.center[:2] for o in a.objects]
        pts += [s.xy for s in a.starts]
        lo, hi = np.min(pts, axis=0) - 2.0, np.max(pts, axis=0) + 2.0
        self.bounds = (tuple(float(v) for v in lo), tuple(float(v) for v in hi))  # the floor: where a hull may be
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        top = max([w.height for w in a.walls], default=3.0)
        floor = tuple(a.floor_color or (0.55, 0.5, 0.45)) + (1.0,)
        self._body(p.GEOM_BOX, [half[0], half[1], 0.05], [mid[0], mid[1], -0.05], 0.0, floor, texture=a.floor_texture)
        ceiling = tuple(a.ceiling_color or (0.93, 0.93, 0.9)) + (1.0,)
        self._body(p.GEOM_BOX, [half[0], half[1], 0.05], [mid[0], mid[1], top + 0.05], 0.0, ceiling)
        for w in a.walls:
            (x0, y0), (x1, y1) = w.from_, w.to
            length = math.hypot(x1 - x0, y1 - y0)
            rgba = tuple(w.color or (0.86, 0.85, 0.8)) + (1.0,)
            # Extend by half the thickness so that corners close.
            half_ext = [length / 2 + w.thickness / 2, w.thickness / 2, w.height / 2]
            body = self._body(p.GEOM_BOX, half_ext, [(x0 + x1) / 2, (y0 + y1) / 2, w.height / 2],
                              math.atan2(y1 - y0, x1 - x0), rgba, visible=not w.glass, texture=w.texture)
            self.obstacles.append(body)
            if w.glass and w.glass_frames:
                for half, centre, yaw, rgb in frame_parts(w.from_, w.to, w.height, w.thickness):
                    self._decor(half, centre, yaw, (*rgb, 1.0))
        for o in a.objects:
            if isinstance(o, BoxObject):
                rgba = tuple(o.color or (0.35, 0.3, 0.3)) + (1.0,)
                body = self._body(p.GEOM_BOX, [s / 2 for s in o.size], o.center, math.radians(o.yaw_deg), rgba,
                                  texture=o.texture)
            else:
                rgba = tuple(o.color or (0.3, 0.35, 0.4)) + (1.0,)
                body = self._body(p.GEOM_CYLINDER, (o.radius, o.height), o.center, 0.0, rgba, texture=o.texture)
            self.obstacles.append(body)
        # The hull is dynamic (mass 1, never stepped) so that contact queries against the
        # static world work; its visual shape is transparent, so it never occludes the camera.
        hull = pb.createCollisionShape(p.GEOM_BOX, halfExtents=[h / 2 for h in HULL])
        hull_vis = pb.createVisualShape(p.GEOM_BOX, halfExtents=[h / 2 for h in HULL], rgbaColor=[0, 0, 0, 0])
        self.hull = pb.createMultiBody(1.0, hull, hull_vis, basePosition=[0, 0, a.flight_height])
        pb.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1)

    # -- state -----------------------------------------------------------------------
    def reset(self, start: int | None = None, pose: tuple[float, float, float] | None = None) -> None:
        """Places the hull at an arena start (random if None) or at (x, y, yaw_deg)."""
        if pose is None:
            i = int(self.rng.integers(len(self.arena.starts))) if start is None else start
            if not 0 <= i < len(self.arena.starts):
                raise ValueError(f"start {i} out of range: arena {self.arena.name!r} has {len(self.arena.starts)} starts")
            st = self.arena.starts[i]
            pose = (st.xy[0], st.xy[1], st.yaw_deg)
        (x0, y0), (x1, y1) = self.bounds
        if not (x0 <= pose[0] <= x1 and y0 <= pose[1] <= y1 and math.isfinite(pose[2])):
            raise ValueError(f"pose ({pose[0]:g}, {pose[1]:g}, {pose[2]:g}°) is off arena {self.arena.name!r}: "
                             f"its floor spans x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m")
        self.x, self.y, self.yaw = float(pose[0]), float(pose[1]), math.radians(pose[2])
        self.distance_m = 0.0
        self._place(self.x, self.y, self.yaw)
        if self.s.randomize_colors:
            self.randomize_colors()

    def pose(self) -> tuple[float, float, float, float]:
        yaw = (math.degrees(self.yaw) + 180.0) % 360.0 - 180.0
        return self.x, self.y, self.z, yaw

    def randomize_colors(self) -> None:
        for body, _ in self._visuals:
            rgb = self.rng.uniform(0.15, 0.95, size=3)
            self.pb.changeVisualShape(body, -1, rgbaColor=[*rgb, 1.0])

    def _place(self, x: float, y: float, yaw: float) -> None:
        self.pb.resetBasePositionAndOrientation(self.hull, [x, y, self.z], _quat(yaw))

    def in_contact(self, x: float, y: float, yaw: float) -> bool:
        self._place(x, y, yaw)
        self.pb.performCollisionDetection()
        return any(c[8] < 0.0 for c in self.pb.getContactPoints(bodyA=self.hull))

    # -- primitives ------------------------------------------------------------------
    def move(self, action: str) -> MoveResult:
        """Executes forward/backward/left/right with noise; hover and the rest do nothing."""
        s, rng = self.s, self.rng
        dist, dyaw, drift = 0.0, 0.0, 0.0
        if action in ("forward", "backward"):
            dist = (s.step_m + rng.normal(0, s.noise_dist_m) if s.noise_dist_m else s.step_m)
            dist *= 1 if action == "forward" else -1
            drift = rng.normal(0, s.noise_drift_m) if s.noise_drift_m else 0.0
        elif action in ("left", "right"):
            dyaw = math.radians(s.yaw_step_deg + (rng.normal(0, s.noise_yaw_deg) if s.noise_yaw_deg else 0.0))
            dyaw *= 1 if action == "left" else -1
            drift = rng.normal(0, s.noise_drift_m / 2) if s.noise_drift_m else 0.0
        else:
            return MoveResult(False, 0.0)
        c, sn = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = c * dist - sn * drift, sn * dist + c * drift
        corner = math.hypot(HULL[0], HULL[1]) / 2
        n = max(1, math.ceil(max(math.hypot(dx, dy), abs(dyaw) * corner) / s.substep_m))
        x0, y0, yaw0 = self.x, self.y, self.yaw
        at = lambda f: (x0 + f * dx, y0 + f * dy, yaw0 + f * dyaw)  # noqa: E731
        free, hit = 0.0, None
        for i in range(1, n + 1):
            if self.in_contact(*at(i / n)):
                hit = i / n
                break
            free = i / n
        if hit is not None:
            for _ in range(6):  # bisect the contact to ~1 mm
                mid = (free + hit) / 2
                if self.in_contact(*at(mid)):
                    hit = mid
                else:
                    free = mid
        self.x, self.y, self.yaw = at(free)
        self._place(self.x, self.y, self.yaw)
        moved = free * math.hypot(dx, dy)
        self.distance_m += moved
        return MoveResult(hit is not None, moved)

    def peek(self, action: str) -> tuple[MoveResult, np.ndarray, np.ndarray]:
        """What `action` would give (result, rgb, depth), leaving pose, odometry and noise as
        they were: the state is restored and the move's noise draw is undone."""
        saved = self.x, self.y, self.yaw, self.distance_m, self.rng.bit_generator.state
        try:
            result = self.move(action)
            rgb, depth = self.render()
        finally:
            self.x, self.y, self.yaw, self.distance_m, self.rng.bit_generator.state = saved
            self._place(self.x, self.y, self.yaw)
        return result, rgb, depth

    # -- camera ----------------------------------------------------------------------
    def camera_pose(self, yaw_offset_deg: float = 0.0):
        c, sn = math.cos(self.yaw), math.sin(self.yaw)
        eye = [self.x + c * CAMERA_X, self.y + sn * CAMERA_X, self.z]
        a = self.yaw + math.radians(yaw_offset_deg)
        return eye, [math.cos(a), math.sin(a), 0.0]

    def render(self, yaw_offset_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """RGB uint8 H×W×3 and planar depth float32 H×W in metres (camera z, as a depth sensor).

        `yaw_offset_deg` turns the camera (not the hull) left (+) or right (-): the LRS
        baseline's side cameras."""
        eye, fwd = self.camera_pose(yaw_offset_deg)
        target = [eye[0] + fwd[0], eye[1] + fwd[1], eye[2]]
        view = self.pb.computeViewMatrix(eye, target, [0, 0, 1])
        w, h = self.s.width, self.s.height
        light = self.look.light if self.look else {"shadow": 0, "lightDirection": [0.4, 0.3, 1.0]}
        _, _, rgba, zbuf, _ = self.pb.getCameraImage(
            w, h, view, self._proj, **light, renderer=p.ER_TINY_RENDERER, flags=p.ER_NO_SEGMENTATION_MASK)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
        if self.look:
            rgb = self.look.camera(rgb)
        zb = np.asarray(zbuf, dtype=np.float32).reshape(h, w)
        near, far = self.s.near_m, self.s.far_m
        depth = far * near / (far - (far - near) * zb)
        return rgb, depth.astype(np.float32)

    def close(self) -> None:
        try:
            self.pb.disconnect()
        except p.error:
            pass
        if self._tex_dir is not None:
            self._tex_dir.cleanup()
            self._tex_dir = None
