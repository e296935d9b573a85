"""Sampling images at continuous pixel coordinates.

ERP sampling is exact at the seam and the poles (see
:mod:`panogeo.conventions`): bilinear taps left of column 0 read column
``W - 1``, and taps above row 0 (below row ``H - 1``) read the row itself at
``lon + 180 deg``, which is where a path over the pole continues. The image is
never padded or copied: the wrap is done in the index arithmetic, so many views
can read one image.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import Array

from . import _validation as V
from .conventions import lat_to_v, lon_to_u
from .spherical import wrap_lon


def compute_dtype(dtype) -> jnp.dtype:
    """Float dtype used to interpolate an image of ``dtype`` (float64 stays float64)."""
    dtype = jnp.dtype(dtype)
    if dtype == jnp.float64:
        return dtype
    return jnp.dtype(jnp.float32)


def cast_back(values: Array, dtype) -> Array:
    """Cast interpolated values back to the image dtype (integers are rounded and clipped)."""
    dtype = jnp.dtype(dtype)
    if jnp.issubdtype(dtype, jnp.floating):
        return values.astype(dtype)
    if dtype == jnp.bool_:
        return values > 0.5
    info = jnp.iinfo(dtype)
    return jnp.clip(jnp.round(values), info.min, info.max).astype(dtype)


def _erp_flat_index(row: Array, col: Array, height: int, width: int) -> Array:
    """Flat index of ERP pixel (row, col) for ``row`` in ``[-1, H]`` and ``col`` in ``[-1, W]``.

    Rows past a pole are reflected and shifted by half a turn.
    """
    north = row < 0
    south = row >= height
    over = north | south
    row = jnp.where(north, -1 - row, jnp.where(south, 2 * height - 1 - row, row))
    col = jnp.where(over, col + width // 2, col)
    col = jnp.where(col >= width, col - width, col)
    col = jnp.where(col < 0, col + width, col)
    # Clipping only guards against NaN coordinates; valid input never needs it.
    return jnp.clip(row, 0, height - 1) * width + jnp.clip(col, 0, width - 1)


def _gather(flat: Array, index: Array) -> Array:
    return jnp.take(flat, index, axis=0, mode="clip")


def sample_erp_uv(erp: Array, u: Array, v: Array, mode: str = "bilinear") -> Array:
    """Sample an ERP image at pixel coordinates ``(u, v)`` = (column, row).

    Args:
      erp: ``(H, W)`` or ``(H, W, C)`` image, any dtype.
      u: columns in ``[-0.5, W - 0.5]`` (longitudes in ``[-pi, pi]``), any shape ``S``.
      v: rows in ``[-0.5, H - 0.5]``, shape ``S``.
      mode: ``"bilinear"`` or ``"nearest"``.

    Returns:
      ``(*S)`` or ``(*S, C)`` array of ``erp.dtype``. Differentiable in
      ``erp``, ``u`` and ``v`` (bilinear).
    """
    h, w = erp.shape[:2]
    flat = erp.reshape((h * w,) + erp.shape[2:])
    if mode == "nearest":
        return _gather(flat, _erp_flat_index(jnp.floor(v + 0.5).astype(jnp.int32), jnp.floor(u + 0.5).astype(jnp.int32), h, w))
    cdt = compute_dtype(erp.dtype)
    u = u.astype(cdt)
    v = v.astype(cdt)
    u0f = jnp.floor(u)
    v0f = jnp.floor(v)
    fu = u - u0f
    fv = v - v0f
    u0 = u0f.astype(jnp.int32)
    v0 = v0f.astype(jnp.int32)
    if erp.ndim == 3:
        fu, fv = fu[..., None], fv[..., None]

    def tap(dr, dc):
        return _gather(flat, _erp_flat_index(v0 + dr, u0 + dc, h, w)).astype(cdt)

    top = tap(0, 0) * (1 - fu) + tap(0, 1) * fu
    bottom = tap(1, 0) * (1 - fu) + tap(1, 1) * fu
    return cast_back(top * (1 - fv) + bottom * fv, erp.dtype)


def sample_erp(erp, lon, lat, *, mode: str = "bilinear") -> Array:
    """Sample an ERP image at spherical coordinates.

    Args:
      erp: ``(H, W)`` or ``(H, W, C)`` image with ``W == 2 H``.
      lon: longitudes in radians, broadcastable with ``lat`` to a shape ``S``;
        any longitude is wrapped.
      lat: latitudes in radians, clipped to ``[-pi/2, pi/2]``.
      mode: ``"bilinear"`` or ``"nearest"``.

    Returns:
      ``(*S)`` or ``(*S, C)`` array of ``erp.dtype``.
    """
    h, w = V.check_erp_image("erp", erp)
    V.check_mode(mode)
    V.check_dtype_for_mode("erp", erp.dtype, mode)
    erp = jnp.asarray(erp)
    lon, lat = jnp.broadcast_arrays(jnp.asarray(lon), jnp.asarray(lat))
    lon = wrap_lon(lon)
    lat = jnp.clip(lat, -math.pi / 2, math.pi / 2)
    return sample_erp_uv(erp, lon_to_u(lon, w), lat_to_v(lat, h), mode)


_sample_erp_uv_jit = jax.jit(sample_erp_uv, static_argnames=("mode",))


def remap(erp, u, v, *, mode: str = "bilinear") -> Array:
    """Sample an ERP image with a precomputed map, e.g. from :func:`panogeo.gaze_coordinates`.

    ``remap(erp, *gaze_coordinates(camera, erp.shape[:2]))`` equals
    ``gaze(erp, camera)``; keeping the map skips the ray math when the same
    cameras see many images (video, datasets).

    Args:
      erp: ``(H, W)`` or ``(H, W, C)`` panorama, ``W == 2 H``.
      u: ERP columns in ``[-0.5, W - 0.5]``, shape ``S``.
      v: ERP rows in ``[-0.5, H - 0.5]``, shape ``S``.
      mode: ``"bilinear"`` or ``"nearest"``.

    Returns:
      ``(*S)`` or ``(*S, C)`` array of ``erp.dtype``.
    """
    V.check_erp_image("erp", erp)
    V.check_mode(mode)
    V.check_dtype_for_mode("erp", erp.dtype, mode)
    u, v = jnp.asarray(u), jnp.asarray(v)
    if u.shape != v.shape:
        raise ValueError(f"u and v must have the same shape, got {u.shape} and {v.shape}")
    return _sample_erp_uv_jit(jnp.asarray(erp), u, v, mode=mode)


def sample_planar(img: Array, x: Array, y: Array, mode: str = "bilinear") -> Array:
    """Sample a planar image at pixel coordinates ``(x, y)`` = (column, row), clamping at the border.

    Args:
      img: ``(h, w)`` or ``(h, w, C)``.
      x, y: coordinates of any common shape ``S`` (pixel centres on integers).
      mode: ``"bilinear"`` or ``"nearest"``.

    Returns:
      ``(*S)`` or ``(*S, C)`` array of ``img.dtype``; positions outside the
      image read the nearest border pixel (mask them with a validity test).
    """
    h, w = img.shape[:2]
    return sample_planar_flat(img.reshape((h * w,) + img.shape[2:]), 0, h, w, x, y, mode)


def sample_planar_flat(flat: Array, offset, h, w, x: Array, y: Array, mode: str = "bilinear") -> Array:
    """:func:`sample_planar` of an ``h x w`` image stored row-major in ``flat[offset : offset + h * w]``.

    ``offset``, ``h`` and ``w`` may be traced (several images of any size in
    one padded buffer share one compiled kernel); ``flat`` is ``(L,)`` or
    ``(L, C)``.
    """
    if mode == "nearest":
        r = jnp.clip(jnp.floor(y + 0.5).astype(jnp.int32), 0, h - 1)
        c = jnp.clip(jnp.floor(x + 0.5).astype(jnp.int32), 0, w - 1)
        return _gather(flat, offset + r * w + c)
    cdt = compute_dtype(flat.dtype)
    x = jnp.clip(x.astype(cdt), 0, w - 1)
    y = jnp.clip(y.astype(cdt), 0, h - 1)
    x0f = jnp.minimum(jnp.floor(x), jnp.maximum(w - 2, 0))
    y0f = jnp.minimum(jnp.floor(y), jnp.maximum(h - 2, 0))
    fx = x - x0f
    fy = y - y0f
    x0 = x0f.astype(jnp.int32)
    y0 = y0f.astype(jnp.int32)
    x1 = jnp.minimum(x0 + 1, w - 1)
    y1 = jnp.minimum(y0 + 1, h - 1)
    if flat.ndim == 2:
        fx, fy = fx[..., None], fy[..., None]

    def tap(r, c):
        return _gather(flat, offset + r * w + c).astype(cdt)

    top = tap(y0, x0) * (1 - fx) + tap(y0, x1) * fx
    bottom = tap(y1, x0) * (1 - fx) + tap(y1, x1) * fx
    return cast_back(top * (1 - fy) + bottom * fy, flat.dtype)
