"""Backend protocols and the data they exchange: a new model is one small class.

Image coordinates
    Every box and point a detector returns or a segmenter receives is in
    *image coordinates*: continuous ``(x, y)`` = (column, row) with the
    origin at the top-left **corner** of the image. Pixel ``(row j, col i)``
    covers ``[i, i + 1) x [j, j + 1)``, its centre is ``(i + 0.5, j + 0.5)``
    and the whole image spans ``[0, W] x [0, H]``. This is the convention of
    SAM / SAM-2, OWLv2, Grounding DINO and Rex-Omni, so model outputs pass
    through unchanged. panogeo places pixel centres on integers
    (`panogeo.conventions`): `to_pixel_centers` converts.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, Protocol, Sequence, runtime_checkable

import numpy as np

MultimaskPolicy = Literal["auto", "best", "single"]
"""How a SAM-style segmenter turns one prompt into one mask.

``"auto"`` (SAM's own guidance): one mask for a box or several points (an
unambiguous prompt), three candidates and the highest predicted IoU for a
lone point. ``"best"``: always three candidates, highest predicted IoU (the
PAP authors' code). ``"single"``: always one mask.
"""

MULTIMASK_POLICIES: tuple[str, ...] = ("auto", "best", "single")


def to_pixel_centers(xy: np.ndarray) -> np.ndarray:
    """Image coordinates (pixel corners at integers) to panogeo's pixel-centre coordinates: ``xy - 0.5``."""
    return np.asarray(xy, np.float64) - 0.5


def _names(names, n: int, default: str, what: str) -> tuple[str, ...]:
    if names is None or (not isinstance(names, str) and len(names) == 0 and n):
        return (default,) * n
    names = (names,) * n if isinstance(names, str) else tuple(str(x) for x in names)
    if len(names) != n:
        raise ValueError(f"{n} {what} but {len(names)} names")
    return names


@dataclasses.dataclass
class Detections:
    """Detector output for one image, in image coordinates (module docstring).

    Attributes:
      boxes: ``(n, 4)`` float32 ``x0, y0, x1, y1``.
      scores: ``(n,)`` float32 (1 where the model gives none).
      points: ``(m, 2)`` float32 ``x, y`` (Rex-Omni's pointing answers; may be empty).
      query: the text query that produced them.
      box_names: the category the model named for each box (Rex-Omni answers
        with a name per group; other detectors repeat the query).
      point_names: the category the model named for each point, as ``box_names``.
      box_categories: the categories the box answer named, in the order they first
        appear, those given no box included (Rex-Omni's ``<|box_start|>None<|box_end|>``;
        the keys of the official parser's dict, in order). Default: the distinct
        names of the boxes, in order.
      point_categories: the categories the point answer named, as ``box_categories``
        (default: the distinct names of the points, in order).
    """

    boxes: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 4), np.float32))
    scores: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0,), np.float32))
    points: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2), np.float32))
    query: str = ""
    box_names: tuple[str, ...] | None = None
    point_names: tuple[str, ...] | None = None
    box_categories: tuple[str, ...] | None = None
    point_categories: tuple[str, ...] | None = None

    def __post_init__(self):
        self.boxes = np.asarray(self.boxes, np.float32).reshape(-1, 4)
        self.scores = np.asarray(self.scores, np.float32).reshape(-1)
        self.points = np.asarray(self.points, np.float32).reshape(-1, 2)
        if len(self.scores) != len(self.boxes):
            if len(self.scores) == 0:
                self.scores = np.ones(len(self.boxes), np.float32)
            else:
                raise ValueError(f"{len(self.boxes)} boxes but {len(self.scores)} scores")
        self.box_names = _names(self.box_names, len(self.boxes), self.query, "boxes")
        self.point_names = _names(self.point_names, len(self.points), self.query, "points")
        self.box_categories = tuple(dict.fromkeys(self.box_names)) if self.box_categories is None else tuple(str(c) for c in self.box_categories)
        self.point_categories = tuple(dict.fromkeys(self.point_names)) if self.point_categories is None else tuple(str(c) for c in self.point_categories)

    def __len__(self) -> int:
        """Number of boxes, or of points when there is no box."""
        return len(self.boxes) or len(self.points)

    def select(self, boxes=None, points=None) -> "Detections":
        """The detections at the given box / point indices (all when None)."""
        b = np.arange(len(self.boxes)) if boxes is None else np.asarray(boxes, int).reshape(-1)
        p = np.arange(len(self.points)) if points is None else np.asarray(points, int).reshape(-1)
        return Detections(self.boxes[b], self.scores[b], self.points[p], self.query, tuple(self.box_names[i] for i in b), tuple(self.point_names[i] for i in p), self.box_categories, self.point_categories)

    def top(self, k: int | None, threshold: float = 0.0) -> "Detections":
        """The ``k`` best boxes (all when None) with score >= ``threshold``, best first; points kept."""
        keep = np.flatnonzero(self.scores >= threshold)
        keep = keep[np.argsort(-self.scores[keep], kind="stable")][:k]
        return self.select(boxes=keep)

    def named(self, name: str) -> "Detections":
        """Only the boxes and points whose category is exactly ``name`` (the authors' rule)."""
        return self.select([i for i, n in enumerate(self.box_names) if n == name], [i for i, n in enumerate(self.point_names) if n == name])

    def to_dict(self) -> dict:
        """JSON-friendly form (coordinates rounded to 0.01 px)."""
        return dict(
            query=self.query,
            boxes=self.boxes.round(2).tolist(),
            scores=self.scores.round(4).tolist(),
            points=self.points.round(2).tolist(),
            box_names=list(self.box_names),
            point_names=list(self.point_names),
            box_categories=list(self.box_categories),
            point_categories=list(self.point_categories),
        )


