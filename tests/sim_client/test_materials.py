import numpy as np
import pytest

from sim_client.arena import Arena
from sim_client.materials import PATTERNS, box_mesh, tile_image
from sim_client.world import SimSettings, World


@pytest.mark.parametrize("pattern", PATTERNS)
def test_tiles_are_seamless_and_deterministic(pattern):
    a = tile_image(pattern, (0.8, 0.7, 0.6), (0.2, 0.2, 0.3), seed=3)
    assert a.shape == (64, 64, 3) and a.dtype == np.uint8 and a.std() > 3
    assert np.array_equal(a, tile_image(pattern, (0.8, 0.7, 0.6), (0.2, 0.2, 0.3), seed=3))
    # Repeating the tile leaves no seam: the step across the wrap is no larger than the largest
    # step between neighbouring columns (or rows) inside the tile.
    for ax in (0, 1):
        b = np.moveaxis(a.astype(int), ax, 0)
        inner = np.abs(np.diff(b, axis=0)).mean(axis=(1, 2)).max()
        assert np.abs(b[0] - b[-1]).mean() <= inner + 1


def test_unknown_pattern_is_refused():
    with pytest.raises(ValueError, match="unknown texture pattern 'marble'"):
        tile_image("marble", (1, 1, 1), None)


def test_box_uvs_are_in_tiles():
    v, n, uv, idx = box_mesh((2.0, 0.1, 1.0), tile_m=0.5)
    v, uv = np.array(v), np.array(uv)
    front = np.isclose(v[:, 1], -0.1)
    assert np.ptp(uv[front, 0]) == pytest.approx(4.0 / 0.5) and np.ptp(uv[front, 1]) == pytest.approx(2.0 / 0.5)
    assert len(idx) % 3 == 0 and max(idx) < len(v)


def _wall_view(tile_m):
    arena = Arena.model_validate({
        "name": "t", "flight_height": 1.0, "starts": [{"xy": [0, 0], "yaw_deg": 0}],
        "walls": [{"from": [1.5, -5], "to": [1.5, 5], "height": 3.0, "color": [0.9, 0.9, 0.9],
                   "texture": {"pattern": "checker", "tile_m": tile_m, "color2": [0.1, 0.1, 0.1]}}]})
    w = World(arena, SimSettings(width=160, height=90, noise_dist_m=0, noise_yaw_deg=0, noise_drift_m=0))
    try:
        w.reset(start=0)
        return w.render()
    finally:
        w.close()


def test_texture_scale_follows_tile_size_and_leaves_depth_alone():
    (rgb_big, d_big), (rgb_small, d_small) = _wall_view(1.0), _wall_view(0.25)
    row = lambda rgb: (rgb[45, :, 0] > 128).astype(int)  # noqa: E731
    edges = lambda rgb: int(np.abs(np.diff(row(rgb))).sum())  # noqa: E731
    assert edges(rgb_small) >= 3 * edges(rgb_big) > 0  # four times the tiles across the view
    assert np.allclose(d_big, d_small)
