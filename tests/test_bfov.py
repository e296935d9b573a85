"""panogeo.bfov: exact spherical IoU of BFoV / rotated BFoV boxes, NMS, solid angle, masks, sph2pob's convention."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import panogeo as pg
from panogeo.conventions import rotation_from_ypr


def _lattice(n: int) -> np.ndarray:
    return pg.fibonacci_directions(n)


def _inside(points, box) -> np.ndarray:
    """The footprint of Camera.from_degrees(lon, lat, roll, fov_x, fov_y), in float64, written out independently."""
    b = np.asarray(box, np.float64)
    roll = b[4] if len(b) == 5 else 0.0
    cam = points @ rotation_from_ypr(*np.deg2rad([b[0], b[1], roll]))
    tx, ty = math.tan(math.radians(b[2]) / 2), math.tan(math.radians(b[3]) / 2)
    return (cam[:, 2] > 0) & (np.abs(cam[:, 0]) <= tx * cam[:, 2]) & (np.abs(cam[:, 1]) <= ty * cam[:, 2])


@pytest.fixture(scope="module")
def lattice():
    return _lattice(1_000_000)


BOXES = np.array([
    [0, 0, 60, 40, 0], [179.5, 10, 30, 30, 20], [-180, -3, 50, 20, -30], [0, 89, 50, 50, 10], [120, -90, 40, 70, 44],
    [33, 12, 0.05, 0.08, 5], [0, 0, 179.9, 179.9, 0], [-60, 20, 179.9, 10, 45], [10, -30, 170, 120, -90],
], float)


def test_identical_boxes_give_exactly_one():
    iou = np.asarray(pg.bfov_iou(BOXES, BOXES))
    assert np.all(iou == 1.0), iou
    assert np.all(np.asarray(jax.jit(pg.bfov_iou)(BOXES, BOXES)) == 1.0)
    assert np.all(np.asarray(pg.bfov_iou(BOXES[:, :4], BOXES[:, :4])) == 1.0)


def test_far_boxes_give_exactly_zero():
    a = np.array([[0, 0, 60, 40, 0], [0, 80, 20, 20, 0], [179, 0, 30, 30, 45], [10, 10, 0.1, 0.1, 0]])
    b = np.array([[90, 0, 60, 40, 0], [0, -80, 20, 20, 0], [0, 0, 30, 30, 10], [10.2, 10, 0.1, 0.1, 0]])
    assert np.all(np.asarray(pg.bfov_iou(a, b)) == 0.0)
    assert float(pg.bfov_iou([0, 0, 20, 20], [20, 0, 20, 20])) == 0.0  # touching sides


def test_a_pair_split_by_the_seam_matches_the_pair_turned_away_from_it():
    rng = np.random.default_rng(1)
    a = np.stack([np.full(20, 179.0), rng.uniform(-60, 60, 20), rng.uniform(10, 90, 20), rng.uniform(10, 90, 20), rng.uniform(-45, 45, 20)], -1)
    b = a + np.stack([rng.uniform(-20, 20, 20), rng.uniform(-10, 10, 20), rng.uniform(-5, 5, 20), rng.uniform(-5, 5, 20), rng.uniform(-20, 20, 20)], -1)
    b[:, 0] = (b[:, 0] + 180) % 360 - 180  # on the other side of the seam for about half of them
    assert np.mean(np.sign(b[:, 0]) != np.sign(a[:, 0])) > 0.2
    seam = np.asarray(pg.bfov_iou(a, b))
    for turn in (-179.0, -90.0, 37.5):
        a2, b2 = a.copy(), b.copy()
        a2[:, 0] = (a2[:, 0] + turn + 180) % 360 - 180
        b2[:, 0] = (b2[:, 0] + turn + 180) % 360 - 180
        np.testing.assert_allclose(np.asarray(pg.bfov_iou(a2, b2)), seam, atol=2e-5)
    assert seam.min() > 0.05  # real overlaps, not zeros agreeing


def test_swapping_a_and_b_changes_nothing():
    rng = np.random.default_rng(2)
    a = np.stack([rng.uniform(-180, 180, 200), rng.uniform(-90, 90, 200), rng.uniform(1, 170, 200), rng.uniform(1, 170, 200), rng.uniform(-90, 90, 200)], -1)
    b = a + rng.normal(0, 15, a.shape)
    b[:, 2:4] = np.clip(b[:, 2:4], 1, 170)
    ab, ba = np.asarray(pg.bfov_iou(a, b)), np.asarray(pg.bfov_iou(b, a))
    np.testing.assert_allclose(ab, ba, atol=2e-5)
    assert (ab > 0.1).sum() > 50


def _pairs(rng, n):
    a = np.stack([rng.uniform(-180, 180, n), np.rad2deg(np.arcsin(rng.uniform(-1, 1, n))), rng.uniform(20, 120, n), rng.uniform(20, 120, n), rng.uniform(-45, 45, n)], -1)
    b = a.copy()
    b[:, :2] += rng.uniform(-0.4, 0.4, (n, 2)) * a[:, 2:4]
    b[:, 1] = np.clip(b[:, 1], -90, 90)
    b[:, 2:] = np.stack([rng.uniform(20, 120, n), rng.uniform(20, 120, n), rng.uniform(-45, 45, n)], -1)
    return a, b


def test_the_dense_count_on_the_sphere_agrees(lattice):
    # The lattice itself against the analytic solid angle.
    for box in ([0, 0, 30, 20], [10, 90, 60, 60, 30], [0, 0, 170, 170]):
        counted = np.count_nonzero(_inside(lattice, box)) * 4 * math.pi / len(lattice)
        assert counted == pytest.approx(float(pg.bfov_solid_angle(box)), rel=2e-3)
    rng = np.random.default_rng(3)
    a, b = _pairs(rng, 12)
    # Over a pole, across the seam, and the widest boxes.
    a = np.concatenate([a, [[0, 85, 60, 40, 30], [179, 0, 50, 40, -20], [0, 0, 179.9, 120, 0]]])
    b = np.concatenate([b, [[150, 80, 50, 70, -10], [-172, 8, 40, 60, 40], [30, 20, 100, 179.9, 45]]])
    iou = np.asarray(jax.jit(pg.bfov_iou)(a, b))
    for x, y, got in zip(a, b, iou):
        ia, ib = _inside(lattice, x), _inside(lattice, y)
        assert got == pytest.approx(np.count_nonzero(ia & ib) / np.count_nonzero(ia | ib), abs=5e-3), (x, y)
    assert np.mean(iou > 0.1) > 0.5


def test_nested_and_tiny_boxes():
    # A box inside another: IoU is the ratio of solid angles.
    big, small = np.array([20, 30, 80, 60, 10]), np.array([25, 28, 20, 10, -30])
    ratio = float(pg.bfov_solid_angle(small) / pg.bfov_solid_angle(big))
    assert float(pg.bfov_iou(big, small)) == pytest.approx(ratio, rel=1e-6)
    assert float(pg.bfov_intersection(big, small)) == pytest.approx(float(pg.bfov_solid_angle(small)), rel=1e-6)
    # Tiny boxes are planar rectangles: half-overlapping squares give 1/3, at the equator and near a pole.
    for lat in (0.0, 75.0):
        got = float(pg.bfov_iou([10, lat, 0.1, 0.1], [10, lat + 0.05, 0.1, 0.1]))
        assert got == pytest.approx(1 / 3, abs=2e-3)


def test_pairwise_matrix_by_broadcasting():
    a, b = BOXES[:4], BOXES[2:7]
    m = np.asarray(pg.bfov_iou(a[:, None], b[None]))
    assert m.shape == (4, 5)
    assert m[2, 0] == 1.0 and m[3, 1] == 1.0
    np.testing.assert_allclose(m[1], np.asarray(pg.bfov_iou(a[1], b)))


def test_gradient_is_finite_at_touching_boxes_and_equals_finite_differences():
    g = jax.grad(pg.bfov_iou)
    for a, b in (([0.0, 0, 20, 20], [20.0, 0, 20, 20]), ([0.0, 0, 20, 20, 0], [0.0, 20, 20, 20, 0]), ([0.0, 0, 20, 20], [0.0, 0, 20, 20]),
                 ([0.0, 0, 20, 20], [0.0, 0, 10, 10]), ([0.0, 89.9, 20, 20, 0], [180.0, 89.9, 20, 20, 0])):
        grad = np.asarray(g(jnp.asarray(a), jnp.asarray(b)))
        assert np.all(np.isfinite(grad)), (a, b, grad)
    a, b = jnp.asarray([5.0, 10, 40, 30, 20]), jnp.asarray([-170.0 + 180, 25, 35, 45, -10])
    grad = np.asarray(g(a, b), np.float64)
    h = 0.01
    fd = [(float(pg.bfov_iou(a + h * e, b)) - float(pg.bfov_iou(a - h * e, b))) / (2 * h) for e in np.eye(5, dtype=np.float32)]
    np.testing.assert_allclose(grad, fd, atol=3e-4)
    assert np.abs(grad).max() > 1e-3
    # As a loss under vmap and jit.
    v = jax.jit(jax.vmap(jax.grad(pg.bfov_iou)))(jnp.asarray(BOXES[:5]), jnp.asarray(BOXES[1:6]))
    assert np.all(np.isfinite(np.asarray(v)))


def test_nms_keeps_the_expected_boxes():
    boxes = np.array([
        [0, 0, 40, 40],        # 0: best
        [8, 0, 40, 40],        # 1: mostly box 0 -> dropped
        [90, 0, 40, 40],       # 2: far away -> kept
        [179, 0, 30, 30],      # 3: on the seam -> kept
        [-178, 0, 30, 30],     # 4: box 3 across the seam (IoU ~0.8) -> dropped
        [30, 0, 40, 40],       # 5: overlaps the dropped box 1 by more than 0.25, box 0 by less -> kept (greedy)
    ], float)
    scores = np.array([0.9, 0.8, 0.5, 0.7, 0.95, 0.6])
    iou = np.asarray(pg.bfov_iou(boxes[:, None], boxes[None]))
    assert iou[0, 1] > 0.5 and iou[3, 4] > 0.5 and iou[1, 5] > 0.25 > iou[0, 5]
    keep = np.asarray(pg.bfov_nms(boxes, scores, 0.25))
    # Box 4 has the best score, so it is the seam pair's survivor.
    assert keep.tolist() == [True, False, True, False, True, True]
    assert np.asarray(jax.jit(pg.bfov_nms, static_argnums=2)(boxes, scores, 0.25)).tolist() == keep.tolist()
    assert np.asarray(pg.bfov_nms(boxes, scores, 0.99)).all()


def test_solid_angle_and_the_erp_mask():
    assert float(pg.bfov_solid_angle([0, 0, 90, 90])) == pytest.approx(2 * math.pi / 3, rel=1e-6)  # a cube face
    h, w = 512, 1024
    rows = pg.erp_row_solid_angles(h)
    for box in ([0, 0, 60, 40], [179, 10, 50, 30, 30], [0, 90, 40, 40, 0], [-90, -70, 100, 60, -45]):
        m = np.asarray(pg.bfov_mask(np.asarray(box, float), (h, w)))
        assert m.shape == (h, w)
        assert float((m * rows[:, None]).sum()) == pytest.approx(float(pg.bfov_solid_angle(box)), rel=0.02)
        # The same pixels as the camera's own footprint (its pixel area, FoV over the pixel edges).
        lon, lat = pg.erp_grid_lonlat((h, w))
        _, _, in_view = pg.bfov_camera(np.asarray(box, float), width=256).project(np.asarray(pg.lonlat_to_vec(np.asarray(lon, np.float64), np.asarray(lat, np.float64))))
        assert np.mean(m != np.asarray(in_view)) < 1e-4
    stack = np.asarray(pg.bfov_mask(BOXES[:3], (64, 128)))
    assert stack.shape == (3, 64, 128)


@pytest.mark.parametrize("box", [[20, 10, 50, 30, 0], [179, -5, 40, 60, 0], [0, 80, 40, 40, 0], [60, -88, 30, 30, 0]])
def test_box_from_its_own_mask(box):
    hw = (512, 1024)
    mask = np.asarray(pg.bfov_mask(np.asarray(box, float), hw))
    got = pg.bfov_from_mask(mask)
    assert got.shape == (5,) and got[4] == 0.0
    assert np.all(np.asarray(pg.bfov_mask(got, hw)) >= mask)  # holds every pixel
    # Tight: the mask's pixels stop within about a pixel of the box's sides.
    assert float(pg.bfov_iou(got, np.asarray(box, float))) > 0.97
    np.testing.assert_allclose(got[2:4], box[2:4], atol=1.0)


def test_box_from_a_mask_with_roll():
    box = np.array([-40.0, 25.0, 60.0, 20.0, 30.0])
    mask = np.asarray(pg.bfov_mask(box, (512, 1024)))
    plain, rolled = pg.bfov_from_mask(mask), pg.bfov_from_mask(mask, roll=True)
    assert float(pg.bfov_solid_angle(rolled)) < 0.8 * float(pg.bfov_solid_angle(plain))
    assert float(pg.bfov_iou(rolled, box)) > 0.95
    assert np.all(np.asarray(pg.bfov_mask(rolled, mask.shape)) >= mask)
    assert pg.bfov_from_mask(np.zeros((8, 16), bool)) is None
    with pytest.raises(ValueError, match="180"):
        pg.bfov_from_mask(np.ones((8, 16), bool))
    with pytest.raises(ValueError, match="2-D"):
        pg.bfov_from_mask(np.ones((2, 8, 16), bool))


def test_a_box_is_its_camera():
    cam = pg.bfov_camera(np.array([[10.0, 20, 60, 40, 5]]), width=64)
    assert cam.batch_shape == (1,) and cam.width == 64
    np.testing.assert_allclose(np.rad2deg([cam.yaw[0], cam.pitch[0], cam.roll[0], cam.fov_x[0], cam.fov_y[0]]), [10, 20, 5, 60, 40])
    np.testing.assert_allclose(pg.bfov_from_camera(cam), [[10, 20, 60, 40, 5]])


def _sph2pob_inside(box_deg, points):
    """The rotated BFoV of AntXinyuan/sph2pob's unbiased IoU, written from sphdet/iou/unbiased_iou_rbfov.py:4-74:
    theta/phi spherical angles in its z-up frame (4-8), the side normals of the tangent-plane box (56-69), turned
    about the centre by gamma with Rodrigues' formula (10-40, 71-74); inside = on the inner side of all four."""
    theta, phi, fx, fy, gamma = np.deg2rad(box_deg)
    look = np.array([np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)])
    right = np.array([-np.sin(theta), np.cos(theta), 0.0])
    up = np.array([-np.cos(phi) * np.cos(theta), -np.cos(phi) * np.sin(theta), np.sin(phi)])
    normals = [-np.cos(fx / 2) * right + np.sin(fx / 2) * look, np.cos(fx / 2) * right + np.sin(fx / 2) * look,
               -np.cos(fy / 2) * up + np.sin(fy / 2) * look, np.cos(fy / 2) * up + np.sin(fy / 2) * look]
    k = look
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    rot = np.eye(3) + np.sin(gamma) * kx + (1 - np.cos(gamma)) * kx @ kx
    normals = np.stack([rot @ n for n in normals])
    # Its points: theta = lon + 180, phi = 90 - lat (sphdet/bbox/box_formator.py:51-55).
    lon, lat = pg.vec_to_lonlat(points)
    th, ph = lon + np.pi, np.pi / 2 - lat
    p = np.stack([np.sin(ph) * np.cos(th), np.sin(ph) * np.sin(th), np.cos(ph)], -1)
    return np.all(p @ normals.T >= 0, -1)


