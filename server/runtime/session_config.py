"""What a training session is told (SessionConfig) and what it persists (SessionState).

Kept apart from the state machine in server/runtime/session.py so that the CLI and the panel can
validate a configuration without importing torch.
"""

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from protocol.messages import ID_PATTERN
from server.defaults import CHECKPOINT_EVERY, DEFAULT_BUDGET, Estimator, Preset
from server.rl.method import DEFAULT_METHOD, REWARD_DEPARTURES, Method, departure, reward_settings
from server.rl.reward import D_RECOVER, RewardSettings

Phase = Literal["expert", "pretrain", "online", "recover", "stopped"]


class SessionConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    session: str = Field(default="train", pattern=ID_PATTERN)
    preset: Preset = "cpu"
    # paper: the method as written; navren: plus the measured departures (server/rl/method.py).
    method: Method = DEFAULT_METHOD
    # The learner's device; auto: CUDA when the host has it (the server image), else the CPU.
    device: str = Field(default="auto", pattern=r"^(auto|cpu|cuda(:\d+)?)$")
    n_expert: int = Field(default=DEFAULT_BUDGET[0], ge=0, description="expert data points (D_E)")
    n_online: int = Field(default=DEFAULT_BUDGET[1], ge=0, description="online data points")
    m_pretrain: int = Field(default=DEFAULT_BUDGET[0], ge=0, description="pre-training updates on D_E (m)")
    b_eps: int | None = Field(default=None, ge=1, description="ε annealing length b_ε; default n_online")
    utd: float = Field(default=1.0, gt=0.0, description="updates per online data point (the paper: 1)")
    # The learner thread overlaps acting, so which updates are done when an action is chosen
    # depends on machine load. Lock-step waits for them: the same seed gives the same session.
    lockstep: bool = Field(default=False, description="wait for each data point's updates before acting "
                                                      "(reproducible for a seed, no overlap: slower)")
    d_recover: float = Field(default=D_RECOVER, gt=0.0, description="recover until d_c ≥ this (scaled, 0.67 m)")
    max_recover_steps: int = Field(default=8, ge=1)
    checkpoint_every: int = Field(default=CHECKPOINT_EVERY, ge=1, description="data points between checkpoints")
    expert_source: Literal["scripted", "teleop"] = "scripted"
    # Unset: the method's reward with NAVREN_REWARD__* variables applied (filled in by _method_reward).
    reward: RewardSettings = Field(default_factory=reward_settings)
    turn_label: Literal["crash", "opposite"] = "crash"
    expert_margin: float | None = Field(default=None, ge=0.0, le=2.0,
                                        description="DQfD margin on the expert's actions; None: the method's")
    no_reversal: bool | None = Field(default=None, description="mask the turn straight back; None: the method's")
    recover_forward: Literal["every", "crashing"] | None = Field(
        default=None, description="which recovery states get (r_i, forward, r_i, r_crash); None: the method's")
    # Off by default, as the paper (its virtual crashes are meant to prevent collisions). Measured in
    # the hallway (frozen trunk, γ 0.9, oracle depth, seed 0): greedy safe flight 7.1 m without, 0.35 m
    # with: the glass hits it learns from look like far, open views.
    learn_collisions: bool = Field(default=False, description="store a physical collision as a crash transition")
    depth_estimator: Estimator = "learned"
    depth_model: str | None = None
    online_capacity: int = Field(default=50_000, ge=100)
    gamma: float | None = Field(default=None, ge=0.0, le=1.0, description="the discount; None: the method's")
    lr: float | None = Field(default=None, gt=0.0, description="override the preset's learning rate")
    double: bool | None = None  # ablation overrides of the preset
    clip: bool | None = None
    target_net: bool | None = None
    trunk: str | None = Field(default=None, description="override the preset's conv trunk: 'shipped', a path, 'none'")
    freeze_trunk: bool | None = None
    frozen_convs: int | None = Field(default=None, ge=0, le=5, description="keep the first k conv layers fixed")
    seed: int = 0

    @model_validator(mode="before")
    @classmethod
    def _method_reward(cls, data):
        if isinstance(data, dict) and data.get("reward") is None:
            data = {**data, "reward": reward_settings(data.get("method") or DEFAULT_METHOD)}
        return data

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
    rng: dict | None = None
