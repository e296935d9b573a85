"""Segmenting one object on the sphere, following it out of the view: the engine of ``follow_mask`` and ``pap annotate``.

A *round* is one framing of the object: gaze views (pinhole cameras), the
prompts each view gets, the segmenter's view masks and their merged
back-projection onto the ERP. When a view mask reaches its view's border (by
more than a small tolerance, where no other view of the round sees on) the
object goes on outside the view: the spherical extent of the cut masks
(`panogeo.view_mask_region`, pushed out past the cut sides) is framed
again with `panogeo.region_cameras`, the
previous mask is carried into the new views as prompts (its box and an
interior point, the box opened on the sides the old view cut), the object is
segmented again and merged, up to a number of rounds.

The view budget (``max_views`` of `follow_object`) counts every view
grounded for the object, the first round's included: each follow round may
only use what the rounds before it left (its views framed with that many at
most), and the following stops when the budget is spent or the new framing
needs more views than are left. The cut views are not given back: they were
grounded (the models ran on them) and their masks stay in the merge.

Two callers: the pipeline (``follow_mask``, `follow_object` after
grounding; the new views are re-gazed and segmented with the carried prompts
or detected again) and the annotator (`segment_on_sphere`: clicks on
the ERP; every round re-frames the whole grown region).

Coordinates: prompts are image coordinates (pixel corners on integers, as in
`pap_agent.backends.base`); ERP prompts' ``x`` may run past ``W`` for a
box dragged across the seam.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Literal, Sequence

import cv2
import jax.numpy as jnp
import numpy as np
import panogeo as pg

from .backends.base import Prompt, Segmenter, segment_views, to_pixel_centers
from .imaging import PanoramaSource

GAZE_DETAIL = 1.25  # ERP samples per view pixel at the view centre (above 1: edges stay sharp too)
BORDER_TOLERANCE = 0.005
"""A view side counts as cutting a mask when more than this fraction of its pixels are in the mask (a stray pixel is no cut object)."""
COVER_MARGIN_PX = 2  # a cut pixel seen at least this far inside another view of the round is not a cut of the object
PREVIOUS_WIDTH = 2048  # the previous round's mask is carried at most this wide (it only places prompts)
MIN_COMPONENT_PX = 16  # components of a carried mask smaller than this (in the new view) get no prompt


def gaze_source(src: PanoramaSource, cameras: pg.Camera) -> np.ndarray:
    """The coarsest decode whose angular resolution matches the views' centres (ERP px/radian >= focal)."""
    return src.at_width(pg.view_erp_width(cameras, detail=GAZE_DETAIL))


def border_tolerance(camera: pg.Camera) -> int:
    """Mask pixels a side of ``camera``'s view may hold before it counts as a cut (`BORDER_TOLERANCE`)."""
    return max(1, int(BORDER_TOLERANCE * max(camera.width, camera.height)))