def test_sph2pob_boxes_are_the_same_pixels():
    pts = _lattice(200_000)
    for theta_box in ([200, 60, 70, 20, 30], [90, 120, 50, 30, -40], [359, 90, 40, 60, 60], [0, 30, 100, 40, 0]):
        ours = pg.from_sph2pob(np.asarray(theta_box, float))
        assert np.array_equal(_sph2pob_inside(theta_box, pts), _inside(pts, ours))
        np.testing.assert_allclose(pg.to_sph2pob(ours), theta_box, atol=1e-9)
    np.testing.assert_allclose(pg.from_sph2pob(np.array([180.0, 90, 30, 20])), [0, 0, 30, 20])
    assert np.asarray(pg.to_sph2pob(jnp.asarray([[-180.0, 0, 10, 10]]))).tolist() == [[0.0, 90.0, 10.0, 10.0]]


def test_bad_boxes_raise_and_traced_ones_are_clipped():
    with pytest.raises(ValueError, match="strictly between 0 and 180"):
        pg.bfov_iou([0, 0, 180, 10], [0, 0, 10, 10])
    with pytest.raises(ValueError, match="strictly between 0 and 180"):
        pg.bfov_solid_angle([0, 0, 0, 10])
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\) or \(\.\.\., 5\)"):
        pg.bfov_iou([0, 0, 10], [0, 0, 10, 10])
    with pytest.raises(ValueError, match="finite"):
        pg.bfov_iou([np.nan, 0, 10, 10], [0, 0, 10, 10])
    with pytest.raises(ValueError, match="scores"):
        pg.bfov_nms(BOXES[:3], np.ones(2), 0.5)
    # Under jit a FoV of 180 is the widest valid one, not NaN.
    got = float(jax.jit(pg.bfov_iou)(jnp.asarray([0.0, 0, 180, 40]), jnp.asarray([0.0, 0, 179.9, 40])))
    assert got == 1.0


def test_fibonacci_directions_are_unit_vectors_that_measure_solid_angles():
    pts = pg.fibonacci_directions(100_000)
    assert pts.shape == (100_000, 3) and pts.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(pts, axis=-1), 1.0, atol=1e-12)
    # A cap of half-angle a has solid angle 2 pi (1 - cos a): counted around three axes.
    for axis in np.eye(3):
        for a in (0.2, 1.0, 2.5):
            counted = np.mean(pts @ axis > math.cos(a)) * 4 * math.pi
            assert abs(counted - 2 * math.pi * (1 - math.cos(a))) < 2e-3 * 4 * math.pi
