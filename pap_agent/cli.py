"""The ``pap`` command line: ``pap predict`` and ``pap demo``.

Every :class:`~pap_agent.config.PapConfig` option has a flag of the same name
(``--grid-cols 5``); ``--preset`` picks the starting point.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import typing
from pathlib import Path

from .config import PRESETS, PapConfig, get_preset

def _add_config_flags(p: argparse.ArgumentParser) -> None:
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
    """The preset named by ``--preset`` with every given option flag applied."""
    overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(PapConfig) if f.name != "preset" and getattr(args, f.name, None) is not None}
    return get_preset(args.preset, **overrides)


def _add_model_flags(p: argparse.ArgumentParser) -> None:
    m = p.add_argument_group("models")
    m.add_argument("--vlm-base-url", help="OpenAI-compatible server for the VLM, e.g. http://localhost:8000/v1")
    m.add_argument("--vlm-model", help="model name on that server")
    m.add_argument("--vlm-api-key-env", default="OPENAI_API_KEY", help="environment variable holding the API key (default: OPENAI_API_KEY)")
    m.add_argument("--vlm-timeout", type=float, default=120.0, help="seconds per VLM request")
    m.add_argument("--vlm-retries", type=int, default=3, help="retries after timeouts and server errors")
    m.add_argument("--vlm-json-schema", action="store_true", help="ask the server for schema-constrained JSON")
    m.add_argument("--scripted-vlm", type=Path, help="replay answers from a file (JSON list, or answers separated by '---' lines)")
    m.add_argument("--vlm", help="in-process VLM: qwen:PATH (Qwen3-VL / Qwen2.5-VL folder or hub id)")
    m.add_argument("--detector", default="rex-omni-http", help="rex-omni-http (served like the VLM), rex-omni:PATH, owlv2:PATH, grounding-dino:PATH, or color:R,G,B (a stand-in)")
    m.add_argument("--detector-base-url", help="server for rex-omni-http (default: --vlm-base-url)")
    m.add_argument("--detector-model", default="IDEA-Research/Rex-Omni", help="model name for rex-omni-http")
    m.add_argument("--segmenter", default="sam2", help="sam2[:PATH], sam[:PATH], or box (fills detector boxes; a stand-in)")
    m.add_argument("--device", help="torch device for in-process models (default: cuda, mps, then cpu)")
    m.add_argument("--dtype", choices=["float32", "bfloat16", "float16"], help="torch dtype for in-process models")


def build_parser() -> argparse.ArgumentParser:
    """The ``pap`` argument parser (predict, eval, demo)."""
    ap = argparse.ArgumentParser(prog="pap", description="Panoramic affordance prediction (PAP) on equirectangular panoramas. Data tools: pap dataset qa | stats, pap annotate (each with --help).")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("predict", help="predict the affordance mask for one panorama and task", description="Predict the affordance mask of TASK in the ERP panorama IMAGE and write mask.png, overlay.png, trace.json and trace.png into --out.")
    p.add_argument("image", type=Path, help="equirectangular (2:1) panorama")
    p.add_argument("--task", required=True, help='the task, e.g. "I want to sit down"')
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--preset", choices=sorted(PRESETS), default="paper", help="option preset (default: paper)")
    _add_model_flags(p)
    _add_config_flags(p)
    e = sub.add_parser("eval", help="evaluate on a dataset (also: pap eval merge | score | report | synth)", description="Run the pipeline on every sample of DATASET (PAP-12K layout or metadata.jsonl), appending results to --out; a rerun resumes. Subcommands: 'pap eval merge SHARDS... --out DIR', 'pap eval score RUN_DIR', 'pap eval report RUN_DIR', 'pap eval synth OUT'.")
    e.add_argument("dataset", type=Path, help="dataset folder")
    e.add_argument("--out", type=Path, required=True, help="run folder (created; rerun to resume)")
    e.add_argument("--preset", choices=sorted(PRESETS), default="paper", help="option preset (default: paper)")
    e.add_argument("--shard", default="0/1", help="run shard i of n (i/n); join shards with 'pap eval merge'")
    e.add_argument("--workers", type=int, default=1, help="samples in flight (use > 1 with HTTP backends)")
    e.add_argument("--limit", type=int, help="first N samples only")
    e.add_argument("--scene-types", nargs="+", help="only these scene types")
    e.add_argument("--fraction", type=float, help="seeded random fraction of the samples (paper's ablations: 0.1)")
    e.add_argument("--seed", type=int, default=0, help="seed of --fraction")
    e.add_argument("--oracle", choices=["none", "vlm", "all"], default="none", help="answer from the GT: the VLM only, or VLM + detector + segmenter (geometry ceilings)")
    e.add_argument("--oracle-error", default="0,0", help="oracle VLM error model DROP_FRACTION,RATE: a cell with less than DROP_FRACTION of the object is left out with probability RATE")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_model_flags(e)
    _add_config_flags(e)
    d = sub.add_parser("demo", help="run the pipeline on a generated panorama with oracle/stand-in models")
    d.add_argument("--out", type=Path, default=Path("out/demo"))
    d.add_argument("--preset", choices=sorted(PRESETS), default="paper")
    return ap


def _fail(message: str) -> int:
    print(f"pap: error: {message}", file=sys.stderr)
    return 2


def _backends(args, need_vlm: bool = True):
    from .backends import ScriptedVLM
    from .backends.openai_chat import OpenAIChatClient, OpenAIVLM
    from .backends.registry import make_detector, make_segmenter, make_vlm
    from .prompts import ROUTING_JSON_SCHEMA

    def client(url, model):
        return OpenAIChatClient(url, model, api_key_env=args.vlm_api_key_env, timeout=args.vlm_timeout, retries=args.vlm_retries)

    if not need_vlm:
        vlm = None
    elif args.scripted_vlm:
        vlm = ScriptedVLM.from_file(args.scripted_vlm)
    elif args.vlm:
        vlm = make_vlm(args.vlm, args.device, args.dtype)
    elif args.vlm_base_url and args.vlm_model:
        vlm = OpenAIVLM(client(args.vlm_base_url, args.vlm_model), json_schema=ROUTING_JSON_SCHEMA if args.vlm_json_schema else None)
    else:
        raise ValueError("give --vlm-base-url and --vlm-model, --vlm qwen:PATH, or --scripted-vlm FILE")
    if vlm is not None:
        _probe(vlm)  # before loading any weights
    det_url = args.detector_base_url or args.vlm_base_url
    http = client(det_url, args.detector_model) if det_url and args.detector == "rex-omni-http" else None
    detector = make_detector(args.detector, args.device, args.dtype, http_client=http)
    return vlm, detector, make_segmenter(args.segmenter, args.device, args.dtype)


def _probe(vlm) -> None:
    """Fail fast with a clear message when an HTTP VLM cannot be reached."""
    client = getattr(vlm, "client", None)
    if client is None:
        return
    import httpx

    try:
        client._client.get(f"{client.base_url}/models", timeout=10.0)
    except httpx.TransportError as e:
        raise ValueError(f"cannot reach the VLM server at {client.base_url}: {e}") from None


def main(argv=None) -> int:
    """Entry point of ``pap``; returns the exit status (0 ok, 1 the query failed, 2 bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("dataset", "annotate"):  # the data tools (pap_agent/datatools)
        from .datatools.cli import main as datatools_main

        return datatools_main(argv)
    from .eval.commands import SUBCOMMANDS, run_command, run_subcommand

    if len(argv) >= 2 and argv[0] == "eval" and argv[1] in SUBCOMMANDS:
        return run_subcommand(argv[1], argv[2:])
    args = build_parser().parse_args(argv)
    if args.command == "eval":
        try:
            config = config_from_args(args)
        except ValueError as e:
            return _fail(str(e))
        return run_command(args, config, _backends)
    if args.command == "demo":
        from .demo import main as demo_main

        return demo_main(["--out", str(args.out), "--preset", args.preset])
    from .imaging import PanoramaSource
    from .pipeline import predict
    from .trace import write_outputs

    try:
        if not args.task.strip():
            raise ValueError("--task must not be empty")
        config = config_from_args(args)
        erp = PanoramaSource(args.image)
        vlm, detector, segmenter = _backends(args)
    except ValueError as e:
        return _fail(str(e))
    except OSError as e:  # from_pretrained: no such folder, no network, no weights
        return _fail(f"cannot load a model: {e}")
    pred = predict(erp, args.task, config, vlm=vlm, detector=detector, segmenter=segmenter)
    paths = write_outputs(pred, erp, args.out)
    print(f"object: {pred.object_name or '-'}  cells: {list(pred.routing.cells)}  mask pixels: {int(pred.mask.sum())}")
    for k, v in paths.items():
        print(f"{k}: {v}")
    if pred.failure:
        print(f"pap: warning: {pred.failure}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
