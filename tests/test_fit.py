"""panogeo.fit_camera: a photo rendered from a fixture panorama is found from an init and from none; a photo of
another panorama gets a low confidence; bad input is refused; the loss's gradients equal finite differences."""

import math

import numpy as np
import pytest

import panogeo as pg
from tests.conftest import fixture_file

cv2 = pytest.importorskip("cv2")
pytest.importorskip("optimistix")

TRUE = dict(yaw=40.0, pitch=-10.0, roll=4.0, fov=70.0)


def _erp(fixtures_dir, name, width=1024):
    img = cv2.imread(str(fixture_file(fixtures_dir, name)), cv2.IMREAD_COLOR)[..., ::-1]
    return np.ascontiguousarray(cv2.resize(img, (width, width // 2), interpolation=cv2.INTER_AREA))


def _photo(erp, camera, seed=0):
    """The view, with another camera's gamma, gain, white balance, noise and JPEG."""
    rng = np.random.default_rng(seed)
    x = np.asarray(pg.gaze(erp, camera)).astype(np.float32) / 255
    x = x ** 1.3 * 0.8 * np.array([1.1, 1.0, 0.9], np.float32)
    x = np.clip(x * 255 + rng.normal(0, 3, x.shape), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(x[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 70])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]


def _rotation_error_deg(a: pg.Camera, b: pg.Camera) -> float:
    r = np.asarray(a.rotation()).T @ np.asarray(b.rotation())
    return math.degrees(math.acos(np.clip((np.trace(r) - 1) / 2, -1, 1)))


@pytest.fixture(scope="module")
def scene(fixtures_dir):
    erp = _erp(fixtures_dir, "pap_demo_classroom.png")
    cam = pg.Camera.from_degrees(TRUE["yaw"], TRUE["pitch"], TRUE["roll"], TRUE["fov"], width=160, height=120)
    return erp, cam, _photo(erp, cam)


def _assert_found(fit, cam):
    assert _rotation_error_deg(fit.camera, cam) < 0.2
    assert abs(math.degrees(float(fit.camera.fov_x) - float(cam.fov_x))) < 0.5
    assert (fit.camera.width, fit.camera.height) == (160, 120)
    assert fit.confidence > 0.9 and fit.loss < 0.1 and fit.iterations > 0


def test_found_from_an_init_off_by_degrees(scene):
    erp, cam, photo = scene
    init = pg.Camera.from_degrees(TRUE["yaw"] + 8, TRUE["pitch"] - 6, TRUE["roll"] + 4, TRUE["fov"] * 1.08, width=640, height=480)
    fit = pg.fit_camera(photo, erp, init)
    _assert_found(fit, cam)
    assert fit.candidates == 0


def test_found_from_no_init(scene):
    erp, cam, photo = scene
    fit = pg.fit_camera(photo, erp, None, fov_range=(40.0, 100.0))
    _assert_found(fit, cam)
    assert fit.candidates > 1000


def test_a_photo_of_another_panorama_gets_a_low_confidence(scene, fixtures_dir):
    erp, cam, photo = scene
    other = _photo(_erp(fixtures_dir, "pap_demo_lib.jpg"), cam, seed=1)
    wrong = pg.fit_camera(other, erp, None, fov_range=(40.0, 100.0))
    right = pg.fit_camera(photo, erp, cam)
    assert wrong.confidence < 0.9 < 0.95 < right.confidence  # benchmark: 0.48-0.80 against 0.99+


def test_bad_input_is_refused(scene):
    erp, cam, photo = scene
    wide = pg.Camera(yaw=0.0, pitch=0.0, roll=0.0, fov_x=math.radians(190), fov_y=math.radians(170), width=160, height=120)
    with pytest.raises(ValueError, match="init.fov_x"):
        pg.fit_camera(photo, erp, wide)
    with pytest.raises(ValueError, match="fov_range"):
        pg.fit_camera(photo, erp, fov_range=(100.0, 40.0))
    with pytest.raises(ValueError, match="fov_range"):
        pg.fit_camera(photo, erp, fov_range=(40.0, 200.0))
    with pytest.raises(ValueError, match="2:1"):
        pg.fit_camera(photo, erp[:, :700])
    nan = pg.Camera(yaw=float("nan"), pitch=0.0, roll=0.0, fov_x=1.0, fov_y=0.8, width=160, height=120)
    with pytest.raises(ValueError, match="init must have finite"):
        pg.fit_camera(photo, erp, nan)
    with pytest.raises(ValueError, match="init must be a single camera"):
        pg.fit_camera(photo, erp, pg.Camera.from_degrees([0.0, 1.0], 0.0, width=160, height=120))
    with pytest.raises(ValueError, match="photo"):
        pg.fit_camera(photo[:4], erp, cam)


def test_loss_gradient_equals_finite_differences(scene):
    erp, cam, _ = scene
    import jax
    import jax.numpy as jnp

    grey = cv2.GaussianBlur(cv2.cvtColor(cv2.resize(erp, (256, 128), interpolation=cv2.INTER_AREA), cv2.COLOR_RGB2GRAY).astype(np.float32) / 255, (0, 0), 1.0)
    photo = np.asarray(pg.gaze(grey, pg.Camera.from_degrees(40.0, -10.0, 4.0, 70.0, width=40, height=30)))

    def loss(theta):
        fov = theta[3]
        c = pg.Camera.from_radians(theta[0], theta[1], theta[2], fov, width=40, height=30)
        return pg.photo_loss(photo, grey, c)

    theta = jnp.asarray(np.deg2rad([43.0, -8.0, 6.0, 74.0]), jnp.float32)
    grad = np.asarray(jax.grad(loss)(theta), np.float64)
    h = 2e-3
    fd = np.array([(float(loss(theta.at[i].add(h))) - float(loss(theta.at[i].add(-h)))) / (2 * h) for i in range(4)])
    assert np.all(np.abs(grad) > 1e-3)  # away from the minimum: every parameter moves the loss
    np.testing.assert_allclose(grad, fd, rtol=0.05, atol=0.02 * np.abs(fd).max())
