"""Dead kernel outputs donated to later calls: the same values, the memory reused, never while a caller can see it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import panogeo as pg
from panogeo import _donated, tiles, views

ERP = np.random.default_rng(5).integers(0, 255, (128, 256, 3)).astype(np.uint8)


@pytest.fixture
def pool(monkeypatch):
    """A fresh pool of dead buffers for the test (the process's one is shared by every test)."""
    fresh = _donated.DeadBuffers(1 << 30)
    monkeypatch.setattr(_donated, "DEAD", fresh)
    monkeypatch.setattr(views, "DEAD", fresh)
    monkeypatch.setattr(tiles, "DEAD", fresh)
    monkeypatch.setattr(tiles, "KEPT_DEAD_OUTPUT_BYTES", 1 << 30)
    return fresh


def _affine(x, scale, shift=1.0):
    return x * scale + shift


def test_a_dead_buffer_is_written_once_another_of_its_shape_is_dead_too(pool):
    kernel = _donated.DonatingKernel(_affine, static_argnames=("scale", "shift"))
    x = jnp.arange(4096.0).reshape(64, 64)
    first = kernel(x, scale=3.0)
    np.testing.assert_array_equal(np.asarray(first), np.arange(4096.0).reshape(64, 64) * 3 + 1)
    ptr = first.unsafe_buffer_pointer()
    pool.give(first)
    second = kernel(x, scale=3.0)  # the only dead buffer is the newest: left alone, XLA allocates
    assert not first.is_deleted() and second.unsafe_buffer_pointer() != ptr
    pool.give(second)
    third = kernel(x + 1, scale=3.0)
    assert first.is_deleted(), "the oldest dead buffer was not donated"
    assert third.unsafe_buffer_pointer() == ptr, "XLA did not write into the donated buffer"
    np.testing.assert_array_equal(np.asarray(third), (np.arange(4096.0).reshape(64, 64) + 1) * 3 + 1)
    assert not second.is_deleted() and pool.idle_bytes == second.nbytes


def test_the_newest_buffer_of_an_earlier_job_is_taken(pool):
    """Every job waits for its calls before it returns, so what it left is idle: the next job's first call writes there."""
    kernel = _donated.DonatingKernel(_affine, static_argnames=("scale", "shift"))
    x = jnp.ones((64, 64))
    kernel(x, scale=2.0)  # compiles both versions
    only = kernel(x, scale=2.0)
    ptr = only.unsafe_buffer_pointer()
    pool.give(only)
    assert kernel(x, scale=2.0).unsafe_buffer_pointer() != ptr and not only.is_deleted(), "the newest of this job was taken"
    pool.new_job()
    out = kernel(x + 1, scale=2.0)
    assert only.is_deleted() and out.unsafe_buffer_pointer() == ptr, "the buffer the earlier job left was not reused"
    np.testing.assert_array_equal(np.asarray(out), 5.0)


def test_other_shapes_dtypes_and_an_empty_budget_take_nothing(pool):
    kernel = _donated.DonatingKernel(_affine, static_argnames=("scale", "shift"))
    kernel(jnp.zeros((64, 64)), scale=2.0)  # the signature's first call compiles both versions and donates nothing
    pool.give(jnp.zeros((64, 64), jnp.float16), jnp.zeros((64, 64), jnp.float16), jnp.zeros((32, 64)), jnp.zeros((32, 64)))
    out = kernel(jnp.ones((64, 64)), scale=2.0)
    assert out.dtype == jnp.float32 and float(out[0, 0]) == 3.0 and pool.idle_bytes == 2 * 64 * 64 * 2 + 2 * 32 * 64 * 4
    pool.set_budget(0)
    pool.give(jnp.zeros((64, 64)), jnp.zeros((64, 64)))
    assert pool.idle_bytes == 0 and pool.take((64, 64), jnp.float32, frozenset(jax.devices()[:1])) is None


def test_a_numpy_view_of_a_given_buffer_keeps_its_pixels(pool):
    """Giving a buffer whose memory a caller still sees must not let a later call overwrite it."""
    kernel = _donated.DonatingKernel(_affine, static_argnames=("scale", "shift"))
    x = jnp.ones((256, 256))
    held = kernel(x, scale=5.0)
    seen = np.asarray(held)  # a zero-copy view on CPU
    pool.give(held, kernel(x, scale=5.0))
    later = kernel(x + 1, scale=5.0)  # the signature is known: held, the oldest, is taken and donated
    assert pool.idle_bytes == held.nbytes, "the kernel did not take a dead buffer"
    np.testing.assert_array_equal(seen, 6.0)
    np.testing.assert_array_equal(np.asarray(later), 11.0)
    with pytest.raises(TypeError, match="not static"):
        kernel(x, scale=1.0, y=x)


def test_a_donation_waits_for_the_calls_that_read_the_buffer():
    """What the views rely on when they give a map as soon as its sampling is dispatched: jax orders the two."""
    kernel = _donated.DonatingKernel(_affine, static_argnames=("scale", "shift"))
    read = jax.jit(lambda a: jnp.cumsum(jnp.sin(a) ** 2, axis=0))
    for k in range(5):
        buf = kernel(jnp.full((512, 4096), float(k)), scale=1.0)
        expected = read(jnp.full((512, 4096), float(k) + 1))
        pending = read(buf)  # dispatched, maybe not run yet
        written = kernel._into(buf, jnp.zeros((512, 4096)), scale=1.0, shift=-3.0)  # overwrite buf's memory
        np.testing.assert_allclose(np.asarray(pending), np.asarray(expected), rtol=1e-6)
        np.testing.assert_array_equal(np.asarray(written), -3.0)


@pytest.mark.parametrize("image", ["uint8", "float32"])
def test_multi_call_views_write_into_dead_outputs_and_keep_their_pixels(pool, image, monkeypatch):
    erp = ERP if image == "uint8" else ERP.astype(np.float32) / 255
    e_j = jax.device_put(erp)
    monkeypatch.setattr(views, "KEPT_VIEW_PIXELS", 0)  # every job computes its map and samples it

    def cams(yaw):
        # 3 views of 224x224: 12 chunks, two kernel calls of 8 chunks: a job assembled on the host.
        return pg.Camera.from_degrees(np.array([0.0, 120.0, 240.0]) + yaw, 10.0, 0.0, 80.0, width=224, height=224)

    yaws = (3.0, 17.0, 41.0, 3.0)
    monkeypatch.setattr(tiles, "KEPT_DEAD_OUTPUT_BYTES", 0)
    plain = [pg.gaze(e_j, cams(yaw)) for yaw in yaws]  # every call in memory XLA allocates
    monkeypatch.setattr(tiles, "KEPT_DEAD_OUTPUT_BYTES", 1 << 30)
    taken = []
    take = pool.take
    monkeypatch.setattr(pool, "take", lambda shape, *a: taken.append((shape, take(shape, *a))) or taken[-1][1])
    jobs = [pg.gaze(e_j, cams(yaw)) for yaw in yaws]
    reused = [shape for shape, buf in taken if buf is not None]
    assert (8, tiles.CHUNK) in reused, "no map was written into a dead map"
    assert (8, tiles.CHUNK, 3) in reused, "no sampling call was written into a dead output"
    for yaw, got, ref in zip(yaws, jobs, plain, strict=True):
        np.testing.assert_array_equal(got, ref)
        full = np.asarray(views._gaze(jnp.asarray(erp), cams(yaw), "bilinear"))  # one computation at full size
        # Vectorised and scalar float code may round the last bit apart: a grey level (uint8), 1e-4 (float).
        assert np.abs(got.astype(np.float64) - full.astype(np.float64)).max() <= (1 if image == "uint8" else 1e-4)
    np.testing.assert_array_equal(jobs[0], jobs[3])


def test_a_one_call_result_is_lent_and_its_memory_reused_only_once_dropped(pool):
    """A one-call job returns its kernel output itself; once the caller drops it, a later call writes into it."""
    erp = ERP.astype(np.float32) / 255
    e_j = jax.device_put(erp)

    def cam(yaw):
        return pg.Camera.from_degrees(yaw, 5.0, 0.0, 70.0, width=300, height=200)  # 4 chunks: one kernel call

    held = pg.gaze(e_j, cam(10.0))
    expected = held.copy()
    assert held.flags.writeable
    pointers = []
    for k in range(6):
        out = pg.gaze(e_j, cam(20.0 + k))
        pointers.append(out.__array_interface__["data"][0])
        full = np.asarray(views._gaze(jnp.asarray(erp), cam(20.0 + k), "bilinear"))  # one computation at full size
        assert np.abs(out - full).max() <= 1e-4
        del out  # dropped: its memory may serve a later call
    assert held.__array_interface__["data"][0] not in pointers, "a held result's memory was lent again"
    assert len(set(pointers)) < len(pointers), "no dropped result's memory served a later call"
    np.testing.assert_array_equal(held, expected)
    held[:] = 0  # the caller's own memory: writing it changes no later result
    np.testing.assert_array_equal(pg.gaze(e_j, cam(10.0)), expected)


def test_x64_mode_gets_its_own_executables(pool):
    """Host float64 arguments run as float32 unless x64 is on: the donating executable of one mode never serves the other."""
    kernel = _donated.DonatingKernel(_affine, static_argnames=("scale", "shift"))
    x = np.linspace(0, 1, 64 * 64).reshape(64, 64)  # float64 on the host
    for x64 in (False, True, False, True):
        with jax.enable_x64(x64):
            outs = [kernel(x, scale=3.0) for _ in range(3)]
            pool.give(*outs[:2])
            out = kernel(x, scale=3.0)  # donated into an output of this mode
            assert out.dtype == (jnp.float64 if x64 else jnp.float32)
            np.testing.assert_allclose(np.asarray(out), x * 3 + 1, rtol=1e-6)


@pytest.mark.parametrize("image", ["float32", "uint8"])
def test_a_large_job_is_one_call_whose_memory_serves_the_next_job(pool, image, monkeypatch):
    """A job of more than 3/4 of ``ONE_CALL_CHUNKS`` is one kernel call (not for the uint8 colour kernel, whose
    temporaries grow with the call); its result is the kernel output, and the next job writes into it once dropped."""
    monkeypatch.setattr(tiles, "ONE_CALL_CHUNKS", 16)  # 4 views of 256x256: 16 chunks
    monkeypatch.setattr(views, "KEPT_VIEW_PIXELS", 0)
    erp = ERP if image == "uint8" else ERP.astype(np.float32) / 255
    e_j = jax.device_put(erp)

    def cams(yaw):
        return pg.Camera.from_degrees(np.array([0.0, 90.0, 180.0, 270.0]) + yaw, 10.0, 0.0, 90.0, width=256, height=256)

    calls = []
    uv_chunks = views._uv_chunks
    monkeypatch.setattr(views, "_uv_chunks", lambda p, o, **k: calls.append(len(p)) or uv_chunks(p, o, **k))
    monkeypatch.setattr(tiles, "ONE_CALL_CHUNKS", 0)
    several = [pg.gaze(e_j, cams(yaw)) for yaw in (5.0, 35.0)]
    assert calls == [8, 8, 8, 8]
    monkeypatch.setattr(tiles, "ONE_CALL_CHUNKS", 16)
    calls.clear()
    first = pg.gaze(e_j, cams(5.0))
    np.testing.assert_array_equal(first, several[0])
    ptr = first.__array_interface__["data"][0]
    if image == "uint8":
        assert calls == [8, 8]
        return
    assert calls == [16]
    assert first.base is not None and first.flags.writeable, "not the kernel output itself"
    full = np.asarray(views._gaze(jnp.asarray(erp), cams(5.0), "bilinear"))  # one computation at full size
    assert np.abs(first - full).max() <= 1e-4
    del first
    second = pg.gaze(e_j, cams(35.0))
    np.testing.assert_array_equal(second, several[1])
    assert second.__array_interface__["data"][0] == ptr, "the dropped result's memory did not serve the next job"
    held = second
    third = pg.gaze(e_j, cams(5.0))
    assert third.__array_interface__["data"][0] != ptr, "a held result's memory was written"
    np.testing.assert_array_equal(held, several[1])
    np.testing.assert_array_equal(third, several[0])


def test_a_kept_map_is_read_in_place():
    """``gaze_coordinates`` returns memory jax shares instead of copying, so ``remap`` of it reads the map where it is."""
    cams = pg.Camera.from_degrees(np.array([0.0, 180.0]), 10.0, 0.0, 90.0, width=400, height=200)  # maps of 320 KB: malloc would give 16-byte alignment
    u, v = pg.gaze_coordinates(cams, (128, 256))
    for a in (u, v):
        assert a.flags.c_contiguous and a.dtype == np.float32
        assert jax.device_put(a).unsafe_buffer_pointer() == a.ctypes.data
    erp = ERP.astype(np.float32) / 255
    np.testing.assert_array_equal(pg.remap(erp, u, v), pg.gaze(erp, cams))


@pytest.mark.parametrize("image", ["uint8", "float32"])
def test_e2c_and_c2e_results_are_lent_and_their_memory_serves_the_next_call(pool, image, monkeypatch):
    """``e2c`` / ``c2e`` return their kernel output itself; once dropped it waits in the pool and the next call writes into it."""
    erp = ERP if image == "uint8" else ERP.astype(np.float32) / 255
    cube = pg.e2c(erp, face_w=48, cube_format="horizon")
    held = pg.c2e(cube, (128, 256), cube_format="horizon")
    expected_cube, expected_erp = cube.copy(), held.copy()
    for _ in range(3):
        c = pg.e2c(erp, face_w=48, cube_format="horizon")
        e = pg.c2e(c, (128, 256), cube_format="horizon")
        np.testing.assert_array_equal(c, expected_cube)
        np.testing.assert_array_equal(e, expected_erp)
        ptrs = (c.__array_interface__["data"][0], e.__array_interface__["data"][0])
        idle = pool.idle_bytes
        del c, e
        assert pool.idle_bytes == idle + expected_cube.nbytes + expected_erp.nbytes, "a dropped result did not come back to the pool"
        c = pg.e2c(erp, face_w=48, cube_format="horizon")
        e = pg.c2e(c, (128, 256), cube_format="horizon")
        assert (c.__array_interface__["data"][0], e.__array_interface__["data"][0]) == ptrs, "the next call did not write into it"
        np.testing.assert_array_equal(c, expected_cube)
        np.testing.assert_array_equal(e, expected_erp)
        del c, e
    assert held.__array_interface__["data"][0] not in ptrs and cube.__array_interface__["data"][0] not in ptrs
    np.testing.assert_array_equal(cube, expected_cube)
    np.testing.assert_array_equal(held, expected_erp)
    monkeypatch.setattr(tiles, "KEPT_DEAD_OUTPUT_BYTES", 0)  # the user's budget holds for e2c and c2e too
    for name, call in (("e2c", lambda: pg.e2c(erp, face_w=48, cube_format="horizon")), ("c2e", lambda: pg.c2e(cube, (128, 256), cube_format="horizon"))):
        pool.set_budget(1 << 30)
        out = call()
        del out
        assert pool.idle_bytes == 0, f"{name} kept a dropped result under a budget of 0"
