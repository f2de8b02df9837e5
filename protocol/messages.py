"""Pydantic message models of protocol v1. Every message carries `v`.

Numbers are finite and range-checked: a NaN or an impossible value fails validation,
which the codec turns into a ProtocolError("value", ...).
"""

from enum import Enum
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

PROTOCOL_VERSION = 1

_U64 = 2**64 - 1
# Vehicle and session ids: they name Zenoh keys and folders, so no wildcards, no slashes, and no
# leading dot ("." and ".." would be folders outside their parent).
ID_PATTERN = r"^[A-Za-z0-9_\-][A-Za-z0-9_.\-]{0,63}$"
_VID = ID_PATTERN


class Action(str, Enum):
    forward = "forward"  # 0.25 m
    left = "left"  # yaw +45°
    right = "right"  # yaw -45°
    backward = "backward"  # 0.25 m, recovery only
    hover = "hover"
    takeoff = "takeoff"
    land = "land"
    observe = "observe"  # send a fresh observation, do not move
    emergency = "emergency"


# The commanded forward step, both vehicles' default (the sim's step_m; the drone's primitive closes
# it on integrated velocity): what a motion cue may take as the camera's baseline between frames.
FORWARD_STEP_M = 0.25


def axis_step_m(action: "Action | None") -> float | None:
    """The camera's commanded displacement along its axis for a move; None for a turn or no move."""
    return {Action.forward: FORWARD_STEP_M, Action.backward: -FORWARD_STEP_M}.get(action)


# The paper's action space A = {a_F, a_L, a_R}, in network-output order.
LEARNED_ACTIONS = (Action.forward, Action.left, Action.right)
MOVES = frozenset({Action.forward, Action.backward, Action.left, Action.right})  # the primitives that move


class FlightState(str, Enum):
    landed = "landed"
    taking_off = "taking_off"
    flying = "flying"
    hovering = "hovering"
    landing = "landing"
    emergency = "emergency"
    unknown = "unknown"


class Message(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=False)
    v: Literal[1] = PROTOCOL_VERSION


