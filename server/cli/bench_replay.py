"""`navren bench replay`: the replay store's costs against its size, with rendered frames.

One store in a temporary folder is filled as a session fills it (add_observation, then
add_transitions, one transition a step) with JPEG frames the sim rendered. At each size of
`--sizes` it measures:
- ms per add (the last 500 adds);
- sample(32) plus the frames of both sides (200 draws): the wire bytes, and decoded through the
  learner's bounded cache;
- one eviction with the store at capacity;
- 100 batched commits of 8 transitions (a fleet actor's tick, `add_batch`), and with `--writers`
  the same from that many writer processes at once;
- the process's peak RSS (with the learner's frame cache as it fills), and bytes on disk per
  transition (database and WAL).
The folder is removed afterwards.
"""

import multiprocessing
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from server.evaluation.benchio import machine, write_json

ADDS, DRAWS, BATCHES = 500, 200, 100


def rendered_frames(n: int = 64) -> list[bytes]:
    """Wire JPEGs of the hallway from a short random flight (each stored as its own copy)."""
    from protocol import Action
    from server.runtime.sim_link import SimLink

    link = SimLink("hallway", seed=0)
    rng = np.random.default_rng(0)
    out = []
    for _ in range(n):
        out.append(link.request(Action(["forward", "left", "right"][int(rng.integers(3))])).wire_frame)
    link.close()
    return out


def batch_of(frames: list[bytes], k: int) -> tuple[list, list]:
    """A fleet actor's tick: 9 new observations and the 8 transitions that chain them."""
    from server.rl.replay import TransitionRow

    obs = [(frames[(k + i) % len(frames)], (0.5, 0.4, 0.6), 1, k + i, "jpeg") for i in range(9)]
    return obs, [TransitionRow(-1 - i, i % 3, 0.1, -2 - i, terminal=False, expert=False, aggregated=False,
                               episode=1, step=k + i) for i in range(8)]


def _writer(path: str, frames: list[bytes], go, n: int, done) -> None:
    """One more writer process on its own connection: n batched commits once `go` is set."""
    from server.rl.replay import ReplayStore

    store = ReplayStore(path, online_capacity=10**9)
    go.wait()
    for k in range(n):
        store.add_batch("bench", *batch_of(frames, k))
    store.close()
    done.put(time.perf_counter())


def many_writers(path: Path, frames: list[bytes], writers: int) -> float:
    """Batched commits a second into one store from `writers` processes at once (each on its own
    connection: SQLite takes one writer at a time, BEGIN IMMEDIATE queues the others)."""
    ctx = multiprocessing.get_context("spawn")  # not fork: the parent holds torch threads
    go, done = ctx.Event(), ctx.Queue()
    procs = [ctx.Process(target=_writer, args=(str(path), frames, go, BATCHES, done)) for _ in range(writers)]
    for p in procs:
        p.start()
    time.sleep(2.0)  # every writer has opened the store
    t0 = time.perf_counter()
    go.set()
    ends = [done.get(timeout=120) for _ in procs]
    for p in procs:
        p.join()
    return writers * BATCHES / (max(ends) - t0)


