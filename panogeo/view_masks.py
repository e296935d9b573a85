"""Masks in a gaze view: where on the sphere they lie, and where the view's border cuts them (host planners).

A view mask is ``(height, width)`` (bool, or numbers where ``> 0`` is inside)
in the pixels of one `Camera`. `view_border_contact`
says which sides of the view a mask reaches (and the rays of the pixels it
has there); `view_mask_region` gives the smallest
`SphericalRegion` holding the mask's pixels, across the seam
and over a pole, optionally pushed out past the sides where the view cut it.
Both run on the host in float64 with the primitives of
`panogeo.conventions` (what the view's pixels are is the camera's
business, not the ERP's, so no ERP raster is involved).
"""

from __future__ import annotations

import math

import numpy as np

from . import _validation as V
from .conventions import NORTH, axis_center, camera_to_world, focal_from_fov, project, rotation_from_ypr, unproject, vec_to_lonlat, world_to_camera
from .regions import SphericalRegion

SIDES = ("left", "right", "top", "bottom")
"""View sides in the order `view_border_contact` reports them (left = column 0, top = row 0)."""

_EXTRUDE_STEPS = 16  # samples along a pushed-out side (straight view lines are great circles: latitude can peak inside)
_MAX_CUT_SAMPLES = 64  # cut pixels kept per side for the push-out (evenly spread, both ends kept)


def _camera_params(camera) -> tuple[np.ndarray, float, float, float, float]:
    """``(R, fx, fy, cx, cy)`` of a single concrete camera, float64."""
    from .camera import Camera, is_concrete

    V.check_instance("camera", camera, Camera, "panogeo.Camera")
    if camera.batch_shape:
        raise ValueError(f"camera must be a single camera (batch shape ()), got batch shape {camera.batch_shape}")
    if not is_concrete(camera):
        raise ValueError("view mask planners need concrete camera values (they cannot run under jit)")
    f = [float(np.asarray(a, np.float64)) for a in (camera.yaw, camera.pitch, camera.roll, camera.fov_x, camera.fov_y)]
    fx = float(focal_from_fov(f[3], camera.width, convention=camera.convention))
    fy = float(focal_from_fov(f[4], camera.height, convention=camera.convention))
    return rotation_from_ypr(f[0], f[1], f[2]), fx, fy, float(axis_center(camera.width)), float(axis_center(camera.height))


def _view_mask(mask, camera) -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 2 or m.shape != (camera.height, camera.width):
        raise ValueError(f"mask must have the camera's shape {(camera.height, camera.width)}, got {m.shape}")
    return m if m.dtype == np.bool_ else m > 0


def _rays(xy: np.ndarray, params) -> np.ndarray:
    """World unit rays ``(n, 3)`` of view pixel coordinates ``(n, 2)`` (pixel centres on integers; any position on the image plane)."""
    r, fx, fy, cx, cy = params
    tx, ty = unproject(xy[:, 0], xy[:, 1], fx, fy, cx, cy)
    d = camera_to_world(r, np.stack([tx, ty, np.ones_like(tx)], -1))
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _contact_pixels(m: np.ndarray, tolerance: int) -> dict[str, np.ndarray]:
    """Per side, the ``(n, 2)`` pixel centres ``(x, y)`` of the mask on that outermost row/column (sides with more than ``tolerance``)."""
    h, w = m.shape
    lines = dict(left=(m[:, 0], lambda i: (np.zeros_like(i), i)), right=(m[:, -1], lambda i: (np.full_like(i, w - 1), i)),
                 top=(m[0], lambda i: (i, np.zeros_like(i))), bottom=(m[-1], lambda i: (i, np.full_like(i, h - 1))))
    out = {}
    for side in SIDES:
        line, to_xy = lines[side]
        idx = np.flatnonzero(line)
        if idx.size > tolerance:
            x, y = to_xy(idx)
            out[side] = np.stack([x, y], -1).astype(np.float64)
    return out


def view_border_contact(mask, camera, *, tolerance: int = 0) -> dict[str, np.ndarray]:
    """Where a view mask reaches the view's border: for each side it touches, the rays of its pixels there.

    Args:
      mask: ``(height, width)`` view mask of ``camera``.
      camera: a single, concrete `Camera`.
      tolerance: a side counts only when more than this many mask pixels lie
        on its outermost row or column (a stray pixel is not a cut object).

    Returns:
      ``{side: (n, 3) float64}`` for the touched sides, in `SIDES`
      order: the world unit rays of the mask's pixel centres on that side
      (project them into other views to see whether they cover the cut).
      Empty when the mask stays inside the view.
    """
    _check_tolerance(tolerance)
    params = _camera_params(camera)
    m = _view_mask(mask, camera)
    return {side: _rays(xy, params) for side, xy in _contact_pixels(m, tolerance).items()}


def _check_tolerance(tolerance) -> None:
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, np.integer)) or tolerance < 0:
        raise ValueError(f"tolerance must be a non-negative integer, got {tolerance!r}")


def _boundary_corners(m: np.ndarray) -> np.ndarray:
    """``(n, 2)`` pixel-area corners ``(x, y)`` (pixel centres on integers) of the mask's boundary pixels."""
    inner = np.zeros_like(m)
    inner[1:-1, 1:-1] = m[1:-1, 1:-1] & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
    ys, xs = np.nonzero(m & ~inner)
    xs, ys = xs.astype(np.float64), ys.astype(np.float64)
    return np.concatenate([np.stack([xs + dx, ys + dy], -1) for dx in (-0.5, 0.5) for dy in (-0.5, 0.5)])


