"""Rotating a whole ERP panorama on the sphere."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import Array

from . import _validation as V
from .conventions import camera_to_world, lat_to_v, lon_to_u, lonlat_to_vec, rotation_from_ypr, vec_to_lonlat
from .sampling import sample_erp_uv
from .spherical import erp_grid_lonlat


@partial(jax.jit, static_argnames=("mode",))
def _rotate(erp: Array, rotation: Array, mode: str) -> Array:
    h, w = erp.shape[:2]
    lon, lat = erp_grid_lonlat((h, w))
    src_lon, src_lat = vec_to_lonlat(camera_to_world(rotation, lonlat_to_vec(lon.astype(rotation.dtype), lat.astype(rotation.dtype))))
    return sample_erp_uv(erp, lon_to_u(src_lon, w), lat_to_v(src_lat, h), mode)


def rotate_erp(erp, yaw=0.0, pitch=0.0, roll=0.0, *, rotation=None, mode: str = "bilinear") -> Array:
    """Re-render a panorama as seen by a turned viewer.

    The output pixel with direction ``d`` shows the input at ``R @ d`` where
    ``R = rotation_from_ypr(yaw, pitch, roll)`` (or ``rotation``): the output's
    centre (lon 0, lat 0) shows what a camera with those angles looks at.
    ``rotate_erp(rotate_erp(x, rotation=R), rotation=R.T)`` gives ``x`` back
    up to interpolation.

    Args:
      erp: ``(H, W)`` or ``(H, W, C)`` panorama, ``W == 2 H``.
      yaw: radians (ignored when ``rotation`` is given).
      pitch: radians (ignored when ``rotation`` is given).
      roll: radians (ignored when ``rotation`` is given).
      rotation: optional ``(3, 3)`` rotation matrix.
      mode: ``"bilinear"`` or ``"nearest"``.

    Returns:
      Array of the same shape and dtype; differentiable in ``erp`` and the angles.
    """
    V.check_erp_image("erp", erp)
    V.check_mode(mode)
    V.check_dtype_for_mode("erp", erp.dtype, mode)
    if rotation is None:
        for name, a in (("yaw", yaw), ("pitch", pitch), ("roll", roll)):
            V.check_finite(name, a)
        rotation = rotation_from_ypr(yaw, pitch, roll)
    rotation = jnp.asarray(rotation, dtype=jnp.result_type(float))
    if rotation.shape != (3, 3):
        raise ValueError(f"rotation must have shape (3, 3), got {rotation.shape}")
    V.check_finite("rotation", rotation)
    return _rotate(jnp.asarray(erp), rotation, mode)
