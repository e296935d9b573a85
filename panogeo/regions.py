"""Spherical rectangles, grids of cells over them, their unions and ERP crops.

A `SphericalRegion` is a longitude arc times a latitude band. The arc
starts at ``lon_min`` (in ``[-pi, pi)``) and runs ``lon_width`` radians to the
right (``0 < lon_width <= 2 pi``), so it may cross the seam at lon = +-pi.
Regions are host-side values (Python floats): they describe where to look,
not differentiable quantities.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Iterable, Sequence

import jax.numpy as jnp
import numpy as np
from jax import Array

from . import _validation as V
from .conventions import lat_to_v, lon_to_u
from .sampling import sample_erp_uv

TWO_PI = 2 * math.pi
_EPS = 1e-9


def _wrap(lon: float) -> float:
    return (lon + math.pi) % TWO_PI - math.pi


@dataclasses.dataclass(frozen=True)
class SphericalRegion:
    """``[lon_min, lon_min + lon_width] x [lat_min, lat_max]`` on the sphere (radians)."""

    lon_min: float
    lon_width: float
    lat_min: float
    lat_max: float

    def __post_init__(self):
        vals = (self.lon_min, self.lon_width, self.lat_min, self.lat_max)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"region bounds must be finite, got {vals}")
        if not 0 < self.lon_width <= TWO_PI + _EPS:
            raise ValueError(f"lon_width must be in (0, 2 pi], got {self.lon_width}")
        if not -math.pi / 2 - _EPS <= self.lat_min < self.lat_max <= math.pi / 2 + _EPS:
            raise ValueError(f"need -pi/2 <= lat_min < lat_max <= pi/2, got {self.lat_min}, {self.lat_max}")
        object.__setattr__(self, "lon_min", _wrap(float(self.lon_min)))
        object.__setattr__(self, "lon_width", min(float(self.lon_width), TWO_PI))
        object.__setattr__(self, "lat_min", max(float(self.lat_min), -math.pi / 2))
        object.__setattr__(self, "lat_max", min(float(self.lat_max), math.pi / 2))

    @classmethod
    def from_degrees(cls, lon_min: float, lon_max: float, lat_min: float, lat_max: float) -> "SphericalRegion":
        """Region from degrees; ``lon_max < lon_min`` means the arc crosses the seam."""
        width = (lon_max - lon_min) % 360.0 or 360.0
        return cls(math.radians(lon_min), math.radians(width), math.radians(lat_min), math.radians(lat_max))

    @classmethod
    def full_sphere(cls) -> "SphericalRegion":
        """The whole sphere."""
        return cls(-math.pi, TWO_PI, -math.pi / 2, math.pi / 2)

    @property
    def lon_max(self) -> float:
        """End of the longitude arc, ``lon_min + lon_width`` (may exceed pi)."""
        return self.lon_min + self.lon_width

    @property
    def lon_center(self) -> float:
        """Longitude of the arc's midpoint, in ``[-pi, pi)``."""
        return _wrap(self.lon_min + self.lon_width / 2)

    @property
    def lat_center(self) -> float:
        """Mid latitude."""
        return (self.lat_min + self.lat_max) / 2

    @property
    def full_turn(self) -> bool:
        """True when the region covers every longitude."""
        return self.lon_width >= TWO_PI - 1e-9

    @property
    def crosses_seam(self) -> bool:
        """True when the arc runs past lon = +-pi."""
        return self.lon_max > math.pi + 1e-12 and not self.full_turn

    @property
    def solid_angle(self) -> float:
        """Area on the unit sphere in steradians."""
        return self.lon_width * (math.sin(self.lat_max) - math.sin(self.lat_min))

    def contains(self, lon, lat) -> np.ndarray:
        """Whether points (radians, broadcastable arrays) lie in the region."""
        lon = np.asarray(lon, dtype=np.float64)
        lat = np.asarray(lat, dtype=np.float64)
        rel = (lon - self.lon_min) % TWO_PI
        in_lon = (rel <= self.lon_width + 1e-12) | self.full_turn
        return in_lon & (lat >= self.lat_min - 1e-12) & (lat <= self.lat_max + 1e-12)

    def boundary(self, *, samples_per_edge: int = 64) -> tuple[np.ndarray, np.ndarray]:
        """``(lon, lat)`` float64 points along the region's outline (closed loop)."""
        t = np.linspace(0.0, 1.0, samples_per_edge, endpoint=False)
        lo, w, a, b = self.lon_min, self.lon_width, self.lat_min, self.lat_max
        lon = np.concatenate([lo + w * t, np.full_like(t, lo + w), lo + w * (1 - t), np.full_like(t, lo)])
        lat = np.concatenate([np.full_like(t, b), b + (a - b) * t, np.full_like(t, a), a + (b - a) * t])
        return lon, lat

    def pixel_bounds(self, erp_hw: tuple[int, int]) -> tuple[float, float, float, float]:
        """Continuous ERP pixel-edge bounds ``(u0, u1, v0, v1)``; ``u1`` may pass ``W`` at the seam."""
        h, w = erp_hw
        u0 = lon_to_u(self.lon_min, w) + 0.5
        return u0, u0 + self.lon_width * w / TWO_PI, lat_to_v(self.lat_max, h) + 0.5, lat_to_v(self.lat_min, h) + 0.5

    def to_degrees(self) -> dict:
        """JSON-friendly bounds in degrees."""
        return dict(
            lon_min=math.degrees(self.lon_min),
            lon_max=math.degrees(self.lon_max),
            lat_min=math.degrees(self.lat_min),
            lat_max=math.degrees(self.lat_max),
        )


