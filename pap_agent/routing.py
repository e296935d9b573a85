"""Recursive Visual Routing: grid prompts on the downsampled panorama, zooming on small targets."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import panogeo as pg

from .backends.base import VLM
from .backends.encoding import roundtrip
from .config import PapConfig
from .grid_prompt import draw_grid
from .imaging import PanoramaSource, as_source, resize
from .failures import Failure, backend_failure
from .parsing import ParseFailure, RoutingDecision, parse_routing_answer
from .prompts import routing_messages


@dataclasses.dataclass
class RoutingRound:
    """One grid prompt: where it looked, what the VLM was sent and what it said.

    ``image`` is the gridded image as drawn; ``clean`` the same without the
    grid (deeper rounds are cut from it); ``sent`` the pixels the VLM got
    after ``vlm_image_encoding`` (the same array for PNG).
    """

    depth: int
    region: pg.SphericalRegion
    image: np.ndarray
    clean: np.ndarray
    system: str | None
    prompt: str
    answer: str
    decision: RoutingDecision | None
    failure: Failure | None
    seconds: float
    adopted: bool = True  # False for a deeper answer the config sets aside (sub_multi_cell="parent")

    def to_dict(self) -> dict:
        return dict(
            depth=self.depth,
            region_deg=self.region.to_degrees(),
            image_size=[int(self.image.shape[1]), int(self.image.shape[0])],
            system=self.system,
            prompt=self.prompt,
            answer=self.answer,
            decision=None if self.decision is None else self.decision.to_dict(),
            adopted=self.adopted,
            failure=None if self.failure is None else self.failure.to_dict(),
            seconds=round(self.seconds, 4),
        )


@dataclasses.dataclass
class RoutingResult:
    """The outcome: the chosen cells (of the deepest adopted round) and the names.

    Attributes:
      rounds: every round, adopted or not.
      grid: the grid of the adopted round (None when routing failed).
      cells: the chosen cells of that grid.
      object_name: the object the VLM named.
      object_part: the part of it the VLM named.
      depth: how many rounds the adopted decision is deep (1 = the whole panorama).
      erp_query: set when the answer was unusable but the config grounds anyway
        (``on_routing_failure="erp"``): the detector runs on the first routing
        image with this query (the task, or the name the answer gave).
      failure: why routing failed, or None.
    """

    rounds: list[RoutingRound]
    grid: pg.Grid | None
    cells: tuple[int, ...]
    object_name: str
    object_part: str
    depth: int = 0
    erp_query: str | None = None
    failure: Failure | None = None

    @property
    def first_image(self) -> np.ndarray | None:
        """The first round's image without the grid (the whole panorama at routing size)."""
        return self.rounds[0].clean if self.rounds else None

    def cell_regions(self) -> list[pg.SphericalRegion]:
        """Spherical regions of the chosen cells."""
        return [] if self.grid is None else self.grid.cells(self.cells)

    def to_dict(self) -> dict:
        return dict(
            rounds=[r.to_dict() for r in self.rounds],
            cells=list(self.cells),
            cell_regions_deg=[c.to_degrees() for c in self.cell_regions()],
            object_name=self.object_name,
            object_part=self.object_part,
            depth=self.depth,
            erp_query=self.erp_query,
            failure=None if self.failure is None else self.failure.to_dict(),
        )