@dataclasses.dataclass(frozen=True)
class Prompt:
    """One object to segment: an optional box and any number of labelled points (image coordinates).

    Attributes:
      box: ``(4,)`` float ``x0, y0, x1, y1`` or None.
      points: ``(k, 2)`` float ``x, y``.
      labels: ``(k,)`` int, 1 for a foreground point, 0 for a background point.
    """

    box: np.ndarray | None = None
    points: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2), np.float32))
    labels: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0,), np.int64))

    def __post_init__(self):
        box = None if self.box is None else np.asarray(self.box, np.float32).reshape(4)
        points = np.asarray(self.points, np.float32).reshape(-1, 2)
        labels = np.asarray(self.labels, np.int64).reshape(-1)
        if len(labels) == 0 and len(points):
            labels = np.ones(len(points), np.int64)
        if len(labels) != len(points):
            raise ValueError(f"{len(points)} points but {len(labels)} labels")
        if box is None and len(points) == 0:
            raise ValueError("a prompt needs a box or at least one point")
        if box is not None and not (box[2] >= box[0] and box[3] >= box[1]):
            raise ValueError(f"box must be x0, y0, x1, y1 with x1 >= x0 and y1 >= y0, got {box.tolist()}")
        object.__setattr__(self, "box", box)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "labels", labels)

    def lone_point(self) -> bool:
        """True for a single point and no box (the one ambiguous prompt)."""
        return self.box is None and len(self.points) == 1

    def shifted(self, dx: float, dy: float, scale: float = 1.0) -> "Prompt":
        """The prompt in an image cropped at ``(dx, dy)`` and then resized by ``scale``."""
        off = np.array([dx, dy], np.float32)
        box = None if self.box is None else (self.box - np.tile(off, 2)) * scale
        return Prompt(box, (self.points - off) * scale, self.labels)

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return dict(box=None if self.box is None else self.box.round(2).tolist(), points=self.points.round(2).tolist(), labels=self.labels.tolist())


@dataclasses.dataclass(frozen=True)
class ChatRequest:
    """How a method's official code asks its VLM: decoding, token budget, message order, image encoding.

    Attributes:
      max_tokens: new tokens at most (``max_tokens`` over HTTP, ``max_new_tokens`` in process).
      temperature: 0 for greedy decoding; None leaves sampling to the server's or
        checkpoint's defaults (``generation_config.json``); > 0 samples.
      text_first: the text before the image in the user turn (default: image first).
      image_encoding: how the image travels (`encoding`).
      sampling: further sampling parameters sent as they are, ``(("top_p", 0.001), ("top_k", 1), ...)``
        (a checkpoint's ``generation_config.json`` values asked for over HTTP; empty: none).
    """

    max_tokens: int
    temperature: float | None = 0.0
    text_first: bool = False
    image_encoding: str = "png"
    sampling: tuple[tuple[str, float], ...] = ()

    def to_dict(self) -> dict:
        """JSON-friendly form (``sampling`` as a dict), as run identities record it."""
        return dict(max_tokens=self.max_tokens, temperature=self.temperature, text_first=self.text_first, image_encoding=self.image_encoding, sampling=dict(self.sampling))


@runtime_checkable
class VLM(Protocol):
    """A vision-language model answering one image + prompt."""

    def chat(self, image: np.ndarray, prompt: str, *, system: str | None = None) -> str:
        """Answer ``prompt`` about ``image`` (``(H, W, 3)`` uint8 RGB); ``system`` is an optional system turn."""
        ...


@runtime_checkable
class Detector(Protocol):
    """An open-vocabulary detector; may also define ``detect_batch(images, query)`` (one forward for all)."""

    def detect(self, image: np.ndarray, query: str) -> Detections:
        """Boxes/points of ``query`` in ``image`` (``(h, w, 3)`` uint8 RGB)."""
        ...


