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


def pin_torch_threads() -> int:
    import torch

    n = torch_threads()
    if torch.get_num_threads() != n:
        torch.set_num_threads(n)
    return n
