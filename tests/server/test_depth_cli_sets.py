"""`navren depth train` reads several sets into one pair of arrays, or refuses them clearly."""

import numpy as np
import pytest

from protocol.depth_shards import write_manifest, write_shard
from server.cli.depth import _load_sets


def _set(path, n, h, w, value):
    path.mkdir()
    rgb = np.full((n, h, w, 3), value, np.uint8)
    depth = np.full((n, h, w), value / 10, np.float32)
    write_manifest(path, [write_shard(path, 0, rgb, depth)], seed=value, width=w, height=h, settings={})
    return path


def test_sets_are_stacked_in_the_order_given(tmp_path):
    a, b = _set(tmp_path / "a", 3, 4, 6, 10), _set(tmp_path / "b", 2, 4, 6, 20)
    rgb, depth = _load_sets([b, a])
    assert rgb.shape == (5, 4, 6, 3) and depth.shape == (5, 4, 6) and depth.dtype == np.float32
    assert rgb[:2].min() == rgb[:2].max() == 20 and rgb[2:].min() == rgb[2:].max() == 10
    np.testing.assert_allclose(depth[:2], 2.0)
    np.testing.assert_allclose(depth[2:], 1.0)


def test_sets_of_different_frame_sizes_are_refused(tmp_path):
    a, b = _set(tmp_path / "a", 2, 4, 6, 10), _set(tmp_path / "b", 2, 8, 6, 20)
    with pytest.raises(ValueError, match=r"differ in frame size.*\(4, 6\), \(8, 6\)"):
        _load_sets([a, b])
