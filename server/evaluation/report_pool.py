"""The report's worker processes (server/evaluation/report.py): one torch thread each, stopped at once
when the report is."""

import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context


def make_pool(jobs: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=get_context("spawn"), initializer=_worker_init)


def _worker_init() -> None:
    import signal

    from server.runtime.procs import die_with_parent

    # A report killed outright: its results have nowhere to go, so the worker ends at once (and
    # the kernel sends its router and sim SIGTERM in turn).
    die_with_parent(signal.SIGKILL)
    # One torch thread per run: two runs on two cores, instead of four threads spinning on two.
    os.environ["OMP_NUM_THREADS"] = "1"
    import torch

    from server.denormals import flush_denormals

    torch.set_num_threads(1)
    flush_denormals()  # the SB3 and classifier baselines train here too


def stop_workers(pool: ProcessPoolExecutor, timeout_s: float = 30.0) -> None:
    """Stops the running workers now, not after their runs: SIGTERM lets each stop its router and sim
    (which also get SIGTERM from the kernel when their worker dies)."""
    workers = list((pool._processes or {}).values())  # the pool has no public way to stop a running task
    pool.shutdown(wait=False, cancel_futures=True)
    for w in workers:
        w.terminate()
    deadline = time.monotonic() + timeout_s
    for w in workers:
        w.join(max(0.1, deadline - time.monotonic()))
        if w.is_alive():
            w.kill()


def as_finished(futures, poll_s: float = 0.25):
    """concurrent.futures.as_completed that wakes every poll_s: the kernel may hand SIGTERM to a pool or
    tqdm thread, and Python runs the handler only when the main thread next runs bytecode, which a wait
    without timeout does not do until a run ends (docs/architecture.md, "Processes")."""
    pending = set(futures)
    while pending:
        finished, pending = wait(pending, timeout=poll_s, return_when=FIRST_COMPLETED)
        yield from finished
