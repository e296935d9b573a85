"""VisionReasoner (JIA-Lab-research/VisionReasoner at c013132), as its official segmentation evaluation runs it.

``evaluation/evaluation_segmentation.py`` builds ``VisionReasonerModel`` and calls
``segment_objects_batch`` (``vision_reasoner/models/vision_reasoner_model.py``,
"vrm.py" below); every constant here is transcribed from there:

- image: resized to 840x840 with PIL bilinear (``vrm.py:57,248``); boxes scaled back by
  ``W / 840``, ``H / 840`` (``vrm.py:246``) and rounded ``int(v * f + 0.5)`` (``vrm.py:135-144``);
- prompt: ``DETECTION_TEMPLATE`` (``vrm.py:85-91``) filled with the question lower-cased and
  stripped of ``."?!`` and the two-object example answer (``vrm.py:251-255``);
- message: one user turn, the image then the text (``vrm.py:259-272``), the checkpoint's chat
  template (``vrm.py:276``; Qwen2.5-VL adds its default system turn);
- decoding: greedy, 2048 new tokens (``vrm.py:289``), special tokens skipped (``vrm.py:295-299``);
- parser: ``<answer>\s*(.*?)\s*</answer>`` (DOTALL), ``json.loads``, ``bbox_2d`` / ``point_2d`` per
  item; any exception leaves no boxes (``vrm.py:125-146``): an empty mask;
- SAM-2 (``facebook/sam2-hiera-large``, ``evaluation_segmentation.py:24``): ``set_image`` on the
  method's image, per item ``predict(point_coords=[point], point_labels=[1], box=bbox)``
  (``multimask_output`` defaults to True), the mask of the highest score, OR-ed (``vrm.py:197-209``);
  no box: an empty mask (``vrm.py:191-192``). In float32: ``SAM2ImagePredictor.from_pretrained``
  (``vrm.py:72``) loads float32 weights and ``generate_masks`` / ``segment_objects_batch`` run no
  autocast (``vrm.py:176-221,575-612``; the file's one autocast, ``vrm.py:861``, is the depth
  model's): ``segmenter_dtype="float32"``. Where it runs: ``method_input`` (`box_point_json`);
- metric: a failed sample counts intersection 0, union = the GT's pixels
  (``evaluation_segmentation.py:34-39,211-223``), scored by ``calculate_iou_with_bbox.py``, the
  script ``eval_segmentation.sh:40`` runs (per-sample IoU, gIoU = their mean, cIoU = summed
  intersections over summed unions, ``calculate_iou_with_bbox.py:41-72``): ``--failure-policy zero``.
"""

from __future__ import annotations

from ..backends.base import ChatRequest
from .box_point_json import BoxPointMethod

TEMPLATE = (
    "Please find \"{Question}\" with bboxs and points."
    "Compare the difference between object(s) and find the most closely matched object(s)."
    "Output the thinking process in <think> </think> and final answer in <answer> </answer> tags."
    "Output the bbox(es) and point(s) inside the interested object(s) in JSON format."
    "i.e., <think> thinking process here </think>"
    "<answer>{Answer}</answer>"
)
"""``DETECTION_TEMPLATE``, ``vision_reasoner_model.py:85-91``."""

ANSWER_EXAMPLE = "[{\"bbox_2d\": [10,100,200,210], \"point_2d\": [30,110]}, {\"bbox_2d\": [225,296,706,786], \"point_2d\": [302,410]}]"
"""The ``Answer=`` of ``vision_reasoner_model.py:254``."""

METHOD = BoxPointMethod(
    name="vision-reasoner",
    template=TEMPLATE,
    answer_example=ANSWER_EXAMPLE,
    strip=".\"?!",
    request=ChatRequest(max_tokens=2048, temperature=0.0),
    size=840,
    segmenter_dtype="float32",  # no autocast around generate_masks (vision_reasoner_model.py:176-221)
    facts=(
        ("repository", "JIA-Lab-research/VisionReasoner at c013132"),
        ("checkpoint", "Ricky06662/VisionReasoner-7B (a Qwen2.5-VL-7B), `vision_reasoner_model.py:43`"),
        ("image sent", "840x840, PIL bilinear, aspect not kept (`vision_reasoner_model.py:57,248`)"),
        ("prompt", "`DETECTION_TEMPLATE` (`vision_reasoner_model.py:85-91`), question `.lower().strip('.\"?!')` (`:253`)"),
        ("message", "one user turn: image, then text; the checkpoint's chat template (`:259-276`)"),
        ("decoding", "greedy, `max_new_tokens=2048` (`:289`), special tokens skipped (`:295-299`)"),
        ("parser", "`<answer>\\s*(.*?)\\s*</answer>`, `json.loads`, `int(v * f + 0.5)` (`:125-144`)"),
        ("unparseable answer", "exception caught, no boxes, empty mask (`:145-146,191-192`); scored intersection 0, union \\|GT\\| (`evaluation/evaluation_segmentation.py:34-39`)"),
        ("SAM-2 call", "`facebook/sam2-hiera-large` (`evaluation_segmentation.py:24`), float32, no autocast (`:72,176-221`); per item box + point, label 1, 3 masks, highest score (`:197-208`)"),
        ("instances", "OR of the items' masks (`:209`)"),
    ),
)
