"""Sampling images at continuous pixel coordinates.

ERP sampling is exact at the seam and the poles (see
:mod:`panogeo.conventions`): bilinear taps left of column 0 read column
``W - 1``, and taps above row 0 (below row ``H - 1``) read the row itself at
``lon + 180 deg``, which is where a path over the pole continues.

Two samplers read the same pixels with the same weights:

- :func:`sample_erp_uv` wraps in the index arithmetic and never copies the
  image (the path under jit/vmap/grad);
- :func:`sample_padded` reads :func:`pad_erp`'s copy with one more pixel on
  every side, so a sample needs one tap index instead of four and its seam and
  pole tests vanish (the concrete views, :func:`remap` and :func:`panogeo.e2c`;
  :func:`padded_erp` keeps the copy for the next call with the same jax array,
  uint8 colour as one 32-bit word per pixel).

The views' map kernel returns its two coordinates packed as one complex array
(:func:`pack_uv`), so that XLA computes both in one loop.
"""

from __future__ import annotations

import math
import sys
import threading
import weakref
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from . import _validation as V
from ._donated import DonatingKernel
from ._donated import on_cpu as _on_cpu
from ._math import small_int
from .conventions import lat_to_v, lon_to_u
from .spherical import wrap_lon
from .tiles import CHUNK, plan_chunks, run_chunks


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

    The same pixels as :func:`_erp_flat_index` of each tap, with the seam and pole tests shared by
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
    pixels :func:`_erp_bilinear_taps` reads. Padded pixel ``(r + 1, c + 1)`` is ERP pixel ``(r, c)``.
    A numpy ``erp`` gives a numpy array aligned for a zero-copy ``jax.device_put``; a jax one a
    jax array (traceable and differentiable).
    """
    h, w = erp.shape[:2]
    if isinstance(erp, np.ndarray):
        out = _aligned_empty((h + 2, w + 2) + erp.shape[2:], erp.dtype)
        out[1 : h + 1, 1 : w + 1] = erp
        _fill_border(out, h, w)
        return out
    rows = jnp.concatenate([jnp.roll(erp[:1], w // 2, axis=1), erp, jnp.roll(erp[-1:], w // 2, axis=1)], axis=0)
    return jnp.concatenate([rows[:, -1:], rows, rows[:, :1]], axis=1)


def pad_words(erp):
    """:func:`pad_erp` of a uint8 RGB or RGBA panorama as 32-bit words, ``(H + 2, W + 2)`` uint32.

    A word holds a pixel's channels in its bytes (channel ``c`` in bits ``8c .. 8c + 7``; the fourth
    byte of RGB is zero), so a bilinear row of two pixels is one 8-byte read instead of two of 3
    bytes (a 1024x1024 view blends in about 0.75x the time). Samplers read words when given the
    image's channel count with a 2-D panorama (:func:`blend_padded`). A numpy ``erp`` gives an
    aligned numpy array; a jax one a jax array.
    """
    if not takes_words(erp):
        raise ValueError(f"pad_words takes uint8 images of 3 or 4 channels on little-endian hosts, got {erp.dtype} of shape {erp.shape}")
    h, w, c = erp.shape
    if isinstance(erp, np.ndarray):
        rgba = _pad_rgb_words(erp) if c == 3 else pad_erp(erp)
        return rgba.view(np.uint32).reshape(h + 2, w + 2)
    return lax.bitcast_convert_type(pad_erp(jnp.pad(erp, ((0, 0), (0, 0), (0, 4 - c)))), jnp.uint32)


def _fill_border(out: np.ndarray, h: int, w: int) -> None:
    """Write :func:`pad_erp`'s border of ``out`` ``(h + 2, w + 2, ...)`` from its interior (the panorama)."""
    out[0, 1 : w + 1] = np.roll(out[1, 1 : w + 1], w // 2, axis=0)
    out[h + 1, 1 : w + 1] = np.roll(out[h, 1 : w + 1], w // 2, axis=0)
    out[:, 0] = out[:, w]
    out[:, w + 1] = out[:, 1]


def _pad_rgb_words(erp: np.ndarray) -> np.ndarray:
    """:func:`pad_erp` of uint8 RGB to 4 channels ``(H + 2, W + 2, 4)``, written as 32-bit words (little-endian hosts).

    Pixel ``i``'s word is the four bytes from byte ``3 i`` of the image, the fourth (the next
    pixel's first channel) masked off: one pass, where a copy into every fourth byte's gaps takes
    7x longer (a 12K panorama 76 ms against 560).
    """
    h, w = erp.shape[:2]
    full = _aligned_empty((h + 2, w + 2, 4), np.uint8)
    words = full.view(np.uint32)[..., 0]
    inner = words[1 : h + 1, 1 : w + 1]
    src = np.ascontiguousarray(erp).reshape(-1)
    # The last pixel's four bytes would run one past the image: it is assembled on its own.
    np.bitwise_and(np.ndarray((h - 1, w), np.uint32, src, 0, (3 * w, 3)), 0xFFFFFF, out=inner[: h - 1])
    np.bitwise_and(np.ndarray((w - 1,), np.uint32, src, 3 * w * (h - 1), (3,)), 0xFFFFFF, out=inner[h - 1, : w - 1])
    r, g, b = (int(c) for c in src[-3:])
    inner[h - 1, w - 1] = r | g << 8 | b << 16
    _fill_border(words, h, w)
    return full


def image_channels(erp) -> int | None:
    """``C`` of an ``(H, W, C)`` image, ``None`` for ``(H, W)``: what a sampler returns of :func:`padded_erp`'s panorama."""
    return erp.shape[2] if len(erp.shape) == 3 else None


def reads_words(padded, channels: int | None) -> bool:
    """Whether the samplers read ``padded`` (from :func:`padded_erp`, ``channels`` from :func:`image_channels`) as :func:`pad_words`' words.

    Their kernels then keep the gathered words in XLA temporaries (16 bytes per bilinear sample),
    which other images' kernels do not: such kernels are not run as one large call
    (:data:`panogeo.tiles.ONE_CALL_CHUNKS`).
    """
    return len(padded.shape) == 2 and channels is not None


def takes_words(erp) -> bool:
    """Whether :func:`padded_erp` keeps ``erp`` as :func:`pad_words` (a jax uint8 image of 3 or 4 channels, a little-endian host)."""
    return np.dtype(erp.dtype) == np.uint8 and len(erp.shape) == 3 and erp.shape[2] in (3, 4) and sys.byteorder == "little"


def _aligned_empty(shape: tuple[int, ...], dtype, align: int = 64) -> np.ndarray:
    """An uninitialised numpy array whose data starts on an ``align``-byte boundary (XLA's CPU client then shares it instead of copying)."""
    dtype = np.dtype(dtype)
    n = math.prod(shape) * dtype.itemsize
    buf = np.empty(n + align, np.uint8)
    start = -buf.ctypes.data % align
    return buf[start : start + n].view(dtype).reshape(shape)


def aligned_copy(a) -> np.ndarray:
    """A contiguous numpy copy of ``a`` in :func:`_aligned_empty` memory: a jax call reads it in place instead of copying it first (on CPU)."""
    out = _aligned_empty(np.shape(a), a.dtype)
    np.copyto(out, a)
    return out


def to_device(a: np.ndarray) -> Array:
    """A numpy array on the default device: on CPU copied once into an aligned buffer that XLA shares (``jnp.asarray`` and an unaligned ``jax.device_put`` copy slower)."""
    if jax.default_backend() != "cpu":
        return jax.device_put(a)
    return jax.device_put(aligned_copy(a))


def padded_taps(u: Array, v: Array, erp_hw: tuple[int, int], mode: str = "bilinear", dtype=jnp.float32) -> tuple[Array, tuple[Array, ...]]:
    """Where :func:`sample_padded` reads in :func:`pad_erp`'s panorama: the flat index of each sample's top-left tap and its ``(fu, fv)`` weights.

    The bilinear taps are ``index``, ``index + 1``, ``index + W + 2`` and ``index + W + 3``: the
    same pixels as :func:`erp_taps`, one index instead of four. ``index`` is uint32 (in bounds for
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
    """:func:`sample_erp_uv` of the panorama given as :func:`pad_erp` of it: identical pixels, a quarter of the tap arithmetic.

    Args:
      padded: ``(H + 2, W + 2)`` or ``(H + 2, W + 2, C)``.
      u, v: ERP coordinates, any common shape ``S``.
      mode: ``"bilinear"`` or ``"nearest"``.
      channels: the image's channel count when ``padded`` has more (see :func:`blend_padded`).

    Returns:
      ``(*S)`` or ``(*S, C)`` array of ``padded.dtype``.
    """
    hp, wp = padded.shape[:2]
    return blend_padded(padded, *padded_taps(u, v, (hp - 2, wp - 2), mode, compute_dtype(padded.dtype)), channels=channels)


def blend_padded(padded: Array, index: Array, weights: tuple[Array, ...], channels: int | None = None) -> Array:
    """Read :func:`pad_erp`'s panorama at taps from :func:`padded_taps` and blend them: the second half of :func:`sample_padded`.

    Kept, ``(index, weights)`` are a precomputed sampler (how :func:`panogeo.e2c` reuses its map).
    A 2-D ``padded`` given ``channels`` is :func:`pad_words`' words: its first ``channels`` byte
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
    """:func:`blend_padded` of :func:`pad_words`' ``(H + 2, W + 2)`` words: each row's two taps are one two-word window."""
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


sample_padded_jit = DonatingKernel(sample_padded, static_argnames=("mode", "channels"))
"""The jitted :func:`sample_padded`: the sampling kernel of :func:`remap` (it writes into a dead output when one fits)."""


def pack_uv(u: Array, v: Array) -> Array:
    """``u + i v``: a map's two coordinates as one complex array (exact: the parts are the floats themselves).

    A kernel that returns one packed array computes both coordinates in one loop; returned as
    two arrays, XLA gives each its own loop and recomputes what they share.
    """
    return lax.complex(u, v)


def unpack_uv(uv):
    """``(u, v)`` of :func:`pack_uv` (numpy views for a numpy array)."""
    return uv.real, uv.imag


def sample_packed(padded: Array, uv: Array, mode: str = "bilinear", channels: int | None = None) -> Array:
    """:func:`sample_padded` at a map packed by :func:`pack_uv`."""
    return sample_padded(padded, *unpack_uv(uv), mode, channels)


sample_packed_jit = DonatingKernel(sample_packed, static_argnames=("mode", "channels"))
"""The jitted :func:`sample_packed`: the sampling kernel of the chunked views (it writes into a dead output when one fits, :mod:`panogeo._donated`)."""


@partial(jax.jit, static_argnames=("erp_hw", "mode", "dtype"))
def packed_taps_jit(uv: Array, erp_hw: tuple[int, int], mode: str, dtype) -> tuple[Array, tuple[Array, ...]]:
    """:func:`padded_taps` at a map packed by :func:`pack_uv` (jitted): a sampler to keep, for :func:`blend_padded`."""
    return padded_taps(*unpack_uv(uv), erp_hw, mode, dtype)


blend_padded_jit = DonatingKernel(blend_padded, static_argnames=("channels",))
"""The jitted :func:`blend_padded`: the per-call kernel of kept samplers (:func:`panogeo.gaze`, :func:`panogeo.e2c`); it writes into a dead output when one fits."""

padded_taps_jit = jax.jit(padded_taps, static_argnames=("erp_hw", "mode"))
"""The jitted :func:`padded_taps` (``erp_hw`` and ``mode`` static)."""

_pad_erp_jit = jax.jit(pad_erp)
_pad_words_jit = jax.jit(pad_words)
_PADDED_KEPT = 2
_padded: dict[int, tuple[weakref.ref, Array]] = {}
_padded_lock = threading.Lock()  # callers may gaze from several threads (pap eval --workers)


def _kept_padded() -> list[Array]:
    """The padded panoramas :func:`padded_erp` keeps now (:func:`panogeo.kept_bytes`)."""
    with _padded_lock:
        return [kept[1] for kept in _padded.values()]


def _release_padded() -> None:
    """Drop the padded panoramas :func:`padded_erp` keeps (:func:`panogeo.release_kept_memory`)."""
    with _padded_lock:
        _padded.clear()


def padded_erp(erp) -> Array:
    """:func:`pad_erp` of a concrete panorama as a jax array, kept for the next calls with the same jax array.

    A numpy panorama is padded on the host into an aligned buffer that ``jax.device_put`` shares
    (the pad replaces the copy to the device). A jax panorama is padded once and the result kept
    (the last :data:`_PADDED_KEPT` of them, dropped with their source array): jax arrays are
    immutable, so views of one image pay for the pad once; a kept uint8 colour panorama is kept as
    words (:func:`pad_words`). Pass :func:`image_channels` of ``erp`` to the samplers.
    """
    if isinstance(erp, np.ndarray):
        # Not kept, so bytes: padding into words costs more than their faster blend saves.
        return jax.device_put(pad_erp(erp))
    erp = jnp.asarray(erp)
    key = id(erp)
    with _padded_lock:
        kept = _padded.get(key)
    if kept is not None and kept[0]() is erp:
        return kept[1]
    pad, pad_jit = (pad_words, _pad_words_jit) if takes_words(erp) else (pad_erp, _pad_erp_jit)
    if _on_cpu(erp):
        out = jax.device_put(pad(np.asarray(erp)), next(iter(erp.devices())))  # numpy views the CPU buffer: no copy
    else:
        out = pad_jit(erp)
    with _padded_lock:
        _padded[key] = (weakref.ref(erp, lambda _, key=key: _padded.pop(key, None)), out)
        while len(_padded) > _PADDED_KEPT:
            _padded.pop(next(iter(_padded)), None)
    return out


def erp_taps(u: Array, v: Array, erp_hw: tuple[int, int], mode: str = "bilinear", dtype=jnp.float32) -> tuple[tuple[Array, ...], tuple[Array, ...]]:
    """Where :func:`sample_erp_uv` reads: ``(indices, weights)`` of the taps at ``(u, v)``.

    ``indices`` are flat pixel indices (one array for ``"nearest"``, four for ``"bilinear"``: top
    left, top right, bottom left, bottom right) and ``weights`` the column and row fractions
    ``(fu, fv)`` in ``dtype`` (none for ``"nearest"``). Kept, they are a precomputed sampler
    (:func:`blend_taps`), which is how :func:`panogeo.e2c` and :func:`panogeo.c2e` reuse a map.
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
    """Read ``flat`` (``(L,)`` or ``(L, C)``) at taps from :func:`erp_taps` and blend them; the result has ``flat``'s dtype."""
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


sample_erp_uv_jit = jax.jit(sample_erp_uv, static_argnames=("mode",))
"""The jitted :func:`sample_erp_uv` (``mode`` static): :func:`remap` of traced input."""


def remap(erp, u, v, *, mode: str = "bilinear") -> np.ndarray | Array:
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
      ``(*S)`` or ``(*S, C)`` array of ``erp.dtype``: numpy when the panorama and the map are
      concrete and on the CPU (the map is read in fixed runs of :data:`panogeo.tiles.CHUNK`
      pixels, so the kernel compiles a bounded number of times whatever ``S``), jax otherwise
      (traceable and differentiable).
    """
    V.check_erp_image("erp", erp)
    V.check_mode(mode)
    V.check_dtype_for_mode("erp", erp.dtype, mode)
    if np.shape(u) != np.shape(v):
        raise ValueError(f"u and v must have the same shape, got {np.shape(u)} and {np.shape(v)}")
    if V.is_concrete(erp) and V.is_concrete(u) and V.is_concrete(v):
        padded = padded_erp(erp)
        if np.size(u) and _on_cpu(padded) and all(isinstance(a, np.ndarray) or (isinstance(a, jax.Array) and _on_cpu(a)) for a in (u, v)):
            return _remap_chunks(padded, u, v, mode, image_channels(erp))
        return sample_padded_jit(padded, jnp.asarray(u), jnp.asarray(v), mode=mode, channels=image_channels(erp))
    return sample_erp_uv_jit(jnp.asarray(erp), jnp.asarray(u), jnp.asarray(v), mode=mode)


def _remap_chunks(padded: Array, u, v, mode: str, channels: int | None) -> np.ndarray:
    """:func:`remap` of a CPU panorama (given padded) at a host map: the sampling kernel over runs of :data:`~panogeo.tiles.CHUNK` map pixels.

    The map is read in place (numpy views of it, shared with XLA when aligned); the calls' outputs
    are assembled as :func:`~panogeo.tiles.run_chunks` assembles views, so a call writes into a dead
    output of an earlier one and the pixels are those of one call at the map's full size.
    """
    shape = np.shape(u)
    flat_u, flat_v = (np.asarray(a).reshape(-1) for a in (u, v))
    plan = plan_chunks(1, (1, flat_u.size), one_call=not reads_words(padded, channels))  # the map as one row of pixels

    def run(start: int, size: int, a: np.ndarray) -> np.ndarray:
        part = a[start : start + size]
        if len(part) < size:  # the last call: any coordinate fills the rest, which is dropped
            part = np.concatenate([part, np.zeros(size - len(part), a.dtype)])
        return part.reshape(-1, CHUNK)

    def kernel(origins: np.ndarray):
        start, size = int(origins[0, 1]), len(origins) * CHUNK  # a call's chunks are consecutive from its first
        return sample_padded_jit(padded, run(start, size, flat_u), run(start, size, flat_v), mode=mode, channels=channels)

    (out,) = run_chunks(kernel, plan, plan.origin)
    return out.reshape(shape + out.shape[3:])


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