def lanczos(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """PIL's LANCZOS resize (what the authors use for every routing image)."""
    from PIL import Image

    return np.asarray(Image.fromarray(np.ascontiguousarray(image)).resize((width, height), Image.LANCZOS))


def first_route_image(src: PanoramaSource, config: PapConfig) -> np.ndarray:
    """The first round's image, ``route_width x route_width/2``.

    ``route_resize="decode"``: the coarsest DCT-scaled decode then an area
    resize; ``"lanczos"``: the full decode and PIL LANCZOS (``run.py:654``).
    """
    w, h = config.route_width, config.route_width // 2
    if config.route_resize == "lanczos":
        return lanczos(src.full(), w, h)
    return resize(src.at_width(w), w, h)


def routed_cell_image(previous: np.ndarray, cell: int, config: PapConfig) -> np.ndarray:
    """A cell cut from the previous round's clean image at the authors' integer bounds, upscaled with LANCZOS.

    ``run.py:271-286,339-341``: cell ``(w // cols) x (h // rows)`` pixels at
    ``(col * (w // cols), row * (h // rows))``, resized to the next round's size.
    """
    h, w = previous.shape[:2]
    cw, ch = w // config.grid_cols, h // config.grid_rows
    r, c = divmod(cell - 1, config.grid_cols)
    crop = previous[r * ch : min(h, (r + 1) * ch), c * cw : min(w, (c + 1) * cw)]
    return lanczos(crop, config.sub_route_width, config.sub_route_height)


def route_image(src: PanoramaSource, region: pg.SphericalRegion, depth: int, config: PapConfig) -> np.ndarray:
    """The image of a routing round: the whole ERP at routing size, or a region's pixel crop resampled."""
    if depth == 0:
        return first_route_image(src, config)
    erp = src.at_width(pg.region_erp_width(region, pixels=config.sub_route_width))
    window = pg.region_window(region, erp.shape[:2])
    return resize(window.crop(erp), config.sub_route_width, config.sub_route_height)


def _parse(answer: str, grid: pg.Grid, depth: int, task: str, parent: RoutingDecision | None, config: PapConfig):
    """The answer of round ``depth`` as a decision or a failure (the authors' round-2 prompt gives cells only)."""
    strict = config.parser == "strict"
    if depth > 0 and config.sub_route_prompt == "released":
        parsed = parse_routing_answer(answer, grid.num_cells, parser=config.parser, cells_key="sub_grid_boxes", need_object=False, default_name=parent.object_name)
        if isinstance(parsed, RoutingDecision):  # the round-1 names are kept; nothing asks whether it is small
            parsed = dataclasses.replace(parsed, object_name=parent.object_name, object_part=parent.object_part, small=False)
        return parsed
    return parse_routing_answer(answer, grid.num_cells, parser=config.parser, default_name=task if strict else "")


def route(image, task: str, vlm: VLM, config: PapConfig) -> RoutingResult:
    """Run the grid prompts, recursing into one small cell while ``max_depth`` allows.

    Round 1 shows the whole panorama; a ``small`` target in one cell is zoomed
    into (its cell re-sampled from the ERP, or cut from the previous image with
    ``sub_route_source="routed"``) and asked again. A deeper round that fails,
    or (``sub_multi_cell="parent"``) names several cells, leaves the earlier
    decision in place, unless the strict parser met JSON the authors' code
    cannot load (then routing fails, as their run does). A failed first round
    ends routing with ``failure`` set, or with ``erp_query`` set where
    ``on_routing_failure="erp"`` and the authors' code would carry on.
    """
    src = as_source(image)
    region = pg.SphericalRegion.full_sphere()
    rounds: list[RoutingRound] = []
    best: tuple[pg.Grid, RoutingDecision, int] | None = None
    clean = None
    for depth in range(config.max_depth):
        grid = pg.Grid(region, config.grid_cols, config.grid_rows)
        if depth == 0:
            clean = first_route_image(src, config)
        elif config.sub_route_source == "routed":
            clean = routed_cell_image(clean, best[1].cells[0], config)
        else:
            clean = route_image(src, region, depth, config)
        shown = draw_grid(clean, config)
        sent = roundtrip(shown, config.vlm_image_encoding)
        parent = best[1] if best else None
        system, prompt = routing_messages(task, config, depth, parent_cell=parent.cells[0] if parent else None, object_name=parent.object_name if parent else "")
        t0 = time.perf_counter()
        try:
            answer = vlm.chat(sent, prompt, system=system)
        except Exception as e:  # a backend error is recorded, never raised
            rounds.append(RoutingRound(depth, region, shown, clean, system, prompt, "", None, backend_failure("routing", e), time.perf_counter() - t0))
            return RoutingResult(rounds, None, (), "", "", failure=rounds[-1].failure)
        parsed = _parse(answer, grid, depth, task, parent, config)
        seconds = time.perf_counter() - t0
        if isinstance(parsed, ParseFailure):
            failure = Failure(parsed.kind, "routing", parsed.reason)
            rounds.append(RoutingRound(depth, region, shown, clean, system, prompt, answer, None, failure, seconds))
            if best is None or not parsed.recoverable:
                erp = config.on_routing_failure == "erp" and parsed.recoverable
                return RoutingResult(rounds, None, (), parsed.object_name, parsed.object_name, erp_query=(parsed.object_name or task) if erp else None, failure=None if erp else failure)
            break
        adopt = not (depth > 0 and len(parsed.cells) > 1 and config.sub_multi_cell == "parent")
        rounds.append(RoutingRound(depth, region, shown, clean, system, prompt, answer, parsed, None, seconds, adopted=adopt))
        if not adopt:
            break
        best = (grid, parsed, depth + 1)
        if not (parsed.small and len(parsed.cells) == 1):
            break
        region = grid.cell(parsed.cells[0])
    grid, decision, depth = best
    return RoutingResult(rounds, grid, decision.cells, decision.object_name, decision.object_part, depth=depth)
