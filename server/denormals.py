"""Denormal floats flushed to zero in every thread that runs torch on a CPU.

Training drives some Q-network weights and activations below 1.2e-38 (the subnormal range),
where x86 arithmetic takes a slow path: a report's trained network took 164 ms for a forward
pass at batch 32, and 24 ms with denormals flushed, so a session's updates slowed 2-3x as it
learned (docs/architecture.md, "Denormals"). The flag lives in each thread's MXCSR register, and a
thread inherits it from the thread that starts it, so call this before starting worker threads.
It stays set in the calling thread (the test suite puts it back after each test).
"""


def flush_denormals() -> None:
    import torch

    torch.set_flush_denormal(True)
