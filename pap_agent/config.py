"""One configuration object for the whole pipeline, with presets.

Every option is a field of `PapConfig` with its help text, and a
``pap`` CLI flag of the same name (``--grid-cols 5``). Presets:

``paper`` (default)
    The paper: adaptive FoV with a 10 degree margin, one view of the union of
    several or seam-crossing cells (several overlapping views when too wide),
    recursion into small targets, lenient answer parsing, every detected
    instance segmented.
``official``
    The authors' released code (EnVision-Research/PAP at 59f8984), step by
    step: their grid drawing and prompt files, one user turn, JPEG q75, the
    strict parser, their round-2 prompt and image, fixed 90/60 degree square
    1200 px views, the ERP for several cells, name-only detection with their
    label rule, boxes zipped with points, SAM-2 on a crop around the
    detections, three-mask argmax, failures excluded from the metrics.
``light``
    The paper with smaller routing images and views, for small GPUs.
``best``
    The paper with every improvement this project makes beyond it switched
    on: ``follow_mask`` (a view whose mask its border cuts is re-gazed on the
    mask's extent, up to `BEST_FOLLOW_ROUNDS` rounds).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

GridStyle = Literal["lines", "blocks", "text"]
GridLook = Literal["paper", "authors"]
RoutingPromptKind = Literal["appendix", "released"]
MessageLayout = Literal["system", "user"]
ParserKind = Literal["lenient", "strict"]
RouteResize = Literal["decode", "lanczos"]
SubRouteSource = Literal["erp", "routed"]
SubRoutePrompt = Literal["same", "released"]
OnRoutingFailure = Literal["fail", "erp"]
GazeMode = Literal["adaptive", "fixed", "none"]
MultiCell = Literal["union", "first", "erp"]
SubMultiCell = Literal["union", "parent"]
GazeSource = Literal["matched", "full"]
KeepDetections = Literal["all", "authors"]
PointPairing = Literal["inside", "zip"]
SegmentCrop = Literal["view", "detections"]
Multimask = Literal["auto", "best", "single"]
NoDetection = Literal["empty", "segment_center", "whole_view"]
FollowPrompts = Literal["mask", "detector"]
FailurePolicy = Literal["zero", "exclude"]


def _opt(default, help: str):
    return dataclasses.field(default=default, metadata={"help": help})


@dataclasses.dataclass(frozen=True)
class PapConfig:
    """Every option of the pipeline (see each field's ``metadata["help"]``, or ``pap predict --help``)."""

    preset: str = "paper"
    # --- Recursive visual routing --------------------------------------------------------------
    route_width: int = _opt(2000, "width of the first routing image (height is half)")
    route_resize: RouteResize = _opt("decode", "first routing image: decode (DCT-scaled decode, area resize) or lanczos (full decode, PIL LANCZOS: the authors)")
    sub_route_width: int = _opt(1500, "width of deeper routing images (cell crops)")
    sub_route_height: int = _opt(1000, "height of deeper routing images")
    sub_route_source: SubRouteSource = _opt("erp", "deeper routing image: erp (the cell re-sampled from the panorama) or routed (cut from the previous routing image and upscaled: the authors)")
    grid_cols: int = _opt(4, "grid columns")
    grid_rows: int = _opt(3, "grid rows")
    grid_style: GridStyle = _opt("lines", "grid prompt: lines, colour blocks, or text (no overlay, divisions described in words: the paper's ablation)")
    grid_look: GridLook = _opt("paper", "grid drawing: paper (red lines, white outlined numbers) or authors (white lines, bold black numbers)")
    grid_font: str = _opt("", "TrueType font for the cell numbers (default: the look's own choice)")
    line_width: int = _opt(5, "grid line width at 2000 px wide")
    font_size: int = _opt(50, "cell number font size at 2000 px wide")
    block_alpha: float = _opt(0.35, "opacity of colour blocks")
    routing_prompt: RoutingPromptKind = _opt("appendix", "routing prompt: appendix (the paper's) or released (the authors' prompt file)")
    chain_of_thought: bool = _opt(True, "ask for step-by-step reasoning before the JSON (the paper's CoT ablation)")
    message_layout: MessageLayout = _opt("system", "system (prompt as a system turn, task in the user turn) or user (one user turn: image + prompt: the authors)")
    parser: ParserKind = _opt("lenient", "answer parsing: lenient (JSON repair, schema coercion) or strict (the authors: json.loads after '### Output')")
    vlm_image_encoding: str = _opt("png", "how images reach the VLM: png (lossless) or jpeg:Q (the authors: jpeg:75)")
    max_depth: int = _opt(2, "routing rounds at most (2 = one zoom into a small target)")
    sub_route_prompt: SubRoutePrompt = _opt("same", "deeper rounds: same (the routing prompt again) or released (the authors' short sub_grid_boxes prompt)")
    on_routing_failure: OnRoutingFailure = _opt("fail", "no usable answer: fail, or erp (ground on the routing image with the task as query: the authors)")
    # --- Adaptive gaze -------------------------------------------------------------------------
    gaze: GazeMode = _opt("adaptive", "adaptive (paper), fixed (authors' code) or none (detector on the ERP crop)")
    multi_cell: MultiCell = _opt("union", "several cells: union view, first cell only, or erp (no view: ground on the routing image)")
    sub_multi_cell: SubMultiCell = _opt("union", "several cells in a deeper round: union of them, or parent (a view of the previous round's cell: the authors)")
    margin_deg: float = _opt(10.0, "degrees added to the adaptive FoV")
    view_size: int = _opt(1200, "long side of a gaze view in pixels")
    max_fov_deg: float = _opt(120.0, "widest single view; wider regions get several views")
    fixed_fov_deg: float = _opt(90.0, "gaze=fixed: FoV for a first-round cell")
    fixed_sub_fov_deg: float = _opt(60.0, "gaze=fixed: FoV for a deeper cell")
    fov_convention: str = _opt("edges", "FoV spans pixel edges (the paper's appendix) or pixel centres (centers: the authors)")
    gaze_source: GazeSource = _opt("matched", "views sampled from the coarsest decode that matches their detail (matched) or the full panorama (full)")
    # --- Cascaded grounding --------------------------------------------------------------------
    detector_fallback: bool = _opt(True, "retry detection with the object part and shorter names")
    keep_detections: KeepDetections = _opt("all", "all, or authors (only boxes/points named exactly as the object; both a box and a point needed)")
    use_points: bool = _opt(True, "pass detector points to the segmenter")
    point_pairing: PointPairing = _opt("inside", "inside (each box with the points inside it) or zip (box i with point i: the authors)")
    max_boxes: int = _opt(0, "instances segmented per view, best scores first (0 = every detection)")
    detection_threshold: float = _opt(0.0, "minimum detector score (after the detector's own threshold)")
    segment_crop: SegmentCrop = _opt("view", "segmenter input: the whole view, or detections (a square crop around them, margin max(100 px, 20%): the authors)")
    multimask: Multimask = _opt("auto", "auto (one mask per box prompt, best of three for a lone point), best (always best of three: the authors) or single")
    on_no_detection: NoDetection = _opt("empty", "what to do when nothing is detected")
    # --- Following the object out of the view (beyond the paper) ----------------------------------
    follow_mask: int = _opt(0, "rounds of re-gazing a view whose mask its border cuts (0 = off; the views re-framed on the mask's extent, capped as gaze views)")
    follow_prompts: FollowPrompts = _opt("mask", "prompts in the re-framed views: mask (the cut mask's box and an interior point) or detector (the detector again)")
    # --- Output and scoring --------------------------------------------------------------------
    erp_mode: Literal["nearest", "bilinear"] = _opt("nearest", "interpolation of the back-projected mask")
    failure_policy: FailurePolicy = _opt("zero", "how pap eval scores a failed sample by default: zero (IoU 0) or exclude (the authors' metric script)")

    def replace(self, **changes) -> "PapConfig":
        """A copy with some options changed (validated)."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise ValueError(f"unknown option(s) {unknown}")
        return dataclasses.replace(self, **changes)

    def __post_init__(self):
        from .backends.encoding import parse_image_encoding

        checks = [
            (self.route_width >= 64 and self.route_width % 2 == 0, "route_width must be an even number >= 64"),
            (self.sub_route_width >= 32 and self.sub_route_height >= 32, "sub_route_width/height must be >= 32"),
            (self.grid_cols >= 1 and self.grid_rows >= 1, "grid_cols and grid_rows must be >= 1"),
            (self.line_width >= 1 and self.font_size >= 4, "line_width must be >= 1 and font_size >= 4"),
            (0.0 <= self.block_alpha <= 1.0, "block_alpha must be in [0, 1]"),
            (self.max_depth >= 1, "max_depth must be >= 1"),
            (0.0 <= self.margin_deg < self.max_fov_deg, "margin_deg must be in [0, max_fov_deg)"),
            (0.0 < self.max_fov_deg < 180.0, "max_fov_deg must be in (0, 180)"),
            (0.0 < self.fixed_fov_deg < 180.0 and 0.0 < self.fixed_sub_fov_deg < 180.0, "fixed FoVs must be in (0, 180)"),
            (self.fov_convention in ("edges", "centers"), "fov_convention must be 'edges' or 'centers'"),
            (self.view_size >= 16, "view_size must be >= 16"),
            (self.max_boxes >= 0, "max_boxes must be >= 0 (0 = all)"),
            (isinstance(self.follow_mask, int) and not isinstance(self.follow_mask, bool) and self.follow_mask >= 0, f"follow_mask must be a whole number of rounds >= 0 (0 = off), got {self.follow_mask!r}"),
            (0.0 <= self.detection_threshold <= 1.0, "detection_threshold must be in [0, 1]"),
            (
                self.routing_prompt != "released" or ((self.grid_cols, self.grid_rows) == (4, 3) and self.chain_of_thought and self.grid_style != "text"),
                "routing_prompt='released' is the authors' file for a drawn 4x3 grid with chain of thought; use routing_prompt='appendix' for other grids and the ablations",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        for f in dataclasses.fields(self):
            choices = _choices(f)
            if choices and getattr(self, f.name) not in choices:
                raise ValueError(f"{f.name} must be one of {list(choices)}, got {getattr(self, f.name)!r}")
        parse_image_encoding(self.vlm_image_encoding)

    def to_dict(self) -> dict:
        """Every option by name (JSON-friendly)."""
        return dataclasses.asdict(self)

    def diff(self, other: "PapConfig") -> dict:
        """The options whose values differ from ``other``'s: ``{name: (self's, other's)}``."""
        a, b = self.to_dict(), other.to_dict()
        return {k: (a[k], b[k]) for k in a if a[k] != b[k]}


def _choices(field: dataclasses.Field) -> tuple | None:
    import typing

    hint = typing.get_type_hints(PapConfig)[field.name]
    return typing.get_args(hint) if typing.get_origin(hint) is typing.Literal else None


PRESETS: dict[str, PapConfig] = {
    "paper": PapConfig(),
    "official": PapConfig(
        preset="official",
        route_resize="lanczos",
        sub_route_width=2000,
        sub_route_height=1000,
        sub_route_source="routed",
        grid_look="authors",
        routing_prompt="released",
        message_layout="user",
        parser="strict",
        vlm_image_encoding="jpeg:75",
        max_depth=2,
        sub_route_prompt="released",
        on_routing_failure="erp",
        gaze="fixed",
        multi_cell="erp",
        sub_multi_cell="parent",
        margin_deg=0.0,
        view_size=1200,
        fov_convention="centers",
        gaze_source="full",
        detector_fallback=False,
        keep_detections="authors",
        point_pairing="zip",
        segment_crop="detections",
        multimask="best",
        failure_policy="exclude",
    ),
    "light": PapConfig(preset="light", route_width=1280, sub_route_width=960, sub_route_height=640, view_size=800),
}
BEST_FOLLOW_ROUNDS = 3
"""``follow_mask`` of the ``best`` preset (rounds of following a cut mask)."""
PRESETS["best"] = PapConfig(preset="best", follow_mask=BEST_FOLLOW_ROUNDS)


def get_preset(name: str, **overrides) -> PapConfig:
    """A preset by name, with optional overrides (unknown option names raise ValueError)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]
