"""The Affordance-R1 protocol metrics, with explicit failure and empty-GT policies.

Per sample: intersection and union of the binarised prediction (resized to
the GT size with nearest neighbour, > 127) and the GT (> 127).

- gIoU: mean per-sample IoU.
- cIoU: sum of intersections / sum of unions.
- P@50: fraction of samples with IoU > 0.5 (strictly).
- P@50:95: mean over t = 0.50, 0.55, ..., 0.95 of the fraction with IoU > t.

Failure policy (a sample with no prediction): ``zero`` (default: counts as
intersection 0, union |GT|, as Affordance-R1 and VisionReasoner do) or
``exclude`` (dropped, as the authors' script does). Empty-GT policy, for a
sample whose GT is empty: ``zero`` (IoU 0 even for an empty prediction, the
authors' script), ``one`` (empty prediction = IoU 1, LISA) or ``exclude``.
"""

from __future__ import annotations

import dataclasses
from typing import Iterable, Literal

import numpy as np

FailurePolicy = Literal["zero", "exclude"]
EmptyGtPolicy = Literal["zero", "one", "exclude"]
THRESHOLDS = tuple(round(0.5 + 0.05 * i, 2) for i in range(10))


@dataclasses.dataclass(frozen=True)
class SampleScore:
    """The counts of one sample (``failed`` = no prediction at all)."""

    sample_id: str
    intersection: int
    union: int
    gt_pixels: int
    pred_pixels: int
    failed: bool = False
    scene_type: str = ""
    hard: bool = False

    def iou(self, empty_gt: EmptyGtPolicy = "zero") -> float:
        """Intersection over union; an empty-GT, empty-prediction pair gives 0, or 1 under ``"one"``."""
        if self.union == 0:  # both empty
            return 1.0 if empty_gt == "one" else 0.0
        return self.intersection / self.union

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _binary(m) -> np.ndarray:
    a = np.asarray(m)
    if a.ndim == 3:
        a = a[..., 0]
    return a if a.dtype == np.bool_ else a > 127


def score_mask(pred, gt, sample_id: str = "", scene_type: str = "", hard: bool = False) -> SampleScore:
    """Counts for one sample. ``pred`` may be None (failed) and of another size (resized nearest)."""
    g = _binary(gt)
    if pred is None:
        return SampleScore(sample_id, 0, int(g.sum()), int(g.sum()), 0, True, scene_type, hard)
    p = _binary(pred)
    if p.shape != g.shape:
        import cv2

        p = cv2.resize(p.astype(np.uint8), (g.shape[1], g.shape[0]), interpolation=cv2.INTER_NEAREST) > 0
    inter = int(np.count_nonzero(p & g))
    union = int(np.count_nonzero(p | g))
    return SampleScore(sample_id, inter, union, int(g.sum()), int(p.sum()), False, scene_type, hard)


@dataclasses.dataclass(frozen=True)
class Summary:
    """Aggregate metrics (percent) over a set of samples."""

    n: int
    giou: float
    ciou: float
    p50: float
    p50_95: float
    failed: int
    excluded: int
    failure_policy: str
    empty_gt_policy: str

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def summarize(scores: Iterable[SampleScore], failure_policy: FailurePolicy = "zero", empty_gt_policy: EmptyGtPolicy = "zero") -> Summary:
    """gIoU, cIoU, P@50 and P@50:95 (percent) under the given policies."""
    if failure_policy not in ("zero", "exclude"):
        raise ValueError(f"failure_policy must be 'zero' or 'exclude', got {failure_policy!r}")
    if empty_gt_policy not in ("zero", "one", "exclude"):
        raise ValueError(f"empty_gt_policy must be 'zero', 'one' or 'exclude', got {empty_gt_policy!r}")
    kept, excluded, failed = [], 0, 0
    for s in scores:
        failed += s.failed
        if (s.failed and failure_policy == "exclude") or (s.gt_pixels == 0 and empty_gt_policy == "exclude"):
            excluded += 1
            continue
        kept.append(s)
    if not kept:
        return Summary(0, float("nan"), float("nan"), float("nan"), float("nan"), failed, excluded, failure_policy, empty_gt_policy)
    ious = np.array([s.iou(empty_gt_policy) for s in kept])
    inter = sum(s.intersection for s in kept)
    union = sum(s.union for s in kept)
    return Summary(
        n=len(kept),
        giou=100 * float(ious.mean()),
        ciou=100 * (inter / union if union else 0.0),
        p50=100 * float((ious > 0.5).mean()),
        p50_95=100 * float(np.mean([(ious > t).mean() for t in THRESHOLDS])),
        failed=failed,
        excluded=excluded,
        failure_policy=failure_policy,
        empty_gt_policy=empty_gt_policy,
    )


def breakdown(scores: list[SampleScore], **policies) -> dict[str, Summary]:
    """Summaries overall, per scene type, and for Hard / Normal samples."""
    out = {"all": summarize(scores, **policies)}
    for st in sorted({s.scene_type for s in scores}):
        out[f"scene:{st}"] = summarize([s for s in scores if s.scene_type == st], **policies)
    out["hard"] = summarize([s for s in scores if s.hard], **policies)
    out["normal"] = summarize([s for s in scores if not s.hard], **policies)
    return out


def _pct(x: float) -> str:
    return "-" if x != x else f"{x:.2f}"  # NaN (nothing scored) shows as "-"


def markdown_table(rows: dict[str, Summary], title: str = "method") -> str:
    """A table shaped like the paper's Table 2 (gIoU, cIoU, P50, P50-95); "-" where nothing was scored."""
    lines = [f"| {title} | n | gIoU | cIoU | P50 | P50-95 | failed | excluded |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in rows.items():
        lines.append(f"| {name} | {s.n} | {_pct(s.giou)} | {_pct(s.ciou)} | {_pct(s.p50)} | {_pct(s.p50_95)} | {s.failed} | {s.excluded} |")
    return "\n".join(lines)
