"""Perspective (gnomonic) views of an ERP panorama: the "gaze".

For every view pixel the ray ``R @ (X_c, Y_c, 1)`` is turned into
``(lon, lat)`` and then into ERP pixel coordinates, where the panorama is
sampled (inverse mapping, as in the paper's appendix). One image serves any
number of cameras: the image is shared, never copied per view.

Two paths compute the same pixels with the same primitives:

- concrete cameras (outside ``jit``/``vmap``/``grad``): views are computed in
  fixed-size chunks of row-major pixels (:mod:`panogeo.tiles`), so the kernel
  compiles a bounded number of times per panorama size whatever the view
  sizes; the chunks laid end to end are the views (returned as numpy). The
  panorama is sampled padded by one pixel (:func:`panogeo.sampling.pad_erp`,
  kept for the next call with the same jax array), which reads the same
  pixels with a single tap index; the taps of cameras seen a second time are
  kept (:data:`KEPT_VIEW_PIXELS`), so their next calls only blend; each kernel call writes into the
  buffer of an earlier, already copied call of the same shape when one is kept
  (:mod:`panogeo._donated`), not into new memory;
- traced cameras or panoramas: one jitted computation at the camera's size,
  vmapped over the camera batch, returning a jax array (differentiable).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from . import _validation as V
from .camera import Camera, is_concrete, tile_params
from .conventions import axis_center, focal_from_fov, lat_to_v, lon_to_u, pixel_ray_coefficients, rotation_from_ypr, xyz_to_lonlat
from ._donated import DEAD, DonatingKernel
from ._kept import KeptLRU
from .sampling import aligned_copy, blend_padded_jit, compute_dtype, image_channels, pack_uv, packed_taps_jit, padded_erp, reads_words, sample_erp_uv, sample_packed_jit, unpack_uv
from .tiles import CHUNK, chunk_rows_cols, plan_chunks, run_chunks

KEPT_VIEW_PIXELS = 1 << 22
"""Pixels of view samplers :func:`gaze` keeps between calls (about 50 MB of taps, bilinear); 0 keeps none.

