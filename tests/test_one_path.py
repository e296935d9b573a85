"""One path: every view operation gives the same pixels and the same type eagerly, under jit, vmap and grad, and keeps nothing."""

import gc
import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import panogeo as pg

HW = (128, 256)


def smooth_panorama(hw=HW, channels=3) -> np.ndarray:
    """A smooth panorama: low-frequency functions of the direction (continuous across the seam and the poles), in [0, 1]."""
    d = np.asarray(pg.lonlat_to_vec(*pg.erp_grid_lonlat(hw)))
    return np.stack([0.5 + 0.4 * np.sin(2 * d[..., 0] + c) * np.cos(d[..., 1] - c) for c in range(channels)], -1).astype(np.float32)


# Views straddling the seam (yaw 180), over both poles, rolled, wide and narrow; two sizes: under one run of
# pixels (eagerly a run per view) and over it (runs laid end to end over the job, a run reaching into the next view).
CAMERAS = [pg.Camera.from_degrees(np.array([179.0, -175.0, 60.0, 0.0]), np.array([5.0, 87.0, -88.0, 20.0]),
                                  np.array([0.0, 15.0, -30.0, 5.0]), np.array([100.0, 80.0, 120.0, 40.0]), width=w, height=h)
           for w, h in ((90, 70), (150, 120))]


def _close(a, b, dtype):
    a, b = np.asarray(a), np.asarray(b)
    if dtype == np.uint8:
        diff = np.abs(a.astype(int) - b.astype(int))
        assert diff.max() <= 1 and (diff > 0).mean() <= 1e-5, (diff.max(), (diff > 0).mean())
    else:
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)


@pytest.mark.parametrize("cam", CAMERAS, ids=["run-per-view", "runs-over-the-job"])
@pytest.mark.parametrize("dtype", [np.float32, np.uint8])
def test_gaze_is_the_same_eager_jitted_and_vmapped(cam, dtype):
    erp = smooth_panorama()
    erp = (erp * 255).round().astype(np.uint8) if dtype == np.uint8 else erp
    eager = pg.gaze(erp, cam)
    jitted = jax.jit(pg.gaze)(erp, cam)
    mapped = jax.vmap(lambda c: pg.gaze(erp, c))(cam)
    for out in (eager, jitted, mapped):
        assert isinstance(out, jax.Array) and out.dtype == dtype and out.shape == (4, cam.height, cam.width, 3)
    _close(eager, jitted, dtype)
    _close(eager, mapped, dtype)


@pytest.mark.parametrize("cam", CAMERAS, ids=["run-per-view", "runs-over-the-job"])
def test_a_views_pixels_do_not_depend_on_its_place_in_the_job(cam):
    erp = smooth_panorama()
    together = np.asarray(pg.gaze(erp, cam))
    for i in range(cam.batch_shape[0]):
        alone = pg.gaze(erp, jax.tree_util.tree_map(lambda a: a[i], cam))
        np.testing.assert_array_equal(np.asarray(alone), together[i])


@pytest.mark.parametrize("cam", CAMERAS, ids=["run-per-view", "runs-over-the-job"])
def test_maps_remap_and_samplers_are_the_same_eager_and_jitted(cam):
    erp = smooth_panorama()
    u, v = pg.gaze_coordinates(cam, HW)
    uj, vj = jax.jit(pg.gaze_coordinates, static_argnums=1)(cam, HW)
    assert all(isinstance(a, jax.Array) for a in (u, v, uj, vj))
    # Near a pole a column coordinate moves fast with the ray: an ulp of the ray is a few thousandths of a pixel.
    np.testing.assert_allclose(u, uj, atol=5e-3)
    np.testing.assert_allclose(v, vj, atol=1e-4)
    np.testing.assert_array_equal(pg.remap(erp, u, v), pg.gaze(erp, cam))
    _close(jax.jit(pg.remap)(erp, uj, vj), pg.gaze(erp, cam), np.float32)
    _close(pg.ViewSampler(cam, HW)(erp), pg.gaze(erp, cam), np.float32)


def test_cubemaps_and_rotation_are_the_same_eager_and_jitted():
    erp = smooth_panorama()
    for fmt in ("dice", "horizon"):
        cube = pg.e2c(erp, 32, cube_format=fmt)
        assert isinstance(cube, jax.Array)
        _close(cube, jax.jit(lambda e, fmt=fmt: pg.e2c(e, 32, cube_format=fmt))(erp), np.float32)
        back = pg.c2e(cube, HW, cube_format=fmt)
        assert isinstance(back, jax.Array)
        _close(back, jax.jit(lambda c, fmt=fmt: pg.c2e(c, HW, cube_format=fmt))(cube), np.float32)
    # vmap over a batch of cubemaps, and the gradient w.r.t. the faces (c2e is linear in them: its
    # vector-Jacobian product of a one-hot cotangent is the pixel's blend weights, summing to 1).
    faces = pg.faces_from_format(pg.e2c(erp, 32, cube_format="dice"), cube_format="dice")
    batch = jnp.stack([faces, 1 - faces])
    mapped = jax.vmap(lambda f: pg.c2e(list(f), HW, cube_format="list"))(batch)
    _close(mapped[1], pg.c2e(list(1 - faces), HW, cube_format="list"), np.float32)
    grad = jax.grad(lambda f: pg.c2e(list(f), HW, cube_format="list")[40, 100, 1])(faces)
    assert abs(float(grad.sum()) - 1.0) < 1e-5 and int((grad != 0).sum()) <= 4 and float(grad.min()) >= 0
    rot = pg.rotate_erp(erp, 0.3, 0.2, 0.1)
    assert isinstance(rot, jax.Array)
    _close(rot, jax.jit(pg.rotate_erp)(erp, 0.3, 0.2, 0.1), np.float32)


