"""How much ERP detail a region or a view needs: host planners for decoding and resampling.

A panorama is often decoded or resampled at a fraction of its size (JPEG DCT
scaling, thumbnails); these give the ERP width that serves a purpose, from
the ERP's angular resolution (`panogeo.conventions.erp_pixels_per_radian`).
"""

from __future__ import annotations

import numpy as np

from . import _validation as V
from .camera import Camera
from .conventions import erp_width_for_pixels_per_radian
from .regions import SphericalRegion


def region_erp_width(region: SphericalRegion, *, pixels: float) -> float:
    """The ERP width at which ``region``'s longitude arc spans ``pixels`` columns.

    E.g. the decode width whose pixel crop of a grid cell is ``pixels`` wide.
    """
    V.check_instance("region", region, SphericalRegion, "SphericalRegion")
    if not pixels > 0:
        raise ValueError(f"pixels must be positive, got {pixels!r}")
    return float(erp_width_for_pixels_per_radian(pixels / region.lon_width))


def view_erp_width(camera: Camera, *, detail: float = 1.0) -> float:
    """The ERP width whose angular resolution matches the views' at their centres, times ``detail``.

    At a view's principal point one pixel spans ``1 / f`` radians; an ERP
    spans ``2 pi / W`` per pixel, so ``W = 2 pi f detail`` (the largest focal
    length over the batch and both axes). ``detail > 1`` gives more ERP
    samples than view pixels (the view's edges are magnified, so they stay
    sharp too).
    """
    V.check_instance("camera", camera, Camera, "panogeo.Camera")
    if not detail > 0:
        raise ValueError(f"detail must be positive, got {detail!r}")
    focal = float(np.max(np.maximum(np.asarray(camera.fx, np.float64), np.asarray(camera.fy, np.float64))))
    return float(erp_width_for_pixels_per_radian(focal * detail))


__all__ = ["region_erp_width", "view_erp_width"]
