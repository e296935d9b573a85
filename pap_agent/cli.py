"""The ``pap`` command line: ``pap predict``, ``pap eval`` (and merge / score / report / synth), ``pap demo``, and the data tools ``pap dataset qa | pseudo | stats`` and ``pap annotate``.

Every `PapConfig` option has a flag of the same name
(``--grid-cols 5``); ``--preset`` picks the starting point. Every argument
and input is checked before any model loads (`pap_agent.preflight`); a
bad one ends the command with the single line ``pap: error: ...``.

Exit status: 0 done; 1 ``pap predict`` ran but found nothing (a failure of
the method: the typed reason is printed); 2 a bad argument or input
(nothing ran); 3 backend errors (``pap predict``: the mask may be
incomplete; ``pap eval``: errored samples, redone by the same command);
130 interrupted (``pap eval`` resumes with the same command).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .config import PRESETS
from .cli_flags import add_config_flags as _add_config_flags
from .cli_flags import add_method_flags as _add_method_flags
from .cli_flags import add_model_flags as _add_model_flags
from .cli_flags import add_run_flags
from .cli_flags import config_from_args
from .executors import add_executor_flags
from .preflight import ArgError, Parser, positive_int, unit_fraction

EXIT_FAILED, EXIT_USAGE, EXIT_ERRORED, EXIT_INTERRUPTED = 1, 2, 3, 130
EXTRA_MODULES = {
    "cv2": ("opencv-python-headless", "agent"), "PIL": ("pillow", "agent"), "torch": ("torch", "agent"),
    "transformers": ("transformers", "agent"), "httpx": ("httpx", "agent"), "tqdm": ("tqdm", "agent"),
    "markdown": ("markdown", "agent"), "simplejpeg": ("simplejpeg", "agent"), "json_repair": ("json-repair", "agent"),
    "fastapi": ("fastapi", "datatools"), "uvicorn": ("uvicorn", "datatools"), "matplotlib": ("matplotlib", "datatools"),
    "ray": ("ray", "ray"), "pyarrow": ("pyarrow", "ray"),
}
"""Optional modules (module -> distribution, extra), named when ``pap`` runs without them."""


def build_parser() -> argparse.ArgumentParser:
    """The ``pap`` argument parser (predict, eval, demo; dataset and annotate are listed, and dispatched before parsing)."""
    ap = Parser(prog="pap", description="Panoramic affordance prediction (PAP) on equirectangular panoramas. Every command: pap COMMAND --help.", epilog=__doc__.split("\n\n", 2)[2], formatter_class=argparse.RawDescriptionHelpFormatter)
    from .compile_cache import HELP as CACHE_HELP

    ap.add_argument("--compilation-cache", metavar="DIR", help=CACHE_HELP)  # taken off any command line before parsing
    ap.add_argument("--no-compilation-cache", action="store_true", help="see --compilation-cache")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=Parser)
    p = sub.add_parser("predict", help="predict the affordance mask for one panorama and task", description="Predict the affordance mask of TASK in the ERP panorama IMAGE and write mask.png, overlay.png, trace.json and trace.png into --out.")
    p.add_argument("image", type=Path, help="equirectangular (2:1) panorama")
    p.add_argument("--task", required=True, help='the task, e.g. "I want to sit down"')
    p.add_argument("--out", type=Path, required=True, help="output folder (created; files in it are replaced)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="paper", help="option preset (default: paper)")
    _add_method_flags(p)
    _add_model_flags(p)
    _add_config_flags(p)
    e = sub.add_parser("eval", help="evaluate on a dataset (also: pap eval merge | score | report | synth)", description="Run the pipeline on every sample of DATASET (PAP-12K layout or metadata.jsonl), appending results to --out; the same command again resumes and redoes errored samples. Subcommands: 'pap eval merge SHARDS... --out DIR', 'pap eval score RUN_DIR', 'pap eval report RUN_DIR', 'pap eval synth OUT'.")
    e.add_argument("dataset", type=Path, help="dataset folder")
    e.add_argument("--out", type=Path, required=True, help="run folder (created; the same command again resumes)")
    e.add_argument("--preset", choices=sorted(PRESETS), default="paper", help="option preset (default: paper)")
    e.add_argument("--shard", default="0/1", help="run shard i of n (i/n); join shards with 'pap eval merge'")
    e.add_argument("--workers", type=positive_int, default=1, help="samples in flight (use > 1 with HTTP backends)")
    e.add_argument("--limit", type=positive_int, help="first N samples only")
    e.add_argument("--scene-types", nargs="+", help="only these scene types")
    e.add_argument("--fraction", type=unit_fraction, help="seeded random fraction of the samples (paper's ablations: 0.1)")
    e.add_argument("--seed", type=int, default=0, help="seed of --fraction")
    e.add_argument("--oracle", choices=["none", "vlm", "all"], default="none", help="answer from the GT: the VLM only, or VLM + detector + segmenter (geometry ceilings; reports say so in large letters)")
    e.add_argument("--oracle-error", default="0,0", help="oracle VLM error model DROP_FRACTION,RATE: a cell with less than DROP_FRACTION of the object is left out with probability RATE")
    add_run_flags(e, "samples")
    _add_method_flags(e)
    add_executor_flags(e)
    _add_model_flags(e)
    _add_config_flags(e)
    d = sub.add_parser("demo", help="run the pipeline on a generated panorama with oracle/stand-in models")
    d.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default: out/demo)")
    d.add_argument("--preset", choices=sorted(PRESETS), default="paper")
    # Listed here for --help only: _dispatch hands them to pap_agent.datatools before this parser runs.
    sub.add_parser("dataset", add_help=False, help="data tools: 'pap dataset qa' (propose questions for a folder of panoramas), 'pap dataset pseudo' (the data engine: pseudo-label every question, resumable, local threads or Ray), 'pap dataset stats' (figure and tables of a dataset)")
    sub.add_parser("annotate", add_help=False, help="'pap annotate DATASET': the web app that reviews and edits labels")
    return ap


def _predict(args) -> int:
    from . import preflight
    from .imaging import PanoramaSource

    if not args.task.strip():
        raise ArgError("--task must not be empty")
    try:
        config = config_from_args(args)
    except ValueError as e:
        raise ArgError(str(e)) from None
    preflight.check_output_folder(args.out, "--out")
    try:
        erp = PanoramaSource(args.image)
        erp.check()  # a truncated or corrupt file fails here, before any model loads
    except ValueError as e:
        raise ArgError(f"IMAGE {e}") from None
    from .methods import get_method

    method = preflight.check_method_args(args)
    the_method = get_method(method, getattr(args, "method_input", "resized"))
    needs = the_method.needs
    preflight.check_model_args(args, need_vlm="vlm" in needs, need_detector="detector" in needs)
    vlm, detector, segmenter = preflight.build_backends(args, need_vlm="vlm" in needs, need_detector="detector" in needs)

    from .trace import write_outputs

    try:
        pred = the_method.predict(erp, args.task, config, vlm=vlm, detector=detector, segmenter=segmenter)
    except ValueError as e:  # the image failed to decode at another scale
        raise ArgError(f"IMAGE {e}") from None
    try:
        paths = write_outputs(pred, erp, args.out)
    except OSError as e:
        raise ArgError(f"--out {args.out}: cannot write the outputs ({e})") from None
    print(f"method: {method}  object: {pred.object_name or '-'}  cells: {list(pred.cells)}  views: {len(getattr(pred, 'views', []))}  mask pixels: {int(pred.mask.sum())}")
    for k, v in paths.items():
        print(f"{k}: {v}")
    if pred.errors:
        print(f"pap: error: {len(pred.errors)} backend error(s), the mask may be incomplete; first: {pred.errors[0]}", file=sys.stderr)
        return EXIT_ERRORED
    if pred.failure is not None:
        print(f"pap: no mask: {pred.failure}", file=sys.stderr)
        return EXIT_FAILED
    return 0


def _dispatch(argv: list[str]) -> int:
    from . import compile_cache

    argv, cache = compile_cache.pop_options(argv)
    if argv and argv[0] not in ("-h", "--help"):
        compile_cache.apply(cache)  # before the first kernel compiles
    if argv and argv[0] in ("dataset", "annotate"):  # the data tools (pap_agent/datatools, where installed)
        from .datatools.cli import main as datatools_main

        return datatools_main(argv)
    if len(argv) >= 2 and argv[0] == "eval" and argv[1] in ("merge", "score", "report", "synth"):
        from .eval.commands import run_subcommand

        return run_subcommand(argv[1], argv[2:], Parser)
    args = build_parser().parse_args(argv)
    if args.command == "eval":
        from . import preflight
        from .eval.commands import run_command

        try:
            config = config_from_args(args)
        except ValueError as e:
            raise ArgError(str(e)) from None
        return run_command(args, config, preflight.build_backends)
    if args.command == "demo":
        from . import preflight
        from .demo import main as demo_main

        preflight.check_output_folder(args.out, "--out")
        return demo_main(["--out", str(args.out), "--preset", args.preset])
    return _predict(args)


def main(argv=None) -> int:
    """Entry point of ``pap``; returns the exit status (module docstring)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return _dispatch(argv)
    except ArgError as e:
        print(f"pap: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("pap: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ModuleNotFoundError as e:
        root = (e.name or "").split(".")[0]
        if root not in EXTRA_MODULES:
            raise
        dist, extra = EXTRA_MODULES[root]
        print(f"pap: error: this command needs the '{extra}' extra (module {root!r} from {dist} is missing): pip install 'panogeo[{extra}]'", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
