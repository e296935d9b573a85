import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jax.test_util import check_grads

import panogeo as pg

py360_utils = pytest.importorskip("py360convert.utils")


def _py360_map(h_fov, v_fov, yaw, pitch, roll, out_hw, erp_hw):
    """py360convert's e2p sampling map, in float64 (its xyzpers casts to float32)."""
    out = np.ones((*out_hw, 3), np.float64)
    x_max, y_max = np.tan(h_fov / 2), np.tan(v_fov / 2)
    x_rng = np.linspace(-x_max, x_max, num=out_hw[1])
    y_rng = np.linspace(-y_max, y_max, num=out_hw[0])
    out[..., :2] = np.stack(np.meshgrid(x_rng, -y_rng), -1)
    rx = py360_utils.rotation_matrix(pitch, py360_utils.Dim.X)
    ry = py360_utils.rotation_matrix(-yaw, py360_utils.Dim.Y)
    ri = py360_utils.rotation_matrix(roll, np.array([0, 0, 1.0]).dot(rx).dot(ry))
    xyz = out.dot(rx).dot(ry).dot(ri)
    u, v = py360_utils.xyz2uv(xyz)
    cx, cy = py360_utils.uv2coor(u, v, *erp_hw)
    return cx[..., 0], cy[..., 0]


@pytest.mark.parametrize(
    "yaw, pitch, roll, fov, out_hw",
    [(30, 20, 0, 90, (256, 320)), (-170, 80, 15, 100, (300, 200)), (179, -89, -30, 60, (128, 128)), (0, 0, 0, 120, (90, 160))],
)
def test_matches_py360convert_map(yaw, pitch, roll, fov, out_hw):
    erp_hw = (1000, 2000)
    with jax.enable_x64(True):
        cam = pg.Camera.from_degrees(yaw, pitch, roll, fov, width=out_hw[1], height=out_hw[0], convention="centers")
        u, v = pg.gaze_coordinates(cam, erp_hw)
        ref_u, ref_v = _py360_map(math.radians(fov), float(cam.fov_y), math.radians(yaw), math.radians(pitch), math.radians(roll), out_hw, erp_hw)
        du = np.abs(np.asarray(u) - ref_u)
        du = np.minimum(du, erp_hw[1] - du)  # the seam: -0.5 and W - 0.5 are one place
        assert du.max() < 1e-4 and np.abs(np.asarray(v) - ref_v).max() < 1e-4
        # The same with an image whose pixels hold their own float64 coordinates.
        rows, cols = np.mgrid[0 : erp_hw[0], 0 : erp_hw[1]].astype(np.float64)
        img = np.stack([np.cos(cols * 2 * np.pi / erp_hw[1]), np.sin(cols * 2 * np.pi / erp_hw[1]), rows], -1)
        view = np.asarray(pg.gaze(img, cam, mode="bilinear"))
        inner = (ref_v > 0) & (ref_v < erp_hw[0] - 1)  # the pole rows are a different (exact) blend
        np.testing.assert_allclose(view[..., 2][inner], ref_v[inner], atol=1e-4)
        ang = np.arctan2(view[..., 1], view[..., 0]) * erp_hw[1] / (2 * np.pi)
        dang = np.abs((ang - ref_u + erp_hw[1] / 2) % erp_hw[1] - erp_hw[1] / 2)
        assert dang[inner].max() < 2e-3  # cos/sin blend of neighbouring columns


