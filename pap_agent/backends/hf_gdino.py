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

from .hf_common import load_model, pil_image_processor
from .hf_detection import ProcessorDetector


class GroundingDinoDetector(ProcessorDetector):
    """Boxes for a text query; ``detect_batch`` runs all images in one forward.

    Images of different sizes are padded to the largest (with a pixel mask), as
    the processor batches them; the backbone then sees the zero padding, so
    batched results equal single-image ones only for images of one size.

    Args:
      threshold: the box threshold of ``post_process_grounded_object_detection`` (its default).
      text_threshold: the text threshold of ``post_process_grounded_object_detection`` (its default).
      max_detections: keep at most this many boxes, best first (None: all, as the post-processor returns).
    """

    def __init__(self, name_or_path: str, device: str | None = None, dtype: str | None = None, *, threshold: float = 0.25, text_threshold: float = 0.25, max_detections: int | None = None):
        from transformers import AutoTokenizer, GroundingDinoForObjectDetection, GroundingDinoImageProcessorPil, GroundingDinoProcessor

        self.model = load_model(GroundingDinoForObjectDetection, name_or_path, device, dtype)
        self.processor = GroundingDinoProcessor(image_processor=pil_image_processor(GroundingDinoImageProcessorPil, name_or_path), tokenizer=AutoTokenizer.from_pretrained(name_or_path))
        self.threshold, self.text_threshold, self.max_detections = threshold, text_threshold, max_detections

    def post_process(self, outputs, inputs, sizes):
        """``post_process_grounded_object_detection`` with the query's token ids."""
        return self.processor.post_process_grounded_object_detection(outputs, input_ids=inputs["input_ids"], threshold=self.threshold, text_threshold=self.text_threshold, target_sizes=sizes)
