"""Statistics of ERP masks: area, solid angle, seam contact, extent, Hard criteria.

Masks are ``(H, W)`` arrays (bool, or numbers where ``> 0`` is inside; use
`binarize` for 0/255 PNGs). Functions return host (numpy/Python) values.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .conventions import erp_row_solid_angles, u_to_lon, v_to_lat
from .regions import SphericalRegion

HARD_LARGE_FRACTION = 0.30
HARD_TINY_FRACTION = 0.001


def binarize(mask, *, threshold: float = 127) -> np.ndarray:
    """Bool mask ``mask > threshold`` (the protocol binarises 0/255 PNGs at > 127); bools pass through."""
    m = np.asarray(mask)
    if m.ndim == 3:
        m = m[..., 0]
    if m.ndim != 2:
        raise ValueError(f"mask must have shape (H, W), got {m.shape}")
    return m if m.dtype == np.bool_ else m > threshold


def _bool(mask) -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask must have shape (H, W), got {m.shape}")
    return m if m.dtype == np.bool_ else m > 0


def pixel_fraction(mask) -> float:
    """Fraction of image pixels inside the mask."""
    m = _bool(mask)
    return float(m.mean())


def solid_angle_fraction(mask) -> float:
    """Fraction of the sphere (4 pi sr) the ERP mask covers; exact per-row pixel areas."""
    m = _bool(mask)
    h, w = m.shape
    full_row = erp_row_solid_angles(h) * (2 * h) / (4 * math.pi)  # fraction of the sphere in each full row
    return float((m.sum(axis=1) / w * full_row).sum())


def touches_both_borders(mask) -> bool:
    """True when the mask touches the left and the right image border (split by the seam)."""
    m = _bool(mask)
    return bool(m[:, 0].any() and m[:, -1].any())


def mask_region(mask) -> SphericalRegion | None:
    """Smallest spherical region enclosing the mask's pixels (pixel edges included); None if empty.

    The longitude arc is the complement of the widest run of empty columns,
    circularly, so a mask split by the seam gets one arc across it.
    """
    m = _bool(mask)
    h, w = m.shape
    cols = m.any(axis=0)
    rows = np.flatnonzero(m.any(axis=1))
    if rows.size == 0:
        return None
    occupied = np.flatnonzero(cols)
    if occupied.size == w:
        lon_min, width = -math.pi, 2 * math.pi
    else:
        # Gaps between consecutive occupied columns, circularly.
        nxt = np.roll(occupied, -1)
        gaps = (nxt - occupied) % w
        gaps[gaps == 0] = w
        i = int(np.argmax(gaps))
        start = int(nxt[i])
        n = w - int(gaps[i]) + 1
        lon_min = u_to_lon(start - 0.5, w)
        width = n * 2 * math.pi / w
    lat_max = v_to_lat(rows[0] - 0.5, h)
    lat_min = v_to_lat(rows[-1] + 0.5, h)
    return SphericalRegion(lon_min, width, lat_min, lat_max)


@dataclasses.dataclass(frozen=True)
class HardCriteria:
    """The paper's Hard-subset tests for one GT mask."""

    pixel_fraction: float
    large: bool
    tiny: bool
    seam: bool

    @property
    def hard(self) -> bool:
        """Any criterion holds."""
        return self.large or self.tiny or self.seam


def hard_criteria(mask, *, large: float = HARD_LARGE_FRACTION, tiny: float = HARD_TINY_FRACTION) -> HardCriteria:
    """Hard if the mask covers more than ``large`` or less than ``tiny`` of the pixels, or touches both borders."""
    frac = pixel_fraction(mask)
    return HardCriteria(pixel_fraction=frac, large=frac > large, tiny=frac < tiny, seam=touches_both_borders(mask))