class Pose(BaseModel):
    """Ground-truth pose in the arena frame (evaluation-only on the wire)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    x: float = Field(ge=-1e4, le=1e4)
    y: float = Field(ge=-1e4, le=1e4)
    z: float = Field(ge=-1e3, le=1e3)
    yaw_deg: float = Field(ge=-360.0, le=360.0)


class Observation(Message):
    """A camera frame after executing command `cmd_seq` (0 before any command).

    The frame (H×W×3 uint8 RGB) and the optional depth (H×W float32 metres) travel as
    binary parts. `depth`, `collided` and `pose` are evaluation/oracle-only: only the sim
    sets them and only the oracle depth estimator and evaluation may read them.
    """

    model_config = ConfigDict(arbitrary_types_allowed=True)
    vehicle: str = Field(pattern=_VID)
    seq: int = Field(ge=0, le=_U64)
    cmd_seq: int = Field(ge=0, le=_U64)
    t_capture_ns: int = Field(ge=0, le=_U64)
    t_send_ns: int = Field(default=0, ge=0, le=_U64)
    # Time the client spent executing the command and capturing, so a peer can subtract
    # it from its own round trip and see what the bus added.
    exec_ns: int = Field(default=0, ge=0, le=_U64)
    width: int = Field(ge=1, le=8192)
    height: int = Field(ge=1, le=8192)
    collided: bool | None = None
    pose: Pose | None = None
    frame: np.ndarray | None = Field(default=None, exclude=True, repr=False)
    depth: np.ndarray | None = Field(default=None, exclude=True, repr=False)
    # The frame part exactly as it arrived, and its encoding: what the replay store keeps, so that
    # learning reads the very bytes acting decoded (docs/architecture.md, "One world").
    wire_frame: bytes | None = Field(default=None, exclude=True, repr=False)
    wire_encoding: Literal["jpeg", "rgb8"] | None = Field(default=None, exclude=True)


class Command(Message):
    vehicle: str = Field(pattern=_VID)
    seq: int = Field(ge=1, le=_U64)
    action: Action
    # Echo of the observation this command answers, for round-trip timing on either clock.
    obs_seq: int = Field(default=0, ge=0, le=_U64)
    obs_t_send_ns: int = Field(default=0, ge=0, le=_U64)
    t_send_ns: int = Field(default=0, ge=0, le=_U64)


class Telemetry(Message):
    vehicle: str = Field(pattern=_VID)
    t_ns: int = Field(ge=0, le=_U64)
    battery_pct: float = Field(ge=0.0, le=100.0)
    altitude_m: float = Field(ge=-10.0, le=100.0)
    state: FlightState = FlightState.unknown


class VehicleInfo(Message):
    vehicle: str = Field(pattern=_VID)
    kind: Literal["sim", "ardrone"]
    camera_width: int = Field(ge=1, le=8192)
    camera_height: int = Field(ge=1, le=8192)
    hfov_deg: float = Field(gt=0.0, lt=180.0)
    vfov_deg: float = Field(gt=0.0, lt=180.0)
    primitives: list[Action]
    frame_encoding: Literal["jpeg", "rgb8"] = "jpeg"
    arena: str | None = None
    starts: int = Field(default=0, ge=0, le=10_000)


class ResetRequest(Message):
    """Payload of `sim/reset`: a start index of the arena, an explicit pose, or a random free pose
    that the sim draws from `free_pose_seed` (it knows the geometry; the same seed, the same pose).
    `seed` reseeds the primitives' noise. `arena_seed` first moves the vehicle to another place: the
    procedural arena of that seed (sim_client/random_arenas.py; protocol/arena_seeds.py), flown from
    then on, the start or pose taken in it; `arena` to one of the sim's shipped arenas, by name."""

    start: int | None = Field(default=None, ge=0, le=10_000)
    pose: Pose | None = None
    free_pose_seed: int | None = Field(default=None, ge=0, le=2**32 - 1)
    seed: int | None = Field(default=None, ge=0, le=2**32 - 1)
    arena_seed: int | None = Field(default=None, ge=0, le=2**32 - 1)
    arena: str | None = Field(default=None, pattern=r"^[a-z][a-z0-9_]{0,39}$")

    @model_validator(mode="after")
    def _one_place(self):
        if sum(x is not None for x in (self.start, self.pose, self.free_pose_seed)) > 1:
            raise ValueError("give one of start, pose and free_pose_seed")
        if self.arena is not None and self.arena_seed is not None:
            raise ValueError("give one of arena and arena_seed")
        return self


class ArenaPlan(Message):
    """Reply of `sim/arena`: the floor plan of the arena a sim flies now (DESIGN.md's arena format, its
    name, walls, objects and starts), for a view of a place that exists as a file nowhere but the sim."""

    name: str = Field(min_length=1, max_length=200)
    walls: list[dict] = Field(max_length=10_000)
    objects: list[dict] = Field(default_factory=list, max_length=10_000)
    starts: list[dict] = Field(max_length=10_000)


class SessionStatus(Message):
    session: str = Field(pattern=_VID)
    vehicle: str = Field(pattern=_VID)
    # `waiting`: the vehicle is gone (or stopped executing) and the session waits for it.
    phase: Literal["idle", "expert", "pretrain", "online", "recover", "stopped", "fly", "waiting"]
    step: int = Field(ge=0, le=_U64)
    episode: int = Field(default=0, ge=0, le=_U64)
    # Probability of the greedy action (the paper's ε, §IV-G); None outside learning.
    p_greedy: float | None = Field(default=None, ge=0.0, le=1.0)
    loss: float | None = None
    reward: float | None = Field(default=None, ge=-1.0, le=1.0)
    action: Action | None = None
    q_values: list[float] = Field(default_factory=list, max_length=16)
    d_l: float | None = Field(default=None, ge=0.0)
    d_c: float | None = Field(default=None, ge=0.0)
    d_r: float | None = Field(default=None, ge=0.0)
    crashed: bool = False
    virtual_crashes: int = Field(default=0, ge=0)
    collisions: int = Field(default=0, ge=0)
    distance_m: float = Field(default=0.0, ge=0.0)
    rejects: int = Field(default=0, ge=0)
    depth_estimator: str = "oracle"


MESSAGE_TYPES: dict[str, type[BaseModel]] = {
    cls.__name__: cls
    for cls in (Observation, Command, Telemetry, VehicleInfo, SessionStatus, ResetRequest, Pose, ArenaPlan)
}
