"""What panogeo keeps between calls is reported by store and let go on request, without touching what callers hold."""

import gc
import weakref

import jax
import numpy as np

import panogeo as pg
from panogeo import _donated

ERP = np.random.default_rng(11).random((128, 256, 3)).astype(np.float32)


def _cams(yaw):
    # 3 views of 224x224: 12 chunks, two kernel calls of 8: the calls' outputs are given to the pool once copied.
    return pg.Camera.from_degrees(np.array([0.0, 120.0, 240.0]) + yaw, 10.0, 0.0, 80.0, width=224, height=224)


def test_release_drops_every_store_and_the_next_calls_see_the_same_pixels():
    pg.release_kept_memory()
    e_j = jax.device_put(ERP)
    first = [pg.gaze(e_j, _cams(5.0)) for _ in range(3)]  # the second sighting keeps the sampler
    cube = pg.e2c(ERP, face_w=32)
    kept = pg.kept_bytes()
    assert kept["view_samplers"] > 0 and kept["dead_buffers"] > 0 and kept["padded_panoramas"] > 0, kept
    pooled = [weakref.ref(a) for a in _donated.DEAD._idle.values()]
    held = pg.gaze(e_j, _cams(5.0))  # a result the caller holds
    expected = held.copy()

    before = pg.kept_bytes()
    assert pg.release_kept_memory() == sum(before.values())
    assert pg.kept_bytes() == {"view_samplers": 0, "dead_buffers": 0, "recycled_results": 0, "padded_panoramas": 0}
    gc.collect()
    assert pooled and all(r() is None or r().is_deleted() for r in pooled), "a released buffer is still referenced"
    np.testing.assert_array_equal(held, expected)  # the caller's result is untouched
    for view in first:
        np.testing.assert_array_equal(view, expected)
    np.testing.assert_array_equal(pg.gaze(e_j, _cams(5.0)), expected)
    np.testing.assert_array_equal(pg.e2c(ERP, face_w=32), cube)
