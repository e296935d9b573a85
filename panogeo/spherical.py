"""ERP pixels, spherical coordinates (lon, lat) and unit vectors.

All conventions come from :mod:`panogeo.conventions`. Every function
broadcasts over leading axes and is jit/vmap/grad-safe.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
from jax import Array

from . import _math
from .conventions import lat_to_v, lon_to_u, u_to_lon, v_to_lat


def lonlat_to_vec(lon, lat) -> Array:
    """Unit vectors for ``(lon, lat)`` in radians.

    Args:
      lon, lat: arrays broadcastable to a common shape ``S``.

    Returns:
      ``(*S, 3)`` float array ``(cos lat sin lon, sin lat, cos lat cos lon)``.
    """
    lon = jnp.asarray(lon)
    lat = jnp.asarray(lat)
    c = jnp.cos(lat)
    return jnp.stack(jnp.broadcast_arrays(c * jnp.sin(lon), jnp.sin(lat), c * jnp.cos(lon)), axis=-1)


def vec_to_lonlat(vec) -> tuple[Array, Array]:
    """``(lon, lat)`` in radians of (not necessarily unit) vectors ``(..., 3)``.

    ``lon`` is in ``[-pi, pi]`` and 0 at the poles, where it is undefined;
    gradients stay finite there.
    """
    vec = jnp.asarray(vec)
    x, y, z = vec[..., 0], vec[..., 1], vec[..., 2]
    lon = _math.atan2(x, z)
    lat = _math.atan2(y, _math.safe_sqrt(x * x + z * z))
    return lon, lat


def pixel_to_lonlat(u, v, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """ERP continuous pixel coordinates ``(u, v)`` = (column, row) to ``(lon, lat)``."""
    h, w = erp_hw
    return u_to_lon(jnp.asarray(u), w), v_to_lat(jnp.asarray(v), h)


def lonlat_to_pixel(lon, lat, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """``(lon, lat)`` to ERP continuous pixel coordinates ``(u, v)``.

    ``lon`` in ``[-pi, pi]`` gives ``u`` in ``[-0.5, W - 0.5]``; ``lat`` in
    ``[-pi/2, pi/2]`` gives ``v`` in ``[-0.5, H - 0.5]``.
    """
    h, w = erp_hw
    return lon_to_u(jnp.asarray(lon), w), lat_to_v(jnp.asarray(lat), h)


def pixel_to_vec(u, v, erp_hw: tuple[int, int]) -> Array:
    """ERP pixel coordinates to unit vectors ``(..., 3)``."""
    return lonlat_to_vec(*pixel_to_lonlat(u, v, erp_hw))


def vec_to_pixel(vec, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """Vectors ``(..., 3)`` to ERP pixel coordinates ``(u, v)``."""
    return lonlat_to_pixel(*vec_to_lonlat(vec), erp_hw)


def erp_grid_lonlat(erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """Longitude and latitude of every ERP pixel centre, each ``(H, W)``."""
    h, w = erp_hw
    lon = u_to_lon(jnp.arange(w, dtype=jnp.float32), w)
    lat = v_to_lat(jnp.arange(h, dtype=jnp.float32), h)
    return jnp.broadcast_to(lon[None, :], (h, w)), jnp.broadcast_to(lat[:, None], (h, w))


def wrap_lon(lon):
    """Wrap longitudes into ``[-pi, pi)``."""
    return jnp.mod(jnp.asarray(lon) + math.pi, 2 * math.pi) - math.pi


def angular_distance(a, b) -> Array:
    """Great-circle angle in radians between vectors ``a`` and ``b`` (``(..., 3)``).

    Uses ``atan2(|a x b|, a . b)``, accurate for tiny and near-pi angles.
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    return _math.atan2(_math.safe_norm(jnp.cross(a, b)), jnp.sum(a * b, axis=-1))


def erp_row_solid_angles(height: int) -> Array:
    """Solid angle (steradians) of one pixel in each ERP row, shape ``(H,)``.

    Exact: ``(sin(lat_top) - sin(lat_bottom)) * 2 pi / W`` with ``W = 2H``;
    the rows sum (times ``W``) to ``4 pi``.
    """
    edges = jnp.sin(math.pi / 2 - jnp.arange(height + 1, dtype=jnp.float32) * (math.pi / height))
    return (edges[:-1] - edges[1:]) * (2 * math.pi / (2 * height))
