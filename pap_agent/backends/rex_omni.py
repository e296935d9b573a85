"""Rex-Omni's prompts and answer format (shared by the HTTP and in-process backends)."""

from __future__ import annotations

import re

import numpy as np

from .base import Detections

_GROUP = re.compile(r"<\|object_ref_start\|>(.*?)<\|object_ref_end\|>\s*<\|box_start\|>(.*?)<\|box_end\|>", re.DOTALL)
_NUM = re.compile(r"<(\d+)>")


def detect_prompt(query: str, kind: str = "box") -> str:
    """Rex-Omni's detection (``"box"``) or pointing (``"point"``) prompt."""
    if kind == "box":
        return f"Detect {query}. Output the bounding box coordinates in [x0, y0, x1, y1] format."
    if kind == "point":
        return f"Point to {query}."
    raise ValueError(f"kind must be 'box' or 'point', got {kind!r}")


def parse_rex_omni(text: str, width: int, height: int) -> Detections:
    """Boxes (4 numbers) and points (2 numbers) from Rex-Omni's token answer.

    Coordinates are bins 0..999 of the image size. Malformed groups are skipped.
    """
    boxes, points, box_names, point_names = [], [], [], []
    for label, body in _GROUP.findall(text or ""):
        name = label.strip()
        for item in body.split(","):
            nums = [int(n) for n in _NUM.findall(item)]
            if len(nums) == 4:
                x0, y0, x1, y1 = nums
                boxes.append([x0 / 999 * width, y0 / 999 * height, x1 / 999 * width, y1 / 999 * height])
                box_names.append(name)
            elif len(nums) == 2:
                points.append([nums[0] / 999 * width, nums[1] / 999 * height])
                point_names.append(name)
    b = np.asarray(boxes, np.float32).reshape(-1, 4)
    if len(b):
        b = np.concatenate([np.minimum(b[:, :2], b[:, 2:]), np.maximum(b[:, :2], b[:, 2:])], axis=1)
    return Detections(boxes=b, scores=np.ones(len(b), np.float32), points=points, box_names=box_names, point_names=point_names)


def combine(query: str, boxes: Detections, points: Detections) -> Detections:
    """The box answer and the point answer of one query as one :class:`Detections`."""
    return Detections(boxes=boxes.boxes, scores=boxes.scores, points=points.points, query=query, box_names=boxes.box_names, point_names=points.point_names)
