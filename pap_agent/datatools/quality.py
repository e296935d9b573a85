"""Quality signals of a pseudo-label, and the ``--min-quality`` rules that keep or drop it.

Every signal comes from the prediction itself (`quality_signals`); none
needs ground truth. Higher is better for the five that rules can test:

- ``detector_score``: the best score among the detections grounding kept, over all views;
- ``segmenter_score``: the segmenter's own score of its masks (SAM/SAM-2: the mask decoder's
  predicted IoU), the lowest over the prompts of the views holding a mask (a label is as good as
  its weakest mask); None for segmenters without scores (the box and fill stand-ins, oracles);
- ``view_agreement``: where two gaze views overlap on the sphere, the IoU of
  their masks inside the overlap (the worst pair); None when no two views
  overlap with a mask in the overlap;
- ``border_free``: the share of the gaze views holding a mask whose mask does
  not touch the view's border (`panogeo.view_border_contact`; 1: the
  object is seen whole in every view; less: it may go on outside a view);
- ``mask_fraction``: the share of the panorama's pixels the mask covers
  (``sphere_fraction`` is the share of the sphere, recorded beside it).
"""

from __future__ import annotations

import numpy as np
import panogeo as pg

RULE_KEYS = ("detector_score", "segmenter_score", "view_agreement", "border_free", "mask_fraction")
AGREEMENT_HEIGHT = 256
"""ERP height on which view masks are compared (the signal, not the label, is computed at this size)."""


def quality_signals(pred, *, agreement_height: int = AGREEMENT_HEIGHT) -> dict:
    """The quality signals of a `Prediction`, computed from its views (module docstring).

    A prediction without views (a baseline `MethodPrediction`) gets only the mask area.

    Returns:
      ``{"views", "views_with_mask", "border_touching_views", "border_free",
      "detector_score", "segmenter_score", "view_agreement", "mask_fraction", "sphere_fraction"}``;
      floats rounded to 6 digits, None where a signal does not apply.
    """
    views = getattr(pred, "views", ())  # a baseline method's prediction has none
    with_mask = [v for v in views if v.grounding.mask.any()]
    gazed = [v for v in with_mask if v.camera is not None]  # not the ERP crops
    touching = sum(bool(pg.view_border_contact(v.grounding.mask, v.camera)) for v in gazed)
    scores = [float(s) for v in views for s in np.asarray(v.grounding.kept.scores)]
    mask_scores = [float(s) for v in with_mask if v.grounding.mask_scores is not None for s in v.grounding.mask_scores]
    hw = (agreement_height, 2 * agreement_height)
    projected = [pg.backproject(v.grounding.mask, v.camera, hw) for v in gazed]
    ious = []
    for i in range(len(projected)):
        for j in range(i + 1, len(projected)):
            (mi, vi), (mj, vj) = projected[i], projected[j]
            both = vi & vj
            union = ((mi | mj) & both).sum()
            if union:
                ious.append(float((mi & mj & both).sum() / union))

    def r(x):
        return None if x is None else round(float(x), 6)

    return dict(
        views=len(views), views_with_mask=len(with_mask), border_touching_views=int(touching),
        border_free=r(1 - touching / len(gazed)) if gazed else None, detector_score=r(max(scores)) if scores else None,
        segmenter_score=r(min(mask_scores)) if mask_scores else None,
        view_agreement=r(min(ious)) if ious else None, mask_fraction=r(pred.mask.mean()), sphere_fraction=r(pg.solid_angle_fraction(pred.mask)),
    )


def parse_min_quality(text: str | None) -> dict[str, float]:
    """``"detector_score=0.3,border_free=1"`` -> ``{"detector_score": 0.3, "border_free": 1.0}`` (each: signal >= value).

    Raises:
      ValueError: an unknown key, or a value that is not a number.
    """
    rules: dict[str, float] = {}
    for part in (text or "").split(","):
        if not part.strip():
            continue
        key, sep, value = part.partition("=")
        key = key.strip()
        if not sep or key not in RULE_KEYS:
            raise ValueError(f"--min-quality {text}: each rule is KEY=VALUE with KEY one of {', '.join(RULE_KEYS)}, got {part.strip()!r}")
        try:
            rules[key] = float(value)
        except ValueError:
            raise ValueError(f"--min-quality {text}: {key} needs a number, got {value.strip()!r}") from None
    return rules


def quality_failure(signals: dict, rules: dict[str, float]) -> str | None:
    """Why ``signals`` fail ``rules`` (every failing rule, e.g. ``"detector_score 0.12 < 0.3"``), or None when they pass.

    A signal that does not apply (None: one view, so no agreement) passes its rule.
    """
    failing = [f"{k} {signals[k]:g} < {v:g}" for k, v in rules.items() if signals.get(k) is not None and signals[k] < v]
    return "; ".join(failing) or None
