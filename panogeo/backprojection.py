"""Back-projection of perspective views (images or masks) onto the ERP panorama.

For each ERP pixel centre the direction is projected into the view (the
`panogeo.conventions.project` primitive) and the view is sampled there;
pixels whose direction falls outside the view's pixel area are invalid.

Cost follows the views' footprints, not the panorama:
`footprint_window` (a host planner) finds the ERP window each
view covers (it may wrap the seam or contain a pole) and only that window is
computed, on fixed-size tiles (`panogeo.tiles`) so that the kernel
compiles a bounded number of times whatever the windows' sizes.
`backproject_window` returns this compact form; `backproject`
pastes it into full ERP-sized arrays, per view or merged. Both take one
camera or a batch ``(N,)`` with ``N`` views.

Every result is a ``jax.Array``. Under ``jit``/``vmap``/``grad`` (traced
cameras or views) `backproject` computes every ERP pixel in one jitted
kernel instead (window sizes depend on the camera's values), with the same
per-pixel formula (`project_window`), differentiable w.r.t. the view and
the camera (bilinear mode); ``window="full"`` asks for that kernel eagerly too.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from . import _validation as V
from .camera import Camera, is_concrete, tile_params
from .conventions import (
    NORTH,
    axis_center,
    focal_from_fov,
    in_pixel_area,
    lonlat_to_vec,
    project_xyz,
    rotation_from_ypr,
    u_to_lon,
    v_to_lat,
    world_to_camera,
)
from .sampling import sample_planar_flat
from .tiles import TILE, plan_tiles, run_tiles
from .windows import ErpWindow, footprint_window

MERGES = ("or", "max", "sum")


@dataclasses.dataclass(frozen=True)
class WindowedValues:
    """Back-projected values on an `ErpWindow`.

    Attributes:
      window: where the values sit in the panorama.
      values: ``jax.Array`` ``(window.height, window.width)`` or ``(..., C)``, zero where invalid.
      valid: ``jax.Array`` ``(window.height, window.width)`` bool, True where the view saw the pixel.
    """

    window: ErpWindow
    values: Array
    valid: Array

    def to_full(self, *, fill=0) -> tuple[Array, Array]:
        """Full ERP-sized ``(values, valid)`` ``jax.Array``s."""
        return _full(self.window, np.asarray(self.values), np.asarray(self.valid), fill)


def _full(window: ErpWindow, values: np.ndarray, valid: np.ndarray, fill=0) -> tuple[Array, Array]:
    """Host window ``values`` and ``valid`` pasted into full ERP-sized ``jax.Array``s."""
    full = _zeros(window.erp_hw + values.shape[2:], values.dtype)
    if np.any(fill):
        full[...] = fill
    mask = _zeros(window.erp_hw, np.bool_)
    return _on_device(window.paste(values, out=full)), _on_device(window.paste(valid, out=mask))


def _zeros(shape: tuple[int, ...], dtype) -> np.ndarray:
    """``np.zeros`` whose data starts on a 64-byte boundary, so that ``jax.device_put`` shares it on a CPU instead of copying (pages still mapped lazily)."""
    dtype = np.dtype(dtype)
    n = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    buf = np.zeros(n + 64, np.uint8)
    start = -buf.ctypes.data % 64
    return buf[start : start + n].view(dtype).reshape(shape)


def _on_device(a: np.ndarray) -> Array:
    """A host result as a ``jax.Array`` (on a CPU, the same memory when it is aligned)."""
    return jax.device_put(a)


def project_window(yaw, pitch, roll, fov_x, fov_y, width, height, convention: str, erp_hw, row0, col0, win_hw):
    """View coordinates ``(x, y)`` and validity of every pixel of an ERP window, each ``win_hw``.

    The single formula of back-projection. The window's rows are
    ``row0 + i`` and its columns ``(col0 + j) % W``; ``row0``, ``col0`` and
    the view's angles and size may be traced.
    """
    h, w = erp_hw
    fx = focal_from_fov(fov_x, width, convention=convention)
    fy = focal_from_fov(fov_y, height, convention=convention)
    dt = jnp.result_type(fx, fy)
    rows = row0 + jnp.arange(win_hw[0], dtype=jnp.int32)
    cols = jnp.mod(col0 + jnp.arange(win_hw[1], dtype=jnp.int32), w)
    lat = v_to_lat(rows.astype(dt), h)
    lon = u_to_lon(cols.astype(dt), w)
    r = rotation_from_ypr(yaw, pitch, roll)
    # lonlat_to_vec(lon, lat) = cos(lat) lonlat_to_vec(lon, 0) + sin(lat) NORTH, so camera coordinates
    # are separable: one 1-D product per column and one per row.
    col_dirs = world_to_camera(r, lonlat_to_vec(lon, jnp.zeros((), dt)))  # (win_w, 3)
    per_col = jnp.stack([col_dirs[:, k] for k in range(3)])  # (3, win_w); a stack, not .T, which XLA keeps as a strided layout
    up = world_to_camera(r, jnp.asarray(NORTH, dt))  # (3,)
    per_row = jnp.stack([jnp.cos(lat)] + [jnp.sin(lat) * up[k] for k in range(3)])  # (4, win_h)
    # The barrier keeps XLA from re-computing the 1-D trigonometry per pixel; the component axis
    # leads so that the per-pixel loop reads contiguous rows.
    per_col, per_row = lax.optimization_barrier((per_col, per_row))
    cam = [per_row[0][:, None] * per_col[k][None, :] + per_row[k + 1][:, None] for k in range(3)]
    x, y, in_front = project_xyz(*cam, fx, fy, axis_center(width), axis_center(height))
    return x, y, in_front & in_pixel_area(x, width) & in_pixel_area(y, height)


def _sampled(flat, offset, width, height, x, y, valid, mode):
    values = sample_planar_flat(flat, offset, height, width, x, y, mode)
    mask = valid[..., None] if flat.ndim == 2 else valid
    return jnp.where(mask, values, jnp.zeros((), flat.dtype)), valid


@partial(jax.jit, static_argnames=("erp_hw", "mode"))
def _backproject_full(view, camera, erp_hw, mode):
    """Every ERP pixel of one (traced) camera: the path under jit/vmap/grad."""
    c = camera
    x, y, valid = project_window(c.yaw, c.pitch, c.roll, c.fov_x, c.fov_y, c.width, c.height, c.convention, erp_hw, 0, 0, erp_hw)
    flat = view.reshape((c.height * c.width,) + view.shape[2:])
    return _sampled(flat, 0, c.width, c.height, x, y, valid, mode)


@partial(jax.jit, static_argnames=("erp_hw", "tile", "mode", "convention"))
def _backproject_tiles(flat, params, offsets, origins, erp_hw, tile, mode, convention):
    """Tiles ``(K, tile, tile[, C])`` of values and validity; each tile has its view's parameters, buffer offset and ERP origin."""

    def one(p, offset, origin):
        x, y, valid = project_window(p[0], p[1], p[2], p[3], p[4], p[5], p[6], convention, erp_hw, origin[0], origin[1], (tile, tile))
        return _sampled(flat, offset, p[5].astype(jnp.int32), p[6].astype(jnp.int32), x, y, valid, mode)

    return jax.vmap(one)(params, offsets, origins)


