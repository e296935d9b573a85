"""The PAP pipeline: routing -> adaptive gaze -> grounding -> back-projection."""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
import panogeo as pg

from .backends.base import Detections, Detector, Prompt, Segmenter, ViewAware, VLM, segment_views_scored
from .config import PapConfig, get_preset
from .failures import Failure, FailureKind, backend_failure
from .gazing import GazePlan, plan_gaze
from .grounding import Grounding, ground_views
from .imaging import PanoramaSource, as_source, resize
from .routing import RoutingResult, route
from .sphere_segmentation import FollowRound, carried_prompts, follow_object, gaze_source, merge_views



@dataclasses.dataclass
class ViewResult:
    """One gaze view (or ERP-crop image) and what grounding found in it."""

    image: np.ndarray
    camera: pg.Camera | None  # None for an ERP crop
    window: pg.ErpWindow | None  # the ERP crop's window when camera is None
    grounding: Grounding


@dataclasses.dataclass
class Prediction:
    """The result of one query.

    Attributes:
      mask: ``(H, W)`` bool mask on the full-resolution panorama.
      task: the question.
      routing: the routing stage's output.
      gaze: the gaze stage's output (the views' plan).
      views: the grounding stage's output, one per view.
      timings: seconds per stage.
      failure: why the mask is empty (a backend error first, else the first
        stage failure); None whenever the mask is not empty.
      errors: every backend error met, even when the mask is not empty (an
        evaluation treats such a prediction as errored, not as a result).
      follow: the rounds of ``follow_mask`` (the first is the gaze views
        above; each later one holds the re-framed views, their
        `ViewResult` in ``groundings``); empty when it did not run.
    """

    mask: np.ndarray
    task: str
    config: PapConfig
    routing: RoutingResult
    gaze: GazePlan
    views: list[ViewResult]
    timings: dict[str, float]
    failure: Failure | None
    errors: tuple[Failure, ...] = ()
    follow: list[FollowRound] = dataclasses.field(default_factory=list)

    @property
    def follow_views(self) -> list[ViewResult]:
        """The views the follow rounds added (their groundings), in order."""
        return [v for r in self.follow[1:] for v in (r.groundings or []) if v is not None]

    @property
    def view_count(self) -> int:
        """Images grounded for this query: the gaze views (or ERP images) and every follow view."""
        return len(self.views) + len(self.follow_views)

    @property
    def errored(self) -> bool:
        """True when any backend error happened (the mask may be incomplete)."""
        return bool(self.errors)

    @property
    def object_name(self) -> str:
        """The object the VLM named (empty when routing failed)."""
        return self.routing.object_name

    @property
    def cells(self) -> tuple[int, ...]:
        """The grid cells routing chose."""
        return tuple(self.routing.cells)

    def trace(self) -> dict:
        """Everything that happened, JSON-friendly (no pixel data)."""
        return dict(
            task=self.task,
            config=self.config.to_dict(),
            erp_size=[int(self.mask.shape[1]), int(self.mask.shape[0])],
            routing=self.routing.to_dict(),
            gaze=self.gaze.to_dict(),
            views=[_view_dict(v) for v in self.views],
            follow=[_round_dict(r, k) for k, r in enumerate(self.follow)],
            view_count=self.view_count,
            mask_pixels=int(self.mask.sum()),
            mask_pixel_fraction=float(self.mask.mean()),
            timings={k: round(t, 4) for k, t in self.timings.items()},
            failure=None if self.failure is None else self.failure.to_dict(),
            errors=[e.to_dict() for e in self.errors],
        )


def _view_dict(v: ViewResult) -> dict:
    return dict(
        camera=None if v.camera is None else v.camera.to_dict(),
        erp_window=None if v.window is None else v.window.to_dict(),
        size=[int(v.image.shape[1]), int(v.image.shape[0])],
        grounding=v.grounding.to_dict(),
    )


def _round_dict(r: FollowRound, k: int) -> dict:
    """A follow round for trace.json: round 0 is the gaze views (listed under ``views``), later rounds carry their own."""
    d = r.to_dict()
    d["round"] = k
    if k:
        d["views"] = [dict(vd, grounding=None if v is None else v.grounding.to_dict()) for vd, v in zip(d["views"], r.groundings or [None] * len(r.cameras), strict=True)]
    else:
        d.pop("views")
    return d


def _announcer(detector, segmenter, sources: list[tuple], erp_hw: tuple[int, int]):
    """An ``announce(i, crop)`` for `ground_views` when a backend is view-aware (oracles), else None.

    ``sources[i]`` is ``(camera, window, image_hw)`` of image ``i``.
    """
    aware = [b for b in {id(detector): detector, id(segmenter): segmenter}.values() if isinstance(b, ViewAware)]
    if not aware:
        return None

    def announce(i: int, crop) -> None:
        camera, window, image_hw = sources[i]
        for b in aware:
            b.on_view(camera, window, image_hw, erp_hw, crop=crop)

    return announce


