"""Recycled result memory: a dropped job result's memory serves the next job, never while a view of it is alive."""

import gc

import numpy as np
import pytest

import panogeo as pg
from panogeo import _recycled, tiles

ERP = np.random.default_rng(3).integers(0, 255, (128, 256, 3)).astype(np.uint8)


@pytest.fixture
def small_results(monkeypatch):
    """Recycle results of any size (the library recycles only results of 32 MB or more), with a fresh pool."""
    monkeypatch.setattr(_recycled, "MIN_BYTES", 0)
    monkeypatch.setattr(tiles, "_results", _recycled.RecycledResults(tiles.KEPT_RESULT_BYTES))


def _cams(yaw):
    # 3 views of 224x224: 4 chunks each, 12 in all: two kernel calls (8 + 8), so the result is assembled on the host.
    return pg.Camera.from_degrees(np.array([0.0, 120.0, 240.0]) + yaw, 10.0, 0.0, 80.0, width=224, height=224)


def _expected(yaw):
    return np.asarray(pg.gaze(ERP, _cams(yaw))).copy()


def test_pool_reuses_memory_only_after_every_view_is_gone():
    pool = _recycled.RecycledResults(1 << 30)
    a = pool.empty((_recycled.MIN_BYTES // 4,), np.float32)
    ptr = a.ctypes.data
    assert a.flags.writeable and a.flags.c_contiguous and a.dtype == np.float32
    views = [a[10:20], a.reshape(-1, 4)[3], np.lib.stride_tricks.as_strided(a, (5,), (8,))]
    del a
    others = []  # kept alive, so that only the first array's memory can come back
    while views:
        gc.collect()
        others.append(pool.empty((_recycled.MIN_BYTES // 4,), np.float32))
        assert others[-1].ctypes.data != ptr, "memory was lent again while a view of it was alive"
        views.pop()
    c = pool.empty((_recycled.MIN_BYTES // 2,), np.int16)  # same bytes, another dtype and shape
    assert c.ctypes.data == ptr and c.shape == (_recycled.MIN_BYTES // 2,)


def test_budget_bounds_the_idle_memory_and_zero_reuses_nothing():
    n = _recycled.MIN_BYTES
    pool = _recycled.RecycledResults(n)
    a, b = pool.empty((n,), np.uint8), pool.empty((n,), np.uint8)
    del a, b
    assert pool.idle_bytes() == n  # two came back, one fits
    pool.set_budget(0)
    assert pool.idle_bytes() == 0
    c = pool.empty((n,), np.uint8)
    del c
    assert pool.idle_bytes() == 0
    small = _recycled.RecycledResults(1 << 30)
    s = small.empty((16,), np.uint8)
    del s
    assert small.idle_bytes() == 0  # under MIN_BYTES: plain np.empty


def test_gaze_results_reuse_a_dropped_result_with_correct_pixels(small_results):
    first = pg.gaze(ERP, _cams(0.0))
    ptr = first.ctypes.data
    del first
    second = pg.gaze(ERP, _cams(7.0))
    assert second.ctypes.data == ptr  # the dropped result's memory
    np.testing.assert_array_equal(second, _expected(7.0))
    second[0, 0, 0] = 0  # the caller's own, writable array
    kept_view = second[1]
    want = _expected(7.0)[1]
    del second
    third = pg.gaze(ERP, _cams(-30.0))
    assert third.ctypes.data != ptr  # a view of the second result is alive: its memory is not lent
    np.testing.assert_array_equal(kept_view, want)
    np.testing.assert_array_equal(third, _expected(-30.0))


def test_no_reuse_with_a_zero_budget(small_results, monkeypatch):
    monkeypatch.setattr(tiles, "KEPT_RESULT_BYTES", 0)
    first = pg.gaze(ERP, _cams(0.0))
    del first
    assert tiles._results.idle_bytes() == 0
    second = pg.gaze(ERP, _cams(7.0))
    np.testing.assert_array_equal(second, _expected(7.0))
    assert tiles._results.idle_bytes() == 0
