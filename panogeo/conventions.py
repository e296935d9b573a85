"""The one place where panogeo's geometric conventions are defined, as primitive formulas.

Every other module builds on the functions here; nothing restates a
convention. Each primitive is array-namespace generic: called with numpy
arrays or Python numbers it computes in numpy (float64, on the host, for the
planners); called with jax arrays or tracers it computes in ``jax.numpy``
(jit/vmap/grad-safe, for the kernels). See `namespace`.

World frame
    Coordinates as seen by a viewer at the sphere centre (a left-handed frame
    when drawn; OpenCV and OpenGL frames in `panogeo.frames`):
    ``x`` points right (lon = +90 deg), ``y`` points up (north pole),
    ``z`` points forward (lon = 0, lat = 0).

Spherical coordinates
    Longitude ``lon`` in radians, positive to the right (towards +x), in
    ``[-pi, pi)``; latitude ``lat`` in radians, positive up, in
    ``[-pi/2, pi/2]`` (`lonlat_to_vec`, `vec_to_lonlat`)::

        x = cos(lat) sin(lon),  y = sin(lat),  z = cos(lat) cos(lon)

ERP (equirectangular) pixels
    An ERP image has shape ``(H, W)`` or ``(H, W, C)`` with ``W == 2 H``, so
    rows and columns share one angular resolution, ``W / (2 pi)`` pixels per
    radian (`erp_pixels_per_radian`). Continuous pixel coordinates
    ``(u, v)`` = (column, row) place pixel centres on integers: pixel
    ``(row 0, col 0)`` has its centre at ``lon = -pi + pi / W`` and
    ``lat = pi/2 - pi / (2 H)`` (`lon_to_u`, `lat_to_v`)::

        u = (lon + pi) / (2 pi) * W - 0.5
        v = (pi/2 - lat) / pi * H - 0.5

    Longitude wraps: column ``-1`` is column ``W - 1``. A sample past a pole
    continues on the other side of it: row ``-1`` at column ``c`` is row
    ``0`` at column ``c + W/2`` (and likewise below the last row).

Camera orientation
    A camera's rotation maps camera coordinates to world coordinates
    (`rotation_from_ypr`, `camera_to_world`)::

        R = R_y(yaw) @ R_x(pitch) @ R_z(roll),   d_world = R @ d_camera

    with ``+yaw`` turning the view to the right (the optical axis of
    ``yaw = a`` points at ``lon = a``), ``+pitch`` tilting it up (optical
    axis at ``lat = pitch``) and ``+roll`` turning the camera clockwise about
    its optical axis as seen from behind it, so the picture's content turns
    counter-clockwise (py360convert's ``in_rot_deg``).

Pinhole (gnomonic) views
    Camera coordinates: ``x`` right, ``y`` up, ``z`` along the optical axis.
    View pixels ``(x, y)`` = (column, row) have integer centres, the
    principal point is the image centre ``((w - 1) / 2, (h - 1) / 2)``
    (`axis_center`) and rows grow downwards (`unproject`,
    `project`)::

        X_c = (x - c_x) / f_x,   Y_c = -(y - c_y) / f_y,   Z_c = 1

    A view's pixel area is ``[-0.5, w - 0.5) x [-0.5, h - 0.5)``: a direction
    is in the view when it is in front (``Z_c > 0``) and projects inside it
    (`in_pixel_area`).

    The field of view (FoV) is a full angle in radians. Two definitions are
    supported, chosen by a `FovConvention` string:

    ``"edges"`` (default, the paper's appendix and the usual pinhole model)
        the FoV spans the outer pixel *edges*: ``f = w / (2 tan(fov / 2))``.
    ``"centers"`` (py360convert's e2p / e2c)
        the FoV spans the first to the last pixel *centre*:
        ``f = (w - 1) / (2 tan(fov / 2))``. Use it to reproduce
        py360convert's sampling maps exactly.

    Pixels are square when ``f_x == f_y`` (`matching_fov`).
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any, Literal

import jax.numpy as jnp
import numpy as np

from . import _math
from ._math import namespace

FovConvention = Literal["edges", "centers"]
"""How a field of view relates to pixel positions (see the module docstring)."""

DEFAULT_FOV_CONVENTION: FovConvention = "edges"
"""The FoV convention of every constructor and kernel unless told otherwise: the FoV spans pixel edges."""

FOV_CONVENTIONS: tuple[str, ...] = ("edges", "centers")
"""Every accepted `FovConvention` value."""


def _asarray(x: Any, xp: ModuleType):
    """``x`` as an array of ``xp``; numpy keeps float64, jax takes its default float."""
    if xp is np:
        return np.asarray(x, dtype=np.result_type(x, np.float64))
    return jnp.asarray(x, dtype=jnp.result_type(x, float))


# ---------------------------------------------------------------------------
# ERP pixels <-> spherical coordinates
# ---------------------------------------------------------------------------


def erp_pixels_per_radian(width):
    """ERP pixels per radian of longitude (and of latitude, as ``W == 2 H``): ``W / (2 pi)``."""
    return width / (2.0 * math.pi)


def erp_radians_per_pixel(width):
    """Angular size of one ERP pixel, ``2 pi / W`` radians (the inverse of `erp_pixels_per_radian`)."""
    return (2.0 * math.pi) / width


def erp_width_for_pixels_per_radian(pixels_per_radian):
    """The ERP width with a given angular resolution; inverse of `erp_pixels_per_radian`."""
    return pixels_per_radian * (2.0 * math.pi)


def lon_to_u(lon, width: int):
    """ERP column coordinate of a longitude (pixel centres on integers)."""
    return (lon + math.pi) * erp_pixels_per_radian(width) - 0.5


def lat_to_v(lat, height: int):
    """ERP row coordinate of a latitude (pixel centres on integers)."""
    return (math.pi / 2.0 - lat) * erp_pixels_per_radian(2 * height) - 0.5


def u_to_lon(u, width: int):
    """Longitude of an ERP column coordinate (inverse of `lon_to_u`)."""
    return (u + 0.5) * erp_radians_per_pixel(width) - math.pi


def v_to_lat(v, height: int):
    """Latitude of an ERP row coordinate (inverse of `lat_to_v`)."""
    return math.pi / 2.0 - (v + 0.5) * erp_radians_per_pixel(2 * height)


def erp_row_solid_angles(height: int) -> np.ndarray:
    """Solid angle (steradians) of one pixel in each row of an ERP ``height`` rows high, float64 ``(H,)``.

    Exact: ``(sin(lat_top) - sin(lat_bottom)) * 2 pi / W`` with ``W = 2H``;
    the rows sum (times ``W``) to ``4 pi``.
    """
    edges = np.sin(v_to_lat(np.arange(height + 1, dtype=np.float64) - 0.5, height))
    return (edges[:-1] - edges[1:]) * erp_radians_per_pixel(2 * height)


# ---------------------------------------------------------------------------
# Directions
# ---------------------------------------------------------------------------

NORTH = (0.0, 1.0, 0.0)
"""The world's up vector: ``lonlat_to_vec(lon, lat) == cos(lat) lonlat_to_vec(lon, 0) + sin(lat) NORTH``."""


