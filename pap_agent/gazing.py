"""Adaptive Gaze: cameras for the routed cells and the views they see (geometry from panogeo)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import panogeo as pg

from .config import PapConfig
from .routing import RoutingResult


@dataclasses.dataclass
class GazePlan:
    """Where to look: cameras (batch ``(n,)``) or None when grounding runs on the routed ERP image."""

    cameras: pg.Camera | None
    region: pg.SphericalRegion | None
    reason: str

    def to_dict(self) -> dict:
        return dict(
            cameras=None if self.cameras is None else self.cameras.to_dict(),
            region_deg=None if self.region is None else self.region.to_degrees(),
            reason=self.reason,
        )


def plan_gaze(routing: RoutingResult, config: PapConfig) -> GazePlan:
    """Cameras for the routed cells, following the config's gaze / multi-cell policy.

    ``gaze="fixed"`` is the authors' view (``run.py:925-940``,
    ``utils/pano_utils.py:57-181``): a square ``view_size`` view centred on the
    (sub-)cell centre with ``fixed_fov_deg`` for a first-round cell and
    ``fixed_sub_fov_deg`` for a deeper one, no roll.
    """
    if routing.erp_query is not None:
        return GazePlan(None, None, f"unusable answer: ground on the routing image with the query {routing.erp_query!r} (authors' fallback)")
    cells = routing.cell_regions()
    if not cells:
        return GazePlan(None, None, "routing failed: no cells")
    if config.gaze == "none":
        return GazePlan(None, pg.union_regions(cells), "gaze disabled: ground on the ERP crop")
    if len(cells) > 1 and config.multi_cell == "erp":
        return GazePlan(None, None, "several cells: no view (authors' behaviour), ground on the routing image")
    if config.multi_cell == "first":
        cells = cells[:1]
    region = pg.union_regions(cells)
    if config.gaze == "fixed":
        fov = config.fixed_fov_deg if routing.depth <= 1 else config.fixed_sub_fov_deg
        cam = pg.Camera.from_radians(
            np.array([region.lon_center]), np.array([region.lat_center]), 0.0, np.array([math.radians(fov)]),
            width=config.view_size, height=config.view_size, convention=config.fov_convention,
        )
        return GazePlan(cam, region, f"fixed {fov:g} degree view at the cell centre")
    cams = pg.region_cameras(
        region, margin=math.radians(config.margin_deg), size=config.view_size, max_fov=math.radians(config.max_fov_deg), convention=config.fov_convention
    )
    n = cams.batch_shape[0]
    return GazePlan(cams, region, "adaptive view" + (f"s ({n}, region too wide for one)" if n > 1 else ""))
