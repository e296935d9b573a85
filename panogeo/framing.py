"""Framing a spherical region with gaze cameras (the paper's Adaptive Gaze): host planners.

The camera looks at the region's centre (its mid longitude and mid latitude,
as the paper aligns the principal point with the grid's centre); a region
that holds a pole (a full turn of longitude up to +-90 deg) looks at the pole.
The FoV is the smallest symmetric one whose view encloses the region's
outline, plus ``margin`` (the paper adds about 10 degrees so that objects
the VLM placed in one of two cells are not cut). Views widen up to
``max_fov``; a region too wide for one view is split into overlapping pieces
(two halves and a piece straddling the cut, recursively), one camera each.
When that needs more than ``max_views`` views, the region is instead cut
into a grid of pieces that each fit one view: with a piece straddling every
cut if that stays within ``max_views``, else the fewest plain pieces.
Everything runs in numpy float64 on the primitives of
`panogeo.conventions`.
"""

from __future__ import annotations

import math

import numpy as np

from . import _validation as V
from .camera import Camera
from .conventions import DEFAULT_FOV_CONVENTION, FovConvention, lonlat_to_vec, matching_fov, rotation_from_ypr, world_to_camera
from .regions import SphericalRegion

DEFAULT_MARGIN = math.radians(10.0)
DEFAULT_MAX_FOV = math.radians(120.0)
DEFAULT_MAX_VIEWS = 6
"""Views per region at most. Measured in ``benchmarks/view_cap.py``: unions of 1-3 grid cells keep
overlapping views (objects of 29 degrees and more seen whole), the worst case drops from 36 views to 6."""

_POLE = math.pi / 2 - 1e-9


def view_shape(fov_x: float, fov_y: float, *, size: int, convention: FovConvention = DEFAULT_FOV_CONVENTION) -> tuple[int, int, float, float]:
    """The square-pixel view size for two FoVs: ``(width, height, fov_x, fov_y)``.

    The longer side gets ``size`` pixels, the other the fewest pixels (at
    least 2) that still span its FoV; that side's FoV is then widened to the
    longer side's focal length, so pixels are square and the view encloses
    both requested FoVs.

    Args:
      fov_x: the horizontal FoV to enclose, radians in (0, pi).
      fov_y: the vertical FoV to enclose, radians in (0, pi).
      size: pixels along the longer side.
      convention: FoV convention of the view.
    """
    tx, ty = math.tan(fov_x / 2), math.tan(fov_y / 2)
    if tx >= ty:
        width, height = size, max(2, math.ceil(size * ty / tx))
        fov_y = float(matching_fov(fov_x, width, height, convention=convention))
    else:
        width, height = max(2, math.ceil(size * tx / ty)), size
        fov_x = float(matching_fov(fov_y, height, width, convention=convention))
    return width, height, fov_x, fov_y


def _aim(region: SphericalRegion) -> tuple[float, float]:
    if region.full_turn and region.lat_max >= _POLE and region.lat_min > -_POLE:
        return region.lon_center, math.pi / 2
    if region.full_turn and region.lat_min <= -_POLE and region.lat_max < _POLE:
        return region.lon_center, -math.pi / 2
    return region.lon_center, region.lat_center


def _enclosing_half_fovs(region: SphericalRegion, yaw: float, pitch: float) -> tuple[float, float] | None:
    """Half-FoVs (x, y) that enclose the region's outline, or None if it reaches behind the camera."""
    cam = world_to_camera(rotation_from_ypr(yaw, pitch, 0.0), lonlat_to_vec(*region.boundary(samples_per_edge=96)))
    if np.any(cam[:, 2] <= 1e-6):
        return None
    return float(np.arctan(np.abs(cam[:, 0] / cam[:, 2]).max())), float(np.arctan(np.abs(cam[:, 1] / cam[:, 2]).max()))


def _frame(region: SphericalRegion, margin: float, max_fov: float) -> tuple[float, float, float, float] | None:
    """``(yaw, pitch, fov_x, fov_y)`` of the one view framing ``region``, or None when it needs more than ``max_fov``."""
    yaw, pitch = _aim(region)
    half = _enclosing_half_fovs(region, yaw, pitch)
    if half is None:
        return None
    fx, fy = 2 * half[0] + margin, 2 * half[1] + margin
    return (yaw, pitch, fx, fy) if fx <= max_fov and fy <= max_fov else None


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
    framed = _frame(region, margin, max_fov)
    if framed is not None:
        return [framed]
    if depth > 8:
        raise ValueError("region could not be split into views within max_fov")
    return [p for piece in _split(region) for p in _plan(piece, margin, max_fov, depth + 1)]