def lonlat_to_vec(lon, lat):
    """Unit vectors ``(..., 3)`` of ``(lon, lat)`` in radians (broadcast against each other)."""
    xp = namespace(lon, lat)
    lon, lat = _asarray(lon, xp), _asarray(lat, xp)
    c = xp.cos(lat)
    return xp.stack(xp.broadcast_arrays(c * xp.sin(lon), xp.sin(lat), c * xp.cos(lon)), axis=-1)


def vec_to_lonlat(vec):
    """``(lon, lat)`` in radians of (not necessarily unit) vectors ``(..., 3)``.

    ``lon`` is in ``[-pi, pi]`` and 0 at the poles, where it is undefined;
    with jax the gradients stay finite there.
    """
    xp = namespace(vec)
    vec = _asarray(vec, xp)
    return xyz_to_lonlat(vec[..., 0], vec[..., 1], vec[..., 2])


def xyz_to_lonlat(x, y, z):
    """`vec_to_lonlat` of vectors given as three arrays (what per-pixel kernels keep)."""
    return _math.atan2(x, z), _math.atan2(y, _math.safe_sqrt(x * x + z * z))


# ---------------------------------------------------------------------------
# Rotations
# ---------------------------------------------------------------------------


def _matrix(xp, rows):
    return xp.stack([xp.stack(xp.broadcast_arrays(*r), axis=-1) for r in rows], axis=-2)