@dataclasses.dataclass
class FollowRound:
    """One framing of the object.

    Attributes:
      region: the spherical region the views frame (None for the pipeline's first views: the routed cells').
      cameras: the views (single cameras).
      images: the views' pixels (``(h, w, 3)`` uint8; None where a view got no prompt and was not gazed).
      prompts: the prompts each view got (view image coordinates; empty: left out).
      masks: ``(h, w)`` bool view masks.
      groundings: what the pipeline's grounding recorded per view (None for the annotator).
      touched: view index -> the sides whose cut the next round follows (filled when the round is checked).
      mask_before: the merged ERP mask before this round, at most
        `PREVIOUS_WIDTH` wide (for the trace figure).
      mask_after: the merged ERP mask after this round, as ``mask_before``.
      stop: why no round followed this one ("" while following goes on).
    """

    region: pg.SphericalRegion | None
    cameras: list[pg.Camera]
    images: list[np.ndarray | None]
    prompts: list[list[Prompt]]
    masks: list[np.ndarray]
    groundings: list | None = None
    touched: dict[int, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    mask_before: np.ndarray | None = None
    mask_after: np.ndarray | None = None
    stop: str = ""

    def to_dict(self) -> dict:
        """JSON-friendly summary (no pixels)."""
        return dict(
            region_deg=None if self.region is None else self.region.to_degrees(),
            views=[
                dict(camera=c.to_dict(), prompts=[p.to_dict() for p in ps], mask_pixels=int(m.sum()), touched=list(self.touched.get(i, ())))
                for i, (c, ps, m) in enumerate(zip(self.cameras, self.prompts, self.masks, strict=True))
            ],
            touched_views=sorted(self.touched),
            mask_pixels_before=None if self.mask_before is None else int(self.mask_before.sum()),
            mask_pixels_after=None if self.mask_after is None else int(self.mask_after.sum()),
            stop=self.stop,
        )


def grounded_views(rnd: FollowRound) -> int:
    """Views of a round the models ran on (the ones that got prompts and were gazed)."""
    return sum(im is not None for im in rnd.images)


SegmentViews = Callable[[list[np.ndarray], list[pg.Camera], list[list[Prompt]]], tuple[list[np.ndarray], list | None]]
"""``segment(images, cameras, prompts) -> (view masks, per-view records or None)``: one call per round."""
PromptsFor = Callable[[pg.Camera, "np.ndarray | None", "np.ndarray | None"], list[Prompt]]
"""``prompts_for(camera, previous, cut_rays) -> prompts``: the previous ERP mask (coarse) and the rays of its cut pixels, both None in a first round."""


def _coarse(mask: np.ndarray, width: int = PREVIOUS_WIDTH) -> np.ndarray:
    """A uint8 copy of an ERP mask at most ``width`` wide."""
    if mask.shape[1] <= width:
        return mask.astype(np.uint8)
    return cv2.resize(mask.astype(np.uint8), (width, width // 2), interpolation=cv2.INTER_NEAREST)


def interior_point(mask: np.ndarray) -> np.ndarray | None:
    """Image coordinates ``(2,)`` of the mask pixel farthest from its border (None when empty)."""
    if not mask.any():
        return None
    dist = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    j, i = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return np.array([i + 0.5, j + 0.5], np.float32)


def seen_mask(previous: np.ndarray, camera: pg.Camera) -> np.ndarray:
    """``(h, w)`` bool: an ERP mask as ``camera``'s view sees it."""
    return np.asarray(pg.gaze(previous, camera, mode="nearest")) > 0


def carried_prompts(camera: pg.Camera, previous: np.ndarray | None, cut_rays: np.ndarray | None) -> list[Prompt]:
    """The previous round's mask as prompts in a new view: per connected part, its box and an interior point.

    A box side that the previous view's border cut (most cut pixels project
    onto it) is opened to the new view's edge, so the segmenter is not held
    to the part the old view saw.

    Args:
      camera: the new view.
      previous: ``(h, w)`` uint8 ERP mask of the previous round (any size), or None.
      cut_rays: ``(n, 3)`` world rays of the previous masks' pixels on their views' borders, or None.
    """
    if previous is None:
        return []
    seen = seen_mask(previous, camera)
    if not seen.any():
        return []
    cuts = np.zeros((0, 2))
    if cut_rays is not None and len(cut_rays):
        xy, _, in_view = camera.project(cut_rays)
        cuts = np.asarray(xy)[np.asarray(in_view)] + 0.5  # pixel centres -> image coordinates
    n, labels = cv2.connectedComponents(seen.astype(np.uint8), connectivity=8)
    prompts = []
    for k in range(1, n):
        part = labels == k
        if part.sum() < MIN_COMPONENT_PX:
            continue
        ys, xs = np.nonzero(part)
        box = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], np.float32)
        box = _open_cut_sides(box, cuts, camera.width, camera.height)
        prompts.append(Prompt(box=box, points=interior_point(part)[None]))
    return prompts


def _open_cut_sides(box: np.ndarray, cuts: np.ndarray, width: int, height: int, near: float = 3.0) -> np.ndarray:
    """The box with each side that holds most of the cut points (within ``near`` px, inside its span) moved to the view's edge."""
    if not len(cuts):
        return box
    x0, y0, x1, y1 = box
    inside = (cuts[:, 0] >= x0 - near) & (cuts[:, 0] <= x1 + near) & (cuts[:, 1] >= y0 - near) & (cuts[:, 1] <= y1 + near)
    c = cuts[inside]
    if not len(c):
        return box
    out = box.copy()
    for dim, value, edge, index in ((0, x0, 0.0, 0), (0, x1, float(width), 2), (1, y0, 0.0, 1), (1, y1, float(height), 3)):
        if np.mean(np.abs(c[:, dim] - value) <= near) > 0.5:
            out[index] = edge
    return out


def _run_round(
    source: PanoramaSource, region, cameras: list[pg.Camera], prompts_for: PromptsFor, segment: SegmentViews,
    previous: np.ndarray | None, cut_rays: np.ndarray | None, erp_mode: str, budget: int | None = None,
) -> tuple[FollowRound, np.ndarray] | None:
    """Prompt, gaze and segment every view of one round; returns the round and its merged full-resolution ERP mask.

    None (nothing gazed) when more than ``budget`` views got prompts.
    """
    h, w = source.shape
    prompts = [prompts_for(c, previous, cut_rays) for c in cameras]
    todo = [i for i, p in enumerate(prompts) if p]
    if budget is not None and len(todo) > budget:
        return None
    images: list[np.ndarray | None] = [None] * len(cameras)
    masks = [np.zeros((c.height, c.width), bool) for c in cameras]
    groundings: list | None = None
    if todo:
        stacked = pg.Camera.stack([cameras[i] for i in todo])
        gazed = np.array(pg.gaze(jnp.asarray(gaze_source(source, stacked)), stacked, mode="bilinear"))  # writable: torch backends wrap it
        found, records = segment(list(gazed), [cameras[i] for i in todo], [prompts[i] for i in todo])
        for k, i in enumerate(todo):
            images[i], masks[i] = gazed[k], np.asarray(found[k], bool)
        if records is not None:
            groundings = [None] * len(cameras)
            for k, i in enumerate(todo):
                groundings[i] = records[k]
    rnd = FollowRound(region, list(cameras), images, prompts, masks, groundings)
    return rnd, merge_views(rnd.masks, rnd.cameras, (h, w), erp_mode)


def merge_views(masks: Sequence[np.ndarray], cameras: Sequence[pg.Camera], erp_hw: tuple[int, int], erp_mode: str = "nearest", out: np.ndarray | None = None) -> np.ndarray:
    """OR the view masks' back-projections into one ``(H, W)`` bool ERP mask (into ``out`` when given)."""
    mask = np.zeros(erp_hw, bool) if out is None else out
    for m, cam in zip(masks, cameras, strict=True):
        if m.any():
            res = pg.backproject_window(m, cam, erp_hw, mode=erp_mode)  # tiled: compiles stay bounded
            values = np.asarray(res.values)
            res.window.paste(values, out=mask, where=values)
    return mask


def cut_sides(rnd: FollowRound, *, tolerance: int | None = None) -> dict[int, dict[str, np.ndarray]]:
    """The view sides that cut the object: view index -> {side: rays of the mask's pixels there}.

    A side counts when more than ``tolerance`` (default `border_tolerance`)
    of its mask pixels are not seen at least `COVER_MARGIN_PX` inside
    another view of the round (there the other view decides whether the
    object goes on).
    """
    out: dict[int, dict[str, np.ndarray]] = {}
    for i, (m, cam) in enumerate(zip(rnd.masks, rnd.cameras, strict=True)):
        if not m.any():
            continue
        tol = border_tolerance(cam) if tolerance is None else tolerance
        sides = {}
        for side, rays in pg.view_border_contact(m, cam, tolerance=tol).items():
            covered = np.zeros(len(rays), bool)
            for j, other in enumerate(rnd.cameras):
                if j == i:
                    continue
                xy, _, in_view = other.project(rays)
                xy = np.asarray(xy)
                inner = (xy[:, 0] >= COVER_MARGIN_PX) & (xy[:, 0] <= other.width - 1 - COVER_MARGIN_PX) & (xy[:, 1] >= COVER_MARGIN_PX) & (xy[:, 1] <= other.height - 1 - COVER_MARGIN_PX)
                covered |= np.asarray(in_view) & inner
            uncovered = rays[~covered]
            if len(uncovered) > tol:
                sides[side] = uncovered
        if sides:
            out[i] = sides
    return out


def _larger(a: pg.SphericalRegion, b: pg.SphericalRegion) -> bool:
    """True when ``a`` reaches past ``b`` in longitude width or latitude span."""
    return a.lon_width > b.lon_width + 1e-9 or a.lat_max - a.lat_min > b.lat_max - b.lat_min + 1e-9


def follow_object(
    source: PanoramaSource,
    first: FollowRound,
    first_mask: np.ndarray,
    *,
    frame: Callable[[pg.SphericalRegion, "int | None"], list[pg.Camera]],
    prompts_for: PromptsFor,
    segment: SegmentViews,
    max_rounds: int,
    regaze: Literal["touched", "all"] = "touched",
    extend: float = 1.0,
    tolerance: int | None = None,
    erp_mode: str = "nearest",
    min_growth: float = 0.002,
    max_views: int | None = None,
) -> tuple[np.ndarray, list[FollowRound]]:
    """Follow the object out of the views of ``first`` for up to ``max_rounds - 1`` more rounds.

    Args:
      source: the panorama.
      first: the round already segmented (its ``region`` may be None).
      first_mask: ``(H, W)`` bool, its merged ERP mask.
      frame: ``frame(region, budget)``: cameras for a region, at most ``budget``
        where it can (e.g. `panogeo.region_cameras` with ``max_views=budget``;
        ``budget`` is None without ``max_views``).
      prompts_for: the prompts of a new view (`PromptsFor`; e.g. `carried_prompts`).
      segment: segments one round's views (`SegmentViews`).
      max_rounds: rounds in all, ``first`` included.
      regaze: ``"touched"``: only the views that cut the object are framed
        again (pushed out past their cut sides by ``extend``; the others keep
        their masks); ``"all"``: the whole region grows to the masks' extent
        and every view is made again (the annotator).
      extend: see `panogeo.view_mask_region` (``regaze="touched"``).
      tolerance: see `cut_sides`.
      erp_mode: interpolation of the back-projection.
      min_growth: stop when a round adds less than this fraction of the mask.
      max_views: views grounded in all, ``first``'s included (None: no
        limit). A round gets the budget the rounds before it left; the
        following stops when none is left or the new framing needs more views
        than that (then no view of it is grounded). The cut views still count
        (the models ran on them) and their masks stay in the merge.

    Returns:
      ``(mask, rounds)``: the merged ``(H, W)`` bool ERP mask and every round,
      ``first`` included; each round's ``touched``, ``mask_before`` /
      ``mask_after`` and ``stop`` are filled in.
    """
    h, w = source.shape
    rounds = [first]
    first.mask_after = _coarse(first_mask) > 0
    mask = first_mask
    while True:
        last = rounds[-1]
        cuts = cut_sides(last, tolerance=tolerance)
        last.touched = {i: tuple(s) for i, s in cuts.items()}
        if not cuts:
            last.stop = last.stop or "no view cuts the object"
            break
        if len(rounds) >= max_rounds:
            last.stop = f"round limit ({max_rounds - 1} follow round(s))"
            break
        follow = [i for i in range(len(last.cameras)) if regaze == "all" or i in cuts]
        tol = lambda cam: border_tolerance(cam) if tolerance is None else tolerance  # noqa: E731
        push = extend if regaze == "touched" else 0.0
        parts = [pg.view_mask_region(last.masks[i], last.cameras[i], extend=push if i in cuts else 0.0, tolerance=tol(last.cameras[i])) for i in follow]
        parts = [p for p in parts if p is not None] + ([last.region] if regaze == "all" else [])
        region = pg.union_regions(parts)
        if regaze == "all" and not _larger(region, last.region):
            last.stop = "the region does not grow"
            break
        followed = merge_views([last.masks[i] for i in follow], [last.cameras[i] for i in follow], (h, w), erp_mode) if regaze == "touched" else mask
        budget = None if max_views is None else max_views - sum(grounded_views(r) for r in rounds)
        if budget is not None and budget < 1:
            last.stop = f"view budget spent ({max_views} views)"
            break
        rays = np.concatenate([r for s in cuts.values() for r in s.values()])
        ran = _run_round(source, region, frame(region, budget), prompts_for, segment, _coarse(followed), rays, erp_mode, budget)
        if ran is None:
            last.stop = f"the new framing needs more views than the {budget} left of the budget ({max_views})"
            break
        rnd, new = ran
        if not any(rnd.prompts):
            last.stop = "no new view sees the object"
            break
        rnd.mask_before = _coarse(mask) > 0
        rounds.append(rnd)
        if regaze == "all":  # the annotator: the new views hold the whole grown region
            mask = new
        else:  # the pipeline: what the cut views saw stays; the new views add what lies beyond
            grew = int((new & ~mask).sum())
            mask = mask | new
        rnd.mask_after = _coarse(mask) > 0
        if regaze == "touched" and grew <= min_growth * max(1, int(mask.sum())):
            rnd.touched = {i: tuple(s) for i, s in cut_sides(rnd, tolerance=tolerance).items()}
            rnd.stop = "the mask no longer grows: the object ends there"
            break
    return mask, rounds


# --- The annotator: prompts on the ERP ---------------------------------------------------------


@dataclasses.dataclass
class SphereSegmentation:
    """The result of `segment_on_sphere`.

    Attributes:
      mask: ``(H, W)`` bool on the full-resolution panorama.
      cameras: the views of the last round (single cameras).
      view_prompts: the prompt each view got (None for a view left out), view image coordinates.
      rounds: how many times the views were made.
      history: every round (`FollowRound`).
    """

    mask: np.ndarray
    cameras: list[pg.Camera]
    view_prompts: list[Prompt | None]
    rounds: int
    history: list[FollowRound] = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-friendly summary (no pixels)."""
        return dict(
            rounds=self.rounds,
            mask_pixels=int(self.mask.sum()),
            views=[dict(camera=c.to_dict(), prompt=None if p is None else p.to_dict()) for c, p in zip(self.cameras, self.view_prompts, strict=True)],
        )


def _lonlat(xy: np.ndarray, erp_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``(lon, lat)`` of ERP image coordinates ``(n, 2)`` (``x`` wrapped at the seam)."""
    c = to_pixel_centers(xy)
    lon, lat = pg.pixel_to_lonlat(c[:, 0], c[:, 1], erp_hw)
    return np.asarray(pg.wrap_lon(lon), np.float64), np.asarray(lat, np.float64)


def _box_samples(box: np.ndarray, n: int = 33) -> np.ndarray:
    """``(n * n, 2)`` ERP image coordinates spread over a box, its edges included."""
    xs = np.linspace(box[0], box[2], n)
    ys = np.linspace(box[1], box[3], n)
    return np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)


