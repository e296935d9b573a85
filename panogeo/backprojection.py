"""Back-projection of a perspective view (image or mask) onto the ERP panorama.

For each ERP pixel centre the direction is projected into the view
(:meth:`Camera.project` geometry) and the view is sampled there; pixels whose
direction falls outside the view's pixel area are invalid.

Cost follows the view's footprint, not the panorama: :func:`footprint_window`
finds the ERP window the view covers (it may wrap the seam or contain a pole)
and only that window is computed. :func:`backproject_window` returns this
compact form; :func:`backproject` pastes it into full ERP-sized arrays.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from . import _validation as V
from .camera import Camera
from .conventions import lat_to_v, lon_to_u, u_to_lon, v_to_lat
from .sampling import sample_planar
from .windows import ErpWindow


@dataclasses.dataclass(frozen=True)
class WindowedValues:
    """Back-projected values on an :class:`ErpWindow`.

    Attributes:
      window: where the values sit in the panorama.
      values: ``(window.height, window.width)`` or ``(..., C)``, zero where invalid.
      valid: ``(window.height, window.width)`` bool, True where the view saw the pixel.
    """

    window: ErpWindow
    values: Array
    valid: Array

    def to_full(self, fill=0) -> tuple[np.ndarray, np.ndarray]:
        """Full ERP-sized ``(values, valid)`` numpy arrays."""
        return self.window.paste(self.values, fill=fill), self.window.paste(self.valid, fill=False)


def _single(camera: Camera) -> None:
    if not isinstance(camera, Camera):
        raise ValueError(f"camera must be a panogeo.Camera, got {type(camera).__name__}")
    if camera.batch_shape:
        raise ValueError(f"camera must be a single camera (batch shape ()), got batch shape {camera.batch_shape}")


def _boundary_xy(width: int, height: int) -> np.ndarray:
    """Closed loop of points along the view's outer pixel edges, ``(n, 2)``."""
    xs = np.linspace(-0.5, width - 0.5, width + 1)
    ys = np.linspace(-0.5, height - 0.5, height + 1)
    top = np.stack([xs, np.full_like(xs, -0.5)], -1)
    right = np.stack([np.full_like(ys, width - 0.5), ys], -1)
    bottom = np.stack([xs[::-1], np.full_like(xs, height - 0.5)], -1)
    left = np.stack([np.full_like(ys, -0.5), ys[::-1]], -1)
    return np.concatenate([top, right, bottom, left])


