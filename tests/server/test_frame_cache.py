"""The learner's decoded-frame cache (server/rl/worker.py): within its byte budget, least recently used
out first, and every frame it returns the one stored under its id."""

import numpy as np

from server.rl.replay import ReplayStore, frame_encoding
from server.rl.worker import FrameCache


def rgb(i: int) -> bytes:
    return bytes([i % 256]) * (10 * 8 * 3)  # a 10×8 frame of one value: its id, mod 256


def test_frames_stay_within_the_byte_budget_least_recently_used_out_first(tmp_path):
    store = ReplayStore(tmp_path / "replay.sqlite")
    ids = [store.add_observation("s", rgb(k), (0.1, 0.2, 0.3), 0, k, frame_encoding("rgb8", 10, 8))
           for k in range(50)]
    cache = FrameCache(store, max_bytes=10 * 240)  # ten frames of 240 bytes
    got = cache.get(ids[:30])  # more than the budget in one call: all of them come back, ten stay
    assert got.shape == (30, 8, 10, 3) and [int(f[0, 0, 0]) for f in got] == list(range(30))
    assert len(cache) == 10 and cache.nbytes == 2400
    cache.get([ids[20]])  # touched: now the most recent
    cache.get(ids[30:39])  # nine new ones push out nine of the oldest, not the one just used
    assert len(cache) == 10 and cache.nbytes <= cache.max_bytes
    assert ids[20] in cache._cache and ids[21] not in cache._cache
    again = cache.get([ids[20], ids[0], ids[20]])  # a hit, a miss read again, a repeat in one call
    assert [int(f[0, 0, 0]) for f in again] == [20, 0, 20]
    assert cache.nbytes == sum(f.nbytes for f in cache._cache.values()) <= cache.max_bytes
    store.close()


def test_the_default_budget_holds_a_fixed_amount_whatever_the_frame_size(tmp_path):
    store = ReplayStore(tmp_path / "replay.sqlite")
    cache = FrameCache(store)
    assert cache.max_bytes == 512 << 20
    big = [store.add_observation("s", bytes(227 * 227 * 3), (0.1, 0.2, 0.3), 0, k,
                                 frame_encoding("rgb8", 227, 227)) for k in range(4)]
    cache.max_bytes = 3 * 227 * 227 * 3
    cache.get(big)
    assert len(cache) == 3 and big[0] not in cache._cache  # the oldest went
    assert np.all(cache.get(big[:1]) == 0)
    store.close()
