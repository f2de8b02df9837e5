"""The two NAVREN-RL methods (docs/architecture.md): `paper` and `navren`, one codebase.

`paper` is Algorithm 1, §IV-D.b and Table I as the paper writes them (our documented
readings where it is silent). `navren`, the default, is the paper plus the departures
below, each a named setting with the paper's value, ours, and why; the report's ablation
table turns each one back to the paper's value, one at a time. Both stay camera-only,
with virtual crashes, recovery, expert data and DDQN with clipped targets.

A departure's value comes from, in order: an explicit setting (CLI, panel, SessionConfig),
a NAVREN_REWARD__* variable (reward settings only), the method.
"""

from dataclasses import dataclass
from typing import Literal

from pydantic_settings import BaseSettings, SettingsConfigDict

from server.rl.reward import RewardSettings

Method = Literal["paper", "navren"]
METHODS: tuple[str, ...] = ("paper", "navren")
DEFAULT_METHOD: Method = "navren"


@dataclass(frozen=True)
class Departure:
    name: str
    paper: object
    navren: object
    why: str


DEPARTURES: tuple[Departure, ...] = (
    Departure("turn_cost", 0.0, 0.1,
              "Algorithm 1 pays d_c(s') for a turn that closes in on nothing and alpha(d_l - d_r) at both ends of "
              "a left-right dither, so its maximiser dithers; a cost per turn (D3QN's -beta|omega|) stops it"),
    Departure("recover_forward", "every", "crashing",
              "§IV-D.b labels forward a crash on every recovery state, the recovered one too; only states that "
              "score a virtual crash themselves get that label (as the authors' code)"),
    Departure("crash_windows", "centre", "all",
              "the centre window is narrower than the hull at close range: walls met at an angle hit the hull "
              "while d_c read 0.5-1 m, and a collision teaches nothing; the nearest window crashes too"),
    Departure("expert_margin", 0.0, 0.2,
              "D_E values the expert's actions but does not rank them above the others; DQfD's large-margin "
              "loss (Hester et al. 2018) on the expert's own choices does, so the first greedy flights follow it"),
    Departure("no_reversal", False, True,
              "a turn straight back returns to the view just left, and near-tied Q values loop left-right there "
              "until the stuck rule ends the flight; acting masks that reversal"),
    Departure("frozen_convs", 0, 1,
              "the authors start the conv layers from ImageNet weights and can keep the first ones fixed "
              "(train_type); here conv1 comes from the shipped sim-render trunk and stays fixed (the rest "
              "start from it and train), so its output is cached per frame and an update skips the costliest layer"),
    Departure("gamma", 0.9, 0.7,
              "with eq. 4's clip at 1 and gamma 0.9 any safe action's target clips to 1 once d_c >= 1.33 m, so the "
              "safe actions tie; at 0.7 the clip binds only from d_c >= 4 m (r / (1 - gamma) = 1)"),
)
BY_NAME = {d.name: d for d in DEPARTURES}
REWARD_DEPARTURES = ("turn_cost", "crash_windows")
LEARNER_DEPARTURES = ("gamma", "expert_margin", "no_reversal", "frozen_convs")  # LearnerConfig fields


def departure(method: str, name: str):
    """The method's value of one departure."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    d = BY_NAME[name]
    return d.paper if method == "paper" else d.navren


class _RewardEnv(BaseSettings):
    """NAVREN_REWARD__<FIELD> variables: the fields a user set, nothing else."""
    model_config = SettingsConfigDict(env_prefix="NAVREN_REWARD__", extra="ignore", case_sensitive=False)
    alpha: float | None = None
    n_pct: float | None = None
    depth_cap_m: float | None = None
    d_thresh: float | None = None
    r_crash: float | None = None
    min_divisor: float | None = None
    turn_cost: float | None = None
    crash_windows: str | None = None


def reward_settings(method: str = DEFAULT_METHOD, **explicit) -> RewardSettings:
    """The method's reward, then NAVREN_REWARD__* variables, then explicit values (None: unset)."""
    values = {name: departure(method, name) for name in REWARD_DEPARTURES}
    values.update(_RewardEnv().model_dump(exclude_none=True))
    values.update({k: v for k, v in explicit.items() if v is not None})
    return RewardSettings(**values)


def discount(method: str = DEFAULT_METHOD, gamma: float | None = None) -> float:
    """The method's γ unless one is given. Every entry point (sessions, `navren server`, imports, the SB3
    baseline) takes the discount from here, as it takes the reward from `reward_settings`."""
    return float(departure(method, "gamma") if gamma is None else gamma)
