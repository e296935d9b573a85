"""Framing a spherical region with gaze cameras (the paper's Adaptive Gaze).

The camera looks at the region's centre (its mid longitude and mid latitude,
as the paper aligns the principal point with the grid's centre); a region
that holds a pole (a full turn of longitude up to +-90 deg) looks at the pole.
The FoV is the smallest symmetric one whose view encloses the region's
outline, plus ``margin`` (the paper adds about 10 degrees so that objects
the VLM placed in one of two cells are not cut). A region too wide for one
pinhole view is split into overlapping pieces, one camera each.
"""

from __future__ import annotations

import math

import numpy as np

from .camera import Camera
from .conventions import DEFAULT_FOV_CONVENTION, FovConvention, fov_span
from .regions import SphericalRegion

DEFAULT_MARGIN = math.radians(10.0)
DEFAULT_MAX_FOV = math.radians(120.0)


def _rot(yaw: float, pitch: float) -> np.ndarray:
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cp, sp], [0, -sp, cp]])
    return ry @ rx


def _aim(region: SphericalRegion) -> tuple[float, float]:
    if region.full_turn and region.lat_max >= math.pi / 2 - 1e-9 and region.lat_min > -math.pi / 2 + 1e-9:
        return region.lon_center, math.pi / 2
    if region.full_turn and region.lat_min <= -math.pi / 2 + 1e-9 and region.lat_max < math.pi / 2 - 1e-9:
        return region.lon_center, -math.pi / 2
    return region.lon_center, region.lat_center


def _enclosing_half_fovs(region: SphericalRegion, yaw: float, pitch: float) -> tuple[float, float] | None:
    """Half-FoVs (x, y) that enclose the region's outline, or None if it reaches behind the camera."""
    lon, lat = region.boundary(96)
    d = np.stack([np.cos(lat) * np.sin(lon), np.sin(lat), np.cos(lat) * np.cos(lon)], -1)
    cam = d @ _rot(yaw, pitch)  # R^T d, row-wise
    if np.any(cam[:, 2] <= 1e-6):
        return None
    return float(np.arctan(np.abs(cam[:, 0] / cam[:, 2]).max())), float(np.arctan(np.abs(cam[:, 1] / cam[:, 2]).max()))


def _split(region: SphericalRegion) -> list[SphericalRegion]:
    """Two halves along the longer side, plus a third piece straddling the cut.

    The straddling piece makes sure an object lying across the cut (say one
    split by the seam in a region around it) is seen whole in one view.
    """
    lo, lw, a, b = region.lon_min, region.lon_width, region.lat_min, region.lat_max
    lat_span = b - a
    if lw * math.cos(max(0.0, min(abs(a), abs(b)))) >= lat_span or lat_span < 1e-6:
        w = lw / 2
        pieces = [SphericalRegion(lo, w, a, b), SphericalRegion(lo + w / 2, w, a, b), SphericalRegion(lo + w, w, a, b)]
        return pieces if not region.full_turn else [SphericalRegion(lo + k * lw / 4, w, a, b) for k in range(4)]
    mid, q = region.lat_center, lat_span / 4
    return [SphericalRegion(lo, lw, mid, b), SphericalRegion(lo, lw, mid - q, mid + q), SphericalRegion(lo, lw, a, mid)]


def _plan(region: SphericalRegion, margin: float, max_fov: float, depth: int = 0) -> list[tuple[float, float, float, float]]:
    yaw, pitch = _aim(region)
    half = _enclosing_half_fovs(region, yaw, pitch)
    if half is not None:
        fx, fy = 2 * half[0] + margin, 2 * half[1] + margin
        if fx <= max_fov and fy <= max_fov:
            return [(yaw, pitch, fx, fy)]
    if depth > 8:
        raise ValueError("region could not be split into views within max_fov")
    return [p for piece in _split(region) for p in _plan(piece, margin, max_fov, depth + 1)]


def region_cameras(
    region: SphericalRegion,
    *,
    margin: float = DEFAULT_MARGIN,
    size: int = 1200,
    max_fov: float = DEFAULT_MAX_FOV,
    min_fov: float = math.radians(1.0),
    convention: FovConvention = DEFAULT_FOV_CONVENTION,
) -> Camera:
    """Gaze camera(s) that enclose a region.

    Args:
      region: the spherical region to look at.
      margin: angle (radians) added to each FoV, half on every side.
      size: pixels along the view's longer side; the other side keeps pixels
        square.
      max_fov: widest FoV of one view (radians, < pi); wider regions are split.
      min_fov: narrowest FoV (radians).
      convention: FoV convention of the returned cameras.

    Returns:
      A :class:`Camera` of batch shape ``(N,)``: ``N == 1`` unless the region
      needed splitting. All views share one size (the largest FoV over the
      pieces, so every piece is still enclosed).
    """
    if not isinstance(region, SphericalRegion):
        raise ValueError(f"region must be a SphericalRegion, got {type(region).__name__}")
    if not 0 < max_fov < math.pi:
        raise ValueError(f"max_fov must lie strictly between 0 and 180 degrees, got {math.degrees(max_fov)}")
    if not 0 <= margin < max_fov:
        raise ValueError(f"margin must be in [0, max_fov), got {math.degrees(margin)} degrees")
    if size < 2:
        raise ValueError(f"size must be >= 2, got {size}")
    plans = _plan(region, margin, max_fov)
    fx = min(max(max(p[2] for p in plans), min_fov), max_fov)
    fy = min(max(max(p[3] for p in plans), min_fov), max_fov)
    tx, ty = math.tan(fx / 2), math.tan(fy / 2)
    if tx >= ty:
        width, height = size, max(2, math.ceil(size * ty / tx))
    else:
        width, height = max(2, math.ceil(size * tx / ty)), size
    # Square pixels: the shorter side's FoV follows from the longer side's focal length.
    if tx >= ty:
        f = fov_span(width, convention) / (2 * tx)
        fy = 2 * math.atan(fov_span(height, convention) / (2 * f))
    else:
        f = fov_span(height, convention) / (2 * ty)
        fx = 2 * math.atan(fov_span(width, convention) / (2 * f))
    yaw = np.array([p[0] for p in plans])
    pitch = np.array([p[1] for p in plans])
    return Camera.from_radians(yaw, pitch, 0.0, np.full(len(plans), fx), np.full(len(plans), fy), width=width, height=height, convention=convention)
