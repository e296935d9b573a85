"""The PAP pipeline: routing -> adaptive gaze -> grounding -> back-projection."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import panogeo as pg

from .backends.base import Detector, Segmenter, ViewAware, VLM
from .config import PapConfig, get_preset
from .failures import Failure, FailureKind
from .gazing import GazePlan, plan_gaze
from .grounding import Grounding, ground_views
from .imaging import PanoramaSource, as_source, resize
from .routing import RoutingResult, route

GAZE_DETAIL = 1.25  # ERP samples per view pixel at the view centre (above 1: edges stay sharp too)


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
      routing, gaze, views: every stage's output.
      timings: seconds per stage.
      failure: why the mask is empty (a backend error first, else the first
        stage failure); None whenever the mask is not empty.
      errors: every backend error met, even when the mask is not empty (an
        evaluation treats such a prediction as errored, not as a result).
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
            views=[
                dict(
                    camera=None if v.camera is None else v.camera.to_dict(),
                    erp_window=None if v.window is None else v.window.to_dict(),
                    size=[int(v.image.shape[1]), int(v.image.shape[0])],
                    grounding=v.grounding.to_dict(),
                )
                for v in self.views
            ],
            mask_pixels=int(self.mask.sum()),
            mask_pixel_fraction=float(self.mask.mean()),
            timings={k: round(t, 4) for k, t in self.timings.items()},
            failure=None if self.failure is None else self.failure.to_dict(),
            errors=[e.to_dict() for e in self.errors],
        )


def _announcer(detector, segmenter, sources: list[tuple], erp_hw: tuple[int, int]):
    """An ``announce(i, crop)`` for :func:`ground_views` when a backend is view-aware (oracles), else None.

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


def gaze_source(src: PanoramaSource, cameras: pg.Camera) -> np.ndarray:
    """The coarsest decode whose angular resolution matches the views' centres (ERP px/radian >= focal)."""
    return src.at_width(pg.view_erp_width(cameras, detail=GAZE_DETAIL))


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
      image: path, ``(H, W, 3)`` uint8 RGB panorama (2:1) or a :class:`PanoramaSource`.
      task: the question, e.g. "I want to sit down".
      config: a :class:`PapConfig` (default: the ``paper`` preset).
      vlm, detector, segmenter: backends (see :mod:`pap_agent.backends`).

    Returns:
      A :class:`Prediction`; stage failures and backend errors are recorded in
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
    if routing.failure is None:
        if plan.cameras is not None:
            source = src.full() if config.gaze_source == "full" else gaze_source(src, plan.cameras)
            images = np.asarray(pg.gaze(jnp.asarray(source), plan.cameras, mode="bilinear"))
            timings["gaze"] = time.perf_counter() - t
            t = time.perf_counter()
            n = plan.cameras.batch_shape[0]
            cams = [plan.cameras[i] for i in range(n)]
            announce = _announcer(detector, segmenter, [(c, None, images[i].shape[:2]) for i, c in enumerate(cams)], (h, w))
            found = ground_views(list(images), routing.object_name, routing.object_part, detector, segmenter, config, announce=announce)
            views = [ViewResult(images[i], cams[i], None, found[i]) for i in range(n)]
            timings["grounding"] = time.perf_counter() - t
            t = time.perf_counter()
            for v in views:
                if v.grounding.mask.any():
                    res = pg.backproject_window(v.grounding.mask, v.camera, (h, w), mode=config.erp_mode)
                    res.window.paste(res.values, out=mask, where=res.values)
            timings["backprojection"] = time.perf_counter() - t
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
    failure, errors = _final_failure(routing, views, mask)
    return Prediction(mask, task, config, routing, plan, views, timings, failure, errors)


def save_prediction(pred: Prediction, image, out_dir) -> dict[str, Path]:
    """Write mask.png, overlay.png, trace.json and trace.png into ``out_dir``; returns the paths."""
    from .trace import write_outputs

    return write_outputs(pred, image, Path(out_dir))