def _round_up(n: int, step: int, cap: int) -> int:
    return min(cap, -(-n // step) * step) if step > 1 else min(n, cap)


def footprint_window(camera: Camera, erp_hw: tuple[int, int], pad: int = 2, bucket: int = 32) -> ErpWindow:
    """The ERP window that contains every pixel a view can see.

    Computed on the host in float64 from the view's boundary (latitude and
    longitude have no extremum inside a region that holds no pole). A view
    containing a pole gets full-width rows up to that pole.

    Args:
      camera: a single, concrete camera.
      erp_hw: ``(H, W)`` of the panorama.
      pad: extra ERP pixels on every side.
      bucket: window sizes are rounded up to multiples of this, so that jit
        compiles few distinct shapes.
    """
    _single(camera)
    h, w = V.check_erp_hw("erp_hw", erp_hw)
    if not V.is_concrete(camera.yaw):
        raise ValueError("footprint_window needs concrete camera values (it cannot run under jit)")
    r = np.asarray(camera.rotation(), dtype=np.float64)
    fx, fy = float(camera.fx), float(camera.fy)
    cx, cy = camera.cx, camera.cy
    xy = _boundary_xy(camera.width, camera.height)
    rays = np.stack([(xy[:, 0] - cx) / fx, -(xy[:, 1] - cy) / fy, np.ones(len(xy))], -1) @ r.T
    lon = np.arctan2(rays[:, 0], rays[:, 2])
    lat = np.arctan2(rays[:, 1], np.hypot(rays[:, 0], rays[:, 2]))

    def pole_inside(sign: float) -> bool:
        c = r.T @ np.array([0.0, sign, 0.0])
        if c[2] <= 0:
            return False
        x = cx + fx * c[0] / c[2]
        y = cy - fy * c[1] / c[2]
        return -0.5 <= x <= camera.width - 0.5 and -0.5 <= y <= camera.height - 0.5

    north, south = pole_inside(1.0), pole_inside(-1.0)
    lat_hi = math.pi / 2 if north else float(lat.max())
    lat_lo = -math.pi / 2 if south else float(lat.min())
    row_lo = max(0, math.floor(lat_to_v(lat_hi, h)) - pad)
    row_hi = min(h - 1, math.ceil(lat_to_v(lat_lo, h)) + pad)

    steps = np.diff(np.concatenate([lon, lon[:1]]))
    steps = (steps + math.pi) % (2 * math.pi) - math.pi
    full_width = north or south or np.abs(steps).max() > math.pi / 4
    if not full_width:
        unwrapped = lon[0] + np.concatenate([[0.0], np.cumsum(steps[:-1])])
        col_lo = math.floor(lon_to_u(float(unwrapped.min()), w)) - pad
        col_hi = math.ceil(lon_to_u(float(unwrapped.max()), w)) + pad
        n_cols = col_hi - col_lo + 1
        full_width = n_cols >= w
    if full_width:
        col0, n_cols = 0, w
    else:
        col0 = col_lo % w
        n_cols = _round_up(n_cols, bucket, w)
    n_rows = _round_up(row_hi - row_lo + 1, bucket, h)
    row0 = min(row_lo, h - n_rows)
    return ErpWindow(row0=int(row0), col0=int(col0), height=int(n_rows), width=int(n_cols), erp_hw=(h, w))


def _project_window(camera: Camera, erp_hw, row0, col0, win_hw):
    """View coordinates ``(x, y)`` and validity of every pixel of an ERP window."""
    h, w = erp_hw
    dt = jnp.result_type(camera.fx)
    rows = row0 + jnp.arange(win_hw[0], dtype=jnp.int32)
    cols = jnp.mod(col0 + jnp.arange(win_hw[1], dtype=jnp.int32), w)
    lat = v_to_lat(rows.astype(dt), h)
    lon = u_to_lon(cols.astype(dt), w)
    r = camera.rotation()
    # Camera coordinates R^T d with d = (cos lat sin lon, sin lat, cos lat cos lon)
    # are separable: c_k = cos(lat) * A_k(lon) + r[1, k] * sin(lat).
    per_col = jnp.stack([r[0, k] * jnp.sin(lon) + r[2, k] * jnp.cos(lon) for k in range(3)])
    per_row = jnp.stack([jnp.cos(lat)] + [r[1, k] * jnp.sin(lat) for k in range(3)])
    # The barrier keeps XLA from re-computing the 1-D trigonometry per pixel.
    per_col, per_row = lax.optimization_barrier((per_col, per_row))
    cam = [per_row[0][:, None] * per_col[k][None, :] + per_row[k + 1][:, None] for k in range(3)]
    z = cam[2]
    in_front = z > 0
    inv_z = 1.0 / jnp.where(in_front, z, 1.0)
    x = camera.cx + camera.fx * cam[0] * inv_z
    y = camera.cy - camera.fy * cam[1] * inv_z
    valid = in_front & (x >= -0.5) & (x < camera.width - 0.5) & (y >= -0.5) & (y < camera.height - 0.5)
    return x, y, valid


@partial(jax.jit, static_argnames=("erp_hw", "win_hw", "mode"))
def _backproject(view, camera, row0, col0, erp_hw, win_hw, mode):
    x, y, valid = _project_window(camera, erp_hw, row0, col0, win_hw)
    values = sample_planar(view, x, y, mode)
    mask = valid[..., None] if view.ndim == 3 else valid
    return jnp.where(mask, values, jnp.zeros((), view.dtype)), valid


def _check_inputs(view, camera, erp_hw, mode):
    vh, vw = V.check_image("view", view)
    _single(camera)
    hw = V.check_erp_hw("erp_hw", erp_hw)
    V.check_mode(mode)
    V.check_dtype_for_mode("view", view.dtype, mode)
    if (vh, vw) != (camera.height, camera.width):
        raise ValueError(f"view has shape {(vh, vw)} but the camera is {camera.height}x{camera.width}")
    return hw


def backproject_window(view, camera: Camera, erp_hw: tuple[int, int], mode: str = "nearest", *, pad: int = 2, bucket: int = 32) -> WindowedValues:
    """Back-project a view onto the part of the ERP panorama it covers.

    Args:
      view: ``(h, w)`` or ``(h, w, C)`` view image or mask (bool, integer or float).
      camera: the single, concrete camera that made the view (``h, w`` must match).
      erp_hw: ``(H, W)`` of the panorama.
      mode: ``"nearest"`` (default, for masks and labels) or ``"bilinear"``.
      pad, bucket: see :func:`footprint_window`.

    Returns:
      :class:`WindowedValues` with the window, the values (view dtype, zero
      where invalid) and the validity mask.
    """
    hw = _check_inputs(view, camera, erp_hw, mode)
    win = footprint_window(camera, hw, pad=pad, bucket=bucket)
    values, valid = _backproject(jnp.asarray(view), camera, jnp.int32(win.row0), jnp.int32(win.col0), hw, (win.height, win.width), mode)
    return WindowedValues(window=win, values=values, valid=valid)


@partial(jax.jit, static_argnames=("erp_hw", "wraps"))
def _paste(values, valid, row0, col0, erp_hw, wraps):
    h, w = erp_hw

    def place(a):
        tail = (0,) * (a.ndim - 2)
        if not wraps:
            return lax.dynamic_update_slice(jnp.zeros((h, w) + a.shape[2:], a.dtype), a, (row0, col0) + tail)
        # Drop the window on a two-turn canvas and fold the second turn onto the first;
        # a window column lands before or after the seam, never both.
        canvas = lax.dynamic_update_slice(jnp.zeros((h, 2 * w) + a.shape[2:], a.dtype), a, (row0, col0) + tail)
        first, second = canvas[:, :w], canvas[:, w:]
        return first | second if a.dtype == jnp.bool_ else first + second

    return place(values), place(valid)


def backproject(view, camera: Camera, erp_hw: tuple[int, int], mode: str = "nearest", window: str = "auto") -> tuple[Array, Array]:
    """Back-project a view onto a full ERP-sized array.

    Args:
      view: ``(h, w)`` or ``(h, w, C)`` view image or mask.
      camera: the single camera that made the view.
      erp_hw: ``(H, W)`` of the panorama, ``W == 2 H``.
      mode: ``"nearest"`` (default) or ``"bilinear"``.
      window: ``"auto"`` computes only the view's footprint window when the
        camera is concrete (fast) and everything under jit; ``"full"``
        always computes every ERP pixel.

    Returns:
      ``(values, valid)``: ``(H, W[, C])`` of the view dtype (zero where
      invalid) and ``(H, W)`` bool. Differentiable w.r.t. ``view`` and the
      camera (bilinear mode).
    """
    hw = _check_inputs(view, camera, erp_hw, mode)
    if window not in ("auto", "full"):
        raise ValueError(f"window must be 'auto' or 'full', got {window!r}")
    view = jnp.asarray(view)
    if window == "auto" and V.is_concrete(camera.yaw) and V.is_concrete(camera.fov_x):
        res = backproject_window(view, camera, hw, mode)
        win = res.window
        return _paste(res.values, res.valid, jnp.int32(win.row0), jnp.int32(win.col0), hw, win.wraps)
    return _backproject(view, camera, jnp.int32(0), jnp.int32(0), hw, hw, mode)


__all__ = ["ErpWindow", "WindowedValues", "backproject", "backproject_window", "footprint_window"]
