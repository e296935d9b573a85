"""Stand-in backends for tests and demos: canned VLM answers, a colour "detector", a box "segmenter".

Ground-truth oracles live in :mod:`pap_agent.backends.oracle`.
"""

from __future__ import annotations

import itertools
import json
from typing import Iterable, Sequence

import numpy as np

from .base import Detections


class ScriptedVLM:
    """Replays answers in order (the last one repeats); records every prompt it was shown."""

    def __init__(self, answers: Sequence[str] | str):
        self.answers = [answers] if isinstance(answers, str) else list(answers)
        if not self.answers:
            raise ValueError("ScriptedVLM needs at least one answer")
        self._it = itertools.chain(self.answers, itertools.repeat(self.answers[-1]))
        self.calls: list[dict] = []

    @classmethod
    def from_file(cls, path) -> "ScriptedVLM":
        """Answers from a JSON list of strings, or a text file with answers separated by lines of '---'."""
        text = open(path, encoding="utf-8").read()
        try:
            data = json.loads(text)
            if isinstance(data, list) and all(isinstance(a, str) for a in data):
                return cls(data)
        except json.JSONDecodeError:
            pass
        return cls([a.strip() for a in text.split("\n---\n") if a.strip()])

    def chat(self, image: np.ndarray, prompt: str, *, system: str | None = None) -> str:
        self.calls.append(dict(shape=tuple(image.shape), prompt=prompt, system=system))
        return next(self._it)


def mask_box(mask: np.ndarray) -> np.ndarray | None:
    """Tight ``x0, y0, x1, y1`` box (pixel edges) of a bool mask, or None when empty."""
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        return None
    return np.array([xs.min() - 0.5, ys.min() - 0.5, xs.max() + 0.5, ys.max() + 0.5], np.float32)


class BoxSegmenter:
    """Fills each box: a segmenter stand-in for smoke tests and demos without SAM weights."""

    def segment(self, image: np.ndarray, boxes: np.ndarray, points: np.ndarray) -> np.ndarray:
        h, w = image.shape[:2]
        out = np.zeros((max(1, len(boxes)), h, w), bool)
        for i, (x0, y0, x1, y1) in enumerate(np.asarray(boxes).reshape(-1, 4)):
            out[i, max(0, int(round(y0 + 0.5))) : int(round(y1 + 0.5)), max(0, int(round(x0 + 0.5))) : int(round(x1 + 0.5))] = True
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
            return Detections(label=query)
        return Detections(boxes=box[None], scores=[float(close.mean())], label=query)
