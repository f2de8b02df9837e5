"""Request bodies of the panel API: only `vehicle` is required, the rest has defaults."""

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from protocol.arena_seeds import PLACE_LIST, is_places, places_of
from protocol.messages import ID_PATTERN
from server.defaults import Estimator, Preset
from server.depth.error_depth import noise_spec

ID = ID_PATTERN


class CreateSession(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    vehicle: str = Field(pattern=ID, description="a live vehicle id (GET /vehicles)")
    vehicles: list[str] = Field(default_factory=list, max_length=64,
                                description="more live vehicles flown by the same session: a fleet, one replay and "
                                            "one learner (docs/architecture.md, A fleet)")
    session: str | None = Field(default=None, pattern=ID, description="session id; default <vehicle>-<n>")
    arena: str | None = Field(default=None, description="sim only: must be the arena the vehicle flies")
    arenas: str | None = Field(default=None, pattern=PLACE_LIST, description="sim only: procedural[:SEED] trains "
                               "across places, each episode in the next procedural training arena; a list "
                               "(procedural,hallway) takes its entries in turn")
    # The session settings below: unset (null) takes the session config's default
    # (server/runtime/session_config.py), the one place each is stated.
    preset: Preset | None = None
    method: Literal["paper", "navren"] | None = Field(
        default=None, description="paper: NAVREN-RL as written; navren (the default): plus the measured departures")
    n_expert: int | None = Field(default=None, ge=0, le=1_000_000, description="default: the arena's budget")
    n_online: int | None = Field(default=None, ge=0, le=10_000_000, description="default: the arena's budget")
    m_pretrain: int | None = Field(default=None, ge=0, le=10_000_000, description="default: n_expert")
    expert_from: list[str] | None = Field(default=None, max_length=64,
                                          description="stored sessions whose expert data D_E this one adds")
    expert_source: Literal["scripted", "teleop"] | None = None
    depth_estimator: Estimator | None = None
    depth_model: str | None = Field(default=None, max_length=4096)
    checkpoint_every: int | None = Field(default=None, ge=1, le=1_000_000)
    seed: int | None = Field(default=None, ge=0, le=2**32 - 1)
    resume: bool = Field(default=False, description="adopt a session that already has data in the store")

    @model_validator(mode="after")
    def _fleet(self):
        import re

        if bad := [v for v in self.vehicles if not re.fullmatch(ID, v)]:
            raise ValueError(f"vehicles: {bad} are not vehicle ids")
        if len(set(self.fleet)) != len(self.fleet):
            raise ValueError(f"vehicles: a vehicle appears twice in {self.fleet}")
        return self

    @field_validator("arenas")
    @classmethod
    def _places(cls, v: str | None) -> str | None:
        """Held-out seeds and arenas the sim does not ship are refused here, not at the sim."""
        from server.panel.settings import SHIPPED_ARENAS  # the sim's files, read as data

        if v is not None:
            entries, _ = places_of(v)
            if bad := [e for e in entries if not is_places(e) and not (SHIPPED_ARENAS / f"{e}.json").is_file()]:
                shipped = ", ".join(sorted(f.stem for f in SHIPPED_ARENAS.glob("*.json")))
                raise ValueError(f"{bad} are not shipped arenas ({shipped})")
        return v

    @property
    def fleet(self) -> list[str]:
        return [self.vehicle, *self.vehicles]

    @model_validator(mode="after")
    def _depth_model(self):
        needs = {"file": "a TorchScript file", "onnx": "an ONNX file", "oracle-noise": "its σ, e.g. 0.2"}
        if self.depth_estimator in needs and not self.depth_model:
            raise ValueError(f"depth_estimator {self.depth_estimator!r} needs depth_model "
                             f"({needs[self.depth_estimator]})")
        if self.depth_estimator == "oracle-noise" and self.depth_model != "borrowed":
            noise_spec(self.depth_model)  # its error names what is wrong
        return self


class TeleopCommand(BaseModel):
    """One WebSocket message: {"cmd": "forward"} or {"cmd": "record", "on": false}."""

    model_config = ConfigDict(extra="forbid")
    cmd: Literal["forward", "left", "right", "hover", "takeoff", "land", "emergency", "record", "episode"]
    on: bool | None = Field(default=None, description="record: on/off; omitted toggles")
