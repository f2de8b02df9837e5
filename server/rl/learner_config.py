"""The learner's settings (Table I and the navren departures it reads), its presets, and a mini-batch."""

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from server.rl.network import ALEXNET_FC, ALEXNET_WIDTHS

__all__ = ["PRESETS", "Batch", "LearnerConfig"]


class LearnerConfig(BaseModel):
    """Hyper-parameters of the learner. Defaults are Table I of the paper (= PRESETS["paper"])."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    lr: float = Field(1e-6, gt=0, description="Adam learning rate (Table I: 1e-6)")
    gamma: float = Field(
        0.9, ge=0, le=1,
        description="discount. The paper gives none; 0.9 (horizon ~10 steps) because obstacle "
                    "avoidance is short-horizon: the rewards are immediate clearances to the nearest "
                    "obstacle and a crash, so what matters is the next few steps. With clipped "
                    "targets in [-1,1] a long horizon would only saturate the clip.")
    beta: float = Field(0.001, ge=0, description="L2 regularisation weight (Table I: 0.001)")
    n_target: int = Field(200, ge=1, description="sync theta -> theta' every n_target updates (Table I: 200)")
    batch: int = Field(32, ge=1, description="mini-batch size n_batch (Table I: 32)")
    input_size: int = Field(227, ge=11, description="frames are resized to input_size x input_size")
    widths: tuple[int, int, int, int, int] = ALEXNET_WIDTHS
    fc: tuple[int, int] = ALEXNET_FC
    double: bool = Field(True, description="van Hasselt DDQN: a* by the online net, its value by the target net")
    clip: bool = Field(
        True,
        description="eq. 4: clip the Bellman TARGET to [-1,1]. (The authors' code clipped the TD "
                    "error instead; we follow the paper.)")
    target_net: bool = Field(True, description="False: targets from the online net itself (Fig. 4 ablation)")
    trunk: str | None = Field(
        None, description="conv layers pre-trained on sim renders (server/rl/trunk.py): 'shipped', a path, "
                          "or None for a random init")
    freeze_trunk: bool = Field(False, description="keep the conv layers fixed; RL trains the FC layers only")
    frozen_convs: int = Field(
        0, ge=0, le=5, description="keep the first k conv layers fixed (freeze_trunk: all 5), as the authors' "
                                   "train_type last4/last3; their outputs are cached per frame, so updates are cheap")
    expert_margin: float = Field(
        0.0, ge=0.0, le=2.0,
        description="not in the paper (0): DQfD's large-margin loss on the expert's own actions, "
                    "max_a [Q(s,a) + m 1(a != a_E)] - Q(s,a_E), so that D_E ranks actions, not only values them")
    expert_weight: float = Field(1.0, ge=0.0, description="weight of the margin loss beside the TD sum")
    no_reversal: bool = Field(
        False, description="not in the paper (False): when acting, mask the turn straight back after a turn; it "
                           "returns to the view just left, so near-tied Q values loop left-right until stuck")
    frame_stack: int = Field(
        1, ge=1, le=8, description="not in the paper (1): a state is the last k stored frames, newest first "
                                   "(server/rl/frame_stack.py), so the net sees what left the view before a turn")
    seed: int = Field(0, description="seeds the network initialisation")


PRESETS: dict[str, LearnerConfig] = {
    # Table I of the paper: lr 1e-6, n_target 200, n_batch 32, beta 0.001; AlexNet at 227x227.
    "paper": LearnerConfig(lr=1e-6, n_target=200, batch=32, beta=0.001, input_size=227,
                           widths=ALEXNET_WIDTHS, fc=ALEXNET_FC),
    # Tuned for a 2-core CPU box: the same 5-conv/3-FC layout at 1/3 width, fc (256, 128), and
    # PEDRA's 103x103 input (its last pool still leaves a 2x2 map, so some left/centre/right
    # layout survives into the FC layers; at 84 the map is 1x1 and no faster: preprocessing and
    # per-layer overheads dominate). lr 1e-4 (the CleanRL/SB3 DQN default) so that it learns
    # within the paper's budget of ~3000 data points (~1 update each); Table I's 1e-6 suits a
    # GPU and a far longer run. Its measured speed: docs/architecture.md, "The cost of an update".
    "cpu": LearnerConfig(lr=1e-4, n_target=200, batch=32, beta=0.001, input_size=103,
                         widths=(32, 64, 96, 96, 64), fc=(256, 128)),
}


@dataclass
class Batch:
    """A mini-batch of transitions (s, a, r, s', terminal); frames are uint8 RGB [B,H,W,3]."""

    s: np.ndarray         # uint8 [B,H,W,3]
    a: np.ndarray         # int64 [B]
    r: np.ndarray         # float32 [B]
    s2: np.ndarray        # uint8 [B,H,W,3]
    terminal: np.ndarray  # bool [B]
    demo: np.ndarray | None = None  # bool [B]: the expert's own choice (not aggregated, not a crash)
    features: bool = False  # s and s2 are frozen-trunk features float32 [B,F] (Learner.features), not frames

    def __post_init__(self):
        n = len(self.a)
        for name in ("s", "r", "s2", "terminal") + (("demo",) if self.demo is not None else ()):
            if len(getattr(self, name)) != n:
                raise ValueError(f"Batch.{name} has {len(getattr(self, name))} rows, a has {n}")