def prompt_region(prompt: Prompt, erp_hw: tuple[int, int]) -> pg.SphericalRegion | None:
    """The smallest spherical region holding the box and the positive points (None if there are neither)."""
    h, w = erp_hw
    px = math.pi / h  # one ERP pixel in radians
    parts = []
    pos = prompt.points[prompt.labels > 0]
    if len(pos):
        lon, lat = _lonlat(pos, erp_hw)
        for lo, la in zip(lon, lat, strict=True):
            parts.append(pg.SphericalRegion(lo - px / 2, px, max(-math.pi / 2, la - px / 2), min(math.pi / 2, la + px / 2)))
    if prompt.box is not None:
        b = prompt.box
        (lon0,), (lat_top,) = _lonlat(np.array([[b[0], b[1]]]), erp_hw)
        (_,), (lat_bottom,) = _lonlat(np.array([[b[0], b[3]]]), erp_hw)
        width = max((b[2] - b[0]) * 2 * math.pi / w, px)
        top, bottom = max(lat_top, lat_bottom), min(lat_top, lat_bottom)
        parts.append(pg.SphericalRegion(lon0, min(width, 2 * math.pi), bottom, max(top, bottom + px)))
    return pg.union_regions(parts) if parts else None


def square_cameras(region: pg.SphericalRegion, *, size: int, margin: float, context: float, max_fov: float) -> list[pg.Camera]:
    """``region_cameras`` made square (the segmenters resize to squares; one view shape compiles once)."""
    cams = pg.region_cameras(region, margin=margin, size=size, max_fov=max_fov, min_fov=min(context, max_fov))
    fov = float(min(max(np.max(np.asarray(cams.fov_x)), np.max(np.asarray(cams.fov_y))), max_fov))
    yaw, pitch = np.asarray(cams.yaw).reshape(-1), np.asarray(cams.pitch).reshape(-1)
    return [pg.Camera.from_radians(float(y), float(p), 0.0, fov, fov, width=size, height=size) for y, p in zip(yaw, pitch, strict=True)]


