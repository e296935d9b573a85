"""Interactive segmentation on the sphere: annotator prompts on the ERP, SAM in an undistorted gaze view.

What the pipeline does after routing, driven by clicks instead of a VLM: the
prompts (points and a box, in ERP image coordinates) span a spherical region;
:func:`panogeo.region_cameras` frames it with a margin (at least
``context_deg`` wide, so one click sees its surroundings); the segmenter runs
in that view with the prompts projected into it; the view mask is
back-projected onto the ERP. An object across the seam, at a pole or larger
than one view therefore stays one object. When the mask reaches a view's
border the object goes on outside it: the region grows to the mask's extent
and the views are made again (up to ``max_rounds``); views that hold none of
the annotator's points are prompted with an interior point of the previous
mask.

Coordinates: ERP image coordinates (pixel corners on integers, as every
prompt in :mod:`pap_agent.backends.base`); ``x`` may run past ``W`` for a box
dragged across the seam.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import jax.numpy as jnp
import numpy as np
import panogeo as pg

from ...backends.base import Prompt, Segmenter, segment_views, to_pixel_centers
from ...imaging import PanoramaSource
from ...pipeline import gaze_source



@dataclasses.dataclass
class SphereSegmentation:
    """The result of :func:`segment_on_sphere`.

    Attributes:
      mask: ``(H, W)`` bool on the full-resolution panorama.
      cameras: the views of the last round (single cameras).
      view_prompts: the prompt each view got (None for a view left out), view image coordinates.
      rounds: how many times the views were made.
    """

    mask: np.ndarray
    cameras: list[pg.Camera]
    view_prompts: list[Prompt | None]
    rounds: int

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


def _box_samples(box: np.ndarray, erp_hw: tuple[int, int], n: int = 33) -> np.ndarray:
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


def _square_cameras(region: pg.SphericalRegion, *, size: int, margin: float, context: float, max_fov: float) -> list[pg.Camera]:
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


def _interior_point(mask: np.ndarray) -> np.ndarray | None:
    """Image coordinates of the mask pixel farthest from its border (None when empty)."""
    if not mask.any():
        return None
    dist = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    j, i = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return np.array([i + 0.5, j + 0.5], np.float32)


def _view_prompt(cam: pg.Camera, prompt: Prompt, erp_hw, previous: np.ndarray | None) -> Prompt | None:
    """The prompt in one view: its visible points and the visible part of the box, or a point from the previous mask."""
    xy, inside = _project(cam, prompt.points, erp_hw)
    points, labels = xy[inside], prompt.labels[inside]
    box = None
    if prompt.box is not None:
        bxy, binside = _project(cam, _box_samples(prompt.box, erp_hw), erp_hw)
        if binside.any():
            lo, hi = bxy[binside].min(0), bxy[binside].max(0)
            box = np.clip(np.array([lo[0], lo[1], hi[0], hi[1]], np.float32), 0, [cam.width, cam.height, cam.width, cam.height])
    if box is None and not (labels > 0).any():
        if previous is None:
            return None
        seen = np.asarray(pg.gaze(previous, cam, mode="nearest")) > 0
        p = _interior_point(seen)
        if p is None:
            return None
        points, labels = np.concatenate([points, p[None]]), np.concatenate([labels, [1]])
    return Prompt(box, points, labels)


def _touches_border(mask: np.ndarray) -> bool:
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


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
    """Segment the object the prompt marks, in gaze views, back onto the full-resolution ERP.

    Args:
      source: the panorama (decoded as finely as the views need).
      prompt: points (label 1 inside, 0 outside) and an optional box, in ERP image coordinates.
      segmenter: a SAM-like :class:`~pap_agent.backends.base.Segmenter`.
      view_size: side of the square views (px).
      context_deg: the narrowest view (degrees): a click sees this much around it.
      margin_deg: added around the prompts' region (degrees).
      max_fov_deg: the widest single view; larger regions get several views.
      max_rounds: how often the views may grow to follow a mask that reaches their border.
      multimask: the segmenter's multimask policy.

    Returns:
      A :class:`SphereSegmentation`; an empty mask when the prompt has no box and no positive point.
    """
    h, w = source.shape
    region = prompt_region(prompt, (h, w))
    if region is None:
        return SphereSegmentation(np.zeros((h, w), bool), [], [], 0)
    context = math.radians(context_deg) if prompt.box is None else 0.0
    mask, previous = np.zeros((h, w), bool), None
    cams: list[pg.Camera] = []
    prompts: list[Prompt | None] = []
    rounds = 0
    for rounds in range(1, max_rounds + 1):
        cams = _square_cameras(region, size=view_size, margin=math.radians(margin_deg), context=context, max_fov=math.radians(max_fov_deg))
        prompts = [_view_prompt(c, prompt, (h, w), previous) for c in cams]
        todo = [i for i, p in enumerate(prompts) if p is not None]
        if not todo:
            break
        stacked = pg.Camera.stack([cams[i] for i in todo])
        images = np.array(pg.gaze(jnp.asarray(gaze_source(source, stacked)), stacked, mode="bilinear"))  # writable: torch backends wrap it
        masks = segment_views(segmenter, list(images), [[prompts[i]] for i in todo], multimask)
        mask = np.zeros((h, w), bool)
        grow = False
        for i, m in zip(todo, masks, strict=True):
            vm = m[0]
            if not vm.any():
                continue
            res = pg.backproject_window(vm, cams[i], (h, w), mode="nearest")  # tiled: compiles stay bounded
            values = np.asarray(res.values)
            res.window.paste(values, out=mask, where=values)
            grow |= _touches_border(vm)
        if not grow or rounds == max_rounds:
            break
        grown = pg.union_regions([region, pg.mask_region(mask)])
        if grown.lon_width <= region.lon_width + 1e-9 and grown.lat_max - grown.lat_min <= region.lat_max - region.lat_min + 1e-9:
            break
        region = grown
        previous = _coarse(mask)
    return SphereSegmentation(mask, cams, prompts, rounds)


def _coarse(mask: np.ndarray, width: int = 2048) -> np.ndarray:
    """A uint8 copy of an ERP mask at most ``width`` wide (only used to place prompt points)."""
    if mask.shape[1] <= width:
        return mask.astype(np.uint8)
    return cv2.resize(mask.astype(np.uint8), (width, width // 2), interpolation=cv2.INTER_NEAREST)
