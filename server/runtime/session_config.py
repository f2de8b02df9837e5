"""What a training session is told (SessionConfig) and what it persists (SessionState).

Kept apart from the state machine in server/runtime/session.py so that the CLI and the panel can
validate a configuration without importing torch.
"""

from typing import Literal

import re

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from protocol.arena_seeds import PLACE_LIST, place_of, places_of
from protocol.messages import ID_PATTERN
from server.defaults import CHECKPOINT_EVERY, MAX_RECOVER_STEPS, Estimator, Preset, budget
from server.rl.method import DEFAULT_METHOD, REWARD_DEPARTURES, Method, departure, reward_settings
from server.rl.reward import D_RECOVER, RewardSettings

Phase = Literal["expert", "pretrain", "online", "recover", "stopped"]


class SessionConfig(BaseModel):
    """Every default of a session, stated once: `navren train`'s flags, the panel's body and autotrain
    leave a field unset to get it (tests/server/test_session_config.py walks the fields)."""
    model_config = ConfigDict(extra="forbid")
    session: str = Field(default="train", pattern=ID_PATTERN, description="session id")
    preset: Preset = Field(default="cpu", description="Q-network size: cpu (fits a CPU session) or paper "
                                                       "(227x227, Table I)")
    # paper: the method as written; navren: plus the measured departures (server/rl/method.py).
    method: Method = Field(default=DEFAULT_METHOD, description="paper: the method as written; navren: plus the "
                                                               "measured departures (server/rl/method.py)")
    # The learner's device; auto: CUDA when the host has it (the server image), else the CPU.
    device: str = Field(default="auto", pattern=r"^(auto|cpu|cuda(:\d+)?)$", description="the learner's device")
    # The arena flown (a shipped name or a file): unset budgets are its own (server/defaults.py BUDGETS).
    arena: str | None = Field(default=None, description="the arena flown; its budgets are the defaults")
    # Training across places (docs/architecture.md, "Places"): every episode in the next procedural arena
    # from the training seed range, its first seed given or the range's first; the budgets stay the arena's.
    arenas: str | None = Field(default=None, pattern=PLACE_LIST,
                               description="procedural[:SEED]: each episode in a new procedural arena (sims only); "
                                           "a list (procedural,hallway) takes its entries in turn")
    # Unset: the arena's budget (filled in by _defaults); m_pretrain unset: n_expert.
    n_expert: int = Field(default=None, ge=0, description="expert data points n_expert (D_E); default: the arena's")
    n_online: int = Field(default=None, ge=0, description="online data points; default: the arena's")
    m_pretrain: int = Field(default=None, ge=0, description="pre-training updates m on D_E; default: n_expert")
    # D_E of other sessions in the same store that this one learns from too (never their online data).
    expert_from: list[str] = Field(default_factory=list, description="sessions whose D_E this session adds")
    b_eps: int | None = Field(default=None, ge=1, description="ε annealing length b_ε; default n_online")
    utd: float = Field(default=1.0, gt=0.0, description="updates per online data point, over all vehicles: the "
                                                  "replay ratio (the paper: 1)")
    # The learner thread overlaps acting, so which updates are done when an action is chosen
    # depends on machine load. Lock-step waits for them: the same seed gives the same session.
    lockstep: bool = Field(default=False, description="wait for each data point's updates before acting "
                                                      "(reproducible for a seed, no overlap: slower)")
    d_recover: float = Field(default=D_RECOVER, gt=0.0, description="recover until d_c ≥ this (scaled, 0.67 m)")
    max_recover_steps: int = Field(default=MAX_RECOVER_STEPS, ge=1, description="recovery moves at most")
    checkpoint_every: int = Field(default=CHECKPOINT_EVERY, ge=1, description="data points between checkpoints")
    expert_source: Literal["scripted", "teleop"] = "scripted"
    # Unset: the method's reward with NAVREN_REWARD__* variables applied (filled in by _method_reward).
    reward: RewardSettings = Field(default_factory=reward_settings)
    turn_label: Literal["crash", "opposite"] = "crash"
    expert_margin: float | None = Field(default=None, ge=0.0, le=2.0,
                                        description="DQfD margin on the expert's actions (default: the method's)")
    no_reversal: bool | None = Field(default=None, description="mask the turn straight back (default: the method's)")
    recover_forward: Literal["every", "crashing"] | None = Field(
        default=None, description="which recovery states get (r_i, forward, r_i, r_crash) (default: the method's)")
    # Off by default, as the paper (its virtual crashes are meant to prevent collisions). Measured in
    # the hallway (frozen trunk, γ 0.9, oracle depth, seed 0): greedy safe flight 7.1 m without, 0.35 m
    # with: the glass hits it learns from look like far, open views.
    learn_collisions: bool = Field(default=False, description="store a physical collision as a crash transition")
    depth_estimator: Estimator = Field(default="learned", description="depth estimator for the reward")
    depth_model: str | None = Field(default=None,
                                    description="depth checkpoint (learned), TorchScript (file) or ONNX (onnx) file")
    online_capacity: int = Field(default=50_000, ge=100, description="online transitions kept, oldest dropped first")
    gamma: float | None = Field(default=None, ge=0.0, le=1.0, description="the discount (default: the method's)")
    lr: float | None = Field(default=None, gt=0.0, description="learning rate (default: the preset's)")
    double: bool | None = None  # ablation overrides of the preset
    clip: bool | None = None
    target_net: bool | None = None
    trunk: str | None = Field(default=None,
                              description="the conv trunk: shipped, a path (navren trunk) or none (default: the preset's)")
    freeze_trunk: bool | None = Field(default=None, description="keep the conv trunk fixed (default: the preset's)")
    frozen_convs: int | None = Field(default=None, ge=0, le=5,
                                     description="keep the first K conv layers fixed (default: the method's)")
    frame_stack: int | None = Field(default=None, ge=1, le=8,
                                    description="a state is the last K views on the vehicle's path (default: 1)")
    seed: int = Field(default=0, description="seed of the learner, exploration and the sim's noise")

    @model_validator(mode="before")
    @classmethod
    def _defaults(cls, data):
        """The defaults that depend on other fields: the method's reward, the arena's budgets."""
        if not isinstance(data, dict):
            return data
        data = {k: v for k, v in data.items() if v is not None}  # None is "unset": every such default is None
        if data.get("reward") is None:
            data["reward"] = reward_settings(data.get("method") or DEFAULT_METHOD)
        n_expert, n_online = budget(data.get("arena"))
        data.setdefault("n_expert", n_expert)
        data.setdefault("n_online", n_online)
        data.setdefault("m_pretrain", data["n_expert"])
        return data

    @field_validator("expert_from")
    @classmethod
    def _expert_ids(cls, v: list[str]) -> list[str]:
        if bad := [s for s in v if not re.fullmatch(ID_PATTERN, s)]:
            raise ValueError(f"expert_from: {bad} are not session ids")
        return list(dict.fromkeys(v))

    @field_validator("arenas")
    @classmethod
    def _training_places(cls, v: str | None) -> str | None:
        if v is not None:
            places_of(v)  # never a held-out arena
        return v

    def place(self, i: int) -> tuple[int | None, str | None]:
        """The i-th episode's place (from 0) when training across places: (a procedural arena seed, None)
        or (None, a shipped arena's name)."""
        return place_of(self.arenas, i)

    def resolved(self, name: str):
        """A departure's value for this session: its own setting, else the method's."""
        own = getattr(self.reward if name in REWARD_DEPARTURES else self, name)
        return departure(self.method, name) if own is None else own


class SessionState(BaseModel):
    phase: Phase = "expert"
    episode: int = 1
    steps: int = 0  # every command, recovery included
    n_expert_done: int = 0
    n_online_done: int = 0
    resume_phase: Phase | None = None  # where a stopped session picks up again
    crashes: int = 0
    collisions: int = 0
    places: int = 0  # procedural arenas flown so far, training across places
    rng: dict | None = None
