"""Backend protocols: a new model is one small class with one method."""

from __future__ import annotations

import dataclasses
from typing import Protocol, runtime_checkable

import numpy as np


@dataclasses.dataclass
class Detections:
    """Detector output in view pixels.

    Attributes:
      boxes: ``(n, 4)`` float ``x0, y0, x1, y1``.
      scores: ``(n,)`` float.
      points: ``(m, 2)`` float ``x, y`` (point prompts; may be empty).
      label: the text query that produced them.
    """

    boxes: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 4), np.float32))
    scores: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0,), np.float32))
    points: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2), np.float32))
    label: str = ""

    def __post_init__(self):
        self.boxes = np.asarray(self.boxes, np.float32).reshape(-1, 4)
        self.scores = np.asarray(self.scores, np.float32).reshape(-1)
        self.points = np.asarray(self.points, np.float32).reshape(-1, 2)
        if len(self.scores) != len(self.boxes):
            if len(self.scores) == 0:
                self.scores = np.ones(len(self.boxes), np.float32)
            else:
                raise ValueError(f"{len(self.boxes)} boxes but {len(self.scores)} scores")

    def __len__(self) -> int:
        return len(self.boxes) + (len(self.points) if len(self.boxes) == 0 else 0)

    def top(self, k: int, threshold: float = 0.0) -> "Detections":
        """The ``k`` best boxes with score >= threshold (points kept)."""
        keep = np.flatnonzero(self.scores >= threshold)
        keep = keep[np.argsort(-self.scores[keep], kind="stable")][:k]
        return Detections(self.boxes[keep], self.scores[keep], self.points, self.label)

    def to_dict(self) -> dict:
        return dict(boxes=self.boxes.round(2).tolist(), scores=self.scores.round(4).tolist(), points=self.points.round(2).tolist(), label=self.label)


@runtime_checkable
class VLM(Protocol):
    """A vision-language model answering one image + prompt."""

    def chat(self, image: np.ndarray, prompt: str, *, system: str | None = None) -> str:
        """Answer ``prompt`` about ``image`` (``(H, W, 3)`` uint8 RGB)."""
        ...


@runtime_checkable
class Detector(Protocol):
    """An open-vocabulary detector."""

    def detect(self, image: np.ndarray, query: str) -> Detections:
        """Boxes/points of ``query`` in ``image`` (``(h, w, 3)`` uint8 RGB)."""
        ...


@runtime_checkable
class Segmenter(Protocol):
    """A promptable segmenter (SAM-like)."""

    def segment(self, image: np.ndarray, boxes: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Masks ``(n, h, w)`` bool, one per box (or one for the points when no box)."""
        ...


@runtime_checkable
class ViewAware(Protocol):
    """Optional: a detector or segmenter told where each image it gets comes from (oracles use it)."""

    def on_view(self, camera, window, image_hw: tuple[int, int], erp_hw: tuple[int, int]) -> None:
        """``camera`` (a single panogeo.Camera) for a gaze view, or ``window`` (an ErpWindow) for an ERP crop."""
        ...


class BackendError(RuntimeError):
    """A backend failed in a way the pipeline records (server down, bad reply ...)."""