def rot_y(angle):
    """Yaw rotation ``(..., 3, 3)``: turns ``+z`` towards ``+x`` by ``angle``."""
    xp = namespace(angle)
    c, s = xp.cos(angle), xp.sin(angle)
    o, i = xp.zeros_like(c), xp.ones_like(c)
    return _matrix(xp, [(c, o, s), (o, i, o), (-s, o, c)])


def rot_x(angle):
    """Pitch rotation ``(..., 3, 3)``: turns ``+z`` towards ``+y`` (up) by ``angle``."""
    xp = namespace(angle)
    c, s = xp.cos(angle), xp.sin(angle)
    o, i = xp.zeros_like(c), xp.ones_like(c)
    return _matrix(xp, [(i, o, o), (o, c, s), (o, -s, c)])


def rot_z(angle):
    """Roll rotation ``(..., 3, 3)``: turns the camera's ``+x`` towards ``-y`` by ``angle``."""
    xp = namespace(angle)
    c, s = xp.cos(angle), xp.sin(angle)
    o, i = xp.zeros_like(c), xp.ones_like(c)
    return _matrix(xp, [(c, s, o), (-s, c, o), (o, o, i)])


def rotation_from_ypr(yaw, pitch, roll=0.0):
    """Camera-to-world rotation ``R_y(yaw) R_x(pitch) R_z(roll)``, shape ``(..., 3, 3)``.

    Angles in radians, broadcast against each other.
    """
    xp = namespace(yaw, pitch, roll)
    yaw, pitch, roll = xp.broadcast_arrays(*(_asarray(a, xp) for a in (yaw, pitch, roll)))
    return rot_y(yaw) @ rot_x(pitch) @ rot_z(roll)


def camera_to_world(rotation, v):
    """``R @ v`` for camera-frame vectors ``v`` ``(..., 3)`` (broadcast against ``rotation`` ``(..., 3, 3)``)."""
    # Three explicit products: the same arithmetic in numpy and in any XLA fusion.
    return rotation[..., :, 0] * v[..., None, 0] + rotation[..., :, 1] * v[..., None, 1] + rotation[..., :, 2] * v[..., None, 2]


def world_to_camera(rotation, d):
    """``R^T @ d`` for world-frame vectors ``d`` ``(..., 3)`` (broadcast against ``rotation`` ``(..., 3, 3)``)."""
    return rotation[..., 0, :] * d[..., None, 0] + rotation[..., 1, :] * d[..., None, 1] + rotation[..., 2, :] * d[..., None, 2]


# ---------------------------------------------------------------------------
# Pinhole views
# ---------------------------------------------------------------------------


def fov_span(size, convention: FovConvention):
    """Number of pixels the FoV spans along an axis of ``size`` pixels.

    ``size`` for ``"edges"``, ``size - 1`` for ``"centers"``.
    """
    if convention == "edges":
        return size * 1.0
    if convention == "centers":
        return size - 1.0
    raise ValueError(f"convention must be one of {FOV_CONVENTIONS}, got {convention!r}")


def focal_from_fov(fov, size, *, convention: FovConvention = DEFAULT_FOV_CONVENTION):
    """Focal length in pixels, ``span / (2 tan(fov / 2))``.

    Args:
      fov: full field of view in radians; array-like of any shape.
      size: the image size (pixels) along the same axis.
      convention: ``"edges"`` or ``"centers"``.

    Returns:
      The focal length, same shape as ``fov`` (numpy float64 for host input).
    """
    xp = namespace(fov, size)
    return fov_span(size, convention) / (2.0 * xp.tan(_asarray(fov, xp) / 2.0))


def fov_from_focal(focal, size, *, convention: FovConvention = DEFAULT_FOV_CONVENTION):
    """Inverse of `focal_from_fov`: ``2 atan(span / (2 f))`` in radians."""
    xp = namespace(focal, size)
    return 2.0 * xp.arctan(fov_span(size, convention) / (2.0 * _asarray(focal, xp)))