def _ground_erp_window(src: PanoramaSource, region, size, routing, detector, segmenter, config) -> tuple[ViewResult, np.ndarray]:
    """Ground on a region's ERP pixel crop (no reprojection); the mask comes back at the window's full resolution."""
    erp = src.at_width(pg.region_erp_width(region, pixels=size))
    crop = pg.region_window(region, erp.shape[:2]).crop(erp)
    ch, cw = crop.shape[:2]
    scale = size / max(ch, cw)
    img = resize(crop, max(2, round(cw * scale)), max(2, round(ch * scale)))
    window = pg.region_window(region, src.shape)
    announce = _announcer(detector, segmenter, [(None, window, img.shape[:2])], src.shape)
    (g,) = ground_views([img], routing.object_name, routing.object_part, detector, segmenter, config, announce=announce)
    return ViewResult(img, None, window, g), resize(g.mask, window.width, window.height)


def _ground_routing_image(routing: RoutingResult, erp_hw: tuple[int, int], detector, segmenter, config) -> ViewResult:
    """Ground on the first routing image (the whole panorama at routing size), as the authors do for several cells."""
    img = routing.first_image
    window = pg.ErpWindow(0, 0, erp_hw[0], erp_hw[1], erp_hw)
    announce = _announcer(detector, segmenter, [(None, window, img.shape[:2])], erp_hw)
    (g,) = ground_views([img], routing.object_name, routing.object_part, detector, segmenter, config, query=routing.erp_query, announce=announce)
    return ViewResult(img, None, window, g)


VIEW_CAP = pg.framing.DEFAULT_MAX_VIEWS
"""Views grounded per query at most with ``follow_mask`` (gaze views and follow views together): the cap of one gaze."""


def _follow(src: PanoramaSource, views: list[ViewResult], mask: np.ndarray, plan: GazePlan, routing: RoutingResult, detector, segmenter, config: PapConfig) -> tuple[np.ndarray, list[FollowRound]]:
    """``follow_mask``: re-gaze the views whose mask their border cuts (`follow_object`).

    The gaze's view cap (`panogeo.framing.DEFAULT_MAX_VIEWS`) bounds the
    views grounded per query in all: the follow rounds share what the gaze
    views left, and stop when it is spent.
    """
    h, w = src.shape
    name = routing.object_name

    def frame(region: pg.SphericalRegion, budget: int | None) -> list[pg.Camera]:
        cams = pg.region_cameras(
            region, margin=math.radians(config.margin_deg), size=config.view_size, max_fov=math.radians(config.max_fov_deg), max_views=budget, convention=config.fov_convention
        )
        return [cams[i] for i in range(cams.batch_shape[0])]

    def segment(images: list[np.ndarray], cams: list[pg.Camera], prompts: list[list[Prompt]]):
        announce = _announcer(detector, segmenter, [(c, None, im.shape[:2]) for c, im in zip(cams, images, strict=True)], (h, w))
        if config.follow_prompts == "detector":
            found = ground_views(images, name, routing.object_part, detector, segmenter, config, announce=announce)
        else:
            found = _segment_carried(images, prompts, name, segmenter, config, announce)
        results = [ViewResult(im, c, None, g) for im, c, g in zip(images, cams, found, strict=True)]
        return [g.mask for g in found], results

    first = FollowRound(plan.region, [v.camera for v in views], [v.image for v in views], [v.grounding.prompts for v in views], [v.grounding.mask for v in views], list(views))
    return follow_object(src, first, mask, frame=frame, prompts_for=carried_prompts, segment=segment, max_rounds=config.follow_mask + 1, regaze="touched", erp_mode=config.erp_mode, max_views=VIEW_CAP)


def _segment_carried(images: list[np.ndarray], prompts: list[list[Prompt]], name: str, segmenter, config: PapConfig, announce) -> list[Grounding]:
    """The segmenter on each view with the prompts carried from the cut mask (no detector); failures recorded."""
    t0 = time.perf_counter()
    try:
        if announce is None:
            found = segment_views_scored(segmenter, images, prompts, config.multimask)
        else:
            found = []
            for i in range(len(images)):
                announce(i, None)
                found += segment_views_scored(segmenter, [images[i]], [prompts[i]], config.multimask)
        masks, scores, failure = [m.any(axis=0) for m, _ in found], [sc for _, sc in found], [None] * len(images)
    except Exception as e:  # a backend error is recorded for every view of the round
        masks, scores, failure = [np.zeros(im.shape[:2], bool) for im in images], [None] * len(images), [backend_failure("segmentation", e)] * len(images)
    seconds = (time.perf_counter() - t0) / max(1, len(images))
    out = []
    for m, ps, f, sc in zip(masks, prompts, failure, scores, strict=True):
        carried = Detections(boxes=[p.box for p in ps if p.box is not None], points=np.concatenate([p.points for p in ps]) if ps else np.zeros((0, 2)), query=f"{name} (carried from the cut mask)")
        if f is None and not m.any():
            f = Failure(FailureKind.EMPTY_MASK, "segmentation", f"the segmenter returned empty masks for {len(ps)} carried prompt(s)")
        out.append(Grounding(m, carried, carried, ps, None, [], f, seconds, sc))
    return out