def _project(cam: pg.Camera, xy: np.ndarray, erp_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """View image coordinates ``(n, 2)`` of ERP image coordinates, and whether each lies in the view."""
    if not len(xy):
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    c = to_pixel_centers(xy)
    d = pg.pixel_to_vec(c[:, 0], c[:, 1], erp_hw)
    v, _, in_view = cam.project(d)
    return np.asarray(v, np.float32) + 0.5, np.asarray(in_view)  # panogeo's pixel centres -> image coordinates


def _annotator_prompt(cam: pg.Camera, prompt: Prompt, erp_hw, previous: np.ndarray | None) -> Prompt | None:
    """The annotator's prompt in one view: its visible points and the visible part of the box, or a point from the previous mask."""
    xy, inside = _project(cam, prompt.points, erp_hw)
    points, labels = xy[inside], prompt.labels[inside]
    box = None
    if prompt.box is not None:
        bxy, binside = _project(cam, _box_samples(prompt.box), erp_hw)
        if binside.any():
            lo, hi = bxy[binside].min(0), bxy[binside].max(0)
            box = np.clip(np.array([lo[0], lo[1], hi[0], hi[1]], np.float32), 0, [cam.width, cam.height, cam.width, cam.height])
    if box is None and not (labels > 0).any():
        if previous is None:
            return None
        p = interior_point(seen_mask(previous, cam))
        if p is None:
            return None
        points, labels = np.concatenate([points, p[None]]), np.concatenate([labels, [1]])
    return Prompt(box, points, labels)


def segment_on_sphere(
    source: PanoramaSource,
    prompt: Prompt,
    segmenter: Segmenter,
    *,
    view_size: int = 1024,
    context_deg: float = 60.0,
    margin_deg: float = 10.0,
    max_fov_deg: float = 120.0,
    max_rounds: int = 4,
    multimask: str = "auto",
) -> SphereSegmentation:
    """Segment the object annotator prompts mark, in gaze views, back onto the full-resolution ERP.

    The prompts span a spherical region; `square_cameras` frames it
    with a margin (at least ``context_deg`` wide, so one click sees its
    surroundings); the segmenter runs in each view with the prompts projected
    into it. When a mask reaches a view's border, the region grows to the
    masks' extent and the views are made again (`follow_object` with
    ``regaze="all"``); views that hold none of the prompts get an interior
    point of the previous mask.

    Args:
      source: the panorama (decoded as finely as the views need).
      prompt: points (label 1 inside, 0 outside) and an optional box, in ERP image coordinates.
      segmenter: a SAM-like `Segmenter`.
      view_size: side of the square views (px).
      context_deg: the narrowest view (degrees): a click sees this much around it.
      margin_deg: added around the prompts' region (degrees).
      max_fov_deg: the widest single view; larger regions get several views.
      max_rounds: how often the views may be made (the first time included).
      multimask: the segmenter's multimask policy.

    Returns:
      A `SphereSegmentation`; an empty mask when the prompt has no box and no positive point.
    """
    h, w = source.shape
    region = prompt_region(prompt, (h, w))
    if region is None:
        return SphereSegmentation(np.zeros((h, w), bool), [], [], 0)
    context = math.radians(context_deg) if prompt.box is None else 0.0

    def frame(r: pg.SphericalRegion, _budget: int | None) -> list[pg.Camera]:  # no budget: each round replaces the last
        return square_cameras(r, size=view_size, margin=math.radians(margin_deg), context=context, max_fov=math.radians(max_fov_deg))

    def prompts_for(cam, previous, _cuts) -> list[Prompt]:
        p = _annotator_prompt(cam, prompt, (h, w), previous)
        return [] if p is None else [p]

    def segment(images, _cams, prompts):
        return [m[0] for m in segment_views(segmenter, images, prompts, multimask)], None

    first, mask = _run_round(source, region, frame(region, None), prompts_for, segment, None, None, "nearest")
    if not any(first.prompts):
        return SphereSegmentation(np.zeros((h, w), bool), first.cameras, [None] * len(first.cameras), 1, [first])
    mask, history = follow_object(source, first, mask, frame=frame, prompts_for=prompts_for, segment=segment, max_rounds=max_rounds, regaze="all", tolerance=0)
    last = history[-1]
    return SphereSegmentation(mask, last.cameras, [p[0] if p else None for p in last.prompts], len(history), history)
