"""Methods that answer ``<answer>[{"bbox_2d": [...], "point_2d": [...]}, ...]</answer>`` (VisionReasoner, Affordance-R1).

Both are Qwen2.5-VL-7B fine-tunes from the Seg-Zero line with the same
inference: the image resized to 840x840 (PIL bilinear, aspect ratio not kept),
one user turn (image, then the filled template), greedy decoding, the answer
parsed by the same regular expression and ``json.loads``, every box with its
point prompted to SAM-2 (best of three by score), the masks OR-ed. They differ
in the template, the question's normalisation, the token budget and the precision of
the SAM-2 call (`vision_reasoner`, `affordance_r1`).

Where SAM-2 runs (``method_input``, ``--method-input``). The official code resizes the
image it is given to 840x840 for the VLM, scales the answer by ``W / 840``, ``H / 840``
and segments the image it was given (VisionReasoner ``vision_reasoner_model.py:198,246``,
Affordance-R1 ``evaluation_aff_r1.py:197-198,216``). ``"resized"`` (the default; the paper
says it resized the ERP to the training resolution): the method is handed the ERP already
resized to 840x840, so the official resize inside is the identity, SAM-2 segments that
840x840 image and the mask returns onto the panorama by nearest neighbour. ``"original"``:
the method is handed the full-resolution ERP; the VLM still gets it resized to 840x840, the
boxes and points are scaled up by ``W / 840``, ``H / 840`` with the official rounding, and
SAM-2 segments the full-resolution ERP.
"""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np

from ..backends.base import ChatRequest, Detections, Prompt
from ..failures import Failure, FailureKind, backend_failure
from .base import MethodPrediction, announce_whole, ordered_box, segment_onto_erp, send_image, with_request

METHOD_INPUTS: tuple[str, ...] = ("resized", "original")
"""What a box-and-point method is handed (module docstring): the ERP at 840x840, or the ERP itself."""

ANSWER = re.compile(r"<answer>\s*(.*?)\s*</answer>", re.DOTALL)
"""The official parsers' expression (both repositories)."""


def round_half_up(v: float, factor: float) -> int:
    """``int(v * factor + 0.5)``: the official rounding of answer coordinates (truncates toward zero below -0.5)."""
    return int(v * factor + 0.5)


def parse_box_point_answer(text: str, x_factor: float = 1.0, y_factor: float = 1.0) -> tuple[list[list[int]], list[list[int]], Failure | None]:
    """Boxes and points of an ``<answer>`` JSON list, scaled and rounded as the official parsers do.

    Returns ``(boxes, points, failure)``. ``failure`` is ``no_answer`` for an
    empty answer, ``unparseable`` without ``<answer>...</answer>`` or when
    ``json.loads`` or an item's ``bbox_2d`` / ``point_2d`` fails (the official
    code then has no boxes: an empty mask), and ``nothing_detected`` for an
    empty list.
    """
    if not text or not text.strip():
        return [], [], Failure(FailureKind.NO_ANSWER, "answer", "the VLM answered with empty text")
    m = ANSWER.search(text)
    if not m:
        return [], [], Failure(FailureKind.UNPARSEABLE, "answer", "no <answer>...</answer> in the answer (the official parser then finds no box: an empty mask)")
    try:
        data = json.loads(m.group(1))
        boxes = [[round_half_up(item["bbox_2d"][i], f) for i, f in enumerate((x_factor, y_factor, x_factor, y_factor))] for item in data]
        points = [[round_half_up(item["point_2d"][0], x_factor), round_half_up(item["point_2d"][1], y_factor)] for item in data]
    except Exception as e:  # noqa: BLE001 - the official code catches everything here too
        return [], [], Failure(FailureKind.UNPARSEABLE, "answer", f"the <answer> JSON does not parse as the official code reads it ({type(e).__name__}: {e}); an empty mask")
    if not boxes:
        return [], [], Failure(FailureKind.NOTHING_DETECTED, "answer", "the answer lists no object")
    return boxes, points, None


def box_point_prompts(boxes, points) -> list[Prompt]:
    """One SAM prompt per answer item: its box with its point (``point_labels=[1]``), pairs zipped."""
    return [Prompt(ordered_box(b), [p]) for b, p in zip(boxes, points)]


