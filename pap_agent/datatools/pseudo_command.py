"""``pap dataset pseudo INPUT --out DATASET``: the data engine's command line (`pseudo`).

Every argument and input is checked before any model loads or any question
is asked (bad ones end in one line, exit 2). Exit status: 0 every question
has a finished line; 3 some hit backend errors (not labels; the same command
redoes them) or the run stopped early; 130 interrupted (the same command resumes).
"""

from __future__ import annotations

import functools
import sys
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

from ..preflight import ArgError, positive_int

EXIT_ERRORED, EXIT_INTERRUPTED = 3, 130


def pseudo_parser():
    """The parser of ``pap dataset pseudo`` (the pipeline and model flags are ``pap eval``'s)."""
    from ..cli_flags import add_config_flags, add_method_flags, add_model_flags, add_run_flags
    from ..config import PRESETS
    from ..executors import add_executor_flags
    from ..preflight import Parser

    p = Parser(
        prog="pap dataset pseudo",
        description="The data engine: run the pipeline on every question of every panorama under INPUT (questions from 'pap dataset qa', "
        "run here or reused with --queue) and write the masks as pseudo-labels in the PAP-12K layout, for 'pap eval' and for review in 'pap annotate'. "
        "Resumable: the same command again redoes only missing and errored questions.",
    )
    p.add_argument("input", type=Path, help="folder of 2:1 panoramas (as for 'pap dataset qa')")
    p.add_argument("--out", type=Path, required=True, help="dataset folder (created; the same command again resumes)")
    p.add_argument("--queue", type=Path, help="questions of a 'pap dataset qa' run (its folder or queue.jsonl); default: run the QA step here with the pipeline's VLM, into OUT/.pap_pseudo/qa")
    p.add_argument("--scene-type", help="scene type of every panorama (default: the first subfolder, else 'others')")
    p.add_argument("--preset", choices=sorted(PRESETS), default="paper", help="option preset (default: paper)")
    p.add_argument("--min-quality", help="keep only labels whose signals reach these values, e.g. detector_score=0.3,border_free=1 (keys: detector_score, segmenter_score, view_agreement, border_free, mask_fraction); the others are listed in OUT/.pap_pseudo/dropped.jsonl")
    p.add_argument("--export", choices=["parquet"], help="also write the dataset as Parquet shards (image path, question, object, mask PNG bytes, quality signals)")
    p.add_argument("--export-dir", type=Path, help="where the shards go (default: OUT/parquet)")
    p.add_argument("--rows-per-shard", type=positive_int, default=1000, help="rows per Parquet shard (default 1000)")
    p.add_argument("--limit", type=positive_int, help="first N panoramas only")
    p.add_argument("--workers", type=positive_int, default=1, help="questions in flight: threads, or Ray actors (times --ray-tasks-per-actor) with --executor ray")
    add_run_flags(p, "questions")
    add_executor_flags(p)
    add_method_flags(p)
    add_model_flags(p)
    add_config_flags(p)
    return p


def pseudo_identity(config, backends: dict, method: dict) -> dict:
    """What produces the labels (``pap eval``'s identity; the work list is not part of it, so new questions add to a run)."""
    from ..eval.runner import default_identity
    from .pseudo import PSEUDO_DATASET

    return default_identity(config, [], backends=backends, dataset=PSEUDO_DATASET, method=method)


def _check_folders(args) -> None:
    from ..preflight import check_output_folder

    check_output_folder(args.out, "--out")
    a, b = Path(args.input).resolve(), Path(args.out).resolve()
    if a == b or a in b.parents or b in a.parents:
        raise ArgError(f"--out {args.out}: INPUT and the dataset folder must not contain each other (the dataset holds copies of the panoramas)")


def _questions(args, panos) -> list:
    """The queue's candidates: read from --queue, or proposed now by the pipeline's VLM (the QA step, resumable)."""
    from .qa import read_queue, run_qa
    from .pseudo import run_dir_of

    if args.queue is not None:
        try:
            return read_queue(args.queue)
        except ValueError as e:
            raise ArgError(f"--queue {e}") from None
    if args.scripted_vlm:
        raise ArgError("--scripted-vlm cannot propose questions: run 'pap dataset qa INPUT --out QA --scripted-vlm FILE' and give --queue QA")
    from .qa import qa_executor

    qa_args = SimpleNamespace(
        vlm_base_url=[args.vlm_base_url] if args.vlm_base_url else [], vlm_model=[args.vlm_model] if args.vlm_model else [], vlm_api_key_env=args.vlm_api_key_env,
        vlm_timeout=max(args.vlm_timeout, 300.0), vlm_retries=args.vlm_retries, max_tokens=4096, vlm=[args.vlm] if args.vlm else [], scripted_vlm=[], device=args.device, dtype=args.dtype,
        executor=args.executor, workers=args.workers, ray_address=args.ray_address, ray_node_ip=args.ray_node_ip, ray_gpus_per_worker=args.ray_gpus_per_worker, ray_cpus_per_worker=args.ray_cpus_per_worker,
        ray_tasks_per_actor=args.ray_tasks_per_actor,
    )
    try:  # the QA step runs on the command's executor too: --workers threads, or the Ray actors
        executor, vlms = qa_executor(qa_args)
        return run_qa(panos, vlms, run_dir_of(args.out) / "qa", progress=not args.no_progress, executor=executor)
    except ValueError as e:
        raise ArgError(f"the QA step: {e}") from None


