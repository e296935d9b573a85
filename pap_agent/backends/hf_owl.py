"""OWLv2 open-vocabulary detector (transformers ``Owlv2ForObjectDetection``).

Inputs and boxes come from ``Owlv2Processor`` itself, built from the
checkpoint's tokenizer and ``Owlv2ImageProcessorPil`` (the image zero-padded
to a square at the bottom/right, resized with antialiasing to 960²,
CLIP-normalised; the text padded to the tokenizer's ``max_length``). Boxes are
``post_process_object_detection``'s, with the reference threshold 0.1; they are
relative to the padded square, which the post-processor accounts for.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .base import Detections
from .hf_common import detections_from, inference, load_model, pil_image_processor, rgb_images, to_model


class Owlv2Detector:
    """Boxes for a text query; ``detect_batch`` runs all images in one forward.

    Args:
      threshold: score threshold of ``post_process_object_detection`` (its default, 0.1).
      max_detections: keep at most this many boxes, best first (None: all, as the post-processor returns).
    """

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None, *, threshold: float = 0.1, max_detections: int | None = None):
        from transformers import AutoTokenizer, Owlv2ForObjectDetection, Owlv2ImageProcessorPil, Owlv2Processor

        self.model = load_model(Owlv2ForObjectDetection, name_or_path, device, dtype)
        self.processor = Owlv2Processor(image_processor=pil_image_processor(Owlv2ImageProcessorPil, name_or_path), tokenizer=AutoTokenizer.from_pretrained(name_or_path))
        self.threshold, self.max_detections = threshold, max_detections

    def detect(self, image: np.ndarray, query: str) -> Detections:
        """Boxes of ``query`` in ``image`` above the threshold, best first (image coordinates)."""
        return self.detect_batch([image], query)[0]

    def detect_batch(self, images: Sequence[np.ndarray], query: str) -> list[Detections]:
        """:meth:`detect` on several images in one forward."""
        images = rgb_images(images)
        inputs = self.processor(images=images, text=[[query]] * len(images), return_tensors="pt")
        with inference(self.model):
            outputs = self.model(**to_model(inputs, self.model))
        outputs.logits, outputs.pred_boxes = outputs.logits.float().cpu(), outputs.pred_boxes.float().cpu()
        results = self.processor.post_process_grounded_object_detection(outputs, threshold=self.threshold, target_sizes=[im.shape[:2] for im in images])
        return [detections_from(r, query, self.max_detections) for r in results]