def test_appendix_equations():
    """The paper's appendix: f = W / (2 tan(FOV/2)), rays (x - cx, y - cy, f), R_y R_x, U, V."""
    w, h, fov, yaw, pitch = 64, 48, math.radians(80), math.radians(25), math.radians(-35)
    erp_h, erp_w = 400, 800
    f = w / (2 * math.tan(fov / 2))
    x, y = np.meshgrid(np.arange(w), np.arange(h))
    # The appendix's camera frame has y pointing down; ours has y up: flip Y and the pitch sign with it.
    rays = np.stack([x - (w - 1) / 2, -(y - (h - 1) / 2), np.full_like(x, f, dtype=float)], -1)
    cp, sp, cy_, sy = math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cp, sp], [0, -sp, cp]])
    ry = np.array([[cy_, 0, sy], [0, 1, 0], [-sy, 0, cy_]])
    d = rays @ (ry @ rx).T
    lam = np.arctan2(d[..., 0], d[..., 2])
    phi = np.arcsin(d[..., 1] / np.linalg.norm(d, axis=-1))
    big_u = (lam / (2 * np.pi) + 0.5) * erp_w
    big_v = (-phi / np.pi + 0.5) * erp_h  # V grows downwards
    with jax.enable_x64(True):
        cam = pg.Camera.from_radians(yaw, pitch, 0.0, fov, width=w, height=h)
        u, v = pg.gaze_coordinates(cam, (erp_h, erp_w))
    # The appendix's U, V put pixel edges on integers; ours put centres there.
    np.testing.assert_allclose(np.asarray(u) + 0.5, big_u, atol=1e-6)
    np.testing.assert_allclose(np.asarray(v) + 0.5, big_v, atol=1e-6)


def test_seam_equivariance_large_view():
    rng = np.random.default_rng(0)
    erp = rng.random((512, 1024, 3)).astype(np.float32)
    rolled = np.roll(erp, 512, axis=1)
    cam = pg.Camera.from_degrees(180, 10, 5, 100, width=1024, height=1024)
    cam2 = pg.Camera.from_degrees(0, 10, 5, 100, width=1024, height=1024)
    a = np.asarray(pg.gaze(erp, cam))
    b = np.asarray(pg.gaze(rolled, cam2))
    np.testing.assert_allclose(a, b, atol=2e-4)
    # Samples really land on the seam.
    u, _ = pg.gaze_coordinates(cam, (512, 1024))
    assert ((np.asarray(u) > 1023) | (np.asarray(u) < 0)).any()


def test_pole_is_continuous():
    # A smooth function of the direction: the view at the pole must be smooth too.
    lon, lat = pg.erp_grid_lonlat((256, 512))
    d = np.asarray(pg.lonlat_to_vec(lon, lat))
    erp = (d[..., 0] * 0.5 + d[..., 2] * 0.3 + 1).astype(np.float32)
    cam = pg.Camera.from_degrees(0, 90, 0, 60, width=128)
    view = np.asarray(pg.gaze(erp, cam))
    rays = np.asarray(cam.pixel_rays())
    expect = rays[..., 0] * 0.5 + rays[..., 2] * 0.3 + 1
    np.testing.assert_allclose(view, expect, atol=0.02)
    assert np.abs(np.diff(view, axis=0)).max() < 0.02


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int32, np.float32, np.bool_])
def test_dtype_preserved(dtype):
    rng = np.random.default_rng(3)
    erp = (rng.random((64, 128, 3)) * 200).astype(dtype)
    cam = pg.Camera.from_degrees(40, 0, 0, 90, width=16)
    mode = "nearest" if dtype in (np.int32, np.bool_) else "bilinear"
    out = pg.gaze(erp, cam, mode=mode)
    assert out.dtype == dtype and out.shape == (16, 16, 3)


def test_label_map_nearest_keeps_labels():
    labels = np.random.default_rng(0).integers(0, 7, (64, 128)).astype(np.int32)
    out = np.asarray(pg.gaze(labels, pg.Camera.from_degrees(-100, -60, 0, 70, width=40), mode="nearest"))
    assert set(np.unique(out)) <= set(range(7))