Like py360convert's kept samplers: a call with the cameras, panorama size and mode of a recent
call (a fixed rig, video, a dataset's fixed views) only reads and blends the panorama. The
least recently used samplers are dropped first; a job larger than the budget is never kept."""

_kept_taps = KeptLRU(KEPT_VIEW_PIXELS)
_seen_once = KeptLRU(64)  # keys of recent jobs not (yet) kept: a sampler is kept the second time its cameras come


def view_ray_coefficients(yaw, pitch, roll, fov_x, fov_y, width, height, convention: str) -> Array:
    """``(..., 3, 3)`` rows ``a, b, c`` of a view's pixel rays ``x a + y b + c`` (see :func:`~panogeo.conventions.pixel_ray_coefficients`).

    Per view, not per pixel: computed once and shared by every pixel of the view (the barrier
    keeps XLA from moving their trigonometry into the per-pixel loop).
    """
    fx = focal_from_fov(fov_x, width, convention=convention)
    fy = focal_from_fov(fov_y, height, convention=convention)
    k = pixel_ray_coefficients(rotation_from_ypr(yaw, pitch, roll), fx, fy, axis_center(width), axis_center(height))
    return lax.optimization_barrier(k)


def coefficients_uv(k, xs, ys, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """ERP coordinates ``(u, v)`` of view pixels at columns ``xs`` and rows ``ys`` (broadcast against each other), from a view's ray coefficients ``k`` ``(3, 3)``.

    The single formula of a view's sampling map: ``xs`` ``(1, w)`` and ``ys`` ``(h, 1)`` give the
    grid, equal-shaped ``xs`` and ``ys`` any list of pixels (the chunked kernel), with the same
    arithmetic per pixel.
    """
    x, y, z = (k[0, i] * xs + k[1, i] * ys + k[2, i] for i in range(3))
    lon, lat = xyz_to_lonlat(x, y, z)
    return lon_to_u(lon, erp_hw[1]), lat_to_v(lat, erp_hw[0])


def view_uv(yaw, pitch, roll, fov_x, fov_y, width, height, convention: str, xs, ys, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """ERP coordinates ``(u, v)`` of view pixels at columns ``xs`` and rows ``ys`` of one view (see :func:`coefficients_uv`).

    ``width``/``height`` (the view size) may be static ints or traced values.
    """
    k = view_ray_coefficients(yaw, pitch, roll, fov_x, fov_y, width, height, convention)
    return coefficients_uv(k, xs, ys, erp_hw)


def _camera_uv(c: Camera, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """``(u, v)`` of every pixel of one unbatched (traced) camera, each ``(height, width)``."""
    dt = jnp.result_type(c.fov_x, c.fov_y)
    return view_uv(c.yaw, c.pitch, c.roll, c.fov_x, c.fov_y, c.width, c.height, c.convention,
                   jnp.arange(c.width, dtype=dt)[None, :], jnp.arange(c.height, dtype=dt)[:, None], erp_hw)


def _chunk_uv(p: Array, origin: Array, chunk: int, convention: str, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """``(u, v)``, each ``(chunk,)``, of ``chunk`` row-major pixels from ``origin`` of a view with parameters ``p`` (see ``tile_params``)."""
    rows, cols = chunk_rows_cols(origin, p[5], chunk)
    return view_uv(p[0], p[1], p[2], p[3], p[4], p[5], p[6], convention, cols.astype(p.dtype), rows.astype(p.dtype), erp_hw)


def _map_cameras(fn, camera: Camera):
    """Apply ``fn(single_camera)`` over the camera's batch axes (vmap over a flat batch)."""
    shape = camera.batch_shape
    cam = camera.broadcast()
    if not shape:
        return fn(cam)
    flat = jax.tree.map(lambda a: a.reshape(-1), cam)
    out = jax.vmap(fn)(flat)
    return jax.tree.map(lambda a: a.reshape(shape + a.shape[1:]), out)


@partial(jax.jit, static_argnames=("erp_hw",))
def _gaze_uv(camera: Camera, erp_hw: tuple[int, int]):
    return _map_cameras(lambda c: _camera_uv(c, erp_hw), camera)


@partial(jax.jit, static_argnames=("mode",))
def _gaze(erp: Array, camera: Camera, mode: str) -> Array:
    hw = erp.shape[:2]
    return _map_cameras(lambda c: sample_erp_uv(erp, *_camera_uv(c, hw), mode), camera)


def _uv_chunks_of(params, origins, erp_hw, chunk, convention):
    """``u + i v`` (complex, :func:`~panogeo.sampling.pack_uv`) ``(K, chunk)`` of ``K`` chunks of views: the map kernel.

    Packed, ``u`` and ``v`` come out of one loop that computes each pixel's ray once (as two
    outputs XLA computes them in two loops, each with its own ray: 1.3x the time).
    """
    return jax.vmap(lambda p, o: pack_uv(*_chunk_uv(p, o, chunk, convention, erp_hw)))(params, origins)


_uv_chunks = DonatingKernel(_uv_chunks_of, static_argnames=("erp_hw", "chunk", "convention"))
"""The jitted map kernel :func:`_uv_chunks_of` (it writes into a dead map when one fits, :mod:`panogeo._donated`)."""


def _gaze_chunks(padded, params, origins, chunk, mode, convention, channels):
    """``(K, chunk[, C])`` view pixels of ``K`` chunks of the panorama given padded (:func:`~panogeo.sampling.pad_erp`): the map kernel, then the sampling kernel.

    Two compiled kernels, not one: in a single XLA module the per-pixel map is fused into the
    sampling loop and recomputed there (about twice the time).
    """
    hp, wp = padded.shape[:2]
    uv = _uv_chunks(params, origins, erp_hw=(hp - 2, wp - 2), chunk=chunk, convention=convention)
    out = sample_packed_jit(padded, uv, mode=mode, channels=channels)
    DEAD.give(uv)  # the next call's map writes into it, once this sampling has read it (jax orders the two)
    return out


def _chunked(camera: Camera, kernel, params=None, one_call: bool = False):
    """Run a per-chunk view kernel over every view of a concrete camera; ``(*B, h, w, ...)`` numpy per kernel output.

    ``params``: the camera's ``tile_params`` when the caller has them already; ``one_call``: the
    kernel may cover a large job in one call (:func:`~panogeo.tiles.plan_chunks`).
    """
    params = tile_params(camera) if params is None else params
    plan = plan_chunks(len(params), (camera.height, camera.width), one_call=one_call)
    outs = [o.reshape(camera.batch_shape + o.shape[1:]) for o in run_chunks(kernel, plan, params[plan.item], plan.origin)]
    return outs[0] if len(outs) == 1 else tuple(outs)


def _gaze_concrete(padded: Array, camera: Camera, mode: str, channels: int | None):
    """:func:`gaze` of concrete cameras and panorama (given padded): the chunked kernels, with the samplers of recent cameras kept.

    A kept sampler is the taps of every kernel call (:func:`~panogeo.sampling.padded_taps`); a call
    with them only blends (:func:`~panogeo.sampling.blend_padded`), the same arithmetic as the
    sampling kernel, so the pixels are identical. ``run_chunks`` calls the kernel in call order.
    Cameras seen for the first time take the map and sampling kernels and keep nothing: computing
    and keeping taps costs more than sampling (a 1024x1024 uint8 view 13 ms against 9), which
    only pays when the cameras come again.
    """
    hw = (padded.shape[0] - 2, padded.shape[1] - 2)
    n_pixels = camera.height * camera.width * max(1, int(np.prod(camera.batch_shape)))
    _kept_taps.set_budget(KEPT_VIEW_PIXELS)
    fresh = partial(_gaze_chunks, padded, chunk=CHUNK, mode=mode, convention=camera.convention, channels=channels)
    one_call = not reads_words(padded, channels)
    if n_pixels > KEPT_VIEW_PIXELS:
        return _chunked(camera, fresh, one_call=one_call)
    dtype = compute_dtype(padded.dtype)
    params = tile_params(camera)
    key = (params.tobytes(), camera.batch_shape, camera.height, camera.width, camera.convention, hw, mode, dtype.name)
    kept = _kept_taps.get(key)
    if kept is not None:
        taps = iter(kept)
        return _chunked(camera, lambda p, o: blend_padded_jit(padded, *next(taps), channels=channels), params)
    if _seen_once.get(key) is None:
        _seen_once.put(key, True, 1)
        return _chunked(camera, fresh, params, one_call=one_call)
    computed = []

    def kernel(p, o):
        uv = _uv_chunks(p, o, erp_hw=hw, chunk=CHUNK, convention=camera.convention)
        computed.append(packed_taps_jit(uv, hw, mode, dtype))
        DEAD.give(uv)
        return blend_padded_jit(padded, *computed[-1], channels=channels)

    out = _chunked(camera, kernel, params)
    _kept_taps.put(key, tuple(computed), n_pixels)
    return out


def gaze_coordinates(camera: Camera, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """The sampling map of a view: ERP pixel coordinates of every view pixel.

    Args:
      camera: a :class:`Camera` with batch shape ``B``.
      erp_hw: ``(H, W)`` of the panorama, ``W == 2 H``.

    Returns:
      ``(u, v)``, each float ``(*B, height, width)``: ERP column in
      ``[-0.5, W - 0.5]`` and row in ``[-0.5, H - 0.5]`` (pixel centres on
      integers). Numpy arrays for a concrete camera, jax arrays under
      jit/vmap/grad. Usable with :func:`panogeo.remap`, with ``cv2.remap``
      after wrapping, or for cross-checks.
    """
    V.check_instance("camera", camera, Camera, "panogeo.Camera")
    hw = V.check_erp_hw("erp_hw", erp_hw)
    if is_concrete(camera):
        uv = _chunked(camera, partial(_uv_chunks, erp_hw=hw, chunk=CHUNK, convention=camera.convention), one_call=True)
        return tuple(aligned_copy(a) for a in unpack_uv(uv))  # read in place by remap (a zero-copy jax view)
    return _gaze_uv(camera, hw)


def gaze(erp, camera: Camera, *, mode: str = "bilinear") -> Array:
    """Render perspective views of an ERP panorama.

    Args:
      erp: ``(H, W)`` or ``(H, W, C)`` panorama with ``W == 2 H``, any dtype
        (uint8 photos, float images, integer label maps with ``"nearest"``).
      camera: a :class:`Camera` with batch shape ``B`` (e.g. ``(N,)`` for N
        views of the same image; the image is not copied per view).
      mode: ``"bilinear"`` (default) or ``"nearest"``.

    Returns:
      ``(*B, height, width)`` or ``(*B, height, width, C)`` array of
      ``erp.dtype``: numpy when the camera and the image are concrete (tiled
      kernel, bounded compiles), jax under jit/vmap/grad. Differentiable
      w.r.t. ``erp`` and every camera angle and FoV (bilinear mode). Concrete
      calls keep the sampler of cameras seen a second time
      (:data:`KEPT_VIEW_PIXELS`): later calls with them read the same pixels
      without computing the map again.

    Raises:
      ValueError: a non-2:1 image, a bad mode, bilinear on a boolean mask,
        or a non-Camera ``camera``.
    """
    V.check_erp_image("erp", erp)
    V.check_mode(mode)
    V.check_dtype_for_mode("erp", erp.dtype, mode)
    V.check_instance("camera", camera, Camera, "panogeo.Camera")
    if is_concrete(camera) and V.is_concrete(erp):
        return _gaze_concrete(padded_erp(erp), camera, mode, image_channels(erp))
    return _gaze(jnp.asarray(erp), camera, mode)


__all__ = ["gaze", "gaze_coordinates", "view_uv"]
