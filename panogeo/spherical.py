"""ERP pixels, spherical coordinates (lon, lat) and unit vectors.

The formulas are the primitives of `panogeo.conventions`. Every function
broadcasts over leading axes; with numpy arrays or Python numbers it computes
in numpy float64 (host), with jax arrays or tracers in ``jax.numpy``
(jit/vmap/grad-safe).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
from jax import Array

from . import _math
from ._math import namespace
from .conventions import erp_row_solid_angles, lat_to_v, lon_to_u, lonlat_to_vec, u_to_lon, v_to_lat, vec_to_lonlat


def pixel_to_lonlat(u, v, erp_hw: tuple[int, int]):
    """ERP continuous pixel coordinates ``(u, v)`` = (column, row) to ``(lon, lat)`` in radians."""
    h, w = erp_hw
    return u_to_lon(u, w), v_to_lat(v, h)


def lonlat_to_pixel(lon, lat, erp_hw: tuple[int, int]):
    """``(lon, lat)`` to ERP continuous pixel coordinates ``(u, v)``.

    ``lon`` in ``[-pi, pi]`` gives ``u`` in ``[-0.5, W - 0.5]``; ``lat`` in
    ``[-pi/2, pi/2]`` gives ``v`` in ``[-0.5, H - 0.5]``.
    """
    h, w = erp_hw
    return lon_to_u(lon, w), lat_to_v(lat, h)


def pixel_to_vec(u, v, erp_hw: tuple[int, int]):
    """ERP pixel coordinates to unit vectors ``(..., 3)``."""
    return lonlat_to_vec(*pixel_to_lonlat(u, v, erp_hw))


def vec_to_pixel(vec, erp_hw: tuple[int, int]):
    """Vectors ``(..., 3)`` to ERP pixel coordinates ``(u, v)``."""
    return lonlat_to_pixel(*vec_to_lonlat(vec), erp_hw)


def erp_grid_lonlat(erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """Longitude and latitude of every ERP pixel centre, each float32 ``(H, W)`` (jax)."""
    h, w = erp_hw
    lon = u_to_lon(jnp.arange(w, dtype=jnp.float32), w)
    lat = v_to_lat(jnp.arange(h, dtype=jnp.float32), h)
    return jnp.broadcast_to(lon[None, :], (h, w)), jnp.broadcast_to(lat[:, None], (h, w))


def wrap_lon(lon):
    """Wrap longitudes into ``[-pi, pi)``."""
    xp = namespace(lon)
    return xp.mod(xp.asarray(lon) + math.pi, 2 * math.pi) - math.pi


def angular_distance(a, b):
    """Great-circle angle in radians between vectors ``a`` and ``b`` (``(..., 3)``).

    Uses ``atan2(|a x b|, a . b)``, accurate for tiny and near-pi angles.
    """
    xp = namespace(a, b)
    a, b = xp.asarray(a), xp.asarray(b)
    return _math.atan2(_math.safe_norm(xp.cross(a, b)), xp.sum(a * b, axis=-1))


def fibonacci_directions(n: int):
    """``(n, 3)`` numpy float64 unit vectors spread evenly over the sphere (the Fibonacci lattice), each standing for ``4 pi / n`` steradians.

    Point ``i`` has ``y = 1 - (2 i + 1) / n`` and longitude ``i pi (3 - sqrt 5)`` (the golden
    angle), so counting the points inside a region measures its solid angle to about ``1 / n``
    (how the spherical-box IoU is checked against a count).
    """
    import numpy as np

    i = np.arange(n, dtype=np.float64)
    y = 1.0 - (2.0 * i + 1.0) / n
    lon = np.mod(i * math.pi * (3.0 - math.sqrt(5.0)), 2 * math.pi) - math.pi
    r = np.sqrt(1.0 - y * y)
    return np.stack([r * np.sin(lon), y, r * np.cos(lon)], -1)


__all__ = [
    "angular_distance", "erp_grid_lonlat", "fibonacci_directions", "erp_row_solid_angles", "lonlat_to_pixel", "lonlat_to_vec",
    "pixel_to_lonlat", "pixel_to_vec", "vec_to_lonlat", "vec_to_pixel", "wrap_lon",
]
