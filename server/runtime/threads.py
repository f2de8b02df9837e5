"""Torch's thread count in a training process (`NAVREN_TORCH_THREADS`).

A session runs two torch users at once, the acting thread (depth and Q of each frame) and
the learner thread, beside the sim's renderer. Torch's default gives each op one thread
per core, so on a small box they spin against each other; one thread each lets acting,
learning and the sim share the cores instead. Measured with `navren bench train` (README).
"""

import logging
import os

log = logging.getLogger("navren.threads")
DEFAULT = 1


def torch_threads() -> int:
    """NAVREN_TORCH_THREADS (a count >= 1), else DEFAULT; a bad value is named and ignored."""
    raw = os.environ.get("NAVREN_TORCH_THREADS", "").strip()
    if not raw:
        return DEFAULT
    try:
        n = int(raw)
        if n < 1:
            raise ValueError
    except ValueError:
        log.warning("NAVREN_TORCH_THREADS=%r is not a thread count >= 1; using %d", raw, DEFAULT)
        return DEFAULT
    return n


def passive_openmp() -> None:
    """OMP_WAIT_POLICY=PASSIVE unless the user set it. OpenMP's default keeps a finished op's
    threads spinning for the next one, which on a busy box steals the cores that acting, the
    sim and the other thread need (an update at 2 threads beside three busy processes: 590-675
    ms spinning, 196-228 ms passive, 264-269 ms at 1 thread). Read once, when torch loads, so
    call it before the first import of torch."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def pin_torch_threads() -> int:
    import torch

    n = torch_threads()
    if torch.get_num_threads() != n:
        torch.set_num_threads(n)
    return n
