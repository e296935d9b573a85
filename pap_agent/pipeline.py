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
from .gazing import GazePlan, plan_gaze
from .grounding import Grounding, ground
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
      failure: the first stage failure, or None.
    """

    mask: np.ndarray
    task: str
    config: PapConfig
    routing: RoutingResult
    gaze: GazePlan
    views: list[ViewResult]
    timings: dict[str, float]
    failure: str | None

    @property
    def object_name(self) -> str:
        """The object the VLM named (empty when routing failed)."""
        return self.routing.object_name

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
            failure=self.failure,
        )


def _ground_erp_window(src: PanoramaSource, region, size, routing, detector, segmenter, config) -> tuple[ViewResult, np.ndarray]:
    """Ground on a region's ERP pixel crop (no reprojection); the mask comes back at full resolution."""
    erp = src.at_width(pg.region_erp_width(region, pixels=size))
    crop = pg.region_window(region, erp.shape[:2]).crop(erp)
    ch, cw = crop.shape[:2]
    scale = size / max(ch, cw)
    img = resize(crop, max(2, round(cw * scale)), max(2, round(ch * scale)))
    window = pg.region_window(region, src.shape)
    _tell_view(detector, segmenter, None, window, img.shape[:2], src.shape)
    g = ground(img, routing.object_name, routing.object_part, detector, segmenter, config)
    return ViewResult(img, None, window, g), resize(g.mask, window.width, window.height)


def _tell_view(detector, segmenter, camera, window, image_hw, erp_hw) -> None:
    """Tell view-aware backends (oracles) where the next image comes from."""
    for b in {id(detector): detector, id(segmenter): segmenter}.values():
        if isinstance(b, ViewAware):
            b.on_view(camera, window, image_hw, erp_hw)


def gaze_source(src: PanoramaSource, cameras: pg.Camera) -> np.ndarray:
    """The coarsest decode whose angular resolution matches the views' centres (ERP px/radian >= focal)."""
    return src.at_width(pg.view_erp_width(cameras, detail=GAZE_DETAIL))


def predict(image, task: str, config: PapConfig | None = None, *, vlm: VLM, detector: Detector, segmenter: Segmenter) -> Prediction:
    """Predict the affordance mask of ``task`` in an ERP panorama.

    Args:
      image: path, ``(H, W, 3)`` uint8 RGB panorama (2:1) or a :class:`PanoramaSource`.
      task: the question, e.g. "I want to sit down".
      config: a :class:`PapConfig` (default: the ``paper`` preset).
      vlm, detector, segmenter: backends (see :mod:`pap_agent.backends`).

    Returns:
      A :class:`Prediction`; stage failures are recorded in it, not raised.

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
            images = np.asarray(pg.gaze(jnp.asarray(gaze_source(src, plan.cameras)), plan.cameras, mode="bilinear"))
            timings["gaze"] = time.perf_counter() - t
            t = time.perf_counter()
            for i in range(plan.cameras.batch_shape[0]):
                cam = plan.cameras[i]
                _tell_view(detector, segmenter, cam, None, images[i].shape[:2], (h, w))
                views.append(ViewResult(images[i], cam, None, ground(images[i], routing.object_name, routing.object_part, detector, segmenter, config)))
            timings["grounding"] = time.perf_counter() - t
            t = time.perf_counter()
            for v in views:
                if v.grounding.mask.any():
                    res = pg.backproject_window(v.grounding.mask, v.camera, (h, w), mode=config.erp_mode)
                    res.window.paste(res.values, out=mask, where=res.values)
            timings["backprojection"] = time.perf_counter() - t
        else:
            region = plan.region or pg.SphericalRegion.full_sphere()
            size = config.view_size if plan.region is not None else config.route_width
            view, crop_mask = _ground_erp_window(src, region, size, routing, detector, segmenter, config)
            views.append(view)
            view.window.paste(crop_mask, out=mask, where=crop_mask)
            timings["grounding"] = time.perf_counter() - t
    failure = routing.failure or next((v.grounding.failure for v in views if v.grounding.failure and not v.grounding.mask.any()), None)
    return Prediction(mask, task, config, routing, plan, views, timings, failure)


def save_prediction(pred: Prediction, image, out_dir) -> dict[str, Path]:
    """Write mask.png, overlay.png, trace.json and trace.png into ``out_dir``; returns the paths."""
    from .trace import write_outputs

    return write_outputs(pred, image, Path(out_dir))
