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
    assert isinstance(tiled, jax.Array) and tiled.shape == (2,) + hw
    traced = jax.jit(pg.gaze, static_argnames="mode")  # whole rows at the camera's size
    np.testing.assert_array_equal(tiled, traced(erp, cams, mode="nearest"))
    rgb = RNG.integers(0, 255, ERP_HW + (3,)).astype(np.uint8)
    diff = np.abs(np.asarray(pg.gaze(rgb, cams, mode="bilinear")).astype(int) - np.asarray(traced(rgb, cams, mode="bilinear")).astype(int))
    # Float rounding may differ in the last bit between vectorised and scalar code: at most one grey level, rarely.
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-3


@pytest.mark.parametrize("hw", SIZES[:4])
def test_tiled_backprojection_equals_every_pixel(hw):
    cam = pg.Camera.from_degrees(RNG.uniform(-180, 180), RNG.uniform(-85, 85), RNG.uniform(-30, 30), 80.0, width=hw[1], height=hw[0])
    mask = RNG.random(hw) > 0.5
    vals, valid = pg.backproject(mask, cam, ERP_HW)
    assert isinstance(vals, jax.Array)
    full_vals, full_valid = pg.backproject(mask, cam, ERP_HW, window="full")
    np.testing.assert_array_equal(vals, np.asarray(full_vals))
    np.testing.assert_array_equal(valid, np.asarray(full_valid))


def test_compiles_are_bounded_by_the_call_sizes():
    """New view and window sizes reuse the compiled tile kernels: at most one compile per call size."""
    erp = RNG.integers(0, 255, (64, 128, 3)).astype(np.uint8)
    hw = (64, 128)
    before_g = views._view_runs._cache_size()
    before_b = backprojection._backproject_tiles._cache_size()
    for k in range(14):
        width, height = int(RNG.integers(8, 300)), int(RNG.integers(8, 300))
        cam = pg.Camera.from_degrees(RNG.uniform(-180, 180), RNG.uniform(-80, 80), 0.0, RNG.uniform(20, 120), width=width, height=height)
        pg.gaze(erp, cam)
        pg.backproject_window(np.ones((height, width), bool), cam, hw)
    # The views' kernel is keyed on the panorama, dtype, mode and its rounded number of calls (views under
    # one run take whole rows at their own size: 8..127 px here are few); back-projection on the number of
    # tiles per call and its view buffer, padded to 2**17, 2**19, ... pixels (here all 2**17).
    assert views._view_runs._cache_size() - before_g <= 8
    assert backprojection._backproject_tiles._cache_size() - before_b <= len(tiles.TILES_PER_CALL)


def test_shared_bilinear_taps_read_the_pixels_of_each_tap():
    """The seam and pole tests shared by the four taps give each tap's own pixel (rows -1..H, columns -1..W)."""
    from panogeo import sampling

    for h in (4, 6, 50):
        w = 2 * h
        v0, u0 = (jax.numpy.asarray(a.ravel()) for a in np.meshgrid(np.arange(-1, h), np.arange(-1, w), indexing="ij"))
        shared = sampling._erp_bilinear_taps(v0, u0, h, w)
        each = [sampling._erp_flat_index(v0 + dr, u0 + dc, h, w) for dr in (0, 1) for dc in (0, 1)]
        for a, b in zip(shared, each, strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("mode", ["nearest", "bilinear"])
def test_cubemaps_with_kept_maps_equal_the_kernels_at_full_size(mode):
    """e2c gives the face views' pixels; CubemapSampler's kept map the one-kernel pixels of c2e."""
    from panogeo import cubemap

    erp = RNG.integers(0, 255, ERP_HW + (3,)).astype(np.uint8)
    faces = pg.e2c(erp, 40, mode=mode, cube_format="list")
    np.testing.assert_array_equal(np.stack([np.asarray(f) for f in faces]), pg.gaze(erp, pg.face_cameras(40), mode=mode))
    cube = np.stack([np.asarray(f) for f in faces])
    kept = np.asarray(pg.CubemapSampler(40, ERP_HW, mode=mode, cube_format="list")(list(cube)))
    full = np.asarray(pg.c2e(list(cube), ERP_HW, mode=mode, cube_format="list"))
    np.testing.assert_array_equal(kept, full)
    assert np.array_equal(full, np.asarray(cubemap._c2e(jax.numpy.asarray(cube), ERP_HW, mode, "centers")))
