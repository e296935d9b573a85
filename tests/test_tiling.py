"""Tiled kernels: the same pixels as a computation at full size, and a bounded number of compiles."""

import jax
import numpy as np
import pytest

import panogeo as pg
from panogeo import backprojection, tiles, views

ERP_HW = (128, 256)
RNG = np.random.default_rng(7)
SIZES = [(33, 47), (100, 130), (128, 128), (129, 257), (7, 300), (250, 61)]


def _labels():
    return RNG.integers(0, 1000, ERP_HW).astype(np.int32)


@pytest.mark.parametrize("hw", SIZES)
def test_tiled_gaze_equals_the_full_size_kernel(hw):
    erp = _labels()
    cams = pg.Camera.from_degrees(RNG.uniform(-180, 180, 2), RNG.uniform(-80, 80, 2), RNG.uniform(-30, 30, 2), 75.0, width=hw[1], height=hw[0])
    tiled = pg.gaze(erp, cams, mode="nearest")
    assert isinstance(tiled, np.ndarray) and tiled.shape == (2,) + hw
    full = np.asarray(views._gaze(jax.numpy.asarray(erp), cams, "nearest"))  # one computation at the camera's size
    np.testing.assert_array_equal(tiled, full)
    rgb = RNG.integers(0, 255, ERP_HW + (3,)).astype(np.uint8)
    diff = np.abs(pg.gaze(rgb, cams, mode="bilinear").astype(int) - np.asarray(views._gaze(jax.numpy.asarray(rgb), cams, "bilinear")).astype(int))
    # Float rounding may differ in the last bit between vectorised and scalar code: at most one grey level, rarely.
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-3


@pytest.mark.parametrize("hw", SIZES[:4])
def test_tiled_backprojection_equals_every_pixel(hw):
    cam = pg.Camera.from_degrees(RNG.uniform(-180, 180), RNG.uniform(-85, 85), RNG.uniform(-30, 30), 80.0, width=hw[1], height=hw[0])
    mask = RNG.random(hw) > 0.5
    vals, valid = pg.backproject(mask, cam, ERP_HW)
    assert isinstance(vals, np.ndarray)
    full_vals, full_valid = pg.backproject(mask, cam, ERP_HW, window="full")
    np.testing.assert_array_equal(vals, np.asarray(full_vals))
    np.testing.assert_array_equal(valid, np.asarray(full_valid))


def test_compiles_are_bounded_by_the_call_sizes():
    """New view and window sizes reuse the compiled tile kernels: at most one compile per call size."""
    erp = RNG.integers(0, 255, (64, 128, 3)).astype(np.uint8)
    hw = (64, 128)
    before_g = views._uv_chunks._cache_size()
    before_b = backprojection._backproject_tiles._cache_size()
    for k in range(14):
        width, height = int(RNG.integers(8, 300)), int(RNG.integers(8, 300))
        cam = pg.Camera.from_degrees(RNG.uniform(-180, 180), RNG.uniform(-80, 80), 0.0, RNG.uniform(20, 120), width=width, height=height)
        pg.gaze(erp, cam)
        pg.backproject_window(np.ones((height, width), bool), cam, hw)
    # The kernels are keyed on the panorama, dtype, mode and the number of tiles per call only; back-projection
    # also on its view buffer, padded to 2**17, 2**19, ... pixels (here all 2**17).
    assert views._uv_chunks._cache_size() - before_g <= len(tiles.TILES_PER_CALL)
    assert backprojection._backproject_tiles._cache_size() - before_b <= len(tiles.TILES_PER_CALL)
