"""panogeo's frame <-> OpenCV's and OpenGL's, for rays (vectors) and rotations.

The three frames share the ``x`` axis (right) and differ by the sign of one
other axis, so each conversion is its own inverse up to the name:

=========  ========  ========  =========  ======================================
frame      x         y         z          the camera looks along
=========  ========  ========  =========  ======================================
panogeo    right     up        forward    ``+z`` (`panogeo.conventions`)
OpenCV     right     down      forward    ``+z`` (image rows grow with ``+y``)
OpenGL     right     up        backward   ``-z``
=========  ========  ========  =========  ======================================

A world frame is written with the same axes as its camera frame at
``yaw = pitch = roll = 0`` (world ``y`` is up for panogeo and OpenGL, down
for OpenCV). A rotation here is camera-to-world (``d_world = R @ d_camera``,
as `panogeo.Camera.rotation`); OpenCV's extrinsic ``R`` in
``x_cam = R x_world + t`` is its transpose (`opencv_camera`).
Drawn with physical axes panogeo's frame is left-handed (``x`` cross ``y``
points backward), OpenCV's and OpenGL's are right-handed; every rotation
matrix stays proper (determinant +1) through the conversions.

Every function broadcasts over leading axes and computes in numpy for host
inputs and in ``jax.numpy`` for jax inputs.
"""

from __future__ import annotations

import numpy as np

from ._math import namespace

OPENCV_AXIS_SIGNS = (1.0, -1.0, 1.0)
"""OpenCV's axes in panogeo's: ``v_opencv = v_panogeo * OPENCV_AXIS_SIGNS``."""

OPENGL_AXIS_SIGNS = (1.0, 1.0, -1.0)
"""OpenGL's axes in panogeo's: ``v_opengl = v_panogeo * OPENGL_AXIS_SIGNS``."""


def _flip_vec(v, signs):
    xp = namespace(v)
    return xp.asarray(v) * xp.asarray(signs)


def _flip_rot(r, signs):
    s = np.asarray(signs)
    return _flip_vec(r, s[:, None] * s[None, :])


def rays_to_opencv(v):
    """panogeo vectors ``(..., 3)`` (camera or world frame) written in OpenCV's frame (``y`` down)."""
    return _flip_vec(v, OPENCV_AXIS_SIGNS)


def rays_from_opencv(v):
    """OpenCV-frame vectors ``(..., 3)`` written in panogeo's frame (inverse of `rays_to_opencv`)."""
    return _flip_vec(v, OPENCV_AXIS_SIGNS)


def rays_to_opengl(v):
    """panogeo vectors ``(..., 3)`` written in OpenGL's frame (``z`` backward)."""
    return _flip_vec(v, OPENGL_AXIS_SIGNS)


def rays_from_opengl(v):
    """OpenGL-frame vectors ``(..., 3)`` written in panogeo's frame (inverse of `rays_to_opengl`)."""
    return _flip_vec(v, OPENGL_AXIS_SIGNS)


def rotation_to_opencv(rotation):
    """A camera-to-world rotation ``(..., 3, 3)`` in panogeo's frames, written in OpenCV's (``F R F``)."""
    return _flip_rot(rotation, OPENCV_AXIS_SIGNS)


def rotation_from_opencv(rotation):
    """An OpenCV camera-to-world rotation ``(..., 3, 3)`` written in panogeo's frames (inverse of `rotation_to_opencv`)."""
    return _flip_rot(rotation, OPENCV_AXIS_SIGNS)


def rotation_to_opengl(rotation):
    """A camera-to-world rotation ``(..., 3, 3)`` in panogeo's frames, written in OpenGL's (``F R F``)."""
    return _flip_rot(rotation, OPENGL_AXIS_SIGNS)


def rotation_from_opengl(rotation):
    """An OpenGL camera-to-world rotation ``(..., 3, 3)`` written in panogeo's frames (inverse of `rotation_to_opengl`)."""
    return _flip_rot(rotation, OPENGL_AXIS_SIGNS)


def opencv_camera(camera):
    """OpenCV's ``(K, R)`` of a `Camera`: ``x_pixel ~ K (R x_world)`` with ``x_world`` in OpenCV's world frame.

    Returns:
      ``K`` ``(*B, 3, 3)`` (`intrinsics`, rows down) and the world-to-camera rotation ``R``
      ``(*B, 3, 3)`` (``cv2.Rodrigues(R)`` gives ``rvec`` for ``cv2.projectPoints`` with ``tvec = 0``).
    """
    xp = namespace(camera.yaw, camera.pitch, camera.roll)
    return camera.intrinsics(), xp.swapaxes(rotation_to_opencv(camera.rotation()), -1, -2)


__all__ = [
    "OPENCV_AXIS_SIGNS", "OPENGL_AXIS_SIGNS", "opencv_camera", "rays_from_opencv", "rays_from_opengl", "rays_to_opencv",
    "rays_to_opengl", "rotation_from_opencv", "rotation_from_opengl", "rotation_to_opencv", "rotation_to_opengl",
]
