"""Rex-Omni's prompts, official inference settings and answer parser (shared by the HTTP and in-process backends).

Everything here follows IDEA-Research/Rex-Omni (``rex_omni/wrapper.py``,
``tasks.py``, ``parser.py``): the task prompts, the system message, the pixel
budget, the token budget, the repetition penalty, and the parser
``parse_standard_prediction``, reproduced rule for rule (see
`parse_rex_omni`).
"""

from __future__ import annotations

import re

import numpy as np

from .base import Detections

SYSTEM_PROMPT = "You are a helpful assistant"
"""The official wrapper's system message (no final full stop)."""

MIN_PIXELS = 16 * 28 * 28
MAX_PIXELS = 2560 * 28 * 28
MAX_NEW_TOKENS = 4096
REPETITION_PENALTY = 1.05
STOP = ("<|im_end|>",)
"""Official ``RexOmniWrapper`` defaults: pixel budget of the image processor, generation length, penalty, stop."""

# The official parser's expressions (rex_omni/parser.py, parse_standard_prediction); no DOTALL.
_GROUP = re.compile(r"<\|object_ref_start\|>\s*([^<]+?)\s*<\|object_ref_end\|>\s*<\|box_start\|>(.*?)<\|box_end\|>")
_NUM = re.compile(r"<(\d+)>")


def detect_prompt(query: str, kind: str = "box") -> str:
    """Rex-Omni's detection (``"box"``) or pointing (``"point"``) prompt (``tasks.py``)."""
    if kind == "box":
        return f"Detect {query}. Output the bounding box coordinates in [x0, y0, x1, y1] format."
    if kind == "point":
        return f"Point to {query}."
    raise ValueError(f"kind must be 'box' or 'point', got {kind!r}")


def parse_rex_omni(text: str, width: int, height: int) -> Detections:
    """Boxes (4 numbers) and points (2 numbers) from Rex-Omni's token answer, as the official parser reads it.

    The answer is cut at the first ``<|im_end|>``, a missing final
    ``<|box_end|>`` is appended (so an answer cut off by the token limit keeps
    its groups), and every ``<|object_ref_start|>NAME<|object_ref_end|>
    <|box_start|>...<|box_end|>`` group is split at commas; an item with 2
    numbers is a point, with 4 a box, anything else (polygons, a truncated
    item) is dropped. Numbers are bins 0..999 of the image size: ``x = bin /
    999 * width``. Each box and point carries its group's NAME (stripped), and
    every NAME is a category in order of first appearance, one whose group
    holds no box or point too (``<|box_start|>None<|box_end|>``: the official
    parser's ``result[category] = []``, ``parser.py:126-128``).
    Unlike the official parser, a box given as ``x1 < x0`` is reordered (a
    prompt needs ``x0 <= x1``).
    """
    text = (text or "").split("<|im_end|>")[0]
    if not text.endswith("<|box_end|>"):
        text = text + "<|box_end|>"
    boxes, points, box_names, point_names, categories = [], [], [], [], {}
    for name, body in _GROUP.findall(text):
        name = name.strip()
        categories[name] = None
        for item in body.split(","):
            nums = [int(n) for n in _NUM.findall(item.strip())]
            if len(nums) == 4:
                boxes.append([nums[0] / 999.0 * width, nums[1] / 999.0 * height, nums[2] / 999.0 * width, nums[3] / 999.0 * height])
                box_names.append(name)
            elif len(nums) == 2:
                points.append([nums[0] / 999.0 * width, nums[1] / 999.0 * height])
                point_names.append(name)
    b = np.asarray(boxes, np.float32).reshape(-1, 4)
    b = np.concatenate([np.minimum(b[:, :2], b[:, 2:]), np.maximum(b[:, :2], b[:, 2:])], axis=1)
    return Detections(boxes=b, scores=np.ones(len(b), np.float32), points=points, box_names=box_names, point_names=point_names, box_categories=tuple(categories), point_categories=tuple(categories))


def combine(query: str, boxes: Detections, points: Detections) -> Detections:
    """The box answer and the point answer of one query as one `Detections`."""
    return Detections(boxes=boxes.boxes, scores=boxes.scores, points=points.points, query=query, box_names=boxes.box_names, point_names=points.point_names,
                      box_categories=boxes.box_categories, point_categories=points.point_categories)


def detect_with(ask, image: np.ndarray, query: str, points: bool = True) -> Detections:
    """Rex-Omni detection of ``query``: a box question and (if ``points``) a point question via ``ask(image, text)``."""
    h, w = image.shape[:2]
    boxes = parse_rex_omni(ask(image, detect_prompt(query, "box")), w, h)
    pts = parse_rex_omni(ask(image, detect_prompt(query, "point")), w, h) if points else Detections()
    return combine(query, boxes, pts)
