import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import panogeo as pg
from panogeo.conventions import focal_from_fov, fov_from_focal, lat_to_v, lon_to_u


def test_erp_pixel_centre_convention():
    lon, lat = pg.pixel_to_lonlat(0.0, 0.0, (500, 1000))
    assert float(lon) == pytest.approx(-math.pi + math.pi / 1000)
    assert float(lat) == pytest.approx(math.pi / 2 - math.pi / 1000)
    # lon = 0, lat = 0 sits on the pixel corner between the four middle pixels.
    u, v = pg.lonlat_to_pixel(0.0, 0.0, (500, 1000))
    assert float(u) == pytest.approx(499.5) and float(v) == pytest.approx(249.5)


def test_world_axes_and_signs():
    np.testing.assert_allclose(pg.lonlat_to_vec(0.0, 0.0), [0, 0, 1], atol=1e-7)
    np.testing.assert_allclose(pg.lonlat_to_vec(math.pi / 2, 0.0), [1, 0, 0], atol=1e-7)
    np.testing.assert_allclose(pg.lonlat_to_vec(0.0, math.pi / 2), [0, 1, 0], atol=1e-7)
    # +yaw looks right, +pitch looks up.
    r = pg.rotation_from_ypr(math.radians(30), math.radians(20), 0.0)
    lon, lat = pg.vec_to_lonlat(r[:, 2])
    assert math.degrees(float(lon)) == pytest.approx(30, abs=1e-4)
    assert math.degrees(float(lat)) == pytest.approx(20, abs=1e-4)


def test_roll_turns_camera_clockwise():
    # With +roll the camera's right vector tips downwards (clockwise seen from behind).
    r = pg.rotation_from_ypr(0.0, 0.0, math.radians(10))
    right = np.asarray(r[:, 0])
    assert right[1] < 0


def test_focal_definitions():
    assert float(focal_from_fov(math.pi / 2, 1000)) == pytest.approx(500)
    assert float(focal_from_fov(math.pi / 2, 1000, convention="centers")) == pytest.approx(499.5)
    assert float(fov_from_focal(500, 1000)) == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError, match="convention"):
        focal_from_fov(1.0, 10, convention="middle")


@settings(max_examples=50, deadline=None)
@given(st.floats(-math.pi, math.pi - 1e-6), st.floats(-math.pi / 2, math.pi / 2))
def test_pixel_lonlat_round_trip(lon, lat):
    hw = (512, 1024)
    u, v = pg.lonlat_to_pixel(lon, lat, hw)
    lon2, lat2 = pg.pixel_to_lonlat(u, v, hw)
    assert float(lon2) == pytest.approx(lon, abs=2e-6)
    assert float(lat2) == pytest.approx(lat, abs=2e-6)


@settings(max_examples=50, deadline=None)
@given(st.floats(-3.14, 3.14), st.floats(-1.57, 1.57))
def test_vec_lonlat_round_trip(lon, lat):
    with jax.enable_x64(True):
        lon2, lat2 = pg.vec_to_lonlat(pg.lonlat_to_vec(jnp.float64(lon), jnp.float64(lat)))
        assert float(lat2) == pytest.approx(lat, abs=1e-12)
        if abs(lat) < 1.5707:
            assert float(lon2) == pytest.approx(lon, abs=1e-9)


def test_fast_atan2_accuracy_and_origin():
    from panogeo import _math

    rng = np.random.default_rng(0)
    y, x = rng.normal(size=(2, 100000)).astype(np.float32)
    err = np.abs(np.asarray(_math.atan2(jnp.asarray(y), jnp.asarray(x))) - np.arctan2(y.astype(np.float64), x))
    assert err.max() < 5e-7
    g = jax.grad(lambda a: _math.atan2(a[0], a[1]))(jnp.zeros(2))
    assert np.all(np.isfinite(g))


def test_lon_u_formulas_are_inverse():
    assert lon_to_u(-math.pi, 100) == pytest.approx(-0.5)
    assert lat_to_v(-math.pi / 2, 50) == pytest.approx(49.5)


def test_row_solid_angles_sum_to_sphere():
    assert float(pg.erp_row_solid_angles(300).sum() * 600) == pytest.approx(4 * math.pi, rel=1e-5)


def test_angular_distance():
    a = pg.lonlat_to_vec(0.0, 0.0)
    b = pg.lonlat_to_vec(math.pi / 2, 0.0)
    assert float(pg.angular_distance(a, b)) == pytest.approx(math.pi / 2, abs=1e-6)
