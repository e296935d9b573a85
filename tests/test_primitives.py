"""The primitives of panogeo.conventions: one formula each, the same values in numpy (host) and jax."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import panogeo as pg
from panogeo import conventions as C

RNG = np.random.default_rng(0)
LON = RNG.uniform(-math.pi, math.pi, 50)
LAT = RNG.uniform(-math.pi / 2, math.pi / 2, 50)
YPR = RNG.uniform([-3, -1.5, -3], [3, 1.5, 3], (50, 3))

# name -> (primitive, numpy arguments)
CASES = {
    "lonlat_to_vec": (C.lonlat_to_vec, (LON, LAT)),
    "vec_to_lonlat": (C.vec_to_lonlat, (C.lonlat_to_vec(LON, LAT) * 2.5,)),
    "rotation_from_ypr": (C.rotation_from_ypr, tuple(YPR.T)),
    "world_to_camera": (C.world_to_camera, (C.rotation_from_ypr(*YPR.T), C.lonlat_to_vec(LON, LAT))),
    "camera_to_world": (C.camera_to_world, (C.rotation_from_ypr(*YPR.T), C.lonlat_to_vec(LON, LAT))),
    "focal_from_fov": (lambda f: C.focal_from_fov(f, 640), (RNG.uniform(0.1, 3.0, 50),)),
    "matching_fov": (lambda f: C.matching_fov(f, 640, 480), (RNG.uniform(0.1, 3.0, 50),)),
    "unproject": (lambda x, y: C.unproject(x, y, 300.0, 310.0, 319.5, 239.5), (RNG.uniform(0, 640, 50), RNG.uniform(0, 480, 50))),
    "project": (lambda v: C.project(v, 300.0, 310.0, 319.5, 239.5), (C.lonlat_to_vec(LON, LAT),)),
    "lon_to_u": (lambda lon: C.lon_to_u(lon, 2048), (LON,)),
    "v_to_lat": (lambda v: C.v_to_lat(v, 1024), (RNG.uniform(-0.5, 1023.5, 50),)),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_numpy_on_the_host_and_jax_on_jax_arrays(name):
    fn, args = CASES[name]
    host = fn(*args)
    dev = fn(*(jnp.asarray(a, jnp.float32) for a in args))
    host_leaves, dev_leaves = jax.tree.leaves(host), jax.tree.leaves(dev)
    assert all(isinstance(h, (np.ndarray, np.floating, np.bool_)) and not isinstance(h, jax.Array) for h in host_leaves)
    assert all(np.asarray(h).dtype in (np.float64, np.bool_) for h in host_leaves)
    assert all(isinstance(d, jax.Array) for d in dev_leaves)
    for h, d in zip(host_leaves, dev_leaves, strict=True):
        if np.asarray(h).dtype == np.bool_:
            np.testing.assert_array_equal(d, h)
        else:
            np.testing.assert_allclose(np.asarray(d, np.float64), h, rtol=2e-5, atol=2e-4)


def test_sphere_formula_is_separable():
    # The identity the back-projection kernel relies on.
    sep = np.cos(LAT)[:, None] * C.lonlat_to_vec(LON, 0.0) + np.sin(LAT)[:, None] * np.asarray(C.NORTH)
    np.testing.assert_allclose(sep, C.lonlat_to_vec(LON, LAT), atol=1e-15)


def test_project_inverts_unproject_and_the_pixel_area():
    x, y = RNG.uniform(-0.5, 63.5, 40), RNG.uniform(-0.5, 47.5, 40)
    tx, ty = C.unproject(x, y, 50.0, 52.0, 31.5, 23.5)
    x2, y2, front = C.project(np.stack([tx, ty, np.ones_like(tx)], -1) * 3.0, 50.0, 52.0, 31.5, 23.5)
    np.testing.assert_allclose(x2, x, atol=1e-12)
    np.testing.assert_allclose(y2, y, atol=1e-12)
    assert front.all()
    _, _, behind = C.project(-np.stack([tx, ty, np.ones_like(tx)], -1), 50.0, 52.0, 31.5, 23.5)
    assert not behind.any()
    # The pixel area is [-0.5, size - 0.5): both edges of pixel 0 and pixel size - 1.
    assert C.in_pixel_area(np.array([-0.5, 63.4999, 63.5, -0.50001]), 64).tolist() == [True, True, False, False]


def test_square_pixels_and_centres():
    fov_y = C.matching_fov(math.radians(90), 640, 360)
    assert float(C.focal_from_fov(math.radians(90), 640)) == pytest.approx(float(C.focal_from_fov(fov_y, 360)), rel=1e-12)
    cam = pg.Camera.from_degrees(20.0, -10.0, 5.0, 70.0, width=64, height=48)
    assert pg.image_center((48, 64)) == (cam.cx, cam.cy) == (31.5, 23.5)
    # The optical axis projects onto the image centre.
    xy, _, inside = cam.project(np.asarray(cam.rotation())[:, 2])
    np.testing.assert_allclose(xy, pg.image_center((48, 64)), atol=1e-9)
    assert bool(inside)


def test_erp_pixels_per_radian():
    w = 2048
    assert C.erp_pixels_per_radian(w) * 2 * math.pi == pytest.approx(w)
    assert C.lon_to_u(0.75, w) - C.lon_to_u(-0.25, w) == pytest.approx(C.erp_pixels_per_radian(w))
    # Rows share the columns' angular resolution.
    assert C.lat_to_v(-0.25, w // 2) - C.lat_to_v(0.75, w // 2) == pytest.approx(C.erp_pixels_per_radian(w))
    assert C.erp_width_for_pixels_per_radian(C.erp_pixels_per_radian(w)) == pytest.approx(w)


def test_row_solid_angles_are_the_mask_statistic():
    h = 90
    rows = pg.erp_row_solid_angles(h)
    assert rows.dtype == np.float64 and rows.sum() * 2 * h == pytest.approx(4 * math.pi, rel=1e-12)
    mask = np.zeros((h, 2 * h), bool)
    mask[10:30, 40:100] = True
    assert pg.solid_angle_fraction(mask) == pytest.approx(rows[10:30].sum() * 60 / (4 * math.pi), rel=1e-12)


def test_rotation_sign_conventions_hold_in_both_namespaces():
    for xp_arg in (math.radians(30), jnp.float32(math.radians(30))):
        r = C.rotation_from_ypr(xp_arg, math.radians(20), 0.0)
        lon, lat = C.vec_to_lonlat(r[..., :, 2])
        assert math.degrees(float(lon)) == pytest.approx(30, abs=1e-4)
        assert math.degrees(float(lat)) == pytest.approx(20, abs=1e-4)
