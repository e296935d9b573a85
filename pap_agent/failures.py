"""Why a query produced no mask: a small closed set of kinds, each a method outcome or an error.

Method outcomes (the VLM gave no usable answer, nothing was detected, the
segmenter found nothing) are results: the evaluation scores them by its
failure policy. Errors (a backend could not be reached or crashed, the image
could not be read) say nothing about the method: the evaluation marks the
sample errored, exits non-zero and redoes it on the next run.
"""

from __future__ import annotations

import dataclasses
import enum


class FailureKind(str, enum.Enum):
    """The kinds of failure; the value is the stable name written to traces and results."""

    NO_ANSWER = "no_answer"  # the VLM answered with empty text
    UNPARSEABLE = "unparseable"  # no JSON, or JSON that does not load (strict parser)
    NO_CELLS = "no_cells"  # the answer names no valid grid cell
    NO_OBJECT = "no_object"  # the answer names no object
    NOTHING_DETECTED = "nothing_detected"  # the detector found nothing it was allowed to keep
    EMPTY_MASK = "empty_mask"  # the segmenter returned empty masks
    BACKEND_ERROR = "backend_error"  # a model backend raised (unreachable, timeout, 5xx, out of memory, bug)
    IMAGE_UNUSABLE = "image_unusable"  # the panorama could not be read or is not 2:1

    @property
    def is_error(self) -> bool:
        """True for infrastructure / input errors, which are not results of the method."""
        return self in (FailureKind.BACKEND_ERROR, FailureKind.IMAGE_UNUSABLE)


@dataclasses.dataclass(frozen=True)
class Failure:
    """One failure: its kind, the stage it happened in and a human-readable message."""

    kind: FailureKind
    stage: str  # "load", "routing", "gaze", "detection", "segmentation"
    message: str

    @property
    def is_error(self) -> bool:
        """See `FailureKind.is_error`."""
        return self.kind.is_error

    def __str__(self) -> str:
        return f"{self.kind.value} ({self.stage}): {self.message}"

    def to_dict(self) -> dict:
        """JSON-friendly form: ``{"kind", "stage", "message", "is_error"}``."""
        return dict(kind=self.kind.value, stage=self.stage, message=self.message, is_error=self.is_error)

    @classmethod
    def from_dict(cls, d: dict) -> "Failure":
        """Inverse of `to_dict`."""
        return cls(FailureKind(d["kind"]), d["stage"], d["message"])


def backend_failure(stage: str, exc: BaseException) -> Failure:
    """The failure for an exception raised by a backend at ``stage``."""
    return Failure(FailureKind.BACKEND_ERROR, stage, f"{type(exc).__name__}: {exc}")
