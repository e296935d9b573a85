import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import panogeo as pg


def test_rotation_is_orthonormal_batched():
    yaw = jnp.linspace(-3, 3, 7)[:, None]
    pitch = jnp.linspace(-1.5, 1.5, 5)[None, :]
    r = pg.rotation_from_ypr(yaw, pitch, 0.3)
    chex.assert_shape(r, (7, 5, 3, 3))
    eye = jnp.einsum("...ij,...kj->...ik", r, r)
    np.testing.assert_allclose(eye, np.broadcast_to(np.eye(3), eye.shape), atol=1e-6)
    np.testing.assert_allclose(jnp.linalg.det(r), 1.0, atol=1e-5)


@pytest.mark.parametrize("direction", [(0, 1, 0), (0, -1, 0), (1, 2, 3), (0, 0, -1)])
def test_look_at_nan_free(direction):
    d = jnp.asarray(direction, jnp.float32)
    r = pg.rotation_look_at(d)
    np.testing.assert_allclose(r[:, 2], d / jnp.linalg.norm(d), atol=1e-6)
    g = jax.jacobian(lambda v: pg.rotation_look_at(v))(d)
    assert np.all(np.isfinite(g))


def test_ypr_round_trip():
    rng = np.random.default_rng(1)
    for yaw, pitch, roll in rng.uniform([-3, -1.4, -3], [3, 1.4, 3], size=(20, 3)):
        y2, p2, r2 = pg.ypr_from_rotation(pg.rotation_from_ypr(yaw, pitch, roll))
        np.testing.assert_allclose([y2, p2, r2], [yaw, pitch, roll], atol=1e-5)


def test_camera_from_degrees_defaults_and_square_pixels():
    cam = pg.Camera.from_degrees(10, 20, 0, 90, width=200, height=100)
    assert (cam.width, cam.height) == (200, 100)
    assert float(cam.fx) == pytest.approx(float(cam.fy), rel=1e-6)
    assert float(cam.fov_x) == pytest.approx(math.pi / 2)
    assert cam.batch_shape == ()


def test_camera_is_pytree_and_batches():
    cams = pg.Camera.from_degrees(np.array([0.0, 90, 180]), 0, 0, 60, width=32)
    assert cams.batch_shape == (3,)
    leaves = jax.tree.leaves(cams)
    assert len(leaves) == 5
    assert cams[1].batch_shape == ()
    stacked = pg.Camera.stack([cams[0], cams[2]])
    assert stacked.batch_shape == (2,)
    assert len(cams) == 3
    out = jax.jit(lambda c: c.rotation())(cams)
    chex.assert_shape(out, (3, 3, 3))


def test_project_inverts_pixel_rays():
    cam = pg.Camera.from_degrees(-150, 40, 15, 75, width=64, height=48)
    rays = cam.pixel_rays()
    xy, front, inside = cam.project(rays)
    grid = np.stack(np.meshgrid(np.arange(64), np.arange(48)), -1)
    np.testing.assert_allclose(xy, grid, atol=2e-3)
    assert bool(front.all()) and bool(inside.all())
    _, front_back, _ = cam.project(-rays)
    assert not bool(front_back.any())


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(fov_x=0), "fov_x"),
        (dict(fov_x=180), "fov_x"),
        (dict(fov_x=-5), "fov_x"),
        (dict(yaw=float("nan")), "yaw"),
        (dict(pitch=float("inf")), "pitch"),
        (dict(width=0), "width"),
        (dict(fov_y=200), "fov_y"),
    ],
)
def test_camera_bad_arguments(kwargs, match):
    args = dict(yaw=0.0, pitch=0.0, fov_x=90.0, width=16)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        pg.Camera.from_degrees(**args)


def test_intrinsics_matrix():
    cam = pg.Camera.from_degrees(0, 0, 0, 90, width=200, height=100)
    k = np.asarray(cam.intrinsics())
    np.testing.assert_allclose(k, [[100, 0, 99.5], [0, 100, 49.5], [0, 0, 1]], atol=1e-4)
    assert pg.Camera.from_degrees(np.zeros(3), 0, width=8).intrinsics().shape == (3, 3, 3)
