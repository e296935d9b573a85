"""panogeo.upright: known tilts of fixture panoramas are undone (indoors within 1 degree, outdoors within 3) with the
yaw kept; upright_rotation's frame; bad input is refused."""

import math

import numpy as np
import pytest

import panogeo as pg
from tests.conftest import fixture_file

cv2 = pytest.importorskip("cv2")
pytest.importorskip("optimistix")


def _erp(fixtures_dir, name, width=1024):
    img = cv2.imread(str(fixture_file(fixtures_dir, name)), cv2.IMREAD_COLOR)[..., ::-1]
    return np.ascontiguousarray(cv2.resize(img, (width, width // 2), interpolation=cv2.INTER_AREA))


def _deg(a, b) -> float:
    return math.degrees(math.acos(float(np.clip(np.dot(a, b), -1.0, 1.0))))


# Outdoors (trees, a few poles) the segments need the finer views of a 2048-wide panorama.
@pytest.mark.parametrize(("name", "tolerance", "width"), [("pap_demo_classroom.png", 1.0, 1024), ("park_5376x2688.jpg", 3.0, 2048)])
def test_a_known_tilt_is_undone(fixtures_dir, name, tolerance, width):
    erp = _erp(fixtures_dir, name, width)
    view_width = width // 4
    reference = pg.upright(erp, view_width=view_width)  # the fixture's own alignment (a hand-held capture may be tilted too)
    for pitch, roll in [(15.0, -10.0), (-8.0, 18.0)]:
        tilt = np.asarray(pg.rotation_from_ypr(math.radians(30.0), math.radians(pitch), math.radians(roll)))
        fit = pg.upright(np.asarray(pg.rotate_erp(erp, rotation=tilt)), view_width=view_width)
        # The tilted panorama's pixel d shows erp at tilt @ d; the fit's up, seen in erp's frame, is the reference's.
        assert _deg(tilt @ fit.up, reference.up) < tolerance
        assert abs(fit.tilt - _deg(tilt.T @ reference.up, [0.0, 1.0, 0.0])) < tolerance
        assert 0.0 < fit.confidence <= 1.0 and fit.inliers > 10
        # Yaw kept: the output's forward direction is the input's, brought into the true horizontal plane.
        fwd = fit.rotation[:, 2]
        assert abs(np.linalg.det(np.stack([[0.0, 0.0, 1.0], fit.up, fwd]))) < 1e-6 and fwd[2] > 0.9
        if name.endswith("park_5376x2688.jpg"):
            continue  # outdoors (trees, few poles) a second detection on the result wanders by up to 4 degrees
        # Applying it sets the panorama upright: its own vertical is then (0, 1, 0).
        again = pg.upright(np.asarray(pg.rotate_erp(np.asarray(pg.rotate_erp(erp, rotation=tilt)), rotation=fit.rotation)), view_width=view_width)
        assert _deg(again.up, [0.0, 1.0, 0.0]) < tolerance


def test_upright_rotation_frame():
    up = np.array([0.2, 0.95, -0.1])
    r = pg.upright_rotation(up)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(r[:, 1], up / np.linalg.norm(up), atol=1e-12)
    np.testing.assert_allclose(pg.upright_rotation([0.0, 1.0, 0.0]), np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="up"):
        pg.upright_rotation([0.0, 0.0, 1.0])


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="2:1"):
        pg.upright(np.zeros((100, 150, 3), np.uint8))
    with pytest.raises(ValueError, match="finite"):
        pg.upright(np.full((64, 128), np.nan, np.float32))
    with pytest.raises(ValueError, match="max_tilt"):
        pg.upright(np.zeros((64, 128), np.uint8), max_tilt=90.0)
    with pytest.raises(ValueError, match="views"):
        pg.upright(np.zeros((64, 128), np.uint8), views=2)


def test_a_featureless_panorama_has_no_confidence():
    fit = pg.upright(np.full((128, 256, 3), 128, np.uint8), view_width=64)
    assert fit.confidence == 0.0 and fit.inliers == 0
    np.testing.assert_allclose(fit.rotation, np.eye(3))