def fill_and_measure(sizes: list[int], folder: Path, writers: tuple[int, ...] = ()) -> list[dict]:
    from server.rl.replay import ReplayStore, TransitionRow
    from server.rl.worker import FrameCache

    frames = rendered_frames()
    store = ReplayStore(folder / "replay.sqlite", online_capacity=max(sizes) + 10)
    rng = np.random.default_rng(0)
    decoded = FrameCache(store)
    s = store.add_observation("bench", frames[0], (0.5, 0.5, 0.5), 1, 0)
    rows, n = [], 0

    def add(k: int) -> int:
        o = store.add_observation("bench", frames[k % len(frames)], (0.5, 0.4, 0.6), 1 + k // 50, k)
        store.add_transitions("bench", [TransitionRow(s, k % 3, 0.1, o, terminal=False, expert=k < 700, aggregated=False,
                                                      episode=1 + k // 50, step=k)])
        return o
    for size in sorted(sizes):
        target = max(size, n + ADDS)  # a size the batched commits below already passed: ADDS more adds
        while n < target:
            if n == target - ADDS:
                t_add = time.perf_counter()
            s = add(n)
            n += 1
        add_ms = 1e3 * (time.perf_counter() - t_add) / ADDS
        store.sample(32, rng, session="bench")
        t0 = time.perf_counter()
        for _ in range(DRAWS):
            ts = store.sample(32, rng, session="bench")
            store.frames([t.s for t in ts] + [t.s2 for t in ts])  # the wire bytes; the learner decodes them
        sample_ms = 1e3 * (time.perf_counter() - t0) / DRAWS
        t0 = time.perf_counter()  # the learner's way: decoded frames, through its bounded cache
        for _ in range(DRAWS):
            ts = store.sample(32, rng, session="bench")
            decoded.get([t.s for t in ts] + [t.s2 for t in ts])
        learner_ms = 1e3 * (time.perf_counter() - t0) / DRAWS
        store.online_capacity = n - 1 - min(n, 700)  # one online row over capacity: the steady state's evict
        t0 = time.perf_counter()
        store.evict("bench")
        evict_ms = 1e3 * (time.perf_counter() - t0)
        store.online_capacity = max(sizes) + 10
        t0 = time.perf_counter()  # a fleet's way in: one transaction per actor tick of 8 vehicles
        for _ in range(BATCHES):
            store.add_batch("bench", *batch_of(frames, n))
            n += 8
        batch_s = time.perf_counter() - t0
        by_writers = {}
        for w in writers:
            by_writers[str(w)] = round(many_writers(store.path, frames, w), 1)
            n += w * BATCHES * 8
        s = add(n)  # the next transition starts from a stored observation again
        n += 1
        disk = sum(p.stat().st_size for p in folder.glob("replay.sqlite*"))
        rows.append({"size": size, "transitions": target, "add_ms": round(add_ms, 3),
                     "sample_ms": round(sample_ms, 3),
                     "learner_sample_ms": round(learner_ms, 3), "frame_cache_mb": round(decoded.nbytes / 2**20, 1),
                     "evict_ms": round(evict_ms, 3),
                     "rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
                     "batch_commits_per_s": round(BATCHES / batch_s, 1),
                     "batch_ms_per_transition": round(1e3 * batch_s / (8 * BATCHES), 3),
                     "batch_commits_per_s_by_writers": by_writers,
                     "bytes_per_transition": round(disk / n),
                     "frame_bytes_mean": round(float(np.mean([len(f) for f in frames])))})
        print(f"  {size:>9} transitions: add {rows[-1]['add_ms']} ms, sample(32)+frames {rows[-1]['sample_ms']} ms, "
              f"evict {rows[-1]['evict_ms']} ms, peak RSS {rows[-1]['rss_mb']} MB", file=sys.stderr, flush=True)
    store.close()
    return rows


def bench_replay(args) -> int:
    try:
        sizes = sorted({int(float(x)) for x in args.sizes.split(",") if x.strip()})
    except ValueError:
        print(f"navren bench replay: --sizes takes counts like 1e3,1e4, got {args.sizes!r}", file=sys.stderr)
        return 2
    if not sizes or sizes[0] < ADDS + 2:
        print(f"navren bench replay: each size must be at least {ADDS + 2}", file=sys.stderr)
        return 2
    try:
        writers = tuple(int(w) for w in args.writers.split(",") if w.strip())
    except ValueError:
        writers = (0,)
    if any(w < 1 for w in writers):
        print(f"navren bench replay: --writers takes counts of processes like 1,2,4, got {args.writers!r}",
              file=sys.stderr)
        return 2
    folder = Path(tempfile.mkdtemp(prefix="navren-replay-"))
    try:
        rows = fill_and_measure(sizes, folder, writers)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    for r in rows:
        r["machine"] = machine()
    print(f"replay store, rendered 160x90 JPEG frames; {machine()}")
    print(f"{'size':>10}{'add ms':>9}{'sample ms':>11}{'decoded ms':>12}{'evict ms':>10}{'batches/s':>11}"
          f"{'RSS MB':>9}{'cache MB':>10}{'bytes/transition':>18}")
    for r in rows:
        print(f"{r['size']:>10}{r['add_ms']:>9}{r['sample_ms']:>11}{r['learner_sample_ms']:>12}{r['evict_ms']:>10}"
              f"{r['batch_commits_per_s']:>11}{r['rss_mb']:>9}{r['frame_cache_mb']:>10}{r['bytes_per_transition']:>18}")
    write_json(args.json, rows)
    return 0


def add_bench_replay_parser(bench_subparsers):
    b = bench_subparsers.add_parser("replay", help="the replay store's add, sample, evict, memory and disk against "
                                                   "its size (rendered frames, a temporary folder)")
    b.add_argument("--sizes", default="1e3,1e4,1e5", help="store sizes in transitions (default 1e3,1e4,1e5)")
    b.add_argument("--writers", default="", help="also commit batches from this many writer processes at once, "
                                                 "e.g. 1,2,4 (each its own connection)")
    b.add_argument("--json", required=True, help="write the rows here (a list, one per size)")
    b.set_defaults(func=bench_replay)
    return b

