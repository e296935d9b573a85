"""``pap dataset qa``, ``pap dataset stats`` and ``pap annotate``: the data tools' command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..executors import add_executor_flags
from ..preflight import Parser, nonnegative_int, port_number, positive_float, positive_int


def _fail(prog: str, message: str) -> int:
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


def qa_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="pap dataset qa",
        description="Phase 1: propose objects and 2-4 affordance questions each for every panorama under INPUT, with one or more VLMs; "
        "writes OUT/answers.jsonl (resumable) and the merged review queue OUT/queue.jsonl that 'pap annotate' opens.",
    )
    p.add_argument("input", type=Path, help="folder of 2:1 panoramas (scene type = first subfolder, e.g. bedroom/room1.jpg; or a PAP-12K dataset)")
    p.add_argument("--out", type=Path, required=True, help="run folder (created; rerun to resume or to add models)")
    p.add_argument("--scene-type", help="scene type of every panorama (default: the first subfolder, else 'others')")
    m = p.add_argument_group("models (repeat to merge several, as the paper merged two)")
    m.add_argument("--vlm-base-url", action="append", default=[], help="OpenAI-compatible server; one for all --vlm-model, or one per --vlm-model")
    m.add_argument("--vlm-model", action="append", default=[], help="model name on that server (repeatable)")
    m.add_argument("--vlm-api-key-env", default="OPENAI_API_KEY", help="environment variable holding the API key (default: OPENAI_API_KEY)")
    m.add_argument("--vlm-timeout", type=positive_float, default=300.0, help="seconds per request (seven images: default 300)")
    m.add_argument("--vlm-retries", type=nonnegative_int, default=3, help="retries after timeouts and server errors")
    m.add_argument("--max-tokens", type=positive_int, default=4096, help="answer token budget")
    m.add_argument("--vlm", action="append", default=[], help="in-process VLM qwen:PATH (repeatable)")
    m.add_argument("--scripted-vlm", action="append", default=[], type=Path, help="replay answers from a file (dry runs; repeatable)")
    m.add_argument("--device", help="torch device for in-process models")
    m.add_argument("--dtype", choices=["float32", "bfloat16", "float16"], help="torch dtype for in-process models")
    p.add_argument("--erp-width", type=positive_int, default=2000, help="width of the panorama image sent (default 2000, the paper's routing size)")
    p.add_argument("--face-size", type=positive_int, default=1024, help="side of each cube face sent (default 1024)")
    p.add_argument("--limit", type=positive_int, help="first N panoramas only")
    p.add_argument("--workers", type=positive_int, default=1, help="panoramas asked at once: threads, or Ray actors (times --ray-tasks-per-actor) with --executor ray (default 1)")
    add_executor_flags(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run_qa_command(argv: list[str]) -> int:
    from .qa import find_panoramas, qa_executor, run_qa

    args = qa_parser().parse_args(argv)
    try:
        panos = find_panoramas(args.input, args.scene_type)
        if args.limit is not None:
            panos = panos[: max(0, args.limit)]
        executor, vlms = qa_executor(args)
        cands = run_qa(panos, vlms, args.out, erp_width=args.erp_width, face_size=args.face_size, progress=not args.no_progress, executor=executor)
    except ValueError as e:
        return _fail("pap dataset qa", str(e))
    except OSError as e:
        return _fail("pap dataset qa", f"cannot load a model: {e}")
    from ..files import read_jsonl

    latest = {r["key"]: r for r in read_jsonl(args.out / "answers.jsonl") if "key" in r}.values()
    failed = [r for r in latest if r.get("failure") and not r.get("error")]
    errored = [r for r in latest if r.get("error")]
    print(f"{len(panos)} panorama(s), {len(vlms.labels)} model(s): {len(cands)} candidate object(s), {sum(len(c.questions) for c in cands)} question(s) in {args.out / 'queue.jsonl'}")
    if failed:
        print(f"{len(failed)} answer(s) could not be used (their failure is in answers.jsonl)", file=sys.stderr)
    if errored:
        print(f"pap dataset qa: {len(errored)} answer(s) hit a backend error; the same command redoes them", file=sys.stderr)
        return 3
    return 0


def stats_parser() -> argparse.ArgumentParser:
    p = Parser(prog="pap dataset stats", description="The statistics figure (stats.png) and tables (stats.md, stats.json) of a dataset in a PAP-12K layout.")
    p.add_argument("dataset", type=Path, help="dataset folder (released layout or metadata.jsonl)")
    p.add_argument("--out", type=Path, help="output folder (default: ./stats_<dataset folder name>)")
    p.add_argument("--polar-deg", type=float, default=60.0, help="an object is polar when its mask reaches this latitude (default 60)")
    p.add_argument("--workers", type=positive_int, default=2, help="masks read in parallel")
    return p


def run_stats_command(argv: list[str]) -> int:
    from .stats import dataset_stats, markdown_table, write_stats

    args = stats_parser().parse_args(argv)
    try:
        stats = dataset_stats(args.dataset, polar_deg=args.polar_deg, workers=args.workers)
    except ValueError as e:
        return _fail("pap dataset stats", str(e))
    out = args.out or Path(f"stats_{args.dataset.resolve().name}")
    paths = write_stats(stats, out)
    print(markdown_table(stats))
    for k, v in paths.items():
        print(f"{k}: {v}")
    return 0


def annotate_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="pap annotate",
        description="Phase 2 and review: a local web app to segment each queued object on its panorama (clicks and boxes, SAM-2 in a gaze view), "
        "accept/edit/reject its questions and save into DATASET in the PAP-12K layout; review mode approves or flags finished samples.",
    )
    p.add_argument("dataset", type=Path, help="dataset folder to write (created); an existing PAP-12K dataset opens for editing and review")
    p.add_argument("--queue", type=Path, help="review queue from 'pap dataset qa' (queue.jsonl or its run folder)")
    p.add_argument("--segmenter", default="sam2", help="sam2[:PATH] (default facebook/sam2.1-hiera-large), sam[:PATH], or fill (a model-free colour fill, for trying the app)")
    p.add_argument("--device", help="torch device for the segmenter")
    p.add_argument("--dtype", choices=["float32", "bfloat16", "float16"], help="torch dtype for the segmenter")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=port_number, default=8765, help="port to listen on (default 8765)")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME", help="a Host name the server answers besides 127.0.0.1, localhost, [::1] and --host (repeatable; e.g. this machine's name)")
    p.add_argument("--token", help="access token (default: $PAP_ANNOTATE_TOKEN, else a random one printed in the URL at start); prefer the variable: other local users can read a command line")
    p.add_argument("--user", help="annotator name recorded in the logs when the browser gives none (default: the OS user)")
    p.add_argument("--review-round", type=positive_int, default=1, help="review round that review mode records (the paper did two)")
    p.add_argument("--view-size", type=positive_int, default=1024, help="side of the gaze view the segmenter sees (px)")
    return p


def run_annotate_command(argv: list[str]) -> int:
    args = annotate_parser().parse_args(argv)
    from .annotate.server import serve

    try:
        return serve(args)
    except ValueError as e:
        return _fail("pap annotate", str(e))
    except OSError as e:
        return _fail("pap annotate", f"cannot load the segmenter or bind the port: {e}")


def main(argv: list[str]) -> int:
    """``argv`` starts with ``dataset`` or ``annotate`` (as dispatched by ``pap``); returns the exit status."""
    if argv[:1] == ["annotate"]:
        return run_annotate_command(argv[1:])
    from .pseudo_command import run_pseudo_command

    commands = {"qa": run_qa_command, "stats": run_stats_command, "pseudo": run_pseudo_command}
    if len(argv) < 2 or argv[1] not in commands:
        print("usage: pap dataset {qa,pseudo,stats} ...   (and: pap annotate DATASET)\n"
              "  qa     propose affordance questions for a folder of panoramas (review queue)\n"
              "  pseudo pseudo-label every question with the pipeline (a resumable data engine; local or Ray)\n"
              "  stats  statistics figure and tables of a dataset", file=sys.stderr if len(argv) < 2 or argv[1] not in ("-h", "--help") else sys.stdout)
        return 0 if argv[1:2] in (["-h"], ["--help"]) else 2
    return commands[argv[1]](argv[2:])
