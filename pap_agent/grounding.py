"""Cascaded Affordance Grounding: detector boxes/points, then SAM-style masks, on one image."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import panogeo as pg

from .backends.base import Detections, Detector, Segmenter
from .config import PapConfig


@dataclasses.dataclass
class Grounding:
    """What grounding found in one image."""

    mask: np.ndarray  # (h, w) bool
    detections: Detections
    queries: list[str]
    failure: str | None
    seconds: float

    def to_dict(self) -> dict:
        return dict(
            detections=self.detections.to_dict(),
            queries=self.queries,
            mask_pixels=int(self.mask.sum()),
            failure=self.failure,
            seconds=round(self.seconds, 4),
        )


def fallback_queries(object_name: str, object_part: str, enabled: bool = True) -> list[str]:
    """Detector queries in order: the name, then the part, then shorter forms of the name."""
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


def ground(image: np.ndarray, object_name: str, object_part: str, detector: Detector, segmenter: Segmenter, config: PapConfig) -> Grounding:
    """Detect the routed object in ``image`` and segment it (union of the kept prompts' masks)."""
    t0 = time.perf_counter()
    h, w = image.shape[:2]
    queries = fallback_queries(object_name, object_part, config.detector_fallback)
    tried: list[str] = []
    found = Detections()
    failure = None
    try:
        for q in queries:
            tried.append(q)
            det = detector.detect(image, q)
            det = det.top(config.max_boxes, config.detection_threshold) if len(det.boxes) else det
            if len(det):
                found = det
                break
    except Exception as e:
        failure = f"detector failed: {type(e).__name__}: {e}"
    mask = np.zeros((h, w), bool)
    if failure is None and not len(found):
        failure = "nothing detected for " + ", ".join(repr(q) for q in tried)
        if config.on_no_detection == "segment_center":
            found = Detections(points=[pg.image_center((h, w))], label="(view centre)")
        elif config.on_no_detection == "whole_view":
            mask[:] = True
    if len(found):
        try:
            points = found.points if config.use_points else np.zeros((0, 2), np.float32)
            masks = np.asarray(segmenter.segment(image, found.boxes, points), bool)
            if masks.ndim == 2:
                masks = masks[None]
            if masks.shape[1:] != (h, w):
                raise ValueError(f"segmenter returned masks of shape {masks.shape[1:]}, expected {(h, w)}")
            mask = masks.any(axis=0)
        except Exception as e:
            failure = f"segmenter failed: {type(e).__name__}: {e}"
    return Grounding(mask, found, tried, failure, time.perf_counter() - t0)