@dataclasses.dataclass(frozen=True)
class BoxPointMethod:
    """A ``<answer>`` bbox/point method (module docstring); the fields are its official constants.

    Attributes:
      name: the ``--method`` name.
      template: the prompt with ``{Question}`` and ``{Answer}``, byte for byte.
      answer_example: what the official code puts for ``{Answer}``.
      strip: characters stripped from the lower-cased question.
      request: decoding (same over HTTP and in process).
      size: the square side the image is resized to (the training resolution).
      facts: where each constant is in the official repository (the methods table in docs/methods.md, run identity).
      segmenter: the official SAM-2 checkpoint, ``--segmenter``'s default for the method.
      segmenter_dtype: the precision of the official SAM-2 call, ``--segmenter-dtype``'s default
        (`SEGMENTER_DTYPES`).
      method_input: ``"resized"`` or ``"original"`` (`METHOD_INPUTS`, module docstring).
    """

    name: str
    template: str
    answer_example: str
    strip: str
    request: ChatRequest
    size: int = 840
    facts: tuple[tuple[str, str], ...] = ()
    needs: tuple[str, ...] = ("vlm", "segmenter")
    segmenter: str = "sam2:facebook/sam2-hiera-large"  # the official SAM-2 checkpoint (the default --segmenter)
    segmenter_dtype: str = "float32"
    method_input: str = "resized"

    def __post_init__(self):
        if self.method_input not in METHOD_INPUTS:
            raise ValueError(f"method_input must be one of {list(METHOD_INPUTS)}, got {self.method_input!r}")

    def prompt(self, task: str) -> str:
        """The filled template (``str.format``, as the official code fills it)."""
        return self.template.format(Question=task.lower().strip(self.strip), Answer=self.answer_example)

    def identity(self) -> dict:
        """The method's name and every constant that decides its results."""
        return dict(name=self.name, size=self.size, resize="PIL bilinear", template=self.template, answer_example=self.answer_example, strip=self.strip,
                    request=self.request.to_dict(), segmenter_call="box + point per item, multimask_output=True, argmax score, OR",
                    segmenter_dtype=self.segmenter_dtype, method_input=self.method_input)

    def detect(self, vlm, image: np.ndarray, query: str, target_hw: tuple[int, int] | None = None) -> tuple[Detections, str, Failure | None]:
        """Ask the method about ``image`` (already at its size) for ``query``: ``(detections, answer, failure)``.

        Boxes and points are scaled to ``target_hw`` (default: ``image``'s own
        size) with the official rounding.
        """
        h, w = image.shape[:2]
        th, tw = target_hw or (h, w)
        answer = with_request(vlm, {"http": self.request}).chat(image, self.prompt(query))
        boxes, points, failure = parse_box_point_answer(answer, tw / w, th / h)
        b = np.asarray([ordered_box(x) for x in boxes], np.float32).reshape(-1, 4)
        return Detections(boxes=b, points=np.asarray(points, np.float32).reshape(-1, 2), query=query), answer, failure

    def predict(self, image, task: str, config=None, *, vlm, detector=None, segmenter) -> MethodPrediction:
        """The official inference: the VLM on the ERP resized to ``size`` x ``size``; SAM-2 on that image or the full ERP (``method_input``); the mask on the ERP."""
        src, sent = send_image(image, (self.size, self.size), "bilinear")
        erp_hw = src.shape
        original = self.method_input == "original"
        out = MethodPrediction(np.zeros(erp_hw, bool), task, self.name, (self.size, self.size), prompt=self.prompt(task))
        announce_whole([vlm], sent.shape[:2], erp_hw)
        announce_whole([segmenter], erp_hw if original else sent.shape[:2], erp_hw)
        try:
            # original: x_factor = W / 840, y_factor = H / 840 (vision_reasoner_model.py:246, evaluation_aff_r1.py:197-198)
            det, out.answer, out.failure = self.detect(vlm, sent, task, target_hw=erp_hw if original else None)
        except Exception as e:  # noqa: BLE001 - a backend error, recorded
            out.failure = backend_failure("answer", e)
            out.errors = (out.failure,)
            return out
        out.detections = det.to_dict()
        if out.failure is not None:
            return out
        # set_image on the image the official code was given (vision_reasoner_model.py:198, evaluation_aff_r1.py:216)
        return segment_onto_erp(out, segmenter, src.full() if original else sent, box_point_prompts(det.boxes, det.points), erp_hw)