def _flat_views(views: np.ndarray) -> np.ndarray:
    """Views ``(N, h, w[, C])`` row-major in one buffer padded to ``2**17``, ``2**19``, ``2**21``, ... pixels.

    Views of any size then share a few compiled kernel shapes (every 1200 px
    view: ``2**21``).
    """
    flat = views.reshape((-1,) + views.shape[3:])
    length = 1 << 17
    while length < flat.shape[0]:
        length <<= 2
    pad = np.zeros((length - flat.shape[0],) + flat.shape[1:], flat.dtype)
    return np.concatenate([flat, pad])


def _check_inputs(views, camera, erp_hw, mode) -> tuple[tuple[int, int], int | None]:
    """Validate; returns ``erp_hw`` and the number of views (None for a single camera)."""
    V.check_instance("camera", camera, Camera, "panogeo.Camera")
    hw = V.check_erp_hw("erp_hw", erp_hw)
    V.check_mode(mode)
    shape = getattr(views, "shape", None)
    if shape is None:
        raise ValueError(f"view must be an array, got {type(views).__name__}")
    V.check_dtype_for_mode("view", views.dtype, mode)
    batch = camera.batch_shape
    if len(batch) > 1:
        raise ValueError(f"camera must be a single camera or a batch of shape (N,), got batch shape {batch}")
    n = batch[0] if batch else None
    lead = (n,) if batch else ()
    if len(shape) not in (len(lead) + 2, len(lead) + 3) or tuple(shape[: len(lead)]) != lead:
        what = f"(N, h, w) or (N, h, w, C) with N = {n}" if batch else "(h, w) or (h, w, C)"
        raise ValueError(f"view must have shape {what} for a camera of batch shape {batch}, got shape {tuple(shape)}")
    vh, vw = shape[len(lead) : len(lead) + 2]
    if (vh, vw) != (camera.height, camera.width):
        raise ValueError(f"view has shape {(vh, vw)} but the camera is {camera.height}x{camera.width}")
    return hw, n


