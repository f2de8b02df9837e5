"""`oracle-noise`: the sim's depth with an error of a known kind, to measure what each kind of depth
error costs a flight (reports/depth-noise.md). Each reads the sim, so none is camera-only.

- "σ": times a smooth random field exp(N(0, σ)), drawn anew each frame on a 2×3 grid;
- "σ,squeeze": first squeezed in range (log slope `squeeze` about 0.7 m), as a least-error network reads;
- "borrowed": times the shipped network's own error field (its map over the truth) of another frame,
  drawn from the last 500 it read: the network's errors, but no longer tied to what this frame shows.
"""

import numpy as np

from server.depth.frame_depth import WEIGHTS, LearnedDepth, OracleDepth

def noise_spec(model) -> tuple[float, float]:
    """`oracle-noise`'s model string "σ" or "σ,squeeze" -> (σ, squeeze), or an error that names it."""
    try:
        parts = [float(x) for x in str(model).split(",")] if model is not None else []
    except ValueError:
        parts = []
    if len(parts) not in (1, 2) or not 0.0 <= parts[0] <= 2.0 or not 0.2 <= (parts + [1.0])[1] <= 1.0:
        raise ValueError(f"the oracle-noise estimator takes its model as σ, σ,squeeze or borrowed (--depth-model 0.2, "
                         f"0,0.6 or borrowed): σ a log error from 0 to 2, squeeze a log slope from 0.2 to 1; got {model!r}")
    return parts[0], (parts + [1.0])[1]


class NoisyOracleDepth(OracleDepth):
    """The sim's depth, squeezed in range (log slope `squeeze` about PIVOT_M: near reads far and far near,
    as a least-error monocular network reads them, server/depth/calibration.py), times a smooth random
    field exp(N(0, σ)) drawn anew each frame on a 2×3 grid and spread bilinearly, so that the windows'
    distances err by about σ in log, each on its own. It measures what a depth error of either kind
    costs a flight (reports/depth-noise.md); it reads the sim, so it is not camera-only."""

    name = "oracle-noise"
    GRID = (2, 3)  # rows, columns: the three windows get errors of their own
    PIVOT_M = 0.7  # the distance the shipped network reads right (its calibration's pivot, 0.68 m)

    def __init__(self, sigma: float, squeeze: float = 1.0, seed: int = 0):
        self.sigma, self.squeeze = noise_spec(f"{sigma},{squeeze}")
        self.rng = np.random.default_rng(seed)

    def estimate(self, frame, oracle_depth: np.ndarray | None = None) -> np.ndarray:
        import cv2

        d = super().estimate(frame, oracle_depth)
        if self.squeeze != 1.0:
            d = (self.PIVOT_M * np.power(np.maximum(d, 1e-3) / self.PIVOT_M, self.squeeze)).astype(np.float32)
        field = np.exp(self.rng.normal(0.0, self.sigma, self.GRID)).astype(np.float32)
        return d * cv2.resize(field, (d.shape[1], d.shape[0]), interpolation=cv2.INTER_LINEAR)



class BorrowedErrorDepth(OracleDepth):
    """The sim's depth times the shipped network's error field of a random earlier frame."""

    name = "oracle-noise"
    KEEP = 500  # error fields kept to borrow from

    def __init__(self, checkpoint=WEIGHTS, seed: int = 0):
        self.net, self.rng, self.fields = LearnedDepth(checkpoint), np.random.default_rng(seed), []

    def estimate(self, frame, oracle_depth: np.ndarray | None = None) -> np.ndarray:
        d = super().estimate(frame, oracle_depth)
        own = np.log(np.maximum(self.net.estimate(frame), 1e-3) / np.maximum(d, 1e-3)).astype(np.float32)
        self.fields = [*self.fields[-(self.KEEP - 1):], own]
        return d * np.exp(self.fields[int(self.rng.integers(len(self.fields)))])


def make_error_depth(model):
    """The `oracle-noise` estimator its model string names."""
    return BorrowedErrorDepth() if model == "borrowed" else NoisyOracleDepth(*noise_spec(model))
