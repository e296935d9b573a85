"""Perspective (gnomonic) views of an ERP panorama: the "gaze".

For every view pixel the ray ``R @ (X_c, Y_c, 1)`` is turned into
``(lon, lat)`` and then into ERP pixel coordinates, where the panorama is
sampled (inverse mapping, as in the paper's appendix). One image serves any
number of cameras: the cameras are vmapped, the image is shared.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import Array

from . import _validation as V
from .camera import Camera
from .conventions import lat_to_v, lon_to_u
from .sampling import sample_erp_uv
from .spherical import vec_to_lonlat


def _single_view_uv(camera: Camera, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """ERP coordinates ``(u, v)``, each ``(h, w)``, seen by one unbatched camera."""
    xs, ys = camera._plane_coords()
    r = camera.rotation()
    d = r[:, 0] * xs[None, :, None] + r[:, 1] * ys[:, None, None] + r[:, 2]
    lon, lat = vec_to_lonlat(d)
    return lon_to_u(lon, erp_hw[1]), lat_to_v(lat, erp_hw[0])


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
    return _map_cameras(lambda c: _single_view_uv(c, erp_hw), camera)


@partial(jax.jit, static_argnames=("mode",))
def _gaze(erp: Array, camera: Camera, mode: str) -> Array:
    hw = erp.shape[:2]
    return _map_cameras(lambda c: sample_erp_uv(erp, *_single_view_uv(c, hw), mode), camera)


def _check_camera(camera) -> None:
    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be a panogeo.Camera, got {type(camera).__name__}")


def gaze_coordinates(camera: Camera, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """The sampling map of a view: ERP pixel coordinates of every view pixel.

    Args:
      camera: a :class:`Camera` with batch shape ``B``.
      erp_hw: ``(H, W)`` of the panorama, ``W == 2 H``.

    Returns:
      ``(u, v)``, each float ``(*B, height, width)``: ERP column in
      ``[-0.5, W - 0.5]`` and row in ``[-0.5, H - 0.5]`` (pixel centres on
      integers). Usable with ``cv2.remap`` after wrapping, or for cross-checks.
    """
    _check_camera(camera)
    return _gaze_uv(camera, V.check_erp_hw("erp_hw", erp_hw))


def gaze(erp, camera: Camera, mode: str = "bilinear") -> Array:
    """Render perspective views of an ERP panorama.

    Args:
      erp: ``(H, W)`` or ``(H, W, C)`` panorama with ``W == 2 H``, any dtype
        (uint8 photos, float images, integer label maps with ``"nearest"``).
      camera: a :class:`Camera` with batch shape ``B`` (e.g. ``(N,)`` for N
        views of the same image; the image is not copied per view).
      mode: ``"bilinear"`` (default) or ``"nearest"``.

    Returns:
      ``(*B, height, width)`` or ``(*B, height, width, C)`` array of
      ``erp.dtype``. Differentiable w.r.t. ``erp`` and every camera angle
      and FoV (bilinear mode).

    Raises:
      ValueError: a non-2:1 image, a bad mode, bilinear on a boolean mask,
        or a non-Camera ``camera``.
    """
    V.check_erp_image("erp", erp)
    V.check_mode(mode)
    V.check_dtype_for_mode("erp", erp.dtype, mode)
    _check_camera(camera)
    return _gaze(jnp.asarray(erp), camera, mode)


__all__ = ["gaze", "gaze_coordinates"]
