"""The flags shared by ``pap predict``, ``pap eval`` and ``pap dataset pseudo``: pipeline options, method, models.

Below `pap_agent.cli` so the data tools' commands use them without importing the ``pap`` command.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from pathlib import Path

from .config import PapConfig, get_preset
from .preflight import nonnegative_int, positive_float


def add_config_flags(p: argparse.ArgumentParser) -> None:
    """One flag per `PapConfig` option (``--grid-cols 5``), default None (the preset's value)."""
    g = p.add_argument_group("pipeline options (default: the preset's value)")
    hints = typing.get_type_hints(PapConfig)
    for f in dataclasses.fields(PapConfig):
        if f.name == "preset":
            continue
        text = f.metadata.get("help", "").replace("%", "%%")  # argparse formats help with %
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        choices = typing.get_args(kind) if typing.get_origin(kind) is typing.Literal else None
        if kind is bool:
            g.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=text)
        else:
            typ = str if choices else kind
            g.add_argument(flag, type=typ, choices=choices, default=None, help=f"{text} (paper: {f.default})")


def config_from_args(args: argparse.Namespace) -> PapConfig:
    """The preset named by ``--preset`` with every given option flag applied.

    ``--grounder`` (a method as the grounding stage) brings that method's own
    SAM-2 call, ``--point-pairing zip --multimask best``, unless those flags are given.
    """
    overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(PapConfig) if f.name != "preset" and getattr(args, f.name, None) is not None}
    if getattr(args, "grounder", None):
        overrides.setdefault("point_pairing", "zip")
        overrides.setdefault("multimask", "best")
    return get_preset(args.preset, **overrides)


def add_run_flags(p: argparse.ArgumentParser, unit: str) -> None:
    """``--max-errors``, ``--allow-mismatch`` and ``--no-progress`` of a resumable run over ``unit`` (samples, questions)."""
    p.add_argument("--max-errors", type=nonnegative_int, default=20, help=f"stop after this many {unit} in a row hit a backend error (default: 20; 0: never stop)")
    p.add_argument("--allow-mismatch", action="store_true", help="continue a run folder made with other options, backends, dataset, versions or code (recorded in run.json; reports flag the run as mixed)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_method_flags(p: argparse.ArgumentParser) -> None:
    """``--method`` and ``--grounder``."""
    from .methods import GROUNDER_NAMES, METHOD_NAMES

    g = p.add_argument_group("method")
    g.add_argument("--method", choices=METHOD_NAMES, default="pap", help="pap (default), or a perspective baseline run on the ERP as the paper's appendix runs it (official code step by step; docs/methods.md)")
    g.add_argument("--grounder", choices=GROUNDER_NAMES, help="PAP with this method as its grounding stage: its boxes and points on each gaze view, then SAM-2; its model from --detector-base-url/--detector-model or --detector qwen:PATH")
    g.add_argument("--method-input", choices=["resized", "original"], default="resized", help="vision-reasoner / affordance-r1: resized (default): the method is handed the ERP at 840x840 and SAM-2 segments that; original: the VLM still gets 840x840, SAM-2 the full-resolution ERP with the boxes scaled up")


def add_model_flags(p: argparse.ArgumentParser) -> None:
    """The model flags of ``pap predict`` / ``pap eval`` / ``pap dataset pseudo`` (VLM, detector, segmenter, device)."""
    m = p.add_argument_group("models")
    m.add_argument("--vlm-base-url", help="OpenAI-compatible server for the VLM, e.g. http://localhost:8000/v1")
    m.add_argument("--vlm-model", help="model name on that server")
    m.add_argument("--vlm-api-key-env", default="OPENAI_API_KEY", help="environment variable holding the API key (default: OPENAI_API_KEY; the key is never recorded)")
    m.add_argument("--vlm-timeout", type=positive_float, default=120.0, help="seconds per request to a server, the reachability probe included (default: 120)")
    m.add_argument("--vlm-retries", type=nonnegative_int, default=3, help="retries after timeouts and server errors (default: 3)")
    m.add_argument("--vlm-json-schema", action="store_true", help="ask the server for schema-constrained JSON")
    m.add_argument("--scripted-vlm", type=Path, help="replay answers from a file (JSON list, or answers separated by '---' lines)")
    m.add_argument("--vlm", help="in-process VLM: qwen:PATH (Qwen3-VL / Qwen2.5-VL folder or hub id)")
    m.add_argument("--detector", help="rex-omni-http (default: served like the VLM), rex-omni:PATH, owlv2:PATH, grounding-dino:PATH, or color:R,G,B (a stand-in)")
    m.add_argument("--detector-base-url", help="server for rex-omni-http (default: --vlm-base-url)")
    m.add_argument("--detector-model", default="IDEA-Research/Rex-Omni", help="model name for rex-omni-http")
    m.add_argument("--segmenter", help="sam2[:PATH] (default), sam[:PATH], or box (fills detector boxes; a stand-in)")
    m.add_argument("--device", help="torch device for in-process models: cpu, cuda, cuda:N, mps (default: cuda, mps, then cpu)")
    m.add_argument("--dtype", choices=["float32", "bfloat16", "float16"], help="torch dtype the in-process models' weights load in (SAM / SAM-2 stay float32 unless given)")
    m.add_argument("--segmenter-dtype", choices=["auto", "float32", "bfloat16", "float16"], help="precision of the SAM / SAM-2 call: auto (bf16 autocast on CUDA), float32 (no autocast), bfloat16/float16 (autocast on any device); default: the method's own (vision-reasoner float32, affordance-r1 and a4-agent bfloat16, pap auto)")
    m.add_argument("--vlm-generation-config", type=Path, help="the served VLM checkpoint's generation_config.json (a4-agent's local thinker asks with its sampling values; default: looked up by --vlm-model in a local folder or the Hugging Face cache, else greedy)")
