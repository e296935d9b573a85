"""panogeo.view_mask_region / view_border_contact: the spherical region of a view mask and where the view cuts it."""

import math

import numpy as np
import pytest

import panogeo as pg

ERP = (1024, 2048)
PX = math.degrees(math.pi / ERP[0])  # one ERP pixel in degrees


def _erp_region(mask, cam):
    res = pg.backproject_window(mask, cam, ERP, mode="nearest")
    return pg.mask_region(res.window.paste(np.asarray(res.values), fill=False))


def _close(a, b, tol):
    da, db = a.to_degrees(), b.to_degrees()
    for k in da:
        assert da[k] == pytest.approx(db[k], abs=tol), (k, da, db)


@pytest.mark.parametrize(
    "yaw, pitch, fov, rows, cols",
    [
        (30, 10, 60, slice(40, 160), slice(30, 120)),  # plain
        (180, 0, 60, slice(50, 150), slice(20, 180)),  # across the seam
        (-170, -20, 90, slice(10, 20), slice(10, 40)),  # small, off-centre, near the seam
        (0, 85, 60, slice(50, 150), slice(50, 150)),  # holds the north pole
        (0, -80, 50, slice(60, 140), slice(60, 140)),  # holds the south pole
        (45, 60, 40, slice(150, 200), slice(0, 200)),  # high, not holding the pole
    ],
)
def test_region_equals_the_back_projected_masks_region(yaw, pitch, fov, rows, cols):
    cam = pg.Camera.from_degrees(yaw, pitch, 0.0, fov, width=200, height=200)
    m = np.zeros((200, 200), bool)
    m[rows, cols] = True
    r = pg.view_mask_region(m, cam)
    _close(r, _erp_region(m, cam), 1.5 * PX)  # the ERP one is quantised to whole ERP pixels
    assert r.crosses_seam == (yaw == 180)
    assert r.full_turn == (abs(pitch) >= 80)
    if pitch >= 80:
        assert r.lat_max == pytest.approx(math.pi / 2)
    if pitch <= -80:
        assert r.lat_min == pytest.approx(-math.pi / 2)


def test_region_of_a_view_through_the_seam_is_one_arc():
    cam = pg.Camera.from_degrees(180, 0, 0, 90, width=100, height=100)
    r = pg.view_mask_region(np.ones((100, 100), bool), cam)
    assert r.crosses_seam and r.lon_width == pytest.approx(math.radians(90), abs=1e-9)
    assert r.lon_center == pytest.approx(-math.pi, abs=1e-9) or r.lon_center == pytest.approx(math.pi, abs=1e-9)
    # The top edge is a great circle: highest in its middle (45 deg), lower at the corners (35.3 deg).
    assert r.lat_max == pytest.approx(math.pi / 4, abs=1e-9)
    assert pg.view_mask_region(np.zeros((100, 100), bool), cam) is None


def test_border_contact_names_the_sides_and_gives_their_rays():
    cam = pg.Camera.from_degrees(20, -10, 0, 70, width=120, height=80)
    m = np.zeros((80, 120), bool)
    m[30:50, 100:] = True  # reaches the right side with 20 pixels
    m[0, 10:13] = True  # three stray pixels on the top
    contact = pg.view_border_contact(m, cam)
    assert list(contact) == ["right", "top"]
    rays = np.asarray(cam.pixel_rays())
    np.testing.assert_allclose(contact["right"], rays[30:50, 119], atol=1e-6)
    assert list(pg.view_border_contact(m, cam, tolerance=3)) == ["right"]
    assert pg.view_border_contact(m, cam, tolerance=20) == {}
    inner = np.zeros((80, 120), bool)
    inner[10:70, 10:110] = True
    assert pg.view_border_contact(inner, cam) == {}


def test_extend_pushes_a_cut_mask_out_on_the_image_plane():
    cam = pg.Camera.from_degrees(0, 0, 0, 60, width=200, height=200)
    m = np.zeros((200, 200), bool)
    m[90:110, 100:] = True  # from the centre column to the right border: cut there
    plain = pg.view_mask_region(m, cam)
    pushed = pg.view_mask_region(m, cam, extend=1.0)
    assert math.degrees(plain.lon_max) == pytest.approx(30.0, abs=1e-6)
    # Its extent on the image plane is tan(30 deg) (the centre to the border): pushed as far again.
    assert math.degrees(pushed.lon_max) == pytest.approx(math.degrees(math.atan(2 * math.tan(math.radians(30)))), abs=1e-6)
    assert pushed.lon_min == pytest.approx(plain.lon_min) and pushed.lat_min == pytest.approx(plain.lat_min, abs=1e-3)
    inside = np.zeros((200, 200), bool)
    inside[90:110, 100:190] = True  # not cut: nothing to push
    _close(pg.view_mask_region(inside, cam, extend=1.0), pg.view_mask_region(inside, cam), 1e-9)
    assert pg.view_mask_region(m, cam, extend=1.0, tolerance=20) == plain  # 20 cut pixels: within the tolerance


def test_extend_over_the_pole_takes_the_pole_in():
    cam = pg.Camera.from_degrees(0, 50, 0, 60, width=200, height=200)  # top edge at 80 degrees
    m = np.zeros((200, 200), bool)
    m[:60, 80:120] = True  # cut by the top border
    plain = pg.view_mask_region(m, cam)
    assert not plain.full_turn and plain.lat_max < math.radians(81)
    pushed = pg.view_mask_region(m, cam, extend=1.0)
    assert pushed.full_turn and pushed.lat_max == pytest.approx(math.pi / 2) and pushed.lat_min == pytest.approx(plain.lat_min, abs=1e-3)


def test_bad_arguments_are_named():
    cam = pg.Camera.from_degrees(0, 0, 0, 60, width=20, height=10)
    with pytest.raises(ValueError, match="mask must have the camera's shape"):
        pg.view_mask_region(np.ones((20, 20), bool), cam)
    with pytest.raises(ValueError, match="extend"):
        pg.view_mask_region(np.ones((10, 20), bool), cam, extend=-1.0)
    with pytest.raises(ValueError, match="tolerance"):
        pg.view_border_contact(np.ones((10, 20), bool), cam, tolerance=-1)
    with pytest.raises(ValueError, match="single camera"):
        pg.view_mask_region(np.ones((10, 20), bool), pg.Camera.from_degrees([0, 1], 0, 0, 60, width=20, height=10))
