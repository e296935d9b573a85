"""Cascaded Affordance Grounding: detector boxes/points, then SAM-style masks, on every view of a query.

All views of one query are detected together (one ``detect_batch`` call per
query text when the backend has it) and segmented together (one
``segment_batch`` call). Which detections are kept, how points pair with
boxes, what image the segmenter sees and how it picks a mask follow the
config (`PapConfig`); the ``official`` preset
reproduces the authors' code (EnVision-Research/PAP ``run.py:397-577``).
Coordinates are image coordinates (`pap_agent.backends.base`).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, Sequence

import numpy as np

from .backends.base import Detections, Detector, Prompt, Segmenter, detect_views, segment_views_scored
from .config import PapConfig
from .failures import Failure, FailureKind, backend_failure

CropBox = tuple[int, int, int, int]  # x0, y0, x1, y1 in pixels of the view, exclusive end


@dataclasses.dataclass
class Grounding:
    """What grounding found in one image.

    Attributes:
      mask: ``(h, w)`` bool, the union of the prompts' masks.
      detections: the detector's answer to the last query tried.
      kept: the detections the config keeps (what the prompts were built from).
      prompts: the segmenter prompts, in the image's coordinates (shifted into ``crop`` for the call).
      crop: the part of the image the segmenter saw, or None for the whole image.
      queries: the queries tried, in order.
      failure: why the mask is empty (or a backend error), else None.
      seconds: the time spent on this image.
      mask_scores: ``(len(prompts),)`` the segmenter's own score of each prompt's mask (SAM/SAM-2:
        the predicted IoU), or None when the segmenter gives none.
    """

    mask: np.ndarray
    detections: Detections
    kept: Detections
    prompts: list[Prompt]
    crop: CropBox | None
    queries: list[str]
    failure: Failure | None
    seconds: float = 0.0
    mask_scores: np.ndarray | None = None

    def to_dict(self) -> dict:
        """JSON-friendly summary (no pixels)."""
        return dict(
            queries=self.queries,
            detections=self.detections.to_dict(),
            kept=self.kept.to_dict(),
            prompts=[p.to_dict() for p in self.prompts],
            segment_crop=None if self.crop is None else list(self.crop),
            mask_pixels=int(self.mask.sum()),
            mask_scores=None if self.mask_scores is None else [round(float(x), 4) for x in self.mask_scores],
            failure=None if self.failure is None else self.failure.to_dict(),
            seconds=round(self.seconds, 4),
        )


def fallback_queries(object_name: str, object_part: str, enabled: bool = True) -> list[str]:
    """Detector queries in order: the name, then the part, then shorter forms of the name.

    With ``enabled=False`` only the name (the part when there is no name).
    """
    queries = [q for q in (object_name.strip(), object_part.strip()) if q]
    if enabled:
        words = object_name.replace(",", " ").split()
        for k in (2, 1):
            if len(words) > k:
                queries.append(" ".join(words[-k:]))
    else:
        queries = queries[:1]
    seen, out = set(), []
    for q in queries:
        if q.lower() not in seen:
            seen.add(q.lower())
            out.append(q)
    return out


def keep_detections(det: Detections, config: PapConfig) -> Detections:
    """The detections the config keeps: authors' name rule, score threshold, best ``max_boxes``.

    ``keep_detections="authors"``: only boxes and points whose category is
    exactly the query, and nothing unless at least one box *and* one point
    remain (``run.py:405-424``).
    """
    if config.keep_detections == "authors":
        det = det.named(det.query)
        if not (len(det.boxes) and len(det.points)):
            return Detections(query=det.query)
    return det.top(config.max_boxes or None, config.detection_threshold)


def _box_area(b: np.ndarray) -> np.ndarray:
    return (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])


def build_prompts(det: Detections, config: PapConfig) -> list[Prompt]:
    """Segmenter prompts for the kept detections, one per instance.

    ``point_pairing="inside"``: each box with the points inside it (a point
    inside several boxes goes to the smallest); points outside every box are
    dropped; with no box, every point is a prompt of its own.
    ``"zip"``: box ``i`` with point ``i`` while both last (``run.py:567``).
    """
    points = det.points if config.use_points else np.zeros((0, 2), np.float32)
    if config.point_pairing == "zip" and len(det.boxes) and len(points):
        return [Prompt(b, p[None]) for b, p in zip(det.boxes, points)]
    if not len(det.boxes):
        return [Prompt(points=p[None]) for p in points]
    owner = np.full(len(points), -1)
    if len(points):
        b = det.boxes[None]  # (1, n, 4)
        p = points[:, None]  # (m, 1, 2)
        inside = (p[..., 0] >= b[..., 0]) & (p[..., 0] <= b[..., 2]) & (p[..., 1] >= b[..., 1]) & (p[..., 1] <= b[..., 3])
        area = np.where(inside, _box_area(det.boxes)[None], np.inf)
        owner = np.where(inside.any(1), area.argmin(1), -1)
    return [Prompt(box, points[owner == i]) for i, box in enumerate(det.boxes)]


def detections_crop(det: Detections, width: int, height: int) -> CropBox:
    """The authors' segmenter crop (``run.py:440-533``): a square around every box corner and point.

    Side: the larger extent plus a margin of max(100 px, 20%) on each side,
    truncated to integers, shifted back inside the image, then clamped.
    """
    xs = np.concatenate([det.boxes[:, [0, 2]].ravel(), det.points[:, 0]])
    ys = np.concatenate([det.boxes[:, [1, 3]].ravel(), det.points[:, 1]])
    if not len(xs):
        return 0, 0, width, height
    x_min, x_max, y_min, y_max = float(xs.min()), float(xs.max()), float(ys.min()), float(ys.max())
    long_side = max(x_max - x_min, y_max - y_min)
    half = (long_side + 2 * max(100.0, 0.2 * long_side)) / 2
    cx, cy = (x_min + x_max) / 2, (y_min + y_max) / 2
    x0, y0, x1, y1 = int(cx - half), int(cy - half), int(cx + half), int(cy + half)
    for lo, hi, size, axis in ((x0, x1, width, 0), (y0, y1, height, 1)):
        shift = -lo if lo < 0 else (size - hi if hi > size else 0)
        if axis == 0:
            x0, x1 = x0 + shift, x1 + shift
        else:
            y0, y1 = y0 + shift, y1 + shift
    return max(0, x0), max(0, y0), min(width, x1), min(height, y1)


def _nothing_kept(det: Detections, tried: list[str], config: PapConfig) -> str:
    """Why a view has no detection to segment: nothing found, or nothing the config keeps."""
    queries = ", ".join(repr(q) for q in tried)
    if not len(det.boxes) and not len(det.points):
        return f"nothing detected for {queries}"
    found = f"{len(det.boxes)} box(es) and {len(det.points)} point(s) for {det.query!r}"
    if config.keep_detections == "authors":
        return f"nothing kept: {found}, but the authors' rule needs a box and a point named exactly {det.query!r} (--keep-detections all keeps any)"
    return f"nothing kept: {found}, none scoring >= {config.detection_threshold:g}"


Announce = Callable[[int, "CropBox | None"], None]
"""``announce(view_index, crop)``: tell view-aware backends which image comes next (oracles)."""


def ground_views(
    images: Sequence[np.ndarray],
    object_name: str,
    object_part: str,
    detector: Detector,
    segmenter: Segmenter,
    config: PapConfig,
    *,
    query: str | None = None,
    announce: Announce | None = None,
) -> list[Grounding]:
    """Detect and segment the routed object in every image of one query.

    Args:
      images: ``(h_i, w_i, 3)`` uint8 views (or ERP crops).
      object_name: the object the VLM named.
      object_part: the part of it the VLM named.
      detector: the detector backend.
      segmenter: the segmenter backend.
      config: the grounding options.
      query: detect this text only, instead of the name and its fallbacks.
      announce: when given, images are processed one at a time and
        ``announce(i, crop)`` is called before each backend call on image
        ``i`` (``crop`` is the segmenter's crop box or None).

    Returns:
      One `Grounding` per image; failures are recorded, never raised.
    """
    t0 = time.perf_counter()
    n = len(images)
    queries = [query] if query else fallback_queries(object_name, object_part, config.detector_fallback)
    tried: list[list[str]] = [[] for _ in range(n)]
    raw = [Detections(query=queries[0] if queries else "") for _ in range(n)]
    kept = list(raw)
    failures: list[Failure | None] = [None] * n
    pending = list(range(n))
    for q in queries:
        if not pending:
            break
        try:
            if announce is None:
                found = detect_views(detector, [images[i] for i in pending], q)
            else:
                found = []
                for i in pending:
                    announce(i, None)
                    found.append(detector.detect(images[i], q))
        except Exception as e:  # a backend error is recorded for every view still waiting
            for i in pending:
                failures[i] = backend_failure("detection", e)
            pending = []
            break
        for i, det in zip(pending, found, strict=True):
            tried[i].append(q)
            raw[i], kept[i] = det, keep_detections(det, config)
        pending = [i for i in pending if not len(kept[i])]

    masks = [np.zeros(im.shape[:2], bool) for im in images]
    prompts: list[list[Prompt]] = [[] for _ in range(n)]
    crops: list[CropBox | None] = [None] * n
    for i, im in enumerate(images):
        if failures[i] is not None:
            continue
        h, w = im.shape[:2]
        if not len(kept[i]):
            failures[i] = Failure(FailureKind.NOTHING_DETECTED, "detection", _nothing_kept(raw[i], tried[i], config))
            if config.on_no_detection == "segment_center":
                prompts[i] = [Prompt(points=[[w / 2, h / 2]])]
            elif config.on_no_detection == "whole_view":
                masks[i][:] = True
            continue
        prompts[i] = build_prompts(kept[i], config)
        if config.segment_crop == "detections":
            crops[i] = detections_crop(kept[i], w, h)

    seg_images = [im if c is None else im[c[1] : c[3], c[0] : c[2]] for im, c in zip(images, crops, strict=True)]
    seg_prompts = [[p.shifted(c[0], c[1]) for p in ps] if c is not None else ps for ps, c in zip(prompts, crops, strict=True)]
    todo = [i for i in range(n) if seg_prompts[i]]
    try:
        if announce is None:
            results = segment_views_scored(segmenter, [seg_images[i] for i in todo], [seg_prompts[i] for i in todo], config.multimask)
        else:
            results = []
            for i in todo:
                announce(i, crops[i])
                results += segment_views_scored(segmenter, [seg_images[i]], [seg_prompts[i]], config.multimask)
    except Exception as e:
        for i in todo:
            failures[i] = backend_failure("segmentation", e)
        results = None
    scores: list[np.ndarray | None] = [None] * n
    if results is not None:
        for i, (m, sc) in zip(todo, results, strict=True):
            scores[i] = sc
            union = m.any(axis=0)
            c = crops[i]
            if c is None:
                masks[i] = union
            else:
                masks[i][c[1] : c[3], c[0] : c[2]] = union
            if failures[i] is None and not masks[i].any():
                failures[i] = Failure(FailureKind.EMPTY_MASK, "segmentation", f"the segmenter returned empty masks for {len(seg_prompts[i])} prompt(s)")
    seconds = (time.perf_counter() - t0) / max(1, n)
    return [Grounding(masks[i], raw[i], kept[i], prompts[i], crops[i], tried[i], failures[i], seconds, scores[i]) for i in range(n)]
