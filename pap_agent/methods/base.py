"""The ``Method`` protocol: a whole affordance method, from an ERP panorama and a task to a mask on it.

A method owns every step its official code takes: the image it sends (the
paper's resize of the ERP, appendix "Details of the Implementation of
Baseline Methods"), the prompt, the decoding settings, the answer parser and
what an unusable answer becomes, the segmenter call, and the way the mask
returns onto the full panorama. It gets the project's backends (a VLM, a
detector, a segmenter; `pap_agent.backends`) and asks each one as its
official code does (`ChatRequest`).

An adapter for another method (LISA, AffordanceVLM, OV-Seg, ...) is a class
with a ``name``, ``identity()`` and ``predict(...)`` returning a
`MethodPrediction` (or anything with its attributes).
"""

from __future__ import annotations

import dataclasses
from typing import Protocol, runtime_checkable

import numpy as np
import panogeo as pg

from ..backends.base import ChatRequest, Prompt, ViewAware
from ..failures import Failure, FailureKind, backend_failure
from ..imaging import PanoramaSource, resize


@runtime_checkable
class Method(Protocol):
    """A method evaluated by ``pap predict`` / ``pap eval --method NAME``."""

    name: str
    needs: tuple[str, ...]  # the backends it uses, of "vlm", "detector", "segmenter"

    def identity(self) -> dict:
        """What decides its results, recorded in a run's identity (compared on resume and merge)."""
        ...

    def predict(self, image, task: str, config, *, vlm, detector, segmenter):
        """The mask of ``task`` on the full panorama ``image`` (path, array or PanoramaSource).

        Returns a `MethodPrediction` (or the pipeline's ``Prediction``):
        failures and backend errors recorded, never raised.
        """
        ...


@dataclasses.dataclass
class MethodPrediction:
    """One query's result for a perspective method run on the (resized) panorama.

    Attributes:
      mask: ``(H, W)`` bool on the full-resolution panorama.
      task: the question.
      method: the method's name.
      sent_size: ``(width, height)`` of the image the method was sent.
      prompt: what the VLM was asked.
      answer: what the VLM said.
      prompts: the segmenter prompts, in pixels of the image segmented (the sent image, or the
        full-resolution ERP under ``method_input="original"``).
      object_name: what the answer named (methods that name one).
      failure: why the mask is empty (typed), else None.
      errors: backend errors met (the sample is then not a result).
      request: how the VLM was asked, where the method chooses that by the model (A4-Agent's
        thinker: interface, model, decoding); None otherwise.
    """

    mask: np.ndarray
    task: str
    method: str
    sent_size: tuple[int, int]
    prompt: str = ""
    answer: str = ""
    prompts: list[Prompt] = dataclasses.field(default_factory=list)
    object_name: str = ""
    failure: Failure | None = None
    errors: tuple[Failure, ...] = ()
    detections: dict | None = None
    request: dict | None = None

    cells: tuple[int, ...] = ()  # no grid routing
    follow: tuple = ()  # no follow_mask rounds
    view_count: int = 1  # one image grounded: the resized panorama

    @property
    def errored(self) -> bool:
        """True when a backend error happened."""
        return bool(self.errors)

    def trace(self) -> dict:
        """Everything that happened, JSON-friendly (no pixels)."""
        return dict(
            method=self.method, task=self.task, erp_size=[int(self.mask.shape[1]), int(self.mask.shape[0])], sent_size=list(self.sent_size),
            prompt=self.prompt, answer=self.answer, object_name=self.object_name, detections=self.detections,
            segmenter_prompts=[p.to_dict() for p in self.prompts], mask_pixels=int(self.mask.sum()), request=self.request,
            failure=None if self.failure is None else self.failure.to_dict(), errors=[e.to_dict() for e in self.errors],
        )


def pil_resize(image: np.ndarray, size: tuple[int, int], resample: str) -> np.ndarray:
    """``image`` resized to ``size = (width, height)`` by Pillow's ``resample`` filter ("bilinear", "lanczos"), as the official code does."""
    from PIL import Image

    filters = {"bilinear": Image.Resampling.BILINEAR, "lanczos": Image.Resampling.LANCZOS}
    pil = Image.fromarray(np.ascontiguousarray(image))
    return np.asarray(pil if pil.size == tuple(size) else pil.resize(tuple(size), filters[resample]))


def send_image(image, size: tuple[int, int], resample: str) -> tuple[PanoramaSource, np.ndarray]:
    """The panorama source and the image a method is sent: the full-resolution ERP resized to ``size``."""
    from ..imaging import as_source

    src = as_source(image)
    return src, pil_resize(src.full(), size, resample)


def mask_on_erp(mask: np.ndarray, erp_hw: tuple[int, int]) -> np.ndarray:
    """A mask of the sent image back onto the full panorama: nearest-neighbour resize (the metric protocol's)."""
    return resize(np.asarray(mask, bool), erp_hw[1], erp_hw[0])


def announce_whole(backends, image_hw: tuple[int, int], erp_hw: tuple[int, int]) -> None:
    """Tell view-aware backends (oracles) that the next image is the whole ERP resized to ``image_hw``."""
    window = pg.ErpWindow(0, 0, erp_hw[0], erp_hw[1], erp_hw)
    for b in {id(b): b for b in backends if isinstance(b, ViewAware)}.values():
        b.on_view(None, window, image_hw, erp_hw)


def with_request(vlm, requests: dict[str, ChatRequest]):
    """``vlm`` asked as the method's official code asks over its transport (``"http"`` or ``"in-process"``).

    A VLM without ``with_request`` (scripted answers, oracles) is used as it is.
    """
    if not hasattr(vlm, "with_request"):
        return vlm
    return vlm.with_request(requests.get(getattr(vlm, "transport", "http"), requests["http"]))


def segment_union(segmenter, image: np.ndarray, prompts: list[Prompt]) -> tuple[np.ndarray, Failure | None]:
    """The OR of the best-of-three masks of every prompt (SAM-2 ``multimask_output=True``, argmax score) and an error if any."""
    if not prompts:
        return np.zeros(image.shape[:2], bool), None
    try:
        masks = np.asarray(segmenter.segment(image, prompts, multimask="best"), bool)
    except Exception as e:  # noqa: BLE001 - a backend error, recorded
        return np.zeros(image.shape[:2], bool), backend_failure("segmentation", e)
    return masks.reshape(-1, *image.shape[:2]).any(axis=0), None


def segment_onto_erp(out: "MethodPrediction", segmenter, image: np.ndarray, prompts: list[Prompt], erp_hw: tuple[int, int]) -> "MethodPrediction":
    """``out`` with the union of ``prompts``' masks in ``image`` (the sent image) put onto the panorama, or the failure."""
    out.prompts = prompts
    mask, error = segment_union(segmenter, image, prompts)
    if error is not None:
        out.failure, out.errors = error, (error,)
        return out
    out.mask = mask_on_erp(mask, erp_hw)
    if not out.mask.any():
        out.failure = Failure(FailureKind.EMPTY_MASK, "segmentation", f"the segmenter returned empty masks for {len(prompts)} prompt(s)")
    return out


def ordered_box(box) -> np.ndarray:
    """``x0, y0, x1, y1`` with ``x0 <= x1`` and ``y0 <= y1`` (a model may answer them swapped; SAM takes the box's corners)."""
    b = np.asarray(box, np.float32).reshape(4)
    return np.array([min(b[0], b[2]), min(b[1], b[3]), max(b[0], b[2]), max(b[1], b[3])], np.float32)