def _grid_pieces(region: SphericalRegion, cols: int, rows: int, cap: float | None, straddle: bool) -> list[SphericalRegion]:
    """The region cut into ``rows`` latitude bands of ``cols`` pieces.

    With ``cap``, a full turn's polar caps (within ``cap`` radians of a pole
    it holds) are one piece each and the bands share the rest. With
    ``straddle``, every cut between two pieces of a band also gets a piece
    of the same size centred on it (as `_split` does), so an object
    lying across a cut is seen whole in one view.
    """
    a, b = region.lat_min, region.lat_max
    pieces = []
    if cap is not None and region.full_turn:
        if b >= _POLE and b - cap > a:
            pieces.append(SphericalRegion(region.lon_min, region.lon_width, b - cap, b))
            b -= cap
        if a <= -_POLE and a + cap < b:
            pieces.append(SphericalRegion(region.lon_min, region.lon_width, a, a + cap))
            a += cap
    w, dlat = region.lon_width / cols, (b - a) / rows
    cuts = range(0 if region.full_turn else 1, cols) if straddle and cols > 1 else range(0)
    for r in range(rows):
        top = b - r * dlat
        pieces += [SphericalRegion(region.lon_min + c * w, w, top - dlat, top) for c in range(cols)]
        pieces += [SphericalRegion(region.lon_min + c * w - w / 2, w, top - dlat, top) for c in cuts]
    return pieces


def _grid_plan(region: SphericalRegion, margin: float, max_fov: float, limit: int, straddle: bool) -> list[tuple[float, float, float, float]] | None:
    """The fewest views (fewer than ``limit``; then the narrowest) framing a grid cut of the region, or None."""
    best, best_key = None, None
    cap = (max_fov - margin) / 2 - 1e-6  # the widest polar cap one view frames
    for rows in range(1, limit):
        for cols in range(1, (limit - 1) // rows + 1):
            for c in (None, cap):
                pieces = _grid_pieces(region, cols, rows, c, straddle)
                if len(pieces) >= limit:
                    continue
                plans = [_frame(piece, margin, max_fov) for piece in pieces]
                if any(p is None for p in plans):
                    continue
                key = (len(plans), max(max(p[2], p[3]) for p in plans))
                if best_key is None or key < best_key:
                    best, best_key = plans, key
    return best


def region_cameras(
    region: SphericalRegion,
    *,
    margin: float = DEFAULT_MARGIN,
    size: int = 1200,
    max_fov: float = DEFAULT_MAX_FOV,
    min_fov: float = math.radians(1.0),
    max_views: int | None = DEFAULT_MAX_VIEWS,
    convention: FovConvention = DEFAULT_FOV_CONVENTION,
) -> Camera:
    """Gaze camera(s) that enclose a region.

    Args:
      region: the spherical region to look at.
      margin: angle (radians) added to each FoV, half on every side.
      size: pixels along the view's longer side; the other side keeps pixels
        square (`view_shape`).
      max_fov: widest FoV of one view (radians, < pi); wider regions are split.
      min_fov: narrowest FoV (radians).
      max_views: the most views for one region (None: no limit). When the
        overlapping split needs more, the region is cut into the fewest grid
        pieces that each fit one view within ``max_fov``; if even that needs
        more than ``max_views``, the overlapping split is kept.
      convention: FoV convention of the returned cameras.

    Returns:
      A `Camera` of batch shape ``(N,)``: ``N == 1`` unless the region
      needed splitting. All views share one size (the largest FoV over the
      pieces, so every piece is still enclosed).
    """
    V.check_instance("region", region, SphericalRegion, "SphericalRegion")
    if not 0 < max_fov < math.pi:
        raise ValueError(f"max_fov must lie strictly between 0 and 180 degrees, got {math.degrees(max_fov)}")
    if not 0 <= margin < max_fov:
        raise ValueError(f"margin must be in [0, max_fov), got {math.degrees(margin)} degrees")
    if size < 2:
        raise ValueError(f"size must be >= 2, got {size}")
    if max_views is not None and (isinstance(max_views, bool) or not isinstance(max_views, int) or max_views < 1):
        raise ValueError(f"max_views must be None or a positive integer, got {max_views!r}")
    plans = _plan(region, margin, max_fov)
    if max_views is not None and len(plans) > max_views:
        # Fewer views: a grid cut with a piece straddling every cut if that fits the cap, else the plain cut.
        straddled = _grid_plan(region, margin, max_fov, max_views + 1, straddle=True)
        plans = straddled or _grid_plan(region, margin, max_fov, len(plans), straddle=False) or plans
    fx = min(max(max(p[2] for p in plans), min_fov), max_fov)
    fy = min(max(max(p[3] for p in plans), min_fov), max_fov)
    width, height, fx, fy = view_shape(fx, fy, size=size, convention=convention)
    n = len(plans)
    yaw = np.array([p[0] for p in plans])
    pitch = np.array([p[1] for p in plans])
    return Camera.from_radians(yaw, pitch, 0.0, np.full(n, fx), np.full(n, fy), width=width, height=height, convention=convention)
