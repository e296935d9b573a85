"""Sampling images at continuous pixel coordinates.

ERP sampling is exact at the seam and the poles (see
`panogeo.conventions`): bilinear taps left of column 0 read column
``W - 1``, and taps above row 0 (below row ``H - 1``) read the row itself at
``lon + 180 deg``, which is where a path over the pole continues.

Two samplers read the same pixels with the same weights:

- `sample_erp_uv` wraps in the index arithmetic and never copies the
  image (the path under jit/vmap/grad);
- `sample_padded` reads `pad_erp`'s copy with one more pixel on
  every side, so a sample needs one tap index instead of four and its seam and
  pole tests vanish (the views, `remap` and `panogeo.e2c`;
  `pad_for_sampling` pads uint8 colour as one 32-bit word per pixel).
"""

from __future__ import annotations

import math
import sys
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from . import _validation as V
from ._loops import in_steps, sample_in_steps
from ._math import small_int
from .conventions import lat_to_v, lon_to_u
from .spherical import wrap_lon
from .tiles import plan_steps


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
    """``flat[index]`` for non-negative indices (XLA clamps others into the array)."""
    return _gather_in_bounds(flat, index.astype(jnp.uint32))


def _erp_bilinear_taps(v0: Array, u0: Array, height: int, width: int) -> tuple[Array, Array, Array, Array]:
    """Flat indices of the four bilinear taps of cells with top-left pixel (``v0``, ``u0``), ``v0`` in ``[-1, H - 1]`` and ``u0`` in ``[-1, W - 1]``.

    The same pixels as `_erp_flat_index` of each tap, with the seam and pole tests shared by
    the taps: this runs once per output pixel and is a large part of a view's cost.
    """
    c0 = jnp.where(u0 < 0, u0 + width, u0)
    c1 = jnp.where(c0 >= width - 1, 0, c0 + 1)
    north = v0 < 0  # the top tap row is row -1: row 0, half a turn away
    south = v0 >= height - 1  # the bottom tap row is row H: row H - 1, half a turn away
    half = width // 2

    def turned(c):
        return jnp.where(c >= half, c - half, c + half)

    top = jnp.where(north, 0, v0) * width
    bottom = jnp.where(south, height - 1, v0 + 1) * width
    return (top + jnp.where(north, turned(c0), c0), top + jnp.where(north, turned(c1), c1),
            bottom + jnp.where(south, turned(c0), c0), bottom + jnp.where(south, turned(c1), c1))


