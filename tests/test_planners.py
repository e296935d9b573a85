"""Host planners: ERP detail for regions and views, view shapes, the view cap, tile plans."""

import math

import numpy as np
import pytest

import panogeo as pg
from panogeo import tiles
from panogeo.conventions import erp_pixels_per_radian, focal_from_fov


@pytest.mark.parametrize("region", [pg.Grid().cell(6), pg.Grid().union([4, 1]), pg.Grid(pg.Grid().cell(2)).cell(7), pg.SphericalRegion.full_sphere()])
@pytest.mark.parametrize("pixels", [500, 1500])
def test_region_erp_width_makes_the_region_span_the_pixels(region, pixels):
    w = pg.region_erp_width(region, pixels=pixels)
    width = 2 * round(w / 2)
    win = pg.region_window(region, (width // 2, width))
    assert abs(win.width - pixels) <= 1


def test_view_erp_width_matches_the_view_centre():
    cams = pg.Camera.from_degrees(np.array([0.0, 40.0]), 0.0, 0.0, np.array([90.0, 30.0]), width=1200, height=800)
    w = pg.view_erp_width(cams, detail=1.25)
    # The narrower view has the larger focal length: its centre pixel spans 1 / f radians.
    assert erp_pixels_per_radian(w) == pytest.approx(1.25 * float(np.max(cams.fy)), rel=1e-12)
    with pytest.raises(ValueError, match="detail"):
        pg.view_erp_width(cams, detail=0)
    with pytest.raises(ValueError, match="pixels"):
        pg.region_erp_width(pg.Grid().cell(1), pixels=-1)


@pytest.mark.parametrize("fovs", [(100.0, 70.0), (40.0, 90.0), (60.0, 60.0), (150.0, 5.0)])
@pytest.mark.parametrize("convention", ["edges", "centers"])
def test_view_shape_square_pixels_enclosing_both_fovs(fovs, convention):
    fx_req, fy_req = (math.radians(a) for a in fovs)
    w, h, fx, fy = pg.view_shape(fx_req, fy_req, size=640, convention=convention)
    assert max(w, h) == 640 and min(w, h) >= 2
    assert float(focal_from_fov(fx, w, convention=convention)) == pytest.approx(float(focal_from_fov(fy, h, convention=convention)), rel=1e-12)
    long_req, long_got = (fx_req, fx) if w >= h else (fy_req, fy)
    assert long_got == pytest.approx(long_req)
    if convention == "edges":
        assert fx >= fx_req - 1e-12 and fy >= fy_req - 1e-12


def test_synthetic_objects_use_the_view_shape_planner():
    from pap_agent.synth import SynthObject, render_object

    erp = np.zeros((128, 256, 3), np.uint8)
    mask = render_object(erp, SynthObject("box", 20.0, 10.0, 40.0, 20.0), view_px=64)
    # The object's exact angular size: its footprint spans 40 degrees of longitude at the horizon.
    cols = np.flatnonzero(mask.any(axis=0))
    assert abs(len(cols) - 40 / 360 * 256) <= 2


def _covered(cams, region, n=40):
    lon, lat = np.meshgrid(np.linspace(region.lon_min, region.lon_max, n), np.linspace(region.lat_min, region.lat_max, n))
    d = pg.lonlat_to_vec(lon, lat)
    inside = np.zeros(lon.shape, bool)
    for i in range(cams.batch_shape[0]):
        inside |= np.asarray(cams[i].project(d)[2])
    return inside


# Connected cell sets: single cells, pairs (one across the seam), rows, columns, L and square shapes, a band, all.
UNIONS = [(6,), (1,), (4, 1), (5, 6), (2, 6), (5, 6, 7), (1, 5, 9), (1, 2, 5), (6, 7, 10, 11), (8, 5, 12, 9), (5, 6, 7, 8), tuple(range(1, 13))]


@pytest.mark.parametrize("cells", UNIONS)
def test_view_cap_bounds_views_and_keeps_coverage(cells):
    region = pg.Grid().union(list(cells))
    capped = pg.region_cameras(region, max_views=6)
    free = pg.region_cameras(region, max_views=None)
    assert capped.batch_shape[0] <= 6
    assert _covered(capped, region).all()
    assert np.all(np.asarray(capped.fov_x) <= math.radians(120) + 1e-9)
    if free.batch_shape[0] <= 6:  # within the cap nothing changes
        np.testing.assert_array_equal(capped.yaw, free.yaw)
        np.testing.assert_array_equal(capped.fov_x, free.fov_x)


def test_view_cap_on_wide_regions():
    band = pg.Grid().union([5, 6, 7, 8])  # a full turn around the horizon
    assert pg.region_cameras(band, max_views=None).batch_shape[0] == 12
    assert pg.region_cameras(band, max_views=4).batch_shape[0] == 4
    sphere = pg.SphericalRegion.full_sphere()
    assert pg.region_cameras(sphere, max_views=None).batch_shape[0] > 6
    six = pg.region_cameras(sphere, max_views=6)
    assert six.batch_shape[0] == 6 and _covered(six, sphere).all()
    with pytest.raises(ValueError, match="max_views"):
        pg.region_cameras(band, max_views=0)


def test_split_calls_use_the_fixed_sizes_and_cover_each_tile_once():
    for n in (1, 7, 8, 9, 63, 64, 65, 200):
        calls = tiles.split_calls(n)
        assert all(len(idx) in tiles.TILES_PER_CALL for idx, _ in calls)
        real = np.concatenate([idx[:count] for idx, count in calls])
        np.testing.assert_array_equal(real, np.arange(n))


def test_eager_run_plans_cover_the_job_once_in_a_few_rounded_call_counts():
    """Runs laid end to end over the views start where the job's pixels are; the call count is rounded to few sizes."""
    for items, shape in ((1, (1024, 1024)), (3, (601, 1200)), (16, (1024, 1024)), (2, (130, 128))):
        plan = tiles.plan_runs(items, shape)
        h, w = shape
        flat = np.arange(plan.starts.shape[0] * plan.starts.shape[1]) * tiles.CHUNK
        real = flat < items * h * w
        view, row, col = plan.starts.reshape(-1, 3).T
        np.testing.assert_array_equal((view * h * w + row * w + col)[real], flat[real])
        assert plan.views == plan.starts.shape[0] * plan.starts.shape[1] >= items and plan.pixels == items * h * w
        assert plan.starts.shape[0] * plan.starts.shape[1] * tiles.CHUNK < 1.26 * items * h * w + 2 * tiles.RUNS_PER_CALL * tiles.CHUNK
    sizes = {tiles.plan_runs(1, (int(h), 1200)).starts.shape[0] for h in np.linspace(600, 1200, 200)}
    assert len(sizes) <= 5  # 200 view sizes, five kernel shapes


def test_eager_run_plans_give_small_views_a_run_each_and_no_run_reaches_past_the_next_view():
    """The kernel's pixel formula takes a run's coefficients from its first view or the next: the plans keep to that."""
    for items, shape in ((5, (70, 90)), (3, (1, 1)), (2, (127, 129)), (4, (128, 128)), (3, (601, 1200))):
        plan = tiles.plan_runs(items, shape)
        h, w = shape
        npix = h * w
        assert plan.stride == max(npix, tiles.CHUNK) and plan.items == items and plan.pixels == items * npix
        view, row, col = plan.starts.reshape(-1, 3).T
        first = view * plan.stride + row * w + col
        real = np.arange(view.size) * plan.run < items * plan.stride
        np.testing.assert_array_equal(first[real], (np.arange(view.size) * plan.run)[real])
        last = first[real] + plan.run - 1  # the run's last pixel, in units of the layout
        assert np.all(last // plan.stride <= view[real] + 1)
        if npix < tiles.CHUNK:
            assert np.all(row[real] == 0) and np.all(col[real] == 0) and real.sum() == items


def test_small_views_are_copied_out_of_their_runs():
    cam = pg.Camera.from_degrees(np.array([0.0, 90.0, 180.0]), 0.0, 0.0, 60.0, width=9, height=7)
    erp = np.random.default_rng(0).random((64, 128, 3)).astype(np.float32)
    out = pg.gaze(erp, cam)
    assert out.shape == (3, 7, 9, 3)
    for i in range(3):
        alone = pg.gaze(erp, pg.Camera.from_degrees(float(i * 90), 0.0, 0.0, 60.0, width=9, height=7))
        np.testing.assert_array_equal(np.asarray(out[i]), np.asarray(alone))


def test_traced_row_plans_are_exact_whole_rows():
    for items, shape in ((1, (20, 24)), (3, (601, 1200)), (2, (1024, 1024))):
        plan = tiles.plan_rows(items, shape)
        rows = plan.run // shape[1]
        assert plan.run % shape[1] == 0 and shape[0] % rows == 0 and plan.pixels == items * shape[0] * shape[1]
        assert plan.starts.shape[0] * plan.run == plan.pixels


def test_tile_plan_assembles_rectangles():
    plan = tiles.plan_tiles([(5, 9), (300, 130)], tile=128)
    assert plan.grid == ((1, 1), (3, 2)) and plan.size == 7

    def kernel(item, origin):  # each pixel holds its item and its (row, column)
        ar = np.arange(128)
        rows = origin[:, 0, None, None] + ar[None, :, None]
        cols = origin[:, 1, None, None] + ar[None, None, :]
        return np.stack(np.broadcast_arrays(item[:, None, None], rows, cols), -1)

    (out,) = tiles.run_tiles(kernel, plan, plan.item, plan.origin)
    for k, (h, w) in enumerate(plan.shapes):
        assert out[k].shape == (h, w, 3)
        np.testing.assert_array_equal(out[k][..., 0], k)
        np.testing.assert_array_equal(out[k][..., 1], np.arange(h)[:, None] + 0 * np.arange(w))
        np.testing.assert_array_equal(out[k][..., 2], np.arange(w)[None, :] + 0 * np.arange(h)[:, None])
