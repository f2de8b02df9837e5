"""Server settings: defaults in code, overridable by NAVREN_* variables (nested with __)."""

from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from server.defaults import MAX_RECOVER_STEPS, Estimator
from server.rl.method import DEFAULT_METHOD, Method, reward_settings
from server.rl.reward import D_RECOVER, RewardSettings


class FlightSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="NAVREN_", env_nested_delimiter="__", extra="ignore")
    vehicle: str | None = Field(default=None, description="vehicle id to fly; None takes the first one alive")
    policy: Literal["expert", "sl", "navren"] = "expert"
    checkpoint: str | None = Field(default=None, description="learner checkpoint for the navren policy")
    flight_guard: bool = Field(default=False, description="fly behind the flight guard: mask the actions whose "
                               "window reads a virtual crash (server/runtime/policies.py Guarded)")
    # The reward is the method's (server/rl/method.py), as a session's; NAVREN_REWARD__* variables apply.
    method: Method = Field(default=DEFAULT_METHOD, description="the method whose reward the flight logs and recovers by")
    # Only the fields given (here or as NAVREN_REWARD__*) override the method's reward.
    reward: RewardSettings = Field(default_factory=RewardSettings)
    depth_estimator: Estimator = "learned"
    depth_model: str | None = Field(default=None, description="checkpoint (learned), TorchScript (file) or ONNX (onnx) file")
    # §IV-C: recover until the centre distance is at least d_recover (scaled units, like d_thresh).
    d_recover: float = Field(default=D_RECOVER, gt=0.0, le=0.75)
    max_recover_steps: int = Field(default=MAX_RECOVER_STEPS, ge=1)
    cmd_timeout_s: float = Field(default=2.0, gt=0.0)
    cmd_retries: int = Field(default=3, ge=0)
    vehicle_wait_s: float = Field(default=30.0, gt=0.0)

    @model_validator(mode="after")
    def _method_reward(self):
        given = {k: getattr(self.reward, k) for k in self.reward.model_fields_set}
        self.reward = reward_settings(self.method, **given)
        return self