@runtime_checkable
class Segmenter(Protocol):
    """A promptable segmenter (SAM-like).

    It may also define ``segment_batch(images, prompts, *, multimask)`` (several images in one
    call) and ``segment_batch_scored(images, prompts, *, multimask)`` (the same, with its own
    score of every mask: ``(masks, scores)`` per image; see `segment_views_scored`).
    """

    def segment(self, image: np.ndarray, prompts: Sequence[Prompt], *, multimask: MultimaskPolicy = "auto") -> np.ndarray:
        """Masks ``(len(prompts), h, w)`` bool for ``image`` (``(h, w, 3)`` uint8 RGB), one per prompt."""
        ...


@runtime_checkable
class ViewAware(Protocol):
    """Optional: a detector or segmenter told where each image it gets comes from (oracles use it)."""

    def on_view(self, camera, window, image_hw: tuple[int, int], erp_hw: tuple[int, int], *, crop=None) -> None:
        """The next image is a gaze view of ``camera`` (a single panogeo.Camera) or the ERP crop ``window``.

        ``image_hw`` is that view's size; ``crop`` (``x0, y0, x1, y1`` pixels,
        end exclusive) is set when the segmenter gets only that part of it.
        """
        ...


class BackendError(RuntimeError):
    """A backend could not answer (server unreachable, timeout, HTTP 5xx after retries, bad reply).

    Infrastructure, not a result of the method: the evaluation marks the
    sample errored and redoes it on the next run.
    """


def detect_views(detector: Detector, images: Sequence[np.ndarray], query: str) -> list[Detections]:
    """``detector`` on several images: one ``detect_batch`` call when the backend has it, else a loop."""
    batch = getattr(detector, "detect_batch", None)
    if batch is not None and len(images) > 1:
        out = list(batch(list(images), query))
        if len(out) != len(images):
            raise BackendError(f"detect_batch returned {len(out)} results for {len(images)} images")
        return out
    return [detector.detect(im, query) for im in images]


def segment_views(segmenter: Segmenter, images: Sequence[np.ndarray], prompts: Sequence[Sequence[Prompt]], multimask: MultimaskPolicy = "auto") -> list[np.ndarray]:
    """``segmenter`` on several images with their prompts: one ``segment_batch`` call when available.

    Images without prompts get an empty ``(0, h, w)`` result without a model call.
    """
    return [m for m, _ in segment_views_scored(segmenter, images, prompts, multimask)]


def segment_views_scored(segmenter: Segmenter, images: Sequence[np.ndarray], prompts: Sequence[Sequence[Prompt]], multimask: MultimaskPolicy = "auto") -> list[tuple[np.ndarray, np.ndarray | None]]:
    """`segment_views` with the segmenter's own score of every mask: ``(masks, scores)`` per image.

    ``scores`` is ``(len(prompts),)`` float (SAM/SAM-2: the decoder's predicted IoU) from a
    segmenter with ``segment_batch_scored(images, prompts, *, multimask)``, else None.

    Raises:
      BackendError: masks or scores of the wrong shape, or scores that are not finite.
    """
    todo = [i for i, p in enumerate(prompts) if len(p)]
    out: list[tuple[np.ndarray, np.ndarray | None]] = [(np.zeros((0, *im.shape[:2]), bool), None) for im in images]
    scored = getattr(segmenter, "segment_batch_scored", None)
    batch = getattr(segmenter, "segment_batch", None)
    if scored is not None and todo:
        res = list(scored([images[i] for i in todo], [list(prompts[i]) for i in todo], multimask=multimask))
    elif batch is not None and len(todo) > 1:
        res = [(m, None) for m in batch([images[i] for i in todo], [list(prompts[i]) for i in todo], multimask=multimask)]
    else:
        res = [(segmenter.segment(images[i], list(prompts[i]), multimask=multimask), None) for i in todo]
    if len(res) != len(todo):
        raise BackendError(f"the segmenter returned {len(res)} results for {len(todo)} images")
    for i, (m, sc) in zip(todo, res, strict=True):
        m = np.asarray(m, bool)
        m = m[None] if m.ndim == 2 else m
        if m.shape != (len(prompts[i]), *images[i].shape[:2]):
            raise BackendError(f"segmenter returned masks of shape {m.shape}, expected {(len(prompts[i]), *images[i].shape[:2])}")
        if sc is not None:
            sc = np.asarray(sc, np.float32).reshape(-1)
            if sc.shape != (len(prompts[i]),) or not np.isfinite(sc).all():
                raise BackendError(f"segmenter returned scores {sc.tolist()} for {len(prompts[i])} prompt(s): one finite score per prompt expected")
        out[i] = (m, sc)
    return out
