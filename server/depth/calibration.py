"""The range calibration of a depth network (docs/architecture.md, "Depth"): a monocular network
trained for the least error regresses to the mean. Near walls read too far and open views too near,
so the window distances the reward reads have a log slope below 1 against the truth (the shipped
network's: 0.5-0.75 per arena on flight poses), and the reward's range is squeezed. Noise of the same
size does not cost the flight; this squeeze may (reports/depth-noise.md).

The calibration fits log d_est = a + k log d_true on the reward's window distances of flight views
with the sim's depth (`navren depth flight-data`, arenas the scoring sets do not use), and undoes it:
d = pivot · (d_est / pivot)^(1/k), where pivot = exp(a / (1 − k)) is the distance the network reads
right. It is stored in the checkpoint's JSON (`meta.range_calibration`, written by `navren depth
calibrate`, server/cli/depth_calibrate.py); `learned` applies it to every map.
"""

import numpy as np

KEY = "range_calibration"
MAX_FIT_M = 5.0  # window distances beyond it are left out of the fit: the reward's near range decides


def apply(d: np.ndarray, cal: dict | None) -> np.ndarray:
    """A map through a checkpoint's calibration (none: unchanged)."""
    if not cal:
        return d
    p, e = float(cal["pivot_m"]), float(cal["exponent"])
    return (p * np.power(np.maximum(d, 1e-3) / p, e)).astype(np.float32)


def check(cal) -> dict:
    """A calibration read from a checkpoint, or an error that names what is wrong with it."""
    try:
        p, e = float(cal["pivot_m"]), float(cal["exponent"])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{KEY} must hold numbers pivot_m and exponent, got {cal!r}") from None
    if not (0.05 <= p <= 20.0 and 0.5 <= e <= 3.0):
        raise ValueError(f"{KEY}: pivot_m {p} must lie in 0.05-20 m and exponent {e} in 0.5-3")
    return cal


def fit(est_m: np.ndarray, true_m: np.ndarray) -> dict:
    """The calibration that gives window distances `est_m` the log slope 1 against `true_m`."""
    est, true = np.asarray(est_m, float).ravel(), np.asarray(true_m, float).ravel()
    keep = (true > 0.05) & (true <= MAX_FIT_M) & (est > 0.05)
    if keep.sum() < 20:
        raise ValueError(f"a calibration needs at least 20 window distances within {MAX_FIT_M} m, got {keep.sum()}")
    lt, le = np.log(true[keep]), np.log(est[keep])
    k, a = np.polyfit(lt, le, 1)
    if not 0.2 <= k <= 2.0:
        raise ValueError(f"the network's log slope against the truth is {k:.2f}: too far from 1 to calibrate")
    return {"pivot_m": round(float(np.exp(a / (1 - k))) if abs(1 - k) > 1e-3 else 1.0, 4),
            "exponent": round(float(1 / k), 4), "slope": round(float(k), 4), "windows": int(keep.sum())}


def window_distances(maps: list[np.ndarray], truths: list[np.ndarray], rs) -> tuple[np.ndarray, np.ndarray]:
    """The reward's three window distances of each estimated map and of its true map (the true map's
    windows for both, as the flight-pose bench reads them)."""
    from server.rl.reward import depth_values, window_distance

    est, true = [], []
    for m, t in zip(maps, truths, strict=True):
        w = depth_values(t, rs)
        true += [w.d_l, w.d_c, w.d_r]
        est += [window_distance(m[win], rs) for win in (w.left, w.centre, w.right)]
    return np.array(est), np.array(true)
