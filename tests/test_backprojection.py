
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import panogeo as pg

ERP_HW = (256, 512)


def _erp_image():
    lon, lat = pg.erp_grid_lonlat(ERP_HW)
    return np.asarray(jnp.stack([jnp.sin(lon) * 0.4 + 0.5, jnp.cos(lat), jnp.sin(3 * lat) * 0.5 + 0.5], -1), np.float32)


@pytest.mark.parametrize("yaw, pitch, roll", [(0, 0, 0), (178, 10, 0), (-60, 85, 20), (120, -88, -10), (-179, -30, 45)])
def test_gaze_then_backproject_is_identity_inside(yaw, pitch, roll):
    erp = _erp_image()
    cam = pg.Camera.from_degrees(yaw, pitch, roll, 70, width=300, height=240)
    view = pg.gaze(erp, cam, mode="nearest")
    back, valid = pg.backproject(view, cam, ERP_HW, mode="bilinear")
    valid = np.asarray(valid)
    assert valid.sum() > 500
    # The view oversamples the ERP here, so re-sampling it returns the ERP values.
    err = np.abs(np.asarray(back) - erp)[valid]
    assert np.median(err) < 0.01


@pytest.mark.parametrize("yaw, pitch", [(0, 0), (179, 0), (-179, 20), (30, 89), (-100, -89), (90, 60)])
def test_window_equals_full(yaw, pitch):
    cam = pg.Camera.from_degrees(yaw, pitch, 12, 80, width=64, height=48)
    view = np.random.default_rng(0).random((48, 64)) > 0.5
    full_vals, full_valid = pg.backproject(view, cam, ERP_HW, window="full")
    vals, valid = pg.backproject(view, cam, ERP_HW)
    np.testing.assert_array_equal(np.asarray(vals), np.asarray(full_vals))
    np.testing.assert_array_equal(np.asarray(valid), np.asarray(full_valid))
    compact = pg.backproject_window(view, cam, ERP_HW)
    np.testing.assert_array_equal(compact.to_full()[1], np.asarray(full_valid))
    # The window is small unless the view holds a pole.
    win = compact.window
    if abs(pitch) < 45:
        assert win.height * win.width < 0.35 * ERP_HW[0] * ERP_HW[1]


def test_window_wraps_seam_and_pole():
    seam = pg.footprint_window(pg.Camera.from_degrees(180, 0, 0, 60, width=32), ERP_HW)
    assert seam.wraps and seam.width < ERP_HW[1] // 2
    pole = pg.footprint_window(pg.Camera.from_degrees(0, 80, 0, 60, width=32), ERP_HW)
    assert pole.row0 == 0 and pole.width == ERP_HW[1]


def test_validity_footprint_matches_projection():
    cam = pg.Camera.from_degrees(-30, 20, 0, 90, width=40, height=30)
    _, valid = pg.backproject(np.ones((30, 40), np.uint8), cam, ERP_HW)
    lon, lat = pg.erp_grid_lonlat(ERP_HW)
    _, _, inside = cam.project(pg.lonlat_to_vec(lon, lat))
    np.testing.assert_array_equal(np.asarray(valid), np.asarray(inside))


def test_backproject_dtypes_and_channels():
    cam = pg.Camera.from_degrees(10, 0, 0, 60, width=20, height=10)
    for view in (np.ones((10, 20), bool), np.full((10, 20, 3), 7, np.uint8), np.ones((10, 20), np.float32)):
        vals, valid = pg.backproject(view, cam, ERP_HW)
        assert vals.dtype == view.dtype and vals.shape == ERP_HW + view.shape[2:]
        assert valid.dtype == jnp.bool_


def test_backproject_gradients_under_jit():
    view = jnp.asarray(np.random.default_rng(1).random((16, 16)), jnp.float32)

    def loss(yaw, fov):
        cam = pg.Camera(yaw, jnp.float32(0.1), jnp.float32(0.0), fov, fov, width=16, height=16)
        vals, _ = pg.backproject(view, cam, (64, 128), mode="bilinear")
        return vals.sum()

    g = jax.jit(jax.grad(loss, argnums=(0, 1)))(jnp.float32(0.3), jnp.float32(1.0))
    assert all(np.isfinite(np.asarray(x)) for x in g)
    assert float(g[1]) > 0  # a wider FoV covers more ERP pixels


def test_backproject_bad_arguments():
    cam = pg.Camera.from_degrees(0, 0, width=8)
    with pytest.raises(ValueError, match="camera is 8x8"):
        pg.backproject(np.zeros((4, 4)), cam, ERP_HW)
    # A batch of two cameras needs a batch of two views.
    with pytest.raises(ValueError, match="N = 2"):
        pg.backproject(np.zeros((8, 8)), pg.Camera.from_degrees(np.zeros(2), 0, width=8), ERP_HW)
    with pytest.raises(ValueError, match="2:1"):
        pg.backproject(np.zeros((8, 8)), cam, (10, 10))
    with pytest.raises(ValueError, match="window"):
        pg.backproject(np.zeros((8, 8)), cam, ERP_HW, window="some")


def test_erp_window_paste_and_crop_round_trip():
    win = pg.ErpWindow(row0=3, col0=500, height=4, width=30, erp_hw=ERP_HW)
    vals = np.arange(4 * 30).reshape(4, 30)
    full = win.paste(vals)
    np.testing.assert_array_equal(win.crop(full), vals)
    assert full[3, 500] == 0 and full[3, 12 + 0] == vals[0, 24]