def _windowed(views: np.ndarray, camera: Camera, hw, mode: str, pad: int) -> list[tuple[ErpWindow, np.ndarray, np.ndarray]]:
    """The window path for ``N`` views ``(N, h, w[, C])`` and a camera of batch ``(N,)``: ``(window, values, valid)`` host arrays per view."""
    n = views.shape[0]
    windows = [footprint_window(camera[i], hw, pad=pad) for i in range(n)]
    plan = plan_tiles([(win.height, win.width) for win in windows], TILE)
    params = tile_params(camera)[plan.item]
    offsets = (plan.item * (camera.height * camera.width)).astype(np.int32)
    starts = np.array([(win.row0, win.col0) for win in windows], np.int32)
    origins = starts[plan.item] + plan.origin
    flat = jnp.asarray(_flat_views(views))
    kernel = partial(_backproject_tiles, flat, erp_hw=hw, tile=TILE, mode=mode, convention=camera.convention)
    values, valid = run_tiles(kernel, plan, params, offsets, origins)
    return list(zip(windows, values, valid, strict=True))


def backproject_window(view, camera: Camera, erp_hw: tuple[int, int], *, mode: str = "nearest", pad: int = 2):
    """Back-project views onto the parts of the ERP panorama they cover.

    Args:
      view: ``(h, w)`` or ``(h, w, C)`` view image or mask (bool, integer or
        float); ``(N, h, w[, C])`` for a camera of batch shape ``(N,)``.
      camera: the concrete camera(s) that made the view(s) (``h, w`` must match).
      erp_hw: ``(H, W)`` of the panorama.
      mode: ``"nearest"`` (default, for masks and labels) or ``"bilinear"``.
      pad: extra ERP pixels around each footprint (see `footprint_window`).

    Returns:
      `WindowedValues` (the window, the values in the view dtype, zero
      where invalid, and the validity mask, as ``jax.Array``); a list of ``N``
      of them for a batched camera.
    """
    hw, n = _check_inputs(view, camera, erp_hw, mode)
    if not (is_concrete(camera) and V.is_concrete(view)):
        raise ValueError("backproject_window needs concrete camera values and views (under jit use backproject)")
    views = np.asarray(view)
    res = [WindowedValues(win, _on_device(v), _on_device(m))
           for win, v, m in _windowed(views if n is not None else views[None], camera if n is not None else Camera.stack([camera]), hw, mode, pad)]
    return res if n is not None else res[0]


