"""Recursive Visual Routing: grid prompts on the downsampled panorama, zooming on small targets."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import panogeo as pg

from .backends.base import VLM
from .config import PapConfig
from .grid_prompt import draw_grid
from .imaging import PanoramaSource, as_source, resize
from .parsing import ParseFailure, RoutingDecision, parse_routing_answer
from .prompts import routing_prompt


@dataclasses.dataclass
class RoutingRound:
    """One grid prompt: where it looked, what the VLM saw and said."""

    depth: int
    region: pg.SphericalRegion
    image: np.ndarray  # the gridded image shown to the VLM
    answer: str
    decision: RoutingDecision | None
    failure: str | None
    seconds: float

    def to_dict(self) -> dict:
        return dict(
            depth=self.depth,
            region_deg=self.region.to_degrees(),
            image_size=[int(self.image.shape[1]), int(self.image.shape[0])],
            answer=self.answer,
            decision=None if self.decision is None else self.decision.to_dict(),
            failure=self.failure,
            seconds=round(self.seconds, 4),
        )


@dataclasses.dataclass
class RoutingResult:
    """The outcome: the chosen cells' regions (of the deepest successful round) and the names."""

    rounds: list[RoutingRound]
    grid: pg.Grid | None  # the grid of the last successful round
    cells: tuple[int, ...]
    object_name: str
    object_part: str
    failure: str | None = None

    @property
    def depth(self) -> int:
        """Number of successful routing rounds."""
        return len([r for r in self.rounds if r.decision is not None])

    def cell_regions(self) -> list[pg.SphericalRegion]:
        """Spherical regions of the chosen cells (of the last successful round)."""
        return [] if self.grid is None else self.grid.cells(self.cells)

    def to_dict(self) -> dict:
        return dict(
            rounds=[r.to_dict() for r in self.rounds],
            cells=list(self.cells),
            cell_regions_deg=[c.to_degrees() for c in self.cell_regions()],
            object_name=self.object_name,
            object_part=self.object_part,
            failure=self.failure,
        )


def route_image(src: PanoramaSource, region: pg.SphericalRegion, depth: int, config: PapConfig) -> np.ndarray:
    """The image of a routing round: the whole ERP downsampled, or a region's pixel crop resampled."""
    if depth == 0:
        return resize(src.at_width(config.route_width), config.route_width, config.route_width // 2)
    erp = src.at_width(pg.region_erp_width(region, pixels=config.sub_route_width))
    window = pg.region_window(region, erp.shape[:2])
    return resize(window.crop(erp), config.sub_route_width, config.sub_route_height)


def route(image, task: str, vlm: VLM, config: PapConfig) -> RoutingResult:
    """Run the grid prompts, recursing into one small cell while ``max_depth`` allows.

    A failed round after a successful one keeps the earlier decision; a failed
    first round ends routing with ``failure`` set.
    """
    src = as_source(image)
    region = pg.SphericalRegion.full_sphere()
    rounds: list[RoutingRound] = []
    best: tuple[pg.Grid, RoutingDecision] | None = None
    system = routing_prompt(task, config.grid_cols, config.grid_rows)
    for depth in range(config.max_depth):
        grid = pg.Grid(region, config.grid_cols, config.grid_rows)
        shown = draw_grid(route_image(src, region, depth, config), config)
        t0 = time.perf_counter()
        try:
            answer = vlm.chat(shown, f"The task instruction is: {task}", system=system)
            parsed = parse_routing_answer(answer, grid.num_cells)
        except Exception as e:  # a backend error is recorded, never raised
            answer, parsed = "", ParseFailure(reason=f"VLM call failed: {type(e).__name__}: {e}", raw="")
        seconds = time.perf_counter() - t0
        if isinstance(parsed, ParseFailure):
            rounds.append(RoutingRound(depth, region, shown, answer, None, parsed.reason, seconds))
            break
        rounds.append(RoutingRound(depth, region, shown, answer, parsed, None, seconds))
        best = (grid, parsed)
        if not (parsed.small and len(parsed.cells) == 1):
            break
        region = grid.cell(parsed.cells[0])
    if best is None:
        return RoutingResult(rounds, None, (), "", "", failure=rounds[-1].failure if rounds else "no routing round ran")
    grid, decision = best
    return RoutingResult(rounds, grid, decision.cells, decision.object_name, decision.object_part)
