"""The one place where panogeo's geometric conventions are defined.

Every other module imports from here; nothing restates a convention.

World frame
    Right-handed coordinates as seen by a viewer at the sphere centre:
    ``x`` points right (lon = +90 deg), ``y`` points up (north pole),
    ``z`` points forward (lon = 0, lat = 0).

Spherical coordinates
    Longitude ``lon`` in radians, positive to the right (towards +x), in
    ``[-pi, pi)``; latitude ``lat`` in radians, positive up, in
    ``[-pi/2, pi/2]``::

        x = cos(lat) sin(lon),  y = sin(lat),  z = cos(lat) cos(lon)

ERP (equirectangular) pixels
    An ERP image has shape ``(H, W)`` or ``(H, W, C)`` with ``W == 2 H``.
    Continuous pixel coordinates ``(u, v)`` = (column, row) place pixel
    centres on integers: pixel ``(row 0, col 0)`` has its centre at
    ``lon = -pi + pi / W`` and ``lat = pi/2 - pi / (2 H)``::

        u = (lon + pi) / (2 pi) * W - 0.5
        v = (pi/2 - lat) / pi * H - 0.5

    Longitude wraps: column ``-1`` is column ``W - 1``. A sample past a pole
    continues on the other side of it: row ``-1`` at column ``c`` is row
    ``0`` at column ``c + W/2`` (and likewise below the last row).

Camera orientation
    A camera's rotation maps camera coordinates to world coordinates::

        R = R_y(yaw) @ R_x(pitch) @ R_z(roll),   d_world = R @ d_camera

    with ``+yaw`` turning the view to the right (the optical axis of
    ``yaw = a`` points at ``lon = a``), ``+pitch`` tilting it up (optical
    axis at ``lat = pitch``) and ``+roll`` turning the camera clockwise about
    its optical axis as seen from behind it, so the picture's content turns
    counter-clockwise (py360convert's ``in_rot_deg``).

Pinhole (gnomonic) views
    Camera coordinates: ``x`` right, ``y`` up, ``z`` along the optical axis.
    View pixels ``(x, y)`` = (column, row) have integer centres, the
    principal point is the image centre ``((w - 1) / 2, (h - 1) / 2)`` and
    rows grow downwards::

        X_c = (x - c_x) / f_x,   Y_c = -(y - c_y) / f_y,   Z_c = 1

    The field of view (FoV) is a full angle in radians. Two definitions are
    supported, chosen by a :data:`FovConvention` string:

    ``"edges"`` (default, the paper's appendix and the usual pinhole model)
        the FoV spans the outer pixel *edges*: ``f = w / (2 tan(fov / 2))``.
    ``"centers"`` (py360convert's e2p / e2c)
        the FoV spans the first to the last pixel *centre*:
        ``f = (w - 1) / (2 tan(fov / 2))``. Use it to reproduce
        py360convert's sampling maps exactly.
"""

from __future__ import annotations

import math
from typing import Literal

FovConvention = Literal["edges", "centers"]
"""How a field of view relates to pixel positions (see the module docstring)."""

DEFAULT_FOV_CONVENTION: FovConvention = "edges"

FOV_CONVENTIONS: tuple[str, ...] = ("edges", "centers")


def fov_span(size: int, convention: FovConvention) -> float:
    """Number of pixels the FoV spans along an axis of ``size`` pixels.

    ``size`` for ``"edges"``, ``size - 1`` for ``"centers"``.
    """
    if convention == "edges":
        return float(size)
    if convention == "centers":
        return float(size - 1)
    raise ValueError(f"convention must be one of {FOV_CONVENTIONS}, got {convention!r}")


def focal_from_fov(fov, size: int, convention: FovConvention = DEFAULT_FOV_CONVENTION):
    """Focal length in pixels, ``span / (2 tan(fov / 2))``.

    Args:
      fov: full field of view in radians; array-like of any shape.
      size: the image size (pixels) along the same axis.
      convention: ``"edges"`` or ``"centers"``.

    Returns:
      The focal length, same shape as ``fov``.
    """
    import jax.numpy as jnp

    return fov_span(size, convention) / (2.0 * jnp.tan(jnp.asarray(fov) / 2.0))


def fov_from_focal(focal, size: int, convention: FovConvention = DEFAULT_FOV_CONVENTION):
    """Inverse of :func:`focal_from_fov`: ``2 atan(span / (2 f))`` in radians."""
    import jax.numpy as jnp

    return 2.0 * jnp.arctan(fov_span(size, convention) / (2.0 * jnp.asarray(focal)))


def matching_fov(fov, size_from: int, size_to: int, convention: FovConvention = DEFAULT_FOV_CONVENTION):
    """FoV along an axis of ``size_to`` pixels that keeps pixels square.

    Given the FoV across ``size_from`` pixels, returns the FoV across
    ``size_to`` pixels sharing the same focal length.
    """
    import jax.numpy as jnp

    ratio = fov_span(size_to, convention) / fov_span(size_from, convention)
    return 2.0 * jnp.arctan(jnp.tan(jnp.asarray(fov) / 2.0) * ratio)


# ---------------------------------------------------------------------------
# ERP pixel <-> spherical, as plain formulas shared by numpy and jax code.
# ---------------------------------------------------------------------------


def lon_to_u(lon, width: int):
    """ERP column coordinate of a longitude (pixel centres on integers)."""
    return (lon + math.pi) * (width / (2.0 * math.pi)) - 0.5


def lat_to_v(lat, height: int):
    """ERP row coordinate of a latitude (pixel centres on integers)."""
    return (math.pi / 2.0 - lat) * (height / math.pi) - 0.5


def u_to_lon(u, width: int):
    """Longitude of an ERP column coordinate."""
    return (u + 0.5) * (2.0 * math.pi / width) - math.pi


def v_to_lat(v, height: int):
    """Latitude of an ERP row coordinate."""
    return math.pi / 2.0 - (v + 0.5) * (math.pi / height)