def _merge_host(results: list[tuple[ErpWindow, np.ndarray, np.ndarray]], hw, merge: str, values_shape, dtype) -> tuple[Array, Array]:
    out_dtype = {"or": np.bool_, "max": dtype, "sum": np.int32 if dtype == np.bool_ else dtype}[merge]
    values = _zeros(hw + values_shape, out_dtype)
    valid = _zeros(hw, bool)
    op = {"or": np.logical_or, "max": np.maximum, "sum": np.add}[merge]
    for win, win_values, win_valid in results:
        r = slice(win.row0, win.row0 + win.height)
        for dst, src in win.runs():
            # Every window's values are zero where its view saw nothing, the identity of all three merges.
            op(values[r, dst], win_values[:, src].astype(out_dtype), out=values[r, dst])
            valid[r, dst] |= win_valid[:, src]
    return _on_device(values), _on_device(valid)


def _merge_traced(values: Array, valid: Array, merge: str | None):
    if merge is None:
        return values, valid
    if merge == "or":
        merged = jnp.any(values != 0, axis=0)
    elif merge == "max":
        merged = jnp.max(values, axis=0)
    else:
        merged = jnp.sum(values.astype(jnp.int32) if values.dtype == jnp.bool_ else values, axis=0)
    return merged, jnp.any(valid, axis=0)


def backproject(view, camera: Camera, erp_hw: tuple[int, int], *, mode: str = "nearest", merge: str | None = None,
                window: str = "auto", pad: int = 2):
    """Back-project views onto full ERP-sized arrays.

    Args:
      view: ``(h, w)`` or ``(h, w, C)`` view image or mask; ``(N, h, w[, C])``
        for a camera of batch shape ``(N,)``.
      camera: the camera(s) that made the view(s).
      erp_hw: ``(H, W)`` of the panorama, ``W == 2 H``.
      mode: ``"nearest"`` (default) or ``"bilinear"``.
      merge: for a batch: None (default) keeps one output per view;
        ``"or"`` (logical OR, bool), ``"max"`` (elementwise maximum) or
        ``"sum"`` (elementwise sum; bool views count the views) merge the N
        views into one panorama. Invalid pixels contribute zero.
      window: ``"auto"`` computes only the views' footprint windows when the
        inputs are concrete (fast; `backproject_window` + paste) and
        every pixel under jit/vmap/grad; ``"full"`` always computes every
        ERP pixel (jax arrays).
      pad: see `footprint_window`.

    Returns:
      ``(values, valid)``: ``([N,] H, W[, C])`` values (zero where invalid)
      and ``([N,] H, W)`` bool (``jax.Array``); no ``N`` axis for a single
      camera or with ``merge``. Differentiable w.r.t. ``view`` and the camera (bilinear mode, under
      jit/vmap/grad).
    """
    hw, n = _check_inputs(view, camera, erp_hw, mode)
    if window not in ("auto", "full"):
        raise ValueError(f"window must be 'auto' or 'full', got {window!r}")
    if merge is not None and merge not in MERGES:
        raise ValueError(f"merge must be None or one of {MERGES}, got {merge!r}")
    if window == "auto" and is_concrete(camera) and V.is_concrete(view):
        views = np.asarray(view)
        if n is None:
            return _full(*_windowed(views[None], Camera.stack([camera]), hw, mode, pad)[0])
        results = _windowed(views, camera, hw, mode, pad)
        if merge is not None:
            return _merge_host(results, hw, merge, views.shape[3:], views.dtype)
        values = _zeros((n,) + hw + views.shape[3:], views.dtype)
        valid = _zeros((n,) + hw, bool)
        for i, (win, win_values, win_valid) in enumerate(results):
            win.paste(win_values, out=values[i])
            win.paste(win_valid, out=valid[i])
        return _on_device(values), _on_device(valid)
    view = jnp.asarray(view)
    if n is None:
        return _backproject_full(view, camera, hw, mode)
    values, valid = jax.vmap(lambda v, c: _backproject_full(v, c, hw, mode))(view, camera.broadcast())
    return _merge_traced(values, valid, merge)


__all__ = ["ErpWindow", "WindowedValues", "backproject", "backproject_window", "footprint_window", "project_window"]
