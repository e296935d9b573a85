"""Stand-in backends for tests and demos: canned VLM answers, a colour "detector", a box "segmenter".

Ground-truth oracles live in `pap_agent.backends.oracle`.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .base import Detections


class ScriptedVLM:
    """Replays answers in order (the last one repeats); records every call (image, prompt, system) in ``calls``."""

    def __init__(self, answers: Sequence[str] | str):
        self.answers = [answers] if isinstance(answers, str) else list(answers)
        if not self.answers:
            raise ValueError("ScriptedVLM needs at least one answer")
        self._it = itertools.chain(self.answers, itertools.repeat(self.answers[-1]))
        self.calls: list[dict] = []

    @classmethod
    def from_file(cls, path) -> "ScriptedVLM":
        """Answers from a JSON list of strings, or a text file with answers separated by lines of '---'."""
        text = Path(path).read_text(encoding="utf-8")
        try:
            data = json.loads(text)
            if isinstance(data, list) and all(isinstance(a, str) for a in data):
                return cls(data)
        except json.JSONDecodeError:
            pass
        return cls([a.strip() for a in text.split("\n---\n") if a.strip()])

    def chat(self, image: np.ndarray, prompt: str, *, system: str | None = None) -> str:
        self.calls.append(dict(shape=tuple(image.shape), prompt=prompt, system=system, image=image))
        return next(self._it)


def mask_box(mask: np.ndarray) -> np.ndarray | None:
    """Tight ``x0, y0, x1, y1`` box of a bool mask in image coordinates (pixel corners), or None when empty."""
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        return None
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], np.float32)


def box_mask(box, height: int, width: int) -> np.ndarray:
    """``(height, width)`` bool: the pixels whose centres lie inside ``box`` (image coordinates)."""
    x0, y0, x1, y1 = (float(v) for v in box)
    cols = (np.arange(width) + 0.5 >= x0) & (np.arange(width) + 0.5 <= x1)
    rows = (np.arange(height) + 0.5 >= y0) & (np.arange(height) + 0.5 <= y1)
    return rows[:, None] & cols[None, :]


class BoxSegmenter:
    """Fills each prompt's box (a point-only prompt gives an empty mask): a SAM stand-in for smoke tests and demos."""

    def segment(self, image: np.ndarray, prompts, *, multimask: str = "auto") -> np.ndarray:
        h, w = image.shape[:2]
        out = np.zeros((len(prompts), h, w), bool)
        for i, p in enumerate(prompts):
            if p.box is not None:
                out[i] = box_mask(p.box, h, w)
        return out


class ColorDetector:
    """Finds pixels close to a colour (demo stand-in for a detector): box of the largest match."""

    def __init__(self, rgb: Iterable[int], tolerance: int = 60):
        self.rgb = np.asarray(list(rgb), np.int32)
        self.tolerance = tolerance

    def detect(self, image: np.ndarray, query: str) -> Detections:
        close = np.abs(image.astype(np.int32) - self.rgb).max(-1) < self.tolerance
        box = mask_box(close)
        if box is None:
            return Detections(query=query)
        return Detections(boxes=box[None], scores=[float(close.mean())], query=query)
