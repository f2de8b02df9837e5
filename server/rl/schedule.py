"""The behaviour policy's exploration schedule (paper §IV-G, Algorithm 2).

READ THIS BEFORE USING: in the paper, "epsilon" is the probability of taking the GREEDY action,
not of exploring. It "is varied linearly from 0.1 to 0.9 as the number of data-points varies from
1 to b_eps" -- the agent starts mostly random and ends mostly greedy. (The authors' code uses the
same convention: it acts randomly when random.random() > epsilon.) To keep anyone from plugging it
into a textbook epsilon-greedy where epsilon is the RANDOM-action probability, the function is
named for what it returns: greedy_probability.
"""

from __future__ import annotations

__all__ = ["greedy_probability"]


def greedy_probability(n: int, b_eps: int, start: float = 0.1, end: float = 0.9) -> float:
    """Probability of the GREEDY action at data point n (1-based): the paper's epsilon.

    Linear from ``start`` (0.1) at n = 1 to ``end`` (0.9) at n = b_eps, constant ``end`` after.
    n < 1 (nothing collected yet) is treated as n = 1. With b_eps = 1 the schedule is already
    saturated at the first data point: ``end`` for every n.

    The probability of a uniformly random action is 1 - greedy_probability(n, b_eps).
    """
    if b_eps < 1:
        raise ValueError(f"b_eps must be >= 1, got {b_eps}")
    if b_eps == 1 or n >= b_eps:
        return float(end)
    n = max(int(n), 1)
    return float(start + (end - start) * (n - 1) / (b_eps - 1))
