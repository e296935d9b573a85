"""A model-free segmenter that fills the clicked region by colour: a stand-in for trying the app and for tests."""

from __future__ import annotations

import cv2
import numpy as np


class FillSegmenter:
    """Each prompt's mask: the pixels connected to its positive points whose colour matches the clicked pixel's.

    A pixel matches when its chromaticity (``rgb / sum``) is within
    ``tolerance`` of the clicked pixel's and its brightness within a factor
    ``brightness`` of it, so shading and stripes of one colour stay one
    region. Flat or gently textured objects (PAP-Synth's) come out whole; negative
    points and the box (when given) cut the mask. Not a substitute for SAM on
    photographs: ``pap annotate --segmenter fill`` is for trying the app
    without model weights.
    """

    def __init__(self, tolerance: float = 0.08, brightness: float = 1.6):
        self.tolerance = tolerance
        self.brightness = brightness

    def _close(self, img: np.ndarray, j: int, i: int) -> np.ndarray:
        total = img.sum(-1, keepdims=True) + 1.0
        chroma = img / total
        ratio = total[..., 0] / total[j, i, 0]
        return (np.abs(chroma - chroma[j, i]).max(-1) <= self.tolerance) & (ratio <= self.brightness) & (ratio >= 1 / self.brightness)

    def segment(self, image: np.ndarray, prompts, *, multimask: str = "auto") -> np.ndarray:
        h, w = image.shape[:2]
        img = image[..., :3].astype(np.float32)
        out = np.zeros((len(prompts), h, w), bool)
        for k, p in enumerate(prompts):
            seeds = [(x, y) for (x, y), lab in zip(p.points, p.labels, strict=True) if lab > 0]
            if not seeds and p.box is not None:
                seeds = [((p.box[0] + p.box[2]) / 2, (p.box[1] + p.box[3]) / 2)]
            for x, y in seeds:
                i, j = min(max(int(x), 0), w - 1), min(max(int(y), 0), h - 1)
                close = self._close(img, j, i).astype(np.uint8)
                _, labels = cv2.connectedComponents(close, connectivity=4)
                out[k] |= labels == labels[j, i]
            for (x, y), lab in zip(p.points, p.labels, strict=True):
                if lab == 0:
                    i, j = min(max(int(x), 0), w - 1), min(max(int(y), 0), h - 1)
                    _, labels = cv2.connectedComponents(out[k].astype(np.uint8), connectivity=4)
                    if labels[j, i]:
                        out[k] &= labels != labels[j, i]
            if p.box is not None:
                x0, y0, x1, y1 = (int(round(v)) for v in p.box)
                keep = np.zeros((h, w), bool)
                keep[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)] = True
                out[k] &= keep
        return out