def _push_out(contact: dict[str, np.ndarray], m: np.ndarray, extend: float) -> tuple[np.ndarray, list[tuple[float, float, float, float]]]:
    """Points of the cut sides pushed ``extend`` x the mask's extent past the view's border, and those strips' rectangles."""
    h, w = m.shape
    ys, xs = np.nonzero(m)
    extent = dict(left=xs.max() - xs.min() + 1, right=xs.max() - xs.min() + 1, top=ys.max() - ys.min() + 1, bottom=ys.max() - ys.min() + 1)
    outward = dict(left=(-1.0, 0.0), right=(1.0, 0.0), top=(0.0, -1.0), bottom=(0.0, 1.0))
    pts, strips = [], []
    for side, xy in contact.items():
        if len(xy) > _MAX_CUT_SAMPLES:
            xy = xy[np.unique(np.linspace(0, len(xy) - 1, _MAX_CUT_SAMPLES).round().astype(int))]
        d = extend * float(extent[side])
        ox, oy = outward[side]
        edge = xy + 0.5 * np.array([ox, oy])  # on the view's outer pixel edge
        # Each cut pixel's two corners along the border, walked outward.
        along = np.array([abs(oy), abs(ox)]) * 0.5
        for t in np.linspace(0.0, 1.0, _EXTRUDE_STEPS + 1):
            step = t * d * np.array([ox, oy])
            pts += [edge - along + step, edge + along + step]
        x0, y0 = (edge - along).min(0)
        x1, y1 = (edge + along).max(0)
        far = d * np.array([ox, oy])
        strips.append((min(x0, x0 + far[0]), min(y0, y0 + far[1]), max(x1, x1 + far[0]), max(y1, y1 + far[1])))
    return (np.concatenate(pts) if pts else np.zeros((0, 2))), strips


def _covering_arc(lon: np.ndarray) -> tuple[float, float]:
    """``(lon_min, width)`` of the shortest arc holding every longitude: the complement of the widest gap, circularly."""
    s = np.sort(np.mod(lon + math.pi, 2 * math.pi) - math.pi)
    gaps = np.diff(np.concatenate([s, s[:1] + 2 * math.pi]))
    i = int(np.argmax(gaps))
    start = s[(i + 1) % len(s)]
    return float(start), float(max(2 * math.pi - gaps[i], 1e-9))


def view_mask_region(mask, camera, *, extend: float = 0.0, tolerance: int = 0) -> SphericalRegion | None:
    """The smallest spherical region holding a view mask's pixels (pixel edges included); None if the mask is empty.

    The view analogue of `mask_region`, computed from the
    camera's rays rather than from ERP pixels: the longitude arc is the
    shortest one holding the rays of the mask's boundary pixels (so a mask
    across the seam gets one arc over it), and a mask that holds a pole's
    direction gets every longitude up to that pole.

    Args:
      mask: ``(height, width)`` view mask of ``camera``.
      camera: a single, concrete `Camera`.
      extend: where the view's border cuts the mask (sides found by
        `view_border_contact` with ``tolerance``), the mask is pushed
        out past that side on the image plane by ``extend`` times its own
        extent along that axis (0: no push-out; 1: as far again as the view
        saw of it): the region an object cut by the view goes on into. Pushed
        strips that reach over a pole take the pole in.
      tolerance: see `view_border_contact`.

    Returns:
      A `SphericalRegion`, or None for an empty mask.
    """
    _check_tolerance(tolerance)
    if not (isinstance(extend, (int, float, np.floating)) and math.isfinite(extend) and extend >= 0):
        raise ValueError(f"extend must be a finite number >= 0, got {extend!r}")
    params = _camera_params(camera)
    m = _view_mask(mask, camera)
    if not m.any():
        return None
    pts = _boundary_corners(m)
    strips: list[tuple[float, float, float, float]] = []
    if extend > 0:
        pushed, strips = _push_out(_contact_pixels(m, tolerance), m, float(extend))
        pts = np.concatenate([pts, pushed])
    lon, lat = vec_to_lonlat(_rays(pts, params))
    lon, lat = np.asarray(lon, np.float64), np.asarray(lat, np.float64)
    lat_min, lat_max = float(lat.min()), float(lat.max())
    full = False
    r, fx, fy, cx, cy = params
    for sign in (1.0, -1.0):
        x, y, in_front = project(world_to_camera(r, sign * np.asarray(NORTH)), fx, fy, cx, cy)
        if not bool(in_front):
            continue
        x, y = float(x), float(y)
        j, i = int(math.floor(y + 0.5)), int(math.floor(x + 0.5))
        holds = (0 <= j < m.shape[0] and 0 <= i < m.shape[1] and bool(m[j, i])) or any(x0 <= x <= x1 and y0 <= y <= y1 for x0, y0, x1, y1 in strips)
        if holds:
            full = True
            lat_max, lat_min = (math.pi / 2, lat_min) if sign > 0 else (lat_max, -math.pi / 2)
    lon_min, width = (-math.pi, 2 * math.pi) if full else _covering_arc(lon)
    return SphericalRegion(lon_min, width, lat_min, max(lat_max, lat_min + 1e-9))
