"""The fleet's messages (docs/architecture.md, "A fleet across machines"): actors stream what they
flew to the learner, the learner says how far along it is and what each actor may fly, and publishes
its newest weights.

- TransitionBatch (actor → learner): the observations and transitions one actor stored in one tick,
  stored by the learner in one transaction (all of it, or none). Its frames travel as one binary part,
  `frames`, sliced by each observation's `length`; a row names observations by the actor's own ids,
  this batch's or an earlier one's of the same run.
- FleetProgress (learner → actors): the phase, the counts and, per actor, how many data points it may
  fly in all (`allowed`), counted since this learner run began: the replay ratio and the budgets are
  held by these grants.
- Weights (learner → actors): the online network's tensors (safetensors, part `tensors`), its
  configuration and the session's, every K updates and on request (a late actor asks at once).
"""

from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from protocol.messages import ID_PATTERN, Message

_U64 = 2**64 - 1
MAX_BATCH = 4096  # observations or rows in one batch: one tick of a large fleet, with recoveries
MAX_ACTORS = 256


class BlobMessage(Message):
    """A message whose binary parts are raw bytes by name (`BLOBS` lists them, each required)."""
    BLOBS: ClassVar[tuple[str, ...]] = ()
    blobs: dict[str, bytes] = Field(default_factory=dict, exclude=True, repr=False)


class FleetObservation(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    local: int = Field(ge=1, le=_U64)  # the actor's id for it
    episode: int = Field(ge=0, le=_U64)
    step: int = Field(ge=0, le=_U64)
    d_l: float = Field(ge=0.0, le=1e4)
    d_c: float = Field(ge=0.0, le=1e4)
    d_r: float = Field(ge=0.0, le=1e4)
    encoding: str = Field(pattern=r"^(jpeg|rgb8:\d{1,5}x\d{1,5})$")
    length: int = Field(ge=1, le=64 * 1024 * 1024)
    prev: int | None = Field(default=None, ge=1, le=_U64)  # the actor's id of the view before it on the path


class FleetRow(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    s: int = Field(ge=1, le=_U64)  # the actor's observation ids
    action: int = Field(ge=0, le=2)
    reward: float = Field(ge=-1.0, le=1.0)
    s2: int = Field(ge=1, le=_U64)
    terminal: bool
    expert: bool
    aggregated: bool
    episode: int = Field(ge=0, le=_U64)
    step: int = Field(ge=0, le=_U64)


class FleetEpisode(BaseModel):
    """An episode an actor's vehicle finished: what the learner's curves and TensorBoard show."""
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    vehicle: str = Field(pattern=ID_PATTERN)
    episode: int = Field(ge=0, le=_U64)  # the actor's number for it
    ret: float = Field(ge=-1e6, le=1e6)
    length: int = Field(ge=0, le=_U64)
    distance_m: float = Field(ge=0.0, le=1e6)


class TransitionBatch(BlobMessage):
    BLOBS: ClassVar[tuple[str, ...]] = ("frames",)
    session: str = Field(pattern=ID_PATTERN)
    actor: str = Field(pattern=ID_PATTERN)
    run: str = Field(pattern=ID_PATTERN)  # this actor process: a restarted actor's ids begin again
    learner_run: str = Field(default="", pattern=r"^[A-Za-z0-9_.\-]{0,64}$")  # the grant it was flown under
    seq: int = Field(ge=1, le=_U64)
    vehicles: int = Field(ge=1, le=MAX_BATCH)
    observations: list[FleetObservation] = Field(default_factory=list, max_length=MAX_BATCH)
    rows: list[FleetRow] = Field(default_factory=list, max_length=MAX_BATCH)
    episodes: list[FleetEpisode] = Field(default_factory=list, max_length=MAX_BATCH)
    crashes: int = Field(default=0, ge=0, le=MAX_BATCH)  # virtual crashes and collisions in this batch
    collisions: int = Field(default=0, ge=0, le=MAX_BATCH)

    @model_validator(mode="after")
    def _unique(self):
        if len({o.local for o in self.observations}) != len(self.observations):
            raise ValueError("observations: a local id appears twice")
        return self

    @property
    def data_points(self) -> int:
        """Flown transitions (not the §IV-D.b aggregated ones): what budgets and grants count."""
        return sum(not r.aggregated for r in self.rows)

    def frames(self) -> list[bytes]:
        """Each observation's frame bytes, cut from the `frames` part by their lengths."""
        data, out, at = self.blobs.get("frames", b""), [], 0
        for o in self.observations:
            out.append(bytes(data[at:at + o.length]))
            at += o.length
        if at != len(data):
            raise ValueError(f"frames part has {len(data)} bytes, the observations' lengths add up to {at}")
        return out


class Grant(BaseModel):
    model_config = ConfigDict(extra="forbid")
    run: str = Field(pattern=ID_PATTERN)  # the actor process it is for
    allowed: int = Field(ge=0, le=_U64)  # data points it may have flown in all, since learner_run began
    ingested: int = Field(ge=0, le=_U64)  # of those, the ones stored


class FleetProgress(Message):
    session: str = Field(pattern=ID_PATTERN)
    learner_run: str = Field(pattern=ID_PATTERN)
    phase: Literal["expert", "pretrain", "online", "stopped"]
    updates: int = Field(ge=0, le=_U64)
    n_expert_done: int = Field(ge=0, le=_U64)
    n_online_done: int = Field(ge=0, le=_U64)
    loss: float | None = None
    grants: dict[str, Grant] = Field(default_factory=dict, max_length=MAX_ACTORS)


class Weights(BlobMessage):
    BLOBS: ClassVar[tuple[str, ...]] = ("tensors",)
    session: str = Field(pattern=ID_PATTERN)
    learner_run: str = Field(pattern=ID_PATTERN)
    updates: int = Field(ge=0, le=_U64)
    learner: dict  # the LearnerConfig, to build the same network
    config: dict  # the SessionConfig: the method, reward and recovery the actors fly by


FLEET_TYPES: dict[str, type[BaseModel]] = {c.__name__: c for c in (TransitionBatch, FleetProgress, Weights)}