def run_pseudo_command(argv: list[str]) -> int:
    """``pap dataset pseudo``; returns the exit status (bad arguments raise ArgError)."""
    from .. import preflight
    from ..cli_flags import config_from_args
    from ..eval import provenance
    from ..eval.commands import method_identity
    from ..eval.runner import prepare_run_dir
    from ..methods import get_method
    from ..executors import executor_from_args, has_in_process_model, ray_session
    from .pseudo import read_dropped, run_dir_of, run_pseudo, tasks_of
    from .qa import find_panoramas
    from .quality import parse_min_quality

    args = pseudo_parser().parse_args(argv)
    try:
        config = config_from_args(args)
        rules = parse_min_quality(args.min_quality)
    except ValueError as e:
        raise ArgError(str(e)) from None
    if args.export_dir and not args.export:
        raise ArgError("--export-dir needs --export parquet")
    if args.export:
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ArgError("--export parquet needs pyarrow: pip install 'panogeo[ray]'") from None
    _check_folders(args)
    try:
        panos = find_panoramas(args.input, args.scene_type)
    except ValueError as e:
        raise ArgError(f"INPUT {e}") from None
    panos = panos[: args.limit] if args.limit else panos
    method = get_method(preflight.check_method_args(args), getattr(args, "method_input", "resized"))
    needs = dict(need_vlm="vlm" in method.needs, need_detector="detector" in method.needs)
    preflight.check_model_args(args, **needs)
    backends = preflight.describe_backends(args, **needs)
    executor = executor_from_args(args, backends)
    identity = pseudo_identity(config, backends, method_identity(args, method))
    invocation = dict(input=str(Path(args.input).resolve()), panoramas=len(panos), queue=None if args.queue is None else str(args.queue), min_quality=rules, executor=executor.to_dict(), device=args.device, git_dirty=provenance.git_state()["dirty"])
    try:  # the folder is checked before any model loads or any question is asked
        prepare_run_dir(run_dir_of(args.out), identity, invocation, args.allow_mismatch, dry_run=True)
    except provenance.RunMismatch as e:
        raise ArgError(f"--out {e}") from None
    with ray_session(executor):  # one Ray instance for the QA step and the pipeline
        candidates = _questions(args, panos)
        tasks, skipped = tasks_of(candidates, panos)
        if not tasks:
            raise ArgError(f"no questions for the {len(panos)} panorama(s) under {args.input} ({skipped} queued object(s) belong to other scenes)")
        if executor.kind == "local":
            real = preflight.build_backends(args, **needs)
            make_backends = lambda: real  # noqa: E731 - the threads share one set, as pap eval's do
        else:
            if not has_in_process_model(backends):
                preflight.build_backends(args, **needs)  # probes the servers here: an unreachable one is one line, before any actor starts
            make_backends = functools.partial(preflight.build_backends, args, **needs)
        try:
            outcome = run_pseudo(tasks, args.out, config, make_backends, method=method, identity=identity, invocation=invocation, executor=executor, rules=rules, allow_mismatch=args.allow_mismatch, max_errors=args.max_errors, progress=not args.no_progress)
        except KeyboardInterrupt:
            print(f"pap: interrupted: the log in {run_dir_of(args.out)} keeps every finished question; the same command resumes", file=sys.stderr)
            return EXIT_INTERRUPTED
    lay = outcome.layout
    print(f"{len(panos)} panorama(s), {len(tasks)} question(s): {lay['written'] + lay['unchanged']} pseudo-label(s) in {args.out} "
          f"({lay['written']} written now, {outcome.evaluated} question(s) run now), {lay['people']} kept as people left them, {lay['rejected']} rejected in review")
    if lay["dropped"]:
        reasons = Counter(d["reason"].split(":")[0] for d in read_dropped(args.out))
        print(f"{lay['dropped']} dropped ({', '.join(f'{k}: {n}' for k, n in sorted(reasons.items()))}); each with its reason in {run_dir_of(args.out) / 'dropped.jsonl'}")
    if skipped:
        print(f"{skipped} queued object(s) belong to scenes not under {args.input} and were skipped", file=sys.stderr)
    if args.export:
        from .export import export_parquet

        try:
            shards = export_parquet(args.out, args.export_dir or Path(args.out) / "parquet", rows_per_shard=args.rows_per_shard)
            print(f"exported {len(shards)} Parquet shard(s) to {shards[0].parent}")
        except ValueError as e:  # no label passed: nothing to export
            print(f"pap: warning: --export: {e}", file=sys.stderr)
    status = 0
    if outcome.stopped:
        print(f"pap: error: stopped early: {outcome.stopped}; fix the backend and run the same command again", file=sys.stderr)
        status = EXIT_ERRORED
    if outcome.errored:
        kinds = Counter((r.get("failure") or {}).get("kind", "unknown") for r in outcome.errored)
        print(f"pap: error: {len(outcome.errored)} of {len(tasks)} questions errored ({', '.join(f'{k}: {n}' for k, n in sorted(kinds.items()))}); they are not labels; the same command redoes them", file=sys.stderr)
        status = EXIT_ERRORED
    return status
