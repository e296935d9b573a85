"""What a run records for the oracles that answer in a baseline's own format (``pap eval --oracle``)."""

from __future__ import annotations


def oracle_backends(base: dict, method: str = "pap", grounder: str | None = None) -> dict:
    """The oracle entries of a run's backends for ``method`` (and a grounder inside PAP); ``base``: PAP's own oracles."""
    if method == "pap" and not grounder:
        return base
    answers = {"a4-agent": "A4-Agent's thinker JSON from the GT (object_part = the object's name)"}.get(method, "<answer> JSON: the GT's box and a point of it in pixels of the image sent")
    out = dict(base, vlm=dict(kind=f"oracle-{method}-format", answers=answers)) if method != "pap" else dict(base)
    if grounder:
        out["detector"] = dict(kind=f"oracle-{grounder}-format", answers="<answer> JSON: the GT's box and a point of it as each gaze view, resized to 840x840, shows it")
    return out


def answer_oracle(gt, object_name: str, method: str):
    """An oracle VLM answering in ``method``'s own format from the GT (`AnswerOracle`)."""
    from ..backends.oracle import AnswerOracle

    return AnswerOracle(gt, object_name, "a4_agent" if method == "a4-agent" else "box_point")


def grounder_oracle(gt, object_name: str, grounder: str):
    """PAP's grounding stage answered by ``grounder``'s format from the GT as each gaze view shows it."""
    from . import get_method
    from .grounder import GrounderDetector

    return GrounderDetector(get_method(grounder), answer_oracle(gt, object_name, grounder))