def test_erp_window_paste_where_and_scaling():
    win = pg.ErpWindow(row0=1, col0=10, height=2, width=4, erp_hw=(8, 16))
    full = np.zeros((8, 16), bool)
    full[1, 11] = True
    m = np.array([[True, False, False, True], [False, False, True, False]])
    win.paste(m, out=full, where=m)  # OR across the seam
    assert full[1, 10] and full[1, 11] and full[1, 13] and full[2, 12] and full.sum() == 4
    rgb = np.zeros((8, 16, 3), np.uint8)
    win.paste(np.full((2, 4, 3), 9, np.uint8), out=rgb, where=m)
    assert (rgb[1, 10] == 9).all() and (rgb[1, 11] == 0).all()
    wrap = pg.ErpWindow(row0=0, col0=14, height=1, width=4, erp_hw=(8, 16))
    out = wrap.paste(np.ones((1, 4), bool), out=np.zeros((8, 16), bool), where=np.array([[False, True, True, False]]))
    assert out[0, 15] and out[0, 0] and out.sum() == 2
    small = pg.ErpWindow(row0=4, col0=8, height=4, width=6, erp_hw=(16, 32)).scaled_to((8, 16))
    assert (small.row0, small.col0, small.height, small.width) == (2, 4, 2, 3)


def _batch(n=3, hw=(40, 56)):
    rng = np.random.default_rng(11)
    cams = pg.Camera.from_degrees(np.array([-175.0, -140.0, 100.0])[:n], np.array([5.0, 60.0, -30.0])[:n], 10.0, 75.0, width=hw[1], height=hw[0])
    views = rng.random((n,) + hw) > 0.4
    return cams, views


def test_batched_backprojection_per_view_equals_a_loop():
    cams, views = _batch()
    vals, valid = pg.backproject(views, cams, ERP_HW)
    assert vals.shape == (3,) + ERP_HW and valid.shape == (3,) + ERP_HW
    for i in range(3):
        v1, m1 = pg.backproject(views[i], cams[i], ERP_HW)
        np.testing.assert_array_equal(vals[i], v1)
        np.testing.assert_array_equal(valid[i], m1)
    windows = pg.backproject_window(views, cams, ERP_HW)
    assert len(windows) == 3 and windows[1].window == pg.footprint_window(cams[1], ERP_HW)


@pytest.mark.parametrize("merge", ["or", "max", "sum"])
def test_batched_backprojection_merges(merge):
    cams, views = _batch()
    per_vals, per_valid = pg.backproject(views, cams, ERP_HW)
    vals, valid = pg.backproject(views, cams, ERP_HW, merge=merge)
    expect = {"or": per_vals.any(0), "max": per_vals.max(0), "sum": per_vals.sum(0, dtype=np.int32)}[merge]
    np.testing.assert_array_equal(vals, expect)
    np.testing.assert_array_equal(valid, per_valid.any(0))
    if merge == "sum":
        assert (vals > 1).any()  # the first two views overlap
    # Float views: max and sum of values.
    fviews = views * np.arange(1, 4, dtype=np.float32)[:, None, None]
    fv, _ = pg.backproject(fviews, cams, ERP_HW, merge="max" if merge == "or" else merge)
    per = pg.backproject(fviews, cams, ERP_HW)[0]
    np.testing.assert_allclose(fv, per.max(0) if merge != "sum" else per.sum(0))


def test_batched_backprojection_under_jit_equals_the_window_path():
    cams, views = _batch()
    host = pg.backproject(views, cams, ERP_HW, merge="or")
    traced = jax.jit(lambda v, y: pg.backproject(v, pg.Camera.from_degrees(y, cams.pitch * 180 / np.pi, 10.0, 75.0, width=56, height=40), ERP_HW, merge="or"))(
        views, np.rad2deg(cams.yaw))
    np.testing.assert_array_equal(np.asarray(traced[0]), host[0])
    np.testing.assert_array_equal(np.asarray(traced[1]), host[1])


def test_vmap_mask_reprojection_over_constructed_cameras():
    # The five-minute example (docs/panogeo.md): vmap over the cameras from_degrees returns (scalar roll and FoV included).
    cams, views = _batch()
    masks, valid = jax.vmap(lambda m, c: pg.backproject(m, c, ERP_HW))(views, cams)
    per_vals, per_valid = pg.backproject(views, cams, ERP_HW)
    np.testing.assert_array_equal(np.asarray(masks), per_vals)
    np.testing.assert_array_equal(np.asarray(valid), per_valid)


def test_seam_crossing_backprojection_pastes_across_the_seam():
    cam = pg.Camera.from_degrees(180.0, 0.0, 0.0, 60.0, width=32, height=32)
    vals, valid = pg.backproject(np.ones((32, 32), bool), cam, ERP_HW)
    assert valid[:, 0].any() and valid[:, -1].any() and not valid[:, ERP_HW[1] // 2].any()
    np.testing.assert_array_equal(valid, np.asarray(pg.backproject(np.ones((32, 32), bool), cam, ERP_HW, window="full")[1]))
    with pytest.raises(ValueError, match="merge"):
        pg.backproject(np.ones((32, 32), bool), cam, ERP_HW, merge="mean")
