"""Interactive segmentation on the sphere for the annotator: the shared engine, `pap_agent.sphere_segmentation`.

What the pipeline does after routing, driven by clicks instead of a VLM (the
prompts' region framed by gaze views, the segmenter in each view, the masks
back-projected, the views grown to follow a mask out of them): this module
only names the engine's annotator entry points for the web app.
"""

from __future__ import annotations

from ...sphere_segmentation import SphereSegmentation, prompt_region, segment_on_sphere

__all__ = ["SphereSegmentation", "prompt_region", "segment_on_sphere"]
