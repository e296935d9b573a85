"""OWLv2 open-vocabulary detector (transformers ``Owlv2ForObjectDetection``).

Inputs and boxes come from ``Owlv2Processor`` itself, built from the
checkpoint's tokenizer and ``Owlv2ImageProcessorPil`` (the image zero-padded
to a square at the bottom/right, resized with antialiasing to 960²,
CLIP-normalised; the text padded to the tokenizer's ``max_length``). Boxes are
``post_process_object_detection``'s, with the reference threshold 0.1; they are
relative to the padded square, which the post-processor accounts for.
"""

from __future__ import annotations

from .hf_common import load_model, pil_image_processor
from .hf_detection import ProcessorDetector


class Owlv2Detector(ProcessorDetector):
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

    def post_process(self, outputs, inputs, sizes):
        """``post_process_grounded_object_detection`` (the image processor's ``post_process_object_detection``)."""
        return self.processor.post_process_grounded_object_detection(outputs, threshold=self.threshold, target_sizes=sizes)
