"""Affordance-R1 (hq-King/Affordance-R1 at d040e27), as its evaluation script runs it.

Constants from ``evaluation_scripts/evaluation_aff_r1.py`` ("eval.py" below); the
demo ``inference_scripts/infer.py`` differs in its template (commas after the
``</think>`` and ``</rethink>`` examples, ``infer.py:81-82``), its example answer
(missing a ``}``, ``infer.py:104``) and strips only ``.`` (``infer.py:103``): the
benchmark numbers come from the evaluation script, so that is what runs here.

- image: resized to 840x840, PIL bilinear (``eval.py:104,139``); boxes scaled by
  ``img_width / 840``, ``img_height / 840`` (``eval.py:197-198``), rounded ``int(v * f + 0.5)``
  (``eval.py:32-41``);
- prompt: ``QUESTION_TEMPLATE`` (``eval.py:120-127``) with the question lower-cased and stripped of
  ``."?!`` and the example answer with affordance types (``eval.py:143-146``);
- message: one user turn, image then text (``eval.py:134-149``; the text part's type is ``"problem"``,
  which the Qwen2.5-VL chat template renders as text);
- decoding: greedy, 1024 new tokens (``eval.py:181``), special tokens skipped (``eval.py:186-188``);
- parser: the same ``<answer>`` expression and ``json.loads`` (``eval.py:26-41``); an exception is
  caught and scored intersection 0, union = the GT's pixels (``eval.py:194-214``); no ``<answer>``:
  no boxes, an empty mask (``eval.py:27-30``);
- SAM-2 (``facebook/sam2-hiera-large``, ``eval.py:18``) under bf16 autocast (``eval.py:192``;
  ``segmenter_dtype="bfloat16"``) on the image the script was given (``eval.py:216``; where that
  is: ``method_input``, `box_point_json`):
  per box and point ``predict(point_coords=[point], point_labels=[1], box=bbox)``, three masks, the
  highest score, OR-ed (``eval.py:216-233``); ``calculate_iou.py:36-61`` gives gIoU, cIoU, P@50, P@50:95.
"""

from __future__ import annotations

from ..backends.base import ChatRequest
from .box_point_json import BoxPointMethod

TEMPLATE = (
    "Please answer \"{Question}\" with bboxs and points."
    "Analyze the functional properties of specific parts of each object in the image and carefully find all the part(s) that matches the problem."
    "Output the thinking process in <think> </think>, rethinking process in <rethink> </rethink> and final answer in <answer> </answer> tags."
    "Output the bbox(es) and point(s) and affordance tpye(s) inside the interested object(s) in JSON format."
    "i.e., <think> thinking process here </think>"
    "<rethink> rethinking process here </rethink>"
    "<answer>{Answer}</answer>"
)
"""``QUESTION_TEMPLATE``, ``evaluation_scripts/evaluation_aff_r1.py:120-127``."""

ANSWER_EXAMPLE = "[{\"bbox_2d\": [10,100,200,210], \"point_2d\": [30,110], \"affordance\": \"hold\"}, {\"bbox_2d\": [225,296,706,786], \"point_2d\": [302,410], \"affordance\": \"grasp\"}]"
"""The ``Answer=`` of ``evaluation_scripts/evaluation_aff_r1.py:145``."""

METHOD = BoxPointMethod(
    name="affordance-r1",
    template=TEMPLATE,
    answer_example=ANSWER_EXAMPLE,
    strip=".\"?!",
    request=ChatRequest(max_tokens=1024, temperature=0.0),
    size=840,
    segmenter_dtype="bfloat16",  # torch.autocast("cuda", dtype=torch.bfloat16), evaluation_aff_r1.py:192
    facts=(
        ("repository", "hq-King/Affordance-R1 at d040e27"),
        ("checkpoint", "hqking/affordance-r1 (a Qwen2.5-VL-7B), `evaluation_scripts/evaluation_aff_r1.py:17`"),
        ("image sent", "840x840, PIL bilinear, aspect not kept (`evaluation_aff_r1.py:104,139`)"),
        ("prompt", "`QUESTION_TEMPLATE` (`evaluation_aff_r1.py:120-127`), question `.lower().strip('.\"?!')` (`:144`)"),
        ("message", "one user turn: image, then text (`:134-149`)"),
        ("decoding", "greedy, `max_new_tokens=1024` (`:181`), special tokens skipped (`:186-188`)"),
        ("parser", "`<answer>\\s*(.*?)\\s*</answer>`, `json.loads`, `int(v * f + 0.5)` (`:26-41`)"),
        ("unparseable answer", "exception caught: intersection 0, union \\|GT\\| (`:200-214`); no `<answer>`: no boxes, empty mask"),
        ("SAM-2 call", "`facebook/sam2-hiera-large` (`:18`), bf16 autocast (`:192`); per item box + point, label 1, 3 masks, highest score (`:224-232`)"),
        ("instances", "OR of the items' masks (`:233`)"),
    ),
)
