"""A box-and-point method as PAP's grounding stage (``--grounder vision-reasoner``): its answer on each gaze view, then SAM-2.

PAP's gaze is a training-free adapter for a perspective model: each gaze view
is an undistorted pinhole image, which is what these methods were trained on.
`GrounderDetector` is a `Detector`: it
resizes the view to the method's size exactly as the method's official code
resizes its input (PIL bilinear to 840x840), asks the method's prompt with the
routed object name as the question, and scales the answer's boxes and points
back to the view with the official rounding. The pipeline then prompts SAM-2
with them; ``pap`` sets ``--point-pairing zip --multimask best`` with
``--grounder``, the methods' own SAM-2 call (each box with its point, best of
three), unless those flags are given.
"""

from __future__ import annotations

import numpy as np

from ..backends.base import Detections, ViewAware
from .base import pil_resize


class GrounderDetector:
    """The detector stage answered by a box-and-point method (`BoxPointMethod`).

    Args:
      method: the method (its template, size, decoding).
      vlm: the method's model (served, in process, or an oracle).
    """

    def __init__(self, method, vlm):
        self.method = method
        self.vlm = vlm

    def on_view(self, camera, window, image_hw, erp_hw, *, crop=None) -> None:
        """Forwarded to a view-aware VLM (oracles)."""
        if isinstance(self.vlm, ViewAware):
            self.vlm.on_view(camera, window, image_hw, erp_hw, crop=crop)

    def detect(self, image: np.ndarray, query: str) -> Detections:
        """Boxes and points of ``query`` in ``image`` (view pixels); empty when the answer is unusable."""
        s = self.method.size
        det, _, _ = self.method.detect(self.vlm, pil_resize(image, (s, s), "bilinear"), query, target_hw=image.shape[:2])
        return det
