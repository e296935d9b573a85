"""One configuration object for the whole pipeline, with presets.

``paper`` follows the paper (adaptive FoV with a 10 degree margin, views for
multi-cell and seam-crossing targets, recursion); ``official`` reproduces the
authors' released code (fixed 90/60 degree square 1200 px views, first listed
cell only, no view for several cells, one recursion level); ``light`` is a
cheaper setting for small GPUs.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

GridStyle = Literal["lines", "blocks"]
GazeMode = Literal["adaptive", "fixed", "none"]
MultiCell = Literal["union", "first", "erp"]
NoDetection = Literal["empty", "segment_center", "whole_view"]


@dataclasses.dataclass(frozen=True)
class PapConfig:
    """Every option of the pipeline; each has a ``pap`` CLI flag of the same name (``--grid-cols`` ...)."""

    preset: str = "paper"
    # Recursive visual routing
    route_width: int = 2000  # first round: the ERP is downsampled to route_width x route_width/2
    sub_route_width: int = 1500  # later rounds: the crop is resampled to this width ...
    sub_route_height: int = 1000  # ... and this height
    grid_cols: int = 4
    grid_rows: int = 3
    grid_style: GridStyle = "lines"
    line_width: int = 5  # at 2000 px wide; scaled with the image
    font_size: int = 50  # at 2000 px wide; scaled with the image
    block_alpha: float = 0.35
    max_depth: int = 2  # routing rounds at most (2 = one zoom into a small target's cell)
    # Adaptive gaze
    gaze: GazeMode = "adaptive"
    multi_cell: MultiCell = "union"  # union of all cells; "first" listed cell only; "erp": no view
    margin_deg: float = 10.0
    view_size: int = 1200  # long side of a gaze view in pixels
    max_fov_deg: float = 120.0
    fixed_fov_deg: float = 90.0  # gaze="fixed": FoV for a first-round cell ...
    fixed_sub_fov_deg: float = 60.0  # ... and for a cell of a deeper round
    # Grounding
    detector_fallback: bool = True  # retry with object_part, then a shorter name
    use_points: bool = True
    max_boxes: int = 1  # prompts kept per view (best scores first)
    detection_threshold: float = 0.0
    on_no_detection: NoDetection = "empty"
    # Output
    erp_mode: Literal["nearest", "bilinear"] = "nearest"

    def replace(self, **changes) -> "PapConfig":
        """A copy with some options changed (validated)."""
        return dataclasses.replace(self, **changes)

    def __post_init__(self):
        checks = [
            (self.route_width >= 64 and self.route_width % 2 == 0, "route_width must be an even number >= 64"),
            (self.sub_route_width >= 32 and self.sub_route_height >= 32, "sub_route_width/height must be >= 32"),
            (self.grid_cols >= 1 and self.grid_rows >= 1, "grid_cols and grid_rows must be >= 1"),
            (self.grid_style in ("lines", "blocks"), "grid_style must be 'lines' or 'blocks'"),
            (self.line_width >= 1 and self.font_size >= 4, "line_width must be >= 1 and font_size >= 4"),
            (0.0 <= self.block_alpha <= 1.0, "block_alpha must be in [0, 1]"),
            (self.max_depth >= 1, "max_depth must be >= 1"),
            (self.gaze in ("adaptive", "fixed", "none"), "gaze must be 'adaptive', 'fixed' or 'none'"),
            (self.multi_cell in ("union", "first", "erp"), "multi_cell must be 'union', 'first' or 'erp'"),
            (0.0 <= self.margin_deg < self.max_fov_deg, "margin_deg must be in [0, max_fov_deg)"),
            (0.0 < self.max_fov_deg < 180.0, "max_fov_deg must be in (0, 180)"),
            (0.0 < self.fixed_fov_deg < 180.0 and 0.0 < self.fixed_sub_fov_deg < 180.0, "fixed FoVs must be in (0, 180)"),
            (self.view_size >= 16, "view_size must be >= 16"),
            (self.max_boxes >= 1, "max_boxes must be >= 1"),
            (self.on_no_detection in ("empty", "segment_center", "whole_view"), "on_no_detection must be empty, segment_center or whole_view"),
            (self.erp_mode in ("nearest", "bilinear"), "erp_mode must be 'nearest' or 'bilinear'"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


PRESETS: dict[str, PapConfig] = {
    "paper": PapConfig(),
    "official": PapConfig(
        preset="official",
        sub_route_width=2000,
        sub_route_height=1000,
        gaze="fixed",
        multi_cell="erp",
        margin_deg=0.0,
        view_size=1200,
        max_depth=2,
    ),
    "light": PapConfig(preset="light", route_width=1280, sub_route_width=960, sub_route_height=640, view_size=800),
}


def get_preset(name: str, **overrides) -> PapConfig:
    """A preset by name, with optional overrides."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]
