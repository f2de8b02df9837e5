"""The report's workers (server/evaluation/report.py): local processes, or Ray tasks on a cluster; one
torch thread each, stopped at once when the report is.

Each run is a pure function of (code, settings, seed) and the run store keeps its result, so a
cluster engine can run them anywhere: `navren report --cluster local` starts a Ray cluster of
`--jobs` workers on this machine, `--cluster ADDRESS` joins a running one (`ray start --head` on
one machine, `ray start --address` on the others). A run writes its session's files under the
report's folder, so a cluster's machines share that folder (NFS, or a mount of the same volume).
"""

import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context


def make_pool(jobs: int, cluster: str | None = None):
    """`cluster`: None, local processes; "local" or a Ray address, Ray tasks (RayPool)."""
    if cluster:
        return RayPool(cluster, jobs)
    return ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=get_context("spawn"), initializer=_worker_init)


class RayPool:
    """The report's runs as Ray tasks, one CPU each: `submit` gives a concurrent.futures.Future, as a
    process pool's does (Ray is an optional extra: pip install 'navren[cluster]')."""

    def __init__(self, cluster: str, jobs: int):
        try:
            import ray
        except ImportError:
            raise ValueError("--cluster runs the report on Ray, which is not installed: "
                             "pip install -e '.[cluster]'") from None
        self.ray = ray
        if cluster == "local":  # a cluster of `jobs` workers on this machine
            ray.init(num_cpus=max(1, jobs), include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=cluster, log_to_driver=False)
        self._task = ray.remote(num_cpus=1, max_retries=0)(_ray_run)
        self._refs: list = []

    def submit(self, fn, *args):
        ref = self._task.remote(fn, *args)
        self._refs.append(ref)
        return ref.future()

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        if cancel_futures:
            for ref in self._refs:
                self.ray.cancel(ref, force=True)
        self.ray.shutdown()


def _ray_run(fn, *args):
    _one_torch_thread()
    return fn(*args)


def _worker_init() -> None:
    import signal

    from server.runtime.procs import die_with_parent

    # A report killed outright: its results have nowhere to go, so the worker ends at once (and
    # the kernel sends its router and sim SIGTERM in turn).
    die_with_parent(signal.SIGKILL)
    _one_torch_thread()


def _one_torch_thread() -> None:
    # One torch thread per run: two runs on two cores, instead of four threads spinning on two.
    os.environ["OMP_NUM_THREADS"] = "1"
    import torch

    from server.denormals import flush_denormals

    torch.set_num_threads(1)
    flush_denormals()  # the SB3 and classifier baselines train here too


def stop_workers(pool, timeout_s: float = 30.0) -> None:
    """Stops the running workers now, not after their runs: SIGTERM lets each stop its router and sim
    (which also get SIGTERM from the kernel when their worker dies)."""
    if isinstance(pool, RayPool):
        pool.shutdown(cancel_futures=True)
        return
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
