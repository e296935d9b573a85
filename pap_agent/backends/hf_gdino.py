"""Grounding DINO open-vocabulary detector (transformers ``GroundingDinoForObjectDetection``).

Inputs and boxes come from ``GroundingDinoProcessor`` itself, built from the
checkpoint's tokenizer and ``GroundingDinoImageProcessorPil`` (shortest side
800, longest at most 1333, ImageNet-normalised, padded with a pixel mask; the
query lower-cased and ended with "."). Boxes are
``post_process_grounded_object_detection``'s: a box's score is its highest
sigmoid over all text tokens, special tokens included, kept above its default
thresholds (0.25 box, 0.25 text).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .base import Detections
from .hf_common import detections_from, inference, load_model, pil_image_processor, rgb_images, to_model


class GroundingDinoDetector:
    """Boxes for a text query; ``detect_batch`` runs all images in one forward.

    Images of different sizes are padded to the largest (with a pixel mask), as
    the processor batches them; the backbone then sees the zero padding, so
    batched results equal single-image ones only for images of one size.

    Args:
      threshold, text_threshold: those of ``post_process_grounded_object_detection`` (its defaults).
      max_detections: keep at most this many boxes, best first (None: all, as the post-processor returns).
    """

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None, *, threshold: float = 0.25, text_threshold: float = 0.25, max_detections: int | None = None):
        from transformers import AutoTokenizer, GroundingDinoForObjectDetection, GroundingDinoImageProcessorPil, GroundingDinoProcessor

        self.model = load_model(GroundingDinoForObjectDetection, name_or_path, device, dtype)
        self.processor = GroundingDinoProcessor(image_processor=pil_image_processor(GroundingDinoImageProcessorPil, name_or_path), tokenizer=AutoTokenizer.from_pretrained(name_or_path))
        self.threshold, self.text_threshold, self.max_detections = threshold, text_threshold, max_detections

    def detect(self, image: np.ndarray, query: str) -> Detections:
        """Boxes of ``query`` in ``image`` above the thresholds, best first (image coordinates)."""
        return self.detect_batch([image], query)[0]

    def detect_batch(self, images: Sequence[np.ndarray], query: str) -> list[Detections]:
        """:meth:`detect` on several images in one forward."""
        images = rgb_images(images)
        inputs = self.processor(images=images, text=[[query]] * len(images), return_tensors="pt")
        with inference(self.model):
            outputs = self.model(**to_model(inputs, self.model))
        outputs.logits, outputs.pred_boxes = outputs.logits.float().cpu(), outputs.pred_boxes.float().cpu()
        results = self.processor.post_process_grounded_object_detection(outputs, input_ids=inputs["input_ids"], threshold=self.threshold, text_threshold=self.text_threshold, target_sizes=[im.shape[:2] for im in images])
        return [detections_from(r, query, self.max_detections) for r in results]