def test_backprojection_is_the_same_eager_jitted_and_vmapped():
    cam = CAMERAS[0]
    masks = np.zeros((4, cam.height, cam.width), bool)
    masks[:, 10:50, 20:70] = True
    values, valid = pg.backproject(masks, cam, HW)
    assert isinstance(values, jax.Array) and isinstance(valid, jax.Array)
    jv, jm = jax.jit(pg.backproject, static_argnums=2)(masks, cam, HW)
    mv, mm = jax.vmap(lambda m, c: pg.backproject(m, c, HW))(masks, cam.broadcast())
    for a, b in ((values, jv), (valid, jm), (values, mv), (valid, mm)):
        np.testing.assert_array_equal(a, b)
    win = pg.backproject_window(masks[0], cam[0], HW)
    assert isinstance(win.values, jax.Array)
    np.testing.assert_array_equal(win.to_full()[0], values[0])


def test_the_grad_of_a_jitted_view_equals_the_eager_grad():
    erp = smooth_panorama()

    def loss(angles):
        cam = pg.Camera.from_radians(angles[0], angles[1], angles[2], angles[3], width=48, height=40)
        return jnp.mean(pg.gaze(erp, cam) ** 2)

    x = jnp.array([3.1, 0.4, 0.1, 1.2])  # looking across the seam
    eager = jax.grad(loss)(x)
    jitted = jax.jit(jax.grad(loss))(x)
    np.testing.assert_allclose(eager, jitted, rtol=1e-5, atol=1e-7)
    assert np.all(np.isfinite(eager)) and np.abs(eager).max() > 0


def test_threads_get_the_serial_results():
    erp = jax.device_put(smooth_panorama())
    cams = [pg.Camera.from_degrees(30.0 * k, 10.0 * (k % 5) - 20, 0.0, 90.0, width=140, height=120 + k) for k in range(8)]
    serial = [np.asarray(pg.gaze(erp, c)) for c in cams]
    got = [None] * len(cams)

    def work(k):
        for _ in range(3):
            got[k] = np.asarray(pg.gaze(erp, cams[k]))

    threads = [threading.Thread(target=work, args=(k,)) for k in range(len(cams))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for a, b in zip(got, serial, strict=True):
        np.testing.assert_array_equal(a, b)


def test_dropped_results_give_their_memory_back():
    """After a job whose results were dropped, JAX holds no array beyond the caller's own."""
    erp = jax.device_put(smooth_panorama())
    cams = pg.Camera.from_degrees(np.linspace(-180, 180, 16, endpoint=False), 10.0, 0.0, 90.0, width=256, height=256)
    pg.gaze(erp, cams)  # compile first: the call below is a warm one
    gc.collect()
    before = {id(a) for a in jax.live_arrays()}
    views = pg.gaze(erp, cams)
    assert views.shape == (16, 256, 256, 3)
    sampler = pg.ViewSampler(cams, HW)
    sampler(erp)
    cube = pg.e2c(erp, 64)
    del views, sampler, cube
    gc.collect()
    assert {id(a) for a in jax.live_arrays()} <= before


@pytest.mark.parametrize("size", [(256, 200), (37, 29), (61, 67)], ids=["whole-steps", "one-step", "padded-steps"])
def test_a_view_sampler_writes_into_a_donated_result(size):
    """``out=`` gives the previous result's buffer to the next: the same pixels as gaze, no new result, the old one deleted."""
    w, h = size
    cam = pg.Camera.from_degrees(np.array([179.0, 60.0, -120.0]), np.array([5.0, 87.0, -40.0]), 0.0, 70.0, width=w, height=h)
    erp = smooth_panorama()
    sampler = pg.ViewSampler(cam, HW)
    first = sampler(erp)
    np.testing.assert_array_equal(np.asarray(first), np.asarray(pg.gaze(erp, cam)))
    where = first.unsafe_buffer_pointer()
    before = len(jax.live_arrays())
    second = sampler(1.0 - erp, out=first)
    assert first.is_deleted() and second.unsafe_buffer_pointer() == where and len(jax.live_arrays()) <= before
    _close(second, pg.gaze(1.0 - erp, cam), np.float32)
    with pytest.raises(ValueError, match="already donated"):
        sampler(erp, out=first)
    for bad in (np.zeros(second.shape, np.float32), jnp.zeros(second.shape[:-1], jnp.float32), jnp.zeros(second.shape, jnp.float16)):
        with pytest.raises(ValueError, match="out must be"):
            sampler(erp, out=bad)
