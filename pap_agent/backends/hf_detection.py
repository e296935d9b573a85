"""The shared loop of the transformers detectors: a reference processor in, its post-processor out."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .base import Detections
from .hf_common import inference, rgb_images, to_model


def detections_from(result: dict, query: str, keep: int | None = None) -> Detections:
    """A transformers post-processor result (``scores``, ``boxes`` x0 y0 x1 y1) as Detections, best first (the first ``keep``; all when None)."""
    scores, boxes = result["scores"].float().cpu().numpy(), result["boxes"].float().cpu().numpy()
    order = np.argsort(-scores, kind="stable")[:keep]
    return Detections(boxes=boxes[order], scores=scores[order], query=query)


class ProcessorDetector:
    """A detector whose ``processor`` (a transformers Processor) builds the inputs and post-processes the outputs.

    Subclasses set ``model``, ``processor`` and ``max_detections`` and define
    `post_process`. ``detect_batch`` runs all images in one forward.
    """

    model = processor = None
    max_detections: int | None = None

    def post_process(self, outputs, inputs: dict, sizes: list[tuple[int, int]]) -> list[dict]:
        """The processor's post-processing of ``outputs`` for images of ``sizes`` (``(h, w)``)."""
        raise NotImplementedError

    def detect(self, image: np.ndarray, query: str) -> Detections:
        """Boxes of ``query`` in ``image`` (``(h, w, 3)`` uint8 RGB) above the thresholds, best first (image coordinates)."""
        return self.detect_batch([image], query)[0]

    def detect_batch(self, images: Sequence[np.ndarray], query: str) -> list[Detections]:
        """`detect` on several images in one forward."""
        images = rgb_images(images)
        inputs = self.processor(images=images, text=[[query]] * len(images), return_tensors="pt")
        with inference(self.model):
            outputs = self.model(**to_model(inputs, self.model))
        outputs.logits, outputs.pred_boxes = outputs.logits.float().cpu(), outputs.pred_boxes.float().cpu()
        results = self.post_process(outputs, inputs, [im.shape[:2] for im in images])
        return [detections_from(r, query, self.max_detections) for r in results]
