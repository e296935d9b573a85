"""An annotator's working mask for one item: prompts, brush strokes, undo, in memory.

A draft is a stack of states. A state holds the operations so far (points and a
box: the segmenter's prompts; brush strokes: edits on top), the segmenter's
mask and the final mask, both stored packed (1 bit per pixel, zlib) so a deep
undo stack of 12K masks stays small. A new point or box re-segments with all
prompts and re-applies the strokes; a stroke edits the current mask; undo pops;
clear pushes an empty state (so it can be undone too).
"""

from __future__ import annotations

import dataclasses
import itertools
import threading
import time
import zlib

import cv2
import numpy as np

from .tiles import MaskPyramid

MAX_UNDO = 50
MAX_STROKE_POINTS = 4096  # points in one brush stroke
MAX_RADIUS = 1024.0  # brush radius, ERP pixels
MAX_OPS = 256  # prompts and strokes in one working mask (all are replayed on each new prompt)
MAX_DRAFT_POINTS = 16384  # stroke points summed over a working mask (they are logged with each save)
_REVISIONS = itertools.count(int(time.time() * 1000))  # never repeats, even across restarts: mask tile URLs stay cacheable


def pack(mask: np.ndarray) -> bytes:
    """A bool mask as zlib-compressed bits."""
    return zlib.compress(np.packbits(mask, axis=None).tobytes(), 1)


def unpack(data: bytes, shape: tuple[int, int]) -> np.ndarray:
    """Inverse of `pack`."""
    bits = np.unpackbits(np.frombuffer(zlib.decompress(data), np.uint8), count=shape[0] * shape[1])
    return bits.reshape(shape).astype(bool)


def apply_stroke(mask: np.ndarray, stroke: dict) -> np.ndarray:
    """``mask`` with one brush stroke painted (``erase``: cleared); the stroke wraps at the seam.

    A stroke is ``{"points": [[x, y], ...], "radius": r, "erase": bool}`` in ERP image coordinates.
    The stroke's centre line is drawn one pixel wide and widened by a distance
    transform over its bounding box only, so the cost grows with the area the
    stroke covers, not with its points times its radius (a circle per point
    of a 2000 px brush was seconds per stroke, replayed on every prompt).
    """
    h, w = mask.shape
    pts = np.asarray(stroke["points"], np.float64).reshape(-1, 2) - 0.5  # image coordinates -> pixel centres
    r = max(0.5, float(stroke.get("radius", 8)))
    out = mask.copy()
    value = not stroke.get("erase")
    pad = int(np.ceil(r)) + 1
    for shift in (-w, 0, w):
        q = np.round(pts + [shift, 0]).astype(np.int64)
        x0, y0 = max(0, int(q[:, 0].min()) - pad), max(0, int(q[:, 1].min()) - pad)
        x1, y1 = min(w, int(q[:, 0].max()) + pad + 1), min(h, int(q[:, 1].max()) + pad + 1)
        if x0 >= x1 or y0 >= y1:
            continue
        # The centre line is drawn on the box widened by the radius (a line beyond it cannot reach the box;
        # OpenCV clips what lies outside the canvas).
        bx0, by0 = x0 - pad, y0 - pad
        line = np.full((y1 - y0 + 2 * pad, x1 - x0 + 2 * pad), 255, np.uint8)
        local = (q - [bx0, by0]).astype(np.int32)
        if len(local) > 1:
            cv2.polylines(line, [local.reshape(-1, 1, 2)], False, 0, thickness=1)
        else:
            line[local[0, 1], local[0, 0]] = 0
        near = cv2.distanceTransform(line, cv2.DIST_L2, 5) <= r
        out[y0:y1, x0:x1][near[y0 - by0 : y1 - by0, x0 - bx0 : x1 - bx0]] = value
    return out


@dataclasses.dataclass(frozen=True)
class DraftState:
    ops: tuple[dict, ...]
    seg: bytes
    mask: bytes
    pixels: int
    views: tuple[dict, ...] = ()


class Draft:
    """The working mask of one item in one browser tab (``start``: the saved mask or None for empty).

    ``rev`` names the current state; it changes with every change and is never reused.
    """

    def __init__(self, shape: tuple[int, int], start: np.ndarray | None = None):
        self.shape = shape
        m = np.zeros(shape, bool) if start is None else np.asarray(start, bool)
        if m.shape != shape:
            raise ValueError(f"start mask has shape {m.shape}, expected {shape}")
        p = pack(m)
        self.states = [DraftState((), p, p, int(m.sum()))]
        self.rev = next(_REVISIONS)
        self.lock = threading.Lock()
        self._cache: tuple[int, np.ndarray, MaskPyramid] | None = None

    def stroke_points(self) -> int:
        """Stroke points in the current state's operations."""
        return sum(len(o["points"]) for o in self.current.ops if o["type"] == "brush")

    def release(self) -> None:
        """Drop the decoded mask and its tiles (made again on the next use): an idle draft keeps only packed bits."""
        self._cache = None

    @property
    def current(self) -> DraftState:
        return self.states[-1]

    def mask(self) -> np.ndarray:
        """The current ``(H, W)`` bool mask."""
        return self._cached()[1]

    def pyramid(self) -> MaskPyramid:
        """Tiles of the current mask."""
        return self._cached()[2]

    def _cached(self):
        rev, cache = self.rev, self._cache
        if cache is None or cache[0] != rev:
            m = unpack(self.current.mask, self.shape)
            cache = self._cache = (rev, m, MaskPyramid(m))
        return cache

    def prompts(self, ops=None) -> tuple[list[list[float]], list[int], list[float] | None]:
        """``(points, labels, box)`` of the prompt operations (the last box wins)."""
        points, labels, box = [], [], None
        for op in self.current.ops if ops is None else ops:
            if op["type"] == "point":
                points.append([op["x"], op["y"]])
                labels.append(int(op["label"]))
            elif op["type"] == "box":
                box = list(op["box"])
        return points, labels, box

    def _push(self, state: DraftState) -> None:
        self.states.append(state)
        del self.states[: max(0, len(self.states) - MAX_UNDO)]
        self.rev = next(_REVISIONS)

    def push_segmentation(self, op: dict, seg: np.ndarray, views=()) -> None:
        """Add a prompt ``op`` whose segmentation (all prompts so far) is ``seg``; strokes are re-applied."""
        ops = self.current.ops + (op,)
        m = seg
        for o in ops:
            if o["type"] == "brush":
                m = apply_stroke(m, o)
        self._push(DraftState(ops, pack(seg), pack(m), int(m.sum()), tuple(views)))

    def push_stroke(self, stroke: dict) -> None:
        """Paint a brush stroke on the current mask."""
        op = dict(stroke, type="brush")
        m = apply_stroke(self.mask(), op)
        self._push(DraftState(self.current.ops + (op,), self.current.seg, pack(m), int(m.sum()), self.current.views))

    def undo(self) -> bool:
        """Back to the previous state; False when there is none."""
        if len(self.states) < 2:
            return False
        self.states.pop()
        self.rev = next(_REVISIONS)
        return True

    def clear(self) -> None:
        """An empty mask and no prompts (undoable)."""
        empty = pack(np.zeros(self.shape, bool))
        self._push(DraftState((), empty, empty, 0))
