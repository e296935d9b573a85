import math

import numpy as np
import pytest

import panogeo as pg


def test_grid_reading_order_and_bounds():
    g = pg.Grid()
    c1, c12 = g.cell(1).to_degrees(), g.cell(12).to_degrees()
    assert c1["lon_min"] == pytest.approx(-180) and c1["lat_max"] == pytest.approx(90)
    assert c12["lon_max"] == pytest.approx(180) and c12["lat_min"] == pytest.approx(-90)
    assert g.index_of(math.radians(-100), math.radians(60)) == 1
    assert g.index_of(math.radians(170), math.radians(-50)) == 12
    with pytest.raises(ValueError, match="cell index"):
        g.cell(13)


def test_union_wraps_seam():
    g = pg.Grid()
    u = g.union([4, 1]).to_degrees()
    assert u["lon_min"] == pytest.approx(90) and u["lon_max"] == pytest.approx(270)
    assert g.union([1, 2, 6]).lon_width == pytest.approx(math.pi)
    assert g.union([8, 5, 9]).lon_width == pytest.approx(math.pi)  # 8 and 5 are seam neighbours
    assert pg.union_regions([g.cell(i) for i in (1, 2, 3, 4)]).full_turn
    assert 4 in g.neighbours(1)


def test_sub_grid_for_recursion():
    g = pg.Grid()
    sub = pg.Grid(g.cell(6))
    c = sub.cell(1).to_degrees()
    assert c["lon_min"] == pytest.approx(-90) and c["lon_max"] == pytest.approx(-67.5)
    assert c["lat_max"] == pytest.approx(30) and c["lat_min"] == pytest.approx(10)


def test_crop_region_is_pixel_crop():
    erp = np.arange(12 * 24, dtype=np.float32).reshape(12, 24)
    cell = pg.Grid().cell(6)  # columns 6..11, rows 4..7
    crop = np.asarray(pg.crop_region(erp, cell, (4, 6), mode="nearest"))
    np.testing.assert_array_equal(crop, erp[4:8, 6:12])
    seam = pg.SphericalRegion.from_degrees(150, -150, -15, 15)
    crop2 = np.asarray(pg.crop_region(erp, seam, (2, 4), mode="nearest"))
    np.testing.assert_array_equal(crop2, erp[5:7][:, [22, 23, 0, 1]])


def _covered(cams, region, n=40):
    lon, lat = np.meshgrid(np.linspace(region.lon_min, region.lon_max, n), np.linspace(region.lat_min, region.lat_max, n))
    d = pg.lonlat_to_vec(lon, lat)
    inside = np.zeros(lon.shape, bool)
    for i in range(cams.batch_shape[0]):
        _, _, v = cams[i].project(d)
        inside |= np.asarray(v)
    return inside


@pytest.mark.parametrize("cells", [[6], [1], [12], [4, 1], [2, 3, 6, 7], [5, 6, 7, 8], list(range(1, 13))])
def test_region_cameras_enclose_region(cells):
    region = pg.Grid().union(cells)
    cams = pg.region_cameras(region)
    assert _covered(cams, region).all()
    assert np.all(np.asarray(cams.fov_x) <= math.radians(120) + 1e-6)


def test_region_camera_margin_and_centre():
    cell = pg.Grid().cell(6)
    tight = pg.region_cameras(cell, margin=0.0)
    wide = pg.region_cameras(cell)
    assert tight.batch_shape == (1,)
    assert float(wide.fov_x[0] - tight.fov_x[0]) == pytest.approx(math.radians(10), abs=1e-3)
    assert math.degrees(float(tight.yaw[0])) == pytest.approx(-45)
    assert math.degrees(float(tight.fov_x[0])) == pytest.approx(90, abs=0.1)
    assert max(wide.width, wide.height) == 1200


def test_polar_cap_looks_at_pole_and_wide_region_splits():
    cap = pg.SphericalRegion.from_degrees(-180, 180, 50, 90)
    cams = pg.region_cameras(cap)
    assert cams.batch_shape == (1,) and math.degrees(float(cams.pitch[0])) == pytest.approx(90)
    assert _covered(cams, cap).all()
    band = pg.SphericalRegion.from_degrees(-100, 100, -10, 10)  # 200 degrees of longitude
    assert pg.region_cameras(band).batch_shape[0] >= 2


def test_region_bad_arguments():
    with pytest.raises(ValueError, match="lon_width"):
        pg.SphericalRegion(0.0, 0.0, 0.0, 0.1)
    with pytest.raises(ValueError, match="lat_min"):
        pg.SphericalRegion(0.0, 1.0, 0.5, 0.1)
    with pytest.raises(ValueError, match="finite"):
        pg.SphericalRegion(float("nan"), 1.0, 0.0, 0.1)
    with pytest.raises(ValueError, match="region"):
        pg.region_cameras("cell 6")


def test_mask_statistics():
    m = np.zeros((100, 200), bool)
    m[40:60, 190:] = True
    m[40:60, :5] = True
    assert pg.touches_both_borders(m)
    assert pg.pixel_fraction(m) == pytest.approx(300 / 20000)
    reg = pg.mask_region(m)
    assert reg.crosses_seam and reg.lon_width == pytest.approx(15 * 2 * math.pi / 200)
    crit = pg.hard_criteria(m)
    assert crit.seam and crit.hard and not crit.large
    assert pg.mask_region(np.zeros((4, 8), bool)) is None
    full = np.ones((50, 100), bool)
    assert pg.solid_angle_fraction(full) == pytest.approx(1.0)
    polar = np.zeros((50, 100), bool)
    polar[:5] = True
    assert pg.solid_angle_fraction(polar) < pg.pixel_fraction(polar)
    tiny = np.zeros((100, 200), bool)
    tiny[50, 50] = True
    assert pg.hard_criteria(tiny).tiny
    assert pg.binarize(np.array([[0, 128], [127, 255]], np.uint8)).tolist() == [[False, True], [False, True]]


def test_io_round_trip(tmp_path):
    pytest.importorskip("PIL")
    from panogeo.io import read_image, write_image

    img = np.random.default_rng(0).integers(0, 255, (8, 16, 3)).astype(np.uint8)
    p = write_image(tmp_path / "a" / "x.png", img)
    np.testing.assert_array_equal(read_image(p), img)
    with pytest.raises(ValueError, match="cannot read"):
        read_image(tmp_path / "missing.png")


def test_region_window_matches_pixel_crop():
    g = pg.Grid()
    win = pg.region_window(g.cell(6), (12, 24))
    assert (win.row0, win.height, win.col0, win.width) == (4, 4, 6, 6)
    seam = pg.region_window(pg.SphericalRegion.from_degrees(150, -150, -15, 15), (12, 24))
    assert seam.wraps and seam.cols().tolist() == [22, 23, 0, 1]
    assert pg.region_window(pg.SphericalRegion.full_sphere(), (12, 24)).width == 24


def test_region_solid_angle_and_contains():
    g = pg.Grid()
    assert sum(c.solid_angle for c in g.cells()) == pytest.approx(4 * math.pi)
    seam = pg.SphericalRegion.from_degrees(170, -170, -5, 5)
    assert seam.contains(math.radians(179.5), 0.0) and seam.contains(math.radians(-175), 0.0)
    assert not seam.contains(0.0, 0.0)
