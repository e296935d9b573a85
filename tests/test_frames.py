"""panogeo <-> OpenCV / OpenGL frames: round trips, known cases, and OpenCV's / OpenGL's own projection formulas."""

import jax.numpy as jnp
import numpy as np
import pytest

import panogeo as pg
from panogeo import frames


def _random_rotations(n, seed):
    rng = np.random.default_rng(seed)
    return pg.rotation_from_ypr(rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.5, 1.5, n), rng.uniform(-np.pi, np.pi, n))


@pytest.mark.parametrize("to, back", [(frames.rays_to_opencv, frames.rays_from_opencv), (frames.rays_to_opengl, frames.rays_from_opengl)])
def test_ray_round_trip(to, back):
    v = np.random.default_rng(0).normal(size=(7, 5, 3))
    np.testing.assert_allclose(back(to(v)), v, atol=0)
    assert not np.allclose(to(v), v)
    out = to(jnp.asarray(v, jnp.float32))  # jax in, jax out
    assert isinstance(out, jnp.ndarray) and np.allclose(out, to(v), atol=1e-6)


@pytest.mark.parametrize("to, back", [(frames.rotation_to_opencv, frames.rotation_from_opencv),
                                      (frames.rotation_to_opengl, frames.rotation_from_opengl)])
def test_rotation_round_trip_stays_a_proper_rotation(to, back):
    r = _random_rotations(20, 1)
    c = to(r)
    np.testing.assert_allclose(back(c), r, atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(c), 1.0, atol=1e-12)
    np.testing.assert_allclose(c @ np.swapaxes(c, -1, -2), np.broadcast_to(np.eye(3), c.shape), atol=1e-12)
    # A rotation and a ray convert together: (F R F)(F d) = F (R d).
    d = np.random.default_rng(2).normal(size=(20, 3))
    ray_to = frames.rays_to_opencv if to is frames.rotation_to_opencv else frames.rays_to_opengl
    np.testing.assert_allclose(np.einsum("nij,nj->ni", c, ray_to(d)), ray_to(np.einsum("nij,nj->ni", r, d)), atol=1e-12)


def test_known_cases():
    fwd, up = np.array([0.0, 0, 1]), np.array([0.0, 1, 0])
    np.testing.assert_array_equal(frames.rays_to_opencv(up), [0, -1, 0])
    np.testing.assert_array_equal(frames.rays_to_opencv(fwd), [0, 0, 1])
    np.testing.assert_array_equal(frames.rays_to_opengl(fwd), [0, 0, -1])
    # A camera turned 90 degrees right looks along world +x: OpenCV's optical axis +z and OpenGL's -z both go there.
    r = pg.rotation_from_ypr(np.pi / 2, 0.0, 0.0)
    np.testing.assert_allclose(frames.rotation_to_opencv(r) @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(frames.rotation_to_opengl(r) @ [0, 0, -1], [1, 0, 0], atol=1e-15)
    # Pitched up 30 degrees: OpenCV's camera looks towards world -y (up), OpenGL's towards +y.
    r = pg.rotation_from_ypr(0.0, np.pi / 6, 0.0)
    np.testing.assert_allclose(frames.rotation_to_opencv(r) @ [0, 0, 1], [0, -0.5, np.sqrt(3) / 2], atol=1e-15)
    np.testing.assert_allclose(frames.rotation_to_opengl(r) @ [0, 0, -1], [0, 0.5, -np.sqrt(3) / 2], atol=1e-15)


def test_opencv_project_points_equals_camera_project():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(3)
    cams = pg.Camera.from_degrees(rng.uniform(-180, 180, 8), rng.uniform(-80, 80, 8), rng.uniform(-90, 90, 8), rng.uniform(40, 110, 8), width=64, height=48)
    k, r = frames.opencv_camera(cams)
    for i in range(8):
        cam = cams[i]
        # World points in front of the camera, written in panogeo's frame and then in OpenCV's.
        d = cam.rotation() @ np.stack([rng.uniform(-0.5, 0.5, 30), rng.uniform(-0.4, 0.4, 30), np.ones(30)])
        pts = d.T * rng.uniform(1, 5, (30, 1))
        xy, in_front, _ = cam.project(pts)
        assert in_front.all()
        ref, _ = cv2.projectPoints(frames.rays_to_opencv(pts), cv2.Rodrigues(r[i])[0], np.zeros(3), k[i], None)
        np.testing.assert_allclose(ref[:, 0], xy, atol=1e-6)


def test_opengl_view_and_projection_matrices_equal_camera_project():
    rng = np.random.default_rng(4)
    cam = pg.Camera.from_degrees(35.0, -20.0, 10.0, 80.0, width=64, height=40)
    near, far = 0.1, 100.0
    view = np.eye(4)
    view[:3, :3] = frames.rotation_to_opengl(cam.rotation()).T  # world -> eye
    tx, ty = 1 / np.tan(float(cam.fov_x) / 2), 1 / np.tan(float(cam.fov_y) / 2)  # FoV over pixel edges, as glFrustum
    proj = np.array([[tx, 0, 0, 0], [0, ty, 0, 0], [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)], [0, 0, -1, 0]])
    d = cam.rotation() @ np.stack([rng.uniform(-0.6, 0.6, 40), rng.uniform(-0.3, 0.3, 40), np.ones(40)])
    pts = (d * rng.uniform(1, 5, 40)).T
    clip = (proj @ view @ np.c_[frames.rays_to_opengl(pts), np.ones(40)].T).T
    ndc = clip[:, :3] / clip[:, 3:]
    px = np.stack([(ndc[:, 0] + 1) / 2 * cam.width - 0.5, (1 - ndc[:, 1]) / 2 * cam.height - 0.5], -1)  # glViewport, rows down
    xy, _, in_view = cam.project(pts)
    np.testing.assert_allclose(px, xy, atol=1e-9)
    assert (np.abs(ndc[:, 2]) < 1).all()