def _final_failure(routing: RoutingResult, views: list[ViewResult], mask: np.ndarray) -> tuple[Failure | None, tuple[Failure, ...]]:
    """``(failure, errors)``: the failure only when the mask is empty; every backend error seen."""
    stage_failures = [routing.failure] + [v.grounding.failure for v in views]
    errors = tuple(f for f in stage_failures if f is not None and f.is_error)
    if mask.any():
        return None, errors
    if errors:
        return errors[0], errors
    return next((f for f in stage_failures if f is not None), Failure(FailureKind.EMPTY_MASK, "backprojection", "the views' masks left nothing on the panorama")), errors


def predict(image, task: str, config: PapConfig | None = None, *, vlm: VLM, detector: Detector, segmenter: Segmenter) -> Prediction:
    """Predict the affordance mask of ``task`` in an ERP panorama.

    Args:
      image: path, ``(H, W, 3)`` uint8 RGB panorama (2:1) or a `PanoramaSource`.
      task: the question, e.g. "I want to sit down".
      config: a `PapConfig` (default: the ``paper`` preset).
      vlm: the VLM backend (see `pap_agent.backends`).
      detector: the detector backend.
      segmenter: the segmenter backend.

    Returns:
      A `Prediction`; stage failures and backend errors are recorded in
      it, not raised. ``failure`` is set only when the final mask is empty.

    Raises:
      ValueError: unreadable or non-2:1 image, empty task.
    """
    if not isinstance(task, str) or not task.strip():
        raise ValueError("task must be a non-empty string")
    config = config or get_preset("paper")
    timings: dict[str, float] = {}
    t = time.perf_counter()
    src = as_source(image)
    h, w = src.shape
    timings["load"] = time.perf_counter() - t

    t = time.perf_counter()
    routing = route(src, task, vlm, config)
    timings["routing"] = time.perf_counter() - t

    t = time.perf_counter()
    plan = plan_gaze(routing, config)
    mask = np.zeros((h, w), bool)
    views: list[ViewResult] = []
    follow: list[FollowRound] = []
    if routing.failure is None:
        if plan.cameras is not None:
            source = src.full() if config.gaze_source == "full" else gaze_source(src, plan.cameras)
            images = np.array(pg.gaze(np.asarray(source), plan.cameras, mode="bilinear"))  # a writable host copy: torch backends wrap it
            timings["gaze"] = time.perf_counter() - t
            t = time.perf_counter()
            n = plan.cameras.batch_shape[0]
            cams = [plan.cameras[i] for i in range(n)]
            announce = _announcer(detector, segmenter, [(c, None, images[i].shape[:2]) for i, c in enumerate(cams)], (h, w))
            found = ground_views(list(images), routing.object_name, routing.object_part, detector, segmenter, config, announce=announce)
            views = [ViewResult(images[i], cams[i], None, found[i]) for i in range(n)]
            timings["grounding"] = time.perf_counter() - t
            t = time.perf_counter()
            merge_views([v.grounding.mask for v in views], cams, (h, w), config.erp_mode, out=mask)
            timings["backprojection"] = time.perf_counter() - t
            if config.follow_mask and mask.any():
                t = time.perf_counter()
                mask, follow = _follow(src, views, mask, plan, routing, detector, segmenter, config)
                timings["follow"] = time.perf_counter() - t
        elif plan.region is not None:
            view, crop_mask = _ground_erp_window(src, plan.region, config.view_size, routing, detector, segmenter, config)
            views.append(view)
            view.window.paste(crop_mask, out=mask, where=crop_mask)
            timings["grounding"] = time.perf_counter() - t
        else:  # several cells under multi_cell="erp", or an unusable answer under on_routing_failure="erp"
            view = _ground_routing_image(routing, (h, w), detector, segmenter, config)
            views.append(view)
            mask = resize(view.grounding.mask, w, h)  # nearest, as the authors' metric resizes
            timings["grounding"] = time.perf_counter() - t
    failure, errors = _final_failure(routing, views + [v for r in follow[1:] for v in (r.groundings or []) if v is not None], mask)
    return Prediction(mask, task, config, routing, plan, views, timings, failure, errors, follow)


def save_prediction(pred: Prediction, image, out_dir) -> dict[str, Path]:
    """Write mask.png, overlay.png, trace.json and trace.png into ``out_dir``; returns the paths."""
    from .trace import write_outputs

    return write_outputs(pred, image, Path(out_dir))
