"""Rectangles of ERP pixels that may wrap around the seam, and the planners that size them.

`region_window` gives the pixels of a spherical region and
`footprint_window` the pixels a view can see; both run on the host in
float64 with the primitives of `panogeo.conventions`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import _validation as V
from .conventions import (
    NORTH,
    axis_center,
    camera_to_world,
    focal_from_fov,
    in_pixel_area,
    lat_to_v,
    lon_to_u,
    project,
    rotation_from_ypr,
    unproject,
    vec_to_lonlat,
    world_to_camera,
)


@dataclasses.dataclass(frozen=True)
class ErpWindow:
    """A rectangle of ERP pixels whose columns may wrap around the seam.

    Rows ``row0 .. row0 + height - 1``; columns ``(col0 + j) % W`` for
    ``j < width``. ``width == W`` covers every longitude.
    """

    row0: int
    col0: int
    height: int
    width: int
    erp_hw: tuple[int, int]

    @property
    def wraps(self) -> bool:
        """True when the window's columns run past the right border to column 0."""
        return self.col0 + self.width > self.erp_hw[1]

    def rows(self) -> np.ndarray:
        """Row indices, ``(height,)``."""
        return np.arange(self.row0, self.row0 + self.height)

    def cols(self) -> np.ndarray:
        """Column indices with the seam wrap applied, ``(width,)``."""
        return (self.col0 + np.arange(self.width)) % self.erp_hw[1]

    def crop(self, erp) -> np.ndarray:
        """The window's pixels of a full ERP array ``(H, W, ...)`` (host copy)."""
        a = np.asarray(erp)
        return np.take(a[self.row0 : self.row0 + self.height], self.cols(), axis=1)

    def paste(self, values, *, fill=0, out: np.ndarray | None = None, where=None) -> np.ndarray:
        """Place window ``values`` ``(height, width, ...)`` into a full ERP array (host).

        Args:
          values: the window's values.
          fill: value of pixels outside the window (ignored with ``out``).
          out: an existing ``(H, W, ...)`` array to write into (in place).
          where: optional window-shaped bool mask: only those pixels are written
            (``paste(m, out=full, where=m)`` ORs a bool mask into ``full``).
        """
        v = np.asarray(values)
        h, w = self.erp_hw
        if out is None:
            # np.zeros maps untouched pages lazily: a full-size output costs about the window's size.
            out = np.zeros((h, w) + v.shape[2:], v.dtype) if not np.any(fill) else np.full((h, w) + v.shape[2:], fill, v.dtype)
        wh = None if where is None else np.asarray(where, bool)
        r = slice(self.row0, self.row0 + self.height)
        for dst, src in self.runs():
            if wh is None:
                out[r, dst] = v[:, src]
            else:
                m = wh[:, src]
                np.copyto(out[r, dst], v[:, src], where=m.reshape(m.shape + (1,) * (v.ndim - 2)))
        return out

    def runs(self) -> list[tuple[slice, slice]]:
        """``(erp_columns, window_columns)`` slices of the one or two column runs (up to the right border, then from column 0)."""
        w = self.erp_hw[1]
        first = min(self.width, w - self.col0)
        runs = [(slice(self.col0, self.col0 + first), slice(0, first))]
        if self.width > first:
            runs.append((slice(0, self.width - first), slice(first, self.width)))
        return runs

    def scaled_to(self, erp_hw: tuple[int, int]) -> "ErpWindow":
        """The same part of the sphere in a panorama of another size (e.g. a thumbnail)."""
        h, w = erp_hw
        sh, sw = self.erp_hw
        return ErpWindow(self.row0 * h // sh, self.col0 * w // sw, max(1, self.height * h // sh), max(1, self.width * w // sw), (h, w))

    def to_dict(self) -> dict:
        """JSON-friendly description."""
        return dict(row0=self.row0, col0=self.col0, height=self.height, width=self.width, erp_hw=list(self.erp_hw))


def region_window(region, erp_hw: tuple[int, int]) -> ErpWindow:
    """The ERP pixels whose centres lie in a `SphericalRegion` (at least one pixel)."""
    h, w = erp_hw
    u0, u1, v0, v1 = region.pixel_bounds(erp_hw)
    c0 = math.floor(u0 + 0.5 - 1e-9)
    c1 = max(c0 + 1, math.ceil(u1 - 0.5 + 1e-9))
    r0 = max(0, math.floor(v0 + 0.5 - 1e-9))
    r1 = min(h, max(r0 + 1, math.ceil(v1 - 0.5 + 1e-9)))
    width = min(c1 - c0, w)
    return ErpWindow(row0=r0, col0=c0 % w if width < w else 0, height=r1 - r0, width=width, erp_hw=(h, w))


def _boundary_xy(width: int, height: int) -> np.ndarray:
    """Closed loop of points along a view's outer pixel edges (its pixel area's border), ``(n, 2)``."""
    xs = np.linspace(-0.5, width - 0.5, width + 1)
    ys = np.linspace(-0.5, height - 0.5, height + 1)
    top = np.stack([xs, np.full_like(xs, -0.5)], -1)
    right = np.stack([np.full_like(ys, width - 0.5), ys], -1)
    bottom = np.stack([xs[::-1], np.full_like(xs, height - 0.5)], -1)
    left = np.stack([np.full_like(ys, -0.5), ys[::-1]], -1)
    return np.concatenate([top, right, bottom, left])


def footprint_window(camera, erp_hw: tuple[int, int], *, pad: int = 2) -> ErpWindow:
    """The ERP window that contains every pixel a view can see.

    Computed on the host in float64 from the view's boundary (latitude and
    longitude have no extremum inside a region that holds no pole). A view
    containing a pole gets full-width rows up to that pole.

    Args:
      camera: a single, concrete `Camera`.
      erp_hw: ``(H, W)`` of the panorama.
      pad: extra ERP pixels on every side.
    """
    from .camera import Camera, is_concrete

    V.check_instance("camera", camera, Camera, "panogeo.Camera")
    if camera.batch_shape:
        raise ValueError(f"camera must be a single camera (batch shape ()), got batch shape {camera.batch_shape}")
    if not is_concrete(camera):
        raise ValueError("footprint_window needs concrete camera values (it cannot run under jit)")
    h, w = V.check_erp_hw("erp_hw", erp_hw)
    f = [float(np.asarray(a, np.float64)) for a in (camera.yaw, camera.pitch, camera.roll, camera.fov_x, camera.fov_y)]
    r = rotation_from_ypr(f[0], f[1], f[2])
    fx = focal_from_fov(f[3], camera.width, convention=camera.convention)
    fy = focal_from_fov(f[4], camera.height, convention=camera.convention)
    cx, cy = axis_center(camera.width), axis_center(camera.height)
    xy = _boundary_xy(camera.width, camera.height)
    tx, ty = unproject(xy[:, 0], xy[:, 1], fx, fy, cx, cy)
    lon, lat = vec_to_lonlat(camera_to_world(r, np.stack([tx, ty, np.ones_like(tx)], -1)))

    def pole_inside(sign: float) -> bool:
        x, y, in_front = project(world_to_camera(r, sign * np.asarray(NORTH)), fx, fy, cx, cy)
        return bool(in_front & in_pixel_area(x, camera.width) & in_pixel_area(y, camera.height))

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
        full_width = col_hi - col_lo + 1 >= w
    if full_width:
        col0, n_cols = 0, w
    else:
        col0, n_cols = col_lo % w, col_hi - col_lo + 1
    return ErpWindow(row0=int(row_lo), col0=int(col0), height=int(row_hi - row_lo + 1), width=int(n_cols), erp_hw=(h, w))
