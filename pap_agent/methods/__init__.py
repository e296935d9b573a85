"""Whole affordance methods behind one protocol (:mod:`.base`): PAP and the paper's perspective baselines.

``pap`` is the pipeline; ``vision-reasoner``, ``affordance-r1`` and ``a4-agent``
follow their official inference code on the ERP resized as the paper's
appendix says. ``get_method(name)`` returns one.
"""

from __future__ import annotations

from .base import Method, MethodPrediction

METHOD_NAMES = ("pap", "vision-reasoner", "affordance-r1", "a4-agent")
GROUNDER_NAMES = ("vision-reasoner", "affordance-r1")
"""Methods that can be PAP's grounding stage (``--grounder``): they answer boxes and points."""


def get_method(name: str) -> Method:
    """The method called ``name`` (one of :data:`METHOD_NAMES`); ValueError otherwise."""
    if name == "pap":
        from .pap import METHOD
    elif name == "vision-reasoner":
        from .vision_reasoner import METHOD
    elif name == "affordance-r1":
        from .affordance_r1 import METHOD
    elif name == "a4-agent":
        from .a4_agent import METHOD
    else:
        raise ValueError(f"unknown method {name!r}; choose from {', '.join(METHOD_NAMES)}")
    return METHOD


__all__ = ["GROUNDER_NAMES", "METHOD_NAMES", "Method", "MethodPrediction", "get_method"]