def test_batch_equals_loop():
    rng = np.random.default_rng(4)
    erp = rng.random((64, 128)).astype(np.float32)
    yaw = np.array([[-170.0, 0, 90], [30, 179, -45]])
    cams = pg.Camera.from_degrees(yaw, 20.0, 0.0, 75.0, width=24, height=20)
    out = np.asarray(pg.gaze(erp, cams))
    assert out.shape == (2, 3, 20, 24)
    for i in range(2):
        for j in range(3):
            single = pg.Camera.from_degrees(yaw[i, j], 20.0, 0.0, 75.0, width=24, height=20)
            np.testing.assert_allclose(out[i, j], pg.gaze(erp, single), atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(
    st.floats(-360, 360),
    st.sampled_from([-90.0, 90.0, -89.999, 0.0, 45.0]) | st.floats(-90, 90),
    st.floats(-180, 180),
    st.floats(1, 179),
)
def test_random_cameras_never_nan(yaw, pitch, roll, fov):
    erp = np.linspace(0, 1, 32 * 64, dtype=np.float32).reshape(32, 64)
    cam = pg.Camera.from_degrees(yaw, pitch, roll, fov, width=9, height=7)
    out = pg.gaze(erp, cam)
    assert np.isfinite(np.asarray(out)).all()
    g = jax.grad(lambda c: pg.gaze(erp, c).sum())(cam)
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(g))


def test_gradients_match_finite_differences():
    lon, lat = pg.erp_grid_lonlat((64, 128))
    erp = (jnp.sin(2 * lon) * jnp.cos(lat) + lat).astype(jnp.float32)
    with jax.enable_x64(True):
        erp64 = erp.astype(jnp.float64)

        def render(params):
            yaw, pitch, roll, fov_x, fov_y = params
            cam = pg.Camera(yaw, pitch, roll, fov_x, fov_y, width=12, height=10)
            return pg.gaze(erp64, cam)

        params = tuple(jnp.float64(x) for x in (0.4, 0.3, 0.2, 1.2, 1.0))
        check_grads(render, (params,), order=1, modes=["rev"], atol=5e-2, rtol=5e-2, eps=1e-4)
        # And w.r.t. the image (linear in it).
        cam = pg.Camera.from_degrees(10, 5, 0, 70, width=8)
        check_grads(lambda im: pg.gaze(im, cam), (erp64,), order=1, modes=["rev"], eps=1e-3)


def test_fov_gradient_sign():
    # Widening the FoV towards a bright region raises the view's mean brightness.
    lon, lat = pg.erp_grid_lonlat((64, 128))
    erp = jnp.abs(lon).astype(jnp.float32)  # brighter away from lon = 0
    g = jax.grad(lambda f: pg.gaze(erp, pg.Camera(0.0, 0.0, 0.0, f, f, width=16, height=16)).mean())(1.0)
    assert float(g) > 0


@pytest.mark.parametrize(
    "erp, mode, match",
    [
        (np.zeros((10, 30)), "bilinear", "2:1"),
        (np.zeros((10,)), "bilinear", "shape"),
        (np.zeros((10, 20), bool), "bilinear", "nearest"),
        (np.zeros((10, 20)), "cubic", "mode"),
    ],
)
def test_gaze_bad_arguments(erp, mode, match):
    with pytest.raises(ValueError, match=match):
        pg.gaze(erp, pg.Camera.from_degrees(0, 0, width=4), mode=mode)
    with pytest.raises(ValueError, match="camera"):
        pg.gaze(np.zeros((10, 20)), "not a camera")


def test_sample_erp_wraps_longitude():
    erp = np.arange(8 * 16, dtype=np.float32).reshape(8, 16)
    a = pg.sample_erp(erp, 0.3, 0.1, mode="nearest")
    b = pg.sample_erp(erp, 0.3 + 2 * math.pi, 0.1, mode="nearest")
    assert float(a) == float(b)


def test_remap_with_gaze_coordinates_equals_gaze():
    erp = np.random.default_rng(5).integers(0, 255, (64, 128, 3)).astype(np.uint8)
    cams = pg.Camera.from_degrees(np.array([170.0, -20.0]), 30.0, 0.0, 80.0, width=32, height=24)
    np.testing.assert_array_equal(pg.remap(erp, *pg.gaze_coordinates(cams, (64, 128))), pg.gaze(erp, cams))
    with pytest.raises(ValueError, match="same shape"):
        pg.remap(erp, np.zeros(3), np.zeros(4))