@dataclasses.dataclass(frozen=True)
class Grid:
    """A ``cols x rows`` grid of equal-angle cells over a region.

    Cells are numbered 1..``cols*rows`` in reading order: left to right
    (increasing longitude) along the top row (highest latitude), then the
    next row down, as in the paper's grid prompt.
    """

    region: SphericalRegion = dataclasses.field(default_factory=SphericalRegion.full_sphere)
    cols: int = 4
    rows: int = 3

    def __post_init__(self):
        V.check_positive_int("cols", self.cols)
        V.check_positive_int("rows", self.rows)

    @property
    def num_cells(self) -> int:
        """``cols * rows``."""
        return self.cols * self.rows

    def cell(self, index: int) -> SphericalRegion:
        """The region of cell ``index`` (1-based, reading order)."""
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 1 <= index <= self.num_cells:
            raise ValueError(f"cell index must be an integer in 1..{self.num_cells}, got {index!r}")
        r, c = divmod(int(index) - 1, self.cols)
        reg = self.region
        dlon = reg.lon_width / self.cols
        dlat = (reg.lat_max - reg.lat_min) / self.rows
        top = reg.lat_max - r * dlat
        return SphericalRegion(reg.lon_min + c * dlon, dlon, top - dlat, top)

    def cells(self, indices: Iterable[int] | None = None) -> list[SphericalRegion]:
        """Regions of the given cells (all cells by default)."""
        return [self.cell(i) for i in (range(1, self.num_cells + 1) if indices is None else indices)]

    def index_of(self, lon: float, lat: float) -> int | None:
        """The cell containing a point, or None outside the grid's region."""
        reg = self.region
        if not reg.contains(lon, lat):
            return None
        rel = ((lon - reg.lon_min) % TWO_PI) / reg.lon_width if not reg.full_turn else ((lon - reg.lon_min) % TWO_PI) / TWO_PI
        c = min(int(rel * self.cols), self.cols - 1)
        r = min(int((reg.lat_max - lat) / (reg.lat_max - reg.lat_min) * self.rows), self.rows - 1)
        return r * self.cols + c + 1

    def union(self, indices: Sequence[int]) -> SphericalRegion:
        """The smallest region holding the given cells (see `union_regions`)."""
        return union_regions(self.cells(indices))

    def neighbours(self, index: int) -> list[int]:
        """Cells sharing an edge with ``index``; columns wrap when the grid spans a full turn."""
        r, c = divmod(index - 1, self.cols)
        out = []
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            rr, cc = r + dr, c + dc
            if self.region.full_turn:
                cc %= self.cols
            if 0 <= rr < self.rows and 0 <= cc < self.cols and (rr, cc) != (r, c):
                out.append(rr * self.cols + cc + 1)
        return sorted(set(out))


def union_regions(regions: Sequence[SphericalRegion]) -> SphericalRegion:
    """Smallest region containing all ``regions``.

    Latitudes take the min/max. Longitudes take the shortest arc covering
    every arc: the complement of the largest uncovered gap on the circle, so
    the last and the first column of a full-turn grid join across the seam.
    """
    if not regions:
        raise ValueError("regions must not be empty")
    lat_min = min(r.lat_min for r in regions)
    lat_max = max(r.lat_max for r in regions)
    if any(r.full_turn for r in regions):
        return SphericalRegion(-math.pi, TWO_PI, lat_min, lat_max)
    # The shortest covering arc starts at the start of one of the arcs.
    best_start, best_len = 0.0, math.inf
    for a in regions:
        length = max((b.lon_min - a.lon_min) % TWO_PI + b.lon_width for b in regions)
        length = max(length, a.lon_width)
        if length < best_len - 1e-12:
            best_start, best_len = a.lon_min, length
    return SphericalRegion(best_start, min(best_len, TWO_PI), lat_min, lat_max)


def crop_region(erp, region: SphericalRegion, out_hw: tuple[int, int], *, mode: str = "bilinear") -> Array:
    """Resample the ERP pixels of a region to ``out_hw`` (no reprojection: an ERP crop).

    Output pixel centres are spread evenly over the region's longitude and
    latitude span, like resizing the pixel crop (the seam is crossed
    seamlessly).

    Args:
      erp: ``(H, W)`` or ``(H, W, C)`` panorama.
      region: the region to crop.
      out_hw: output ``(height, width)``.
      mode: ``"bilinear"`` or ``"nearest"``.

    Returns:
      ``(height, width[, C])`` array of ``erp.dtype``.
    """
    h, w = V.check_erp_image("erp", erp)
    oh, ow = V.check_hw("out_hw", out_hw)
    V.check_mode(mode)
    V.check_dtype_for_mode("erp", erp.dtype, mode)
    u0, u1, v0, v1 = region.pixel_bounds((h, w))
    us = u0 + (np.arange(ow) + 0.5) * (u1 - u0) / ow - 0.5
    vs = v0 + (np.arange(oh) + 0.5) * (v1 - v0) / oh - 0.5
    us = (us + 0.5) % w - 0.5  # keep columns in [-0.5, W - 0.5)
    uu, vv = np.meshgrid(us.astype(np.float32), vs.astype(np.float32))
    return sample_erp_uv(jnp.asarray(erp), jnp.asarray(uu), jnp.asarray(vv), mode)
