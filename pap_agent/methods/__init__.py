"""Whole affordance methods behind one protocol (`base`): PAP and the paper's perspective baselines.

``pap`` is the pipeline; ``vision-reasoner``, ``affordance-r1`` and ``a4-agent``
follow their official inference code on the ERP resized as the paper's
appendix says. ``get_method(name)`` returns one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .base import Method, MethodPrediction

METHOD_NAMES = ("pap", "vision-reasoner", "affordance-r1", "a4-agent")
GROUNDER_NAMES = ("vision-reasoner", "affordance-r1")
"""Methods that can be PAP's grounding stage (``--grounder``): they answer boxes and points."""

METHOD_INPUT_NAMES = GROUNDER_NAMES
"""Methods with a ``method_input`` (``--method-input resized|original``: where their SAM-2 runs)."""


def get_method(name: str, method_input: str = "resized") -> Method:
    """The method called ``name`` (one of `METHOD_NAMES`); ValueError otherwise.

    ``method_input="original"`` (VisionReasoner, Affordance-R1 only): the VLM gets the ERP
    resized to 840x840 and SAM-2 the full-resolution ERP (`box_point_json`).
    """
    if method_input != "resized":
        if name not in METHOD_INPUT_NAMES:
            raise ValueError(f"method_input {method_input!r}: only {', '.join(METHOD_INPUT_NAMES)} have one (got method {name!r})")
        import dataclasses

        return dataclasses.replace(get_method(name), method_input=method_input)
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


def __getattr__(name: str):
    # The protocol and its result load on first use: ``pap --help`` reads only the names above,
    # and must work without the agent extra (cv2, torch, ...) to say which extra a command needs.
    if name in ("Method", "MethodPrediction"):
        from . import base

        return getattr(base, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["GROUNDER_NAMES", "METHOD_INPUT_NAMES", "METHOD_NAMES", "Method", "MethodPrediction", "get_method"]