def pad_erp(erp):
    """The panorama with one more pixel on every side, ``(H + 2, W + 2[, C])``: bilinear taps read it without wrapping.

    Column ``-1`` is column ``W - 1`` and column ``W`` is column ``0`` (the seam); row ``-1`` is row
    ``0`` and row ``H`` is row ``H - 1`` half a turn away (past the poles; corners included), the
    pixels `_erp_bilinear_taps` reads. Padded pixel ``(r + 1, c + 1)`` is ERP pixel ``(r, c)``.
    A jax array (traceable and differentiable).
    """
    erp = jnp.asarray(erp)
    h, w = erp.shape[:2]
    if erp.ndim == 2:  # words and masks: concatenations of rolled strips (2-3x faster than the gather)
        rows = jnp.concatenate([jnp.roll(erp[:1], w // 2, axis=1), erp, jnp.roll(erp[-1:], w // 2, axis=1)], axis=0)
        return jnp.concatenate([rows[:, -1:], rows, rows[:, :1]], axis=1)
    # Channels: one gather. The concatenations of (H, W, C) strips made full-size temporaries
    # (17 against 3.9 ms for a 2000x1000 float32 RGB alone, most of it their page faults).
    rows = jnp.arange(-1, h + 1)
    past_pole = (rows < 0) | (rows >= h)
    cols = (jnp.arange(-1, w + 1)[None, :] + jnp.where(past_pole, w // 2, 0)[:, None]) % w
    return erp[jnp.clip(rows, 0, h - 1)[:, None], cols]


def pad_words(erp):
    """`pad_erp` of a uint8 RGB or RGBA panorama as 32-bit words, ``(H + 2, W + 2)`` uint32.

    A word holds a pixel's channels in its bytes (channel ``c`` in bits ``8c .. 8c + 7``; the fourth
    byte of RGB is zero), so a bilinear row of two pixels is one 8-byte read instead of two of 3
    bytes (a 1024x1024 view blends in about 0.75x the time). Samplers read words when given the
    image's channel count with a 2-D panorama (`blend_padded`). The words are assembled with
    shifts, one pass (a pad to four channels and a bitcast took 2-3x as long). A jax array.
    """
    if not takes_words(erp):
        raise ValueError(f"pad_words takes uint8 images of 3 or 4 channels on little-endian hosts, got {erp.dtype} of shape {erp.shape}")
    return pad_erp(to_words(erp))


def to_words(img) -> Array:
    """A uint8 image ``(..., C)`` of 3 or 4 channels as 32-bit words ``(...)`` uint32: channel ``c`` in bits ``8c .. 8c + 7`` (see `pad_words`)."""
    img = jnp.asarray(img)
    words = img[..., 0].astype(jnp.uint32)
    for c in range(1, img.shape[-1]):
        words = words | (img[..., c].astype(jnp.uint32) << (8 * c))
    return words


def image_channels(erp) -> int | None:
    """``C`` of an ``(H, W, C)`` image, ``None`` for ``(H, W)``: what a sampler returns of `pad_for_sampling`'s panorama."""
    return erp.shape[2] if len(erp.shape) == 3 else None


def reads_words(padded, channels: int | None) -> bool:
    """Whether the samplers read ``padded`` (from `pad_for_sampling`, ``channels`` from `image_channels`) as `pad_words`' words."""
    return len(padded.shape) == 2 and channels is not None


def takes_words(erp) -> bool:
    """Whether `pad_for_sampling` pads ``erp`` as `pad_words` (a uint8 image of 3 or 4 channels, a little-endian host)."""
    return np.dtype(erp.dtype) == np.uint8 and len(erp.shape) == 3 and erp.shape[2] in (3, 4) and sys.byteorder == "little"


def padded_taps(u: Array, v: Array, erp_hw: tuple[int, int], mode: str = "bilinear", dtype=jnp.float32) -> tuple[Array, tuple[Array, ...]]:
    """Where `sample_padded` reads in `pad_erp`'s panorama: the flat index of each sample's top-left tap and its ``(fu, fv)`` weights.

    The bilinear taps are ``index``, ``index + 1``, ``index + W + 2`` and ``index + W + 3``: the
    same pixels as `erp_taps`, one index instead of four. ``index`` is uint32 (in bounds for
    coordinates in the ERP's range; others read some pixel of the image); ``weights`` are
    empty for ``"nearest"``.
    """
    h, w = erp_hw
    if mode == "nearest":
        u0, v0 = jnp.floor(u + 0.5), jnp.floor(v + 0.5)
        weights = ()
    else:
        u, v = u.astype(dtype), v.astype(dtype)
        u0, v0 = jnp.floor(u), jnp.floor(v)
        weights = (u - u0, v - v0)
    index = (small_int(v0) + 1) * (w + 2) + small_int(u0) + 1
    return index.astype(jnp.uint32), weights


def sample_padded(padded: Array, u: Array, v: Array, mode: str = "bilinear", channels: int | None = None) -> Array:
    """`sample_erp_uv` of the panorama given as `pad_erp` of it: identical pixels, a quarter of the tap arithmetic.

    Args:
      padded: ``(H + 2, W + 2)`` or ``(H + 2, W + 2, C)``.
      u: ERP column coordinates, any shape ``S`` shared with ``v``.
      v: ERP row coordinates, the shape ``S`` of ``u``.
      mode: ``"bilinear"`` or ``"nearest"``.
      channels: the image's channel count when ``padded`` has more (see `blend_padded`).

    Returns:
      ``(*S)`` or ``(*S, C)`` array of ``padded.dtype``.
    """
    hp, wp = padded.shape[:2]
    return blend_padded(padded, *padded_taps(u, v, (hp - 2, wp - 2), mode, compute_dtype(padded.dtype)), channels=channels)


def blend_padded(padded: Array, index: Array, weights: tuple[Array, ...], channels: int | None = None) -> Array:
    """Read `pad_erp`'s panorama at taps from `padded_taps` and blend them: the second half of `sample_padded`.

    Kept, ``(index, weights)`` are a precomputed sampler (`panogeo.ViewSampler`).
    A 2-D ``padded`` given ``channels`` is `pad_words`' words: its first ``channels`` byte
    channels are returned (same pixels and weights, the same arithmetic).
    Returns ``(*S)`` or ``(*S, C)`` of ``padded.dtype`` (uint8 for words) for taps of shape ``S``.
    """
    hp, wp = padded.shape[:2]
    if reads_words(padded, channels):
        return _blend_words(padded, index, weights, channels)
    flat = padded.reshape((hp * wp,) + padded.shape[2:])
    if not weights:
        return _gather(flat, index)
    if not (jnp.issubdtype(flat.dtype, jnp.floating) and flat.ndim == 2):
        # Integer and one-channel images are faster read tap by tap: the four-index blend.
        return blend_taps(flat, (index, index + 1, index + wp, index + wp + 1), weights)
    # Float colour images: each row's pair of taps as one two-pixel window (measured 1.6x faster on CPU).
    cdt = compute_dtype(flat.dtype)
    fu, fv = (w.astype(cdt)[..., None] for w in weights)
    top_pair, bottom_pair = (_gather_pair(flat, index + offset).astype(cdt) for offset in (0, wp))
    top = top_pair[..., 0, :] * (1 - fu) + top_pair[..., 1, :] * fu
    bottom = bottom_pair[..., 0, :] * (1 - fu) + bottom_pair[..., 1, :] * fu
    return cast_back(top * (1 - fv) + bottom * fv, flat.dtype)


def _blend_words(padded: Array, index: Array, weights: tuple[Array, ...], channels: int) -> Array:
    """`blend_padded` of `pad_words`' ``(H + 2, W + 2)`` words: each row's two taps are one two-word window."""
    hp, wp = padded.shape
    # Reshaped, not bitcast from bytes here: XLA's CPU bitcast-convert of a (.., 4) array copies it
    # (a 5952x2976 panorama's 71 MB in every call), so the words are made once, when padding.
    words = padded.reshape(hp * wp)
    shifts = jnp.arange(channels, dtype=jnp.uint32) * 8

    def channels_of(w):
        return (w[..., None] >> shifts) & 0xFF

    if not weights:
        return channels_of(_gather(words, index)).astype(jnp.uint8)
    fu, fv = (w.astype(jnp.float32)[..., None] for w in weights)

    def row(offset):
        pair = channels_of(_gather_pair(words, index + offset)).astype(jnp.float32)  # (*S, 2, channels)
        return pair[..., 0, :] * (1 - fu) + pair[..., 1, :] * fu

    # A bilinear blend of bytes lies in [0, 255], so cast_back's clip is not needed: small_int rounds
    # half to even, as jnp.round, and the low byte is the result (NaN gives 0, as cast_back).
    return small_int(row(0) * (1 - fv) + row(wp) * fv).astype(jnp.uint8)


def _gather_pair(flat: Array, index: Array) -> Array:
    """``flat[index : index + 2]`` of ``flat`` ``(L, C)`` for every index: ``(*S, 2, C)`` (XLA clamps windows into the array)."""
    nd = index.ndim
    dims = lax.GatherDimensionNumbers(offset_dims=tuple(range(nd, nd + flat.ndim)), collapsed_slice_dims=(), start_index_map=(0,))
    return lax.gather(flat, index[..., None], dims, slice_sizes=(2,) + flat.shape[1:], mode=lax.GatherScatterMode.PROMISE_IN_BOUNDS)


def _gather_in_bounds(flat: Array, index: Array) -> Array:
    # Unsigned indices skip jnp's negative-index wrap; XLA's gather clamps them into the array.
    return flat.at[index].get(mode="promise_in_bounds")


def pad_for_sampling(erp: Array) -> Array:
    """The padded panorama the samplers read (jax, traceable): `pad_words` for uint8 colour, `pad_erp` otherwise.

    Pass `image_channels` of ``erp`` to the samplers with it. Padding copies the panorama
    once per call (a 2000x1000 RGB in about a millisecond); the copy is what lets every sample read
    one tap index instead of four.
    """
    return pad_words(erp) if takes_words(erp) else pad_erp(erp)


def erp_taps(u: Array, v: Array, erp_hw: tuple[int, int], mode: str = "bilinear", dtype=jnp.float32) -> tuple[tuple[Array, ...], tuple[Array, ...]]:
    """Where `sample_erp_uv` reads: ``(indices, weights)`` of the taps at ``(u, v)``.

    ``indices`` are flat pixel indices (one array for ``"nearest"``, four for ``"bilinear"``: top
    left, top right, bottom left, bottom right) and ``weights`` the column and row fractions
    ``(fu, fv)`` in ``dtype`` (none for ``"nearest"``). Kept, they are a precomputed sampler
    (`blend_taps`), which is how `panogeo.e2c` and `panogeo.c2e` reuse a map.
    """
    h, w = erp_hw
    if mode == "nearest":
        return (_erp_flat_index(jnp.floor(v + 0.5).astype(jnp.int32), jnp.floor(u + 0.5).astype(jnp.int32), h, w),), ()
    u = u.astype(dtype)
    v = v.astype(dtype)
    u0f = jnp.floor(u)
    v0f = jnp.floor(v)
    return _erp_bilinear_taps(v0f.astype(jnp.int32), u0f.astype(jnp.int32), h, w), (u - u0f, v - v0f)


def blend_taps(flat: Array, indices: tuple[Array, ...], weights: tuple[Array, ...]) -> Array:
    """Read ``flat`` (``(L,)`` or ``(L, C)``) at taps from `erp_taps` and blend them; the result has ``flat``'s dtype."""
    if not weights:
        return _gather(flat, indices[0])
    cdt = compute_dtype(flat.dtype)
    fu, fv = (a.astype(cdt) for a in weights)
    if flat.ndim == 2:
        fu, fv = fu[..., None], fv[..., None]

    def tap(index):
        return _gather(flat, index).astype(cdt)

    top = tap(indices[0]) * (1 - fu) + tap(indices[1]) * fu
    bottom = tap(indices[2]) * (1 - fu) + tap(indices[3]) * fu
    return cast_back(top * (1 - fv) + bottom * fv, flat.dtype)


def sample_erp_uv(erp: Array, u: Array, v: Array, mode: str = "bilinear") -> Array:
    """Sample an ERP image at pixel coordinates ``(u, v)`` = (column, row).

    Args:
      erp: ``(H, W)`` or ``(H, W, C)`` image, any dtype.
      u: columns in ``[-0.5, W - 0.5]`` (longitudes in ``[-pi, pi]``), any shape ``S``.
      v: rows in ``[-0.5, H - 0.5]``, shape ``S``.
      mode: ``"bilinear"`` or ``"nearest"``.

    Returns:
      ``(*S)`` or ``(*S, C)`` array of ``erp.dtype``. Differentiable in
      ``erp``, ``u`` and ``v`` (bilinear). Coordinates outside the ranges
      read some pixel of the image (never out of bounds).
    """
    h, w = erp.shape[:2]
    flat = erp.reshape((h * w,) + erp.shape[2:])
    return blend_taps(flat, *erp_taps(u, v, (h, w), mode, compute_dtype(erp.dtype)))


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


@partial(jax.jit, static_argnames=("mode",))
def _remap(erp: Array, u: Array, v: Array, mode: str) -> Array:
    # In loop steps of at most 2**20 pixels (`plan_steps`): the temporaries of one step, not of the whole map. 16 maps
    # of 1024x1024 in one fusion took 78k page faults a call: uint8 184-201 -> 98-107 ms, float32 172-193 -> 176-206
    # (interleaved A/B); a smaller step made one 1024x1024 float32 map up to 3x slower.
    padded, channels = pad_for_sampling(erp), image_channels(erp)
    steps, chunk = plan_steps(math.prod(u.shape), 1 << 20)
    blocks = tuple(in_steps(a.reshape(-1), steps, chunk) for a in (u, v))
    return sample_in_steps(lambda uv: sample_padded(padded, *uv, mode, channels), blocks, u.shape)


def remap(erp, u, v, *, mode: str = "bilinear") -> Array:
    """Sample an ERP image with a precomputed map, e.g. from `panogeo.gaze_coordinates`.

    ``remap(erp, *gaze_coordinates(camera, erp.shape[:2]))`` equals ``gaze(erp, camera)``: the
    same sampler at the same coordinates. To sample many panoramas with one fixed map, a
    `panogeo.ViewSampler` also keeps the taps.

    Args:
      erp: ``(H, W)`` or ``(H, W, C)`` panorama, ``W == 2 H``.
      u: ERP columns in ``[-0.5, W - 0.5]``, shape ``S``.
      v: ERP rows in ``[-0.5, H - 0.5]``, shape ``S``.
      mode: ``"bilinear"`` or ``"nearest"``.

    Returns:
      ``jax.Array`` ``(*S)`` or ``(*S, C)`` of ``erp.dtype`` (one jitted kernel per map shape,
      walking the map in steps of at most 2**20 pixels; traceable and differentiable).
    """
    V.check_erp_image("erp", erp)
    V.check_mode(mode)
    V.check_dtype_for_mode("erp", erp.dtype, mode)
    if np.shape(u) != np.shape(v):
        raise ValueError(f"u and v must have the same shape, got {np.shape(u)} and {np.shape(v)}")
    return _remap(jnp.asarray(erp), jnp.asarray(u), jnp.asarray(v), mode)


def sample_planar(img: Array, x: Array, y: Array, mode: str = "bilinear") -> Array:
    """Sample a planar image at pixel coordinates ``(x, y)`` = (column, row), clamping at the border.

    Args:
      img: ``(h, w)`` or ``(h, w, C)``.
      x: column coordinates, any shape ``S`` shared with ``y`` (pixel centres on integers).
      y: row coordinates, the shape ``S`` of ``x``.
      mode: ``"bilinear"`` or ``"nearest"``.

    Returns:
      ``(*S)`` or ``(*S, C)`` array of ``img.dtype``; positions outside the
      image read the nearest border pixel (mask them with a validity test).
    """
    h, w = img.shape[:2]
    return sample_planar_flat(img.reshape((h * w,) + img.shape[2:]), 0, h, w, x, y, mode)


def sample_planar_flat(flat: Array, offset, h, w, x: Array, y: Array, mode: str = "bilinear") -> Array:
    """`sample_planar` of an ``h x w`` image stored row-major in ``flat[offset : offset + h * w]``.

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
