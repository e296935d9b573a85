"""Rectangles of ERP pixels that may wrap around the seam."""

from __future__ import annotations

import dataclasses
import math

import numpy as np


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

    def paste(self, values, fill=0, out: np.ndarray | None = None, where=None) -> np.ndarray:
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
            out = np.full((h, w) + v.shape[2:], fill, dtype=v.dtype)
        wh = None if where is None else np.asarray(where, bool)
        r = slice(self.row0, self.row0 + self.height)
        first = min(self.width, w - self.col0)
        # Two column runs at most: up to the right border, then from column 0.
        for dst, src in ((slice(self.col0, self.col0 + first), slice(0, first)), (slice(0, self.width - first), slice(first, self.width))):
            if src.stop > src.start:
                if wh is None:
                    out[r, dst] = v[:, src]
                else:
                    m = wh[:, src]
                    np.copyto(out[r, dst], v[:, src], where=m.reshape(m.shape + (1,) * (v.ndim - 2)))
        return out

    def scaled_to(self, erp_hw: tuple[int, int]) -> "ErpWindow":
        """The same part of the sphere in a panorama of another size (e.g. a thumbnail)."""
        h, w = erp_hw
        sh, sw = self.erp_hw
        return ErpWindow(self.row0 * h // sh, self.col0 * w // sw, max(1, self.height * h // sh), max(1, self.width * w // sw), (h, w))

    def to_dict(self) -> dict:
        """JSON-friendly description."""
        return dict(row0=self.row0, col0=self.col0, height=self.height, width=self.width, erp_hw=list(self.erp_hw))


def region_window(region, erp_hw: tuple[int, int]) -> ErpWindow:
    """The ERP pixels whose centres lie in a :class:`~panogeo.SphericalRegion` (at least one pixel)."""
    h, w = erp_hw
    u0, u1, v0, v1 = region.pixel_bounds(erp_hw)
    c0 = math.floor(u0 + 0.5 - 1e-9)
    c1 = max(c0 + 1, math.ceil(u1 - 0.5 + 1e-9))
    r0 = max(0, math.floor(v0 + 0.5 - 1e-9))
    r1 = min(h, max(r0 + 1, math.ceil(v1 - 0.5 + 1e-9)))
    width = min(c1 - c0, w)
    return ErpWindow(row0=r0, col0=c0 % w if width < w else 0, height=r1 - r0, width=width, erp_hw=(h, w))
