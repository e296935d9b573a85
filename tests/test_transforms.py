"""Every kernel under jit, vmap and grad (dm_pix's TestJit / TestVmap pattern).

Each kernel is written as a function of arrays only (cameras are built
inside from their angles), with a small example input. ``jit`` must give the
eager result, ``vmap`` over a batch the stacked per-item results, and
``grad`` finite gradients that match finite differences (float64).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import panogeo as pg

HW = (16, 32)


def _smooth_erp(hw=HW, channels=None):
    lon, lat = pg.erp_grid_lonlat(hw)
    base = jnp.sin(2 * lon) * jnp.cos(lat) + 0.5 * jnp.sin(lat)
    return base if channels is None else jnp.stack([base * (k + 1) for k in range(channels)], -1)


def _cam(yaw, width=6, height=5):
    return pg.Camera.from_radians(yaw, 0.2, 0.1, 1.2, width=width, height=height)


def _view():
    yy, xx = np.mgrid[0:5, 0:6]
    return jnp.asarray(np.cos(xx / 3.0) + np.sin(yy / 2.0), jnp.float32)


def _faces():
    f = np.linspace(0, 1, 6 * 4 * 4, dtype=np.float32).reshape(6, 4, 4)
    return jnp.asarray(np.sin(3 * f) + f)


# name -> (fn(x, yaw), x, differentiable in x, differentiable in yaw)
KERNELS = {
    "gaze": (lambda x, yaw: pg.gaze(x, _cam(yaw)), _smooth_erp(), True, True),
    "gaze_coordinates": (lambda x, yaw: jnp.stack(pg.gaze_coordinates(_cam(yaw), HW)) + 0 * x.sum(), _smooth_erp(), False, True),
    "remap": (lambda x, yaw: pg.remap(x, *pg.gaze_coordinates(_cam(yaw), HW)), _smooth_erp(), True, True),
    "sample_erp": (lambda x, yaw: pg.sample_erp(x, yaw + jnp.linspace(-1, 1, 7), jnp.linspace(-0.5, 0.6, 7)), _smooth_erp(), True, True),
    "backproject": (lambda x, yaw: pg.backproject(x, _cam(yaw), HW, mode="bilinear")[0], _view(), True, True),
    "rotate_erp": (lambda x, yaw: pg.rotate_erp(x, yaw, 0.3, -0.2), _smooth_erp(), True, True),
    "e2c": (lambda x, yaw: pg.e2c(pg.rotate_erp(x, yaw), 4, cube_format="horizon"), _smooth_erp(), True, True),
    "c2e": (lambda x, yaw: pg.rotate_erp(pg.c2e(x, HW, cube_format="list"), yaw), _faces(), True, True),
    "crop_region": (lambda x, yaw: pg.crop_region(pg.rotate_erp(x, yaw), pg.Grid().cell(6), (4, 6)), _smooth_erp(), True, True),
}
NAMES = sorted(KERNELS)


def _c2e_input(x):
    return list(x) if x.ndim == 3 and x.shape[0] == 6 else x


def _call(name, x, yaw):
    fn = KERNELS[name][0]
    return fn(_c2e_input(x) if name == "c2e" else x, yaw)


@pytest.mark.parametrize("name", NAMES)
def test_jit(name):
    x, yaw = KERNELS[name][1], 0.4
    eager = np.asarray(_call(name, x, yaw))
    jitted = np.asarray(jax.jit(lambda a, y: _call(name, a, y))(x, yaw))
    np.testing.assert_allclose(jitted, eager, atol=2e-5)


@pytest.mark.parametrize("name", NAMES)
def test_vmap_over_angles(name):
    x, yaws = KERNELS[name][1], jnp.array([-2.5, 0.4, 3.0])
    mapped = np.asarray(jax.vmap(lambda y: _call(name, x, y))(yaws))
    looped = np.stack([np.asarray(_call(name, x, float(y))) for y in yaws])
    np.testing.assert_allclose(mapped, looped, atol=2e-5)


@pytest.mark.parametrize("name", NAMES)
def test_vmap_over_images(name):
    x = KERNELS[name][1]
    batch = jnp.stack([x, 2 * x - 0.3])
    mapped = np.asarray(jax.vmap(lambda a: _call(name, a, 0.4))(batch))
    looped = np.stack([np.asarray(_call(name, a, 0.4)) for a in batch])
    np.testing.assert_allclose(mapped, looped, atol=2e-5)


@pytest.mark.parametrize("name", NAMES)
def test_grad(name):
    _, x, in_x, in_yaw = KERNELS[name]
    weights = jnp.cos(jnp.arange(np.asarray(_call(name, x, 0.4)).size, dtype=jnp.float32))

    def loss(a, y):
        return jnp.sum(weights.reshape(np.shape(_call(name, x, 0.4))) * _call(name, a, y))

    g_x, g_yaw = jax.grad(loss, argnums=(0, 1))(x, 0.4)
    assert np.all(np.isfinite(np.asarray(g_x))) and np.isfinite(float(g_yaw))
    if in_x:
        assert np.abs(np.asarray(g_x)).max() > 0
    if in_yaw:
        assert abs(float(g_yaw)) > 0
    with jax.enable_x64(True):
        x64 = jnp.asarray(x, jnp.float64)
        w64 = jnp.asarray(weights, jnp.float64).reshape(np.shape(_call(name, x, 0.4)))
        if in_x:
            check_grads(lambda a: jnp.sum(w64 * _call(name, a, 0.4)), (x64,), order=1, modes=["rev"], atol=1e-3, rtol=1e-3, eps=1e-4)
        if in_yaw:
            # Bilinear sampling is piecewise linear: small steps, loose tolerance.
            check_grads(lambda y: jnp.sum(w64 * _call(name, x64, y)), (jnp.float64(0.4),), order=1, modes=["rev"], atol=5e-2, rtol=5e-2, eps=1e-5)


def test_every_kernel_is_in_the_table():
    kernels = {"gaze", "gaze_coordinates", "remap", "sample_erp", "backproject", "rotate_erp", "e2c", "c2e", "crop_region"}
    assert kernels == set(KERNELS)
    assert math.isfinite(float(np.asarray(_call("gaze", _smooth_erp(), 0.0)).sum()))