def matching_fov(fov, size_from, size_to, *, convention: FovConvention = DEFAULT_FOV_CONVENTION):
    """The square-pixel rule: FoV along an axis of ``size_to`` pixels sharing the focal length of ``fov`` across ``size_from``."""
    return fov_from_focal(focal_from_fov(fov, size_from, convention=convention), size_to, convention=convention)


def axis_center(size):
    """Coordinate of the centre of an axis of ``size`` pixels (pixel centres on integers): ``(size - 1) / 2``."""
    return (size - 1) / 2.0


def image_center(hw: tuple[int, int]) -> tuple[float, float]:
    """``(x, y)`` = (column, row) of the centre of an ``(h, w)`` image: its principal point."""
    h, w = hw
    return axis_center(w), axis_center(h)


def in_pixel_area(coord, size):
    """True where a continuous pixel coordinate lies in the pixel area ``[-0.5, size - 0.5)``."""
    return (coord >= -0.5) & (coord < size - 0.5)


def unproject(x, y, fx, fy, cx, cy):
    """Tangent-plane coordinates ``(X_c, Y_c)`` (``Z_c = 1``) of view pixel coordinates ``(x, y)``."""
    return (x - cx) / fx, -(y - cy) / fy


def pixel_ray_coefficients(rotation, fx, fy, cx, cy):
    """The world-frame ray of view pixel ``(x, y)`` as an affine map: ``ray = x * a + y * b + c``.

    The same ray as ``camera_to_world(R, (X_c, Y_c, 1))`` with ``(X_c, Y_c) = unproject(x, y, ...)``,
    rearranged so that a pixel's ray costs six multiply-adds and no division:
    ``a = R[:, 0] / fx``, ``b = -R[:, 1] / fy``, ``c = R[:, 2] - cx a - cy b``.

    Args:
      rotation: ``(..., 3, 3)`` camera-to-world rotations.
      fx: horizontal focal length in pixels, broadcast against ``rotation[..., 0, 0]`` (as are the others).
      fy: vertical focal length in pixels.
      cx: principal point column.
      cy: principal point row.

    Returns:
      ``(..., 3, 3)``: rows ``a``, ``b``, ``c`` (each an ``(x, y, z)`` world vector).
    """
    xp = namespace(rotation, fx, fy, cx, cy)
    rotation = _asarray(rotation, xp)
    fx, fy, cx, cy = (_asarray(v, xp)[..., None] for v in (fx, fy, cx, cy))
    a = rotation[..., :, 0] / fx
    b = -rotation[..., :, 1] / fy
    return xp.stack([a, b, rotation[..., :, 2] - cx * a - cy * b], axis=-2)


def plane_rays(rotation, xs, ys):
    """World-frame rays ``R @ (X_c, Y_c, 1)`` of a grid of tangent-plane coordinates.

    Args:
      rotation: ``(..., 3, 3)`` camera-to-world rotations.
      xs: ``(..., w)`` values of ``X_c`` (one per column); ys: ``(..., h)`` of ``Y_c`` (one per row).

    Returns:
      ``(..., h, w, 3)`` rays (not normalised).
    """
    r = rotation[..., None, None, :, :]
    return r[..., :, 0] * xs[..., None, :, None] + r[..., :, 1] * ys[..., :, None, None] + r[..., :, 2]


def project(cam, fx, fy, cx, cy):
    """View pixel coordinates of camera-frame vectors ``cam`` ``(..., 3)``.

    Returns:
      ``(x, y, in_front)``; ``in_front`` is ``Z_c > 0`` (behind the camera
      ``x, y`` are finite but meaningless).
    """
    return project_xyz(cam[..., 0], cam[..., 1], cam[..., 2], fx, fy, cx, cy)


def project_xyz(x_c, y_c, z_c, fx, fy, cx, cy):
    """`project` of camera-frame coordinates given as three arrays (what per-pixel kernels keep)."""
    xp = namespace(x_c, y_c, z_c, fx, fy)
    in_front = z_c > 0
    inv_z = 1.0 / xp.where(in_front, z_c, 1.0)
    return cx + fx * x_c * inv_z, cy - fy * y_c * inv_z, in_front
