"""The ``pap eval`` commands: run, merge, score, report, synth.

Exit status: 0 every selected sample has a result; 3 some samples errored
(infrastructure or input errors: not results; the same command again redoes
them) or the run stopped early; 2 a bad argument or input (nothing ran);
130 interrupted (the same command again resumes).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path

from ..executors import executor_from_args
from ..preflight import ArgError, check_new_folder, check_run_folder, describe_backends, positive_int
from . import provenance
from .dataset import load_dataset, select_samples
from .metrics import breakdown, markdown_table
from .policies import add_policy_flags, policies_of
from .runner import check_inputs, is_run_dir, merge_runs, parse_shard, read_run_info, rescore, run_eval, scores_of, shard_samples, unique_results

SUBCOMMANDS = ("merge", "score", "report", "synth")
EXIT_ERRORED = 3
EXIT_INTERRUPTED = 130


def sub_parser(name: str, parser_class=argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The parser of ``pap eval NAME`` (merge, score, report, synth)."""
    p = parser_class(prog=f"pap eval {name}")
    if name == "merge":
        p.description = "Join shard run folders into a new run folder. Refuses shards made differently (config, backends, oracle, dataset, versions, commit) and samples with different results in different shards."
        p.add_argument("shards", nargs="+", type=Path, help="shard run folders")
        p.add_argument("--out", type=Path, required=True, help="merged run folder (must not exist)")
        p.add_argument("--allow-mismatch", action="store_true", help="merge shards made differently anyway (recorded in run.json and shown by reports)")
    elif name == "score":
        p.description = "Re-score a run from its records (or, with --recount, its saved masks) under any policy; no model runs."
        p.add_argument("run_dir", type=Path)
        p.add_argument("--recount", action="store_true", help="recount intersections from the saved mask PNGs and the GT files")
        add_policy_flags(p)
    elif name == "report":
        p.description = "Write report.md, report.html and a gallery of overlays into the run folder."
        p.add_argument("run_dir", type=Path)
        p.add_argument("--per-section", type=positive_int, default=8, help="gallery images per section")
        add_policy_flags(p)
    elif name == "synth":
        p.description = "Generate PAP-Synth (exact masks, PAP-12K layout) from a seed into a new folder."
        p.add_argument("out", type=Path)
        p.add_argument("--scenes", type=positive_int, default=6)
        p.add_argument("--objects", type=positive_int, default=3, help="objects per scene")
        p.add_argument("--height", type=positive_int, default=512, help="ERP height, >= 32 (width is twice)")
        p.add_argument("--seed", type=int, default=0)
    return p


def _scored_tables(run_dir: Path, scores, fp: str, egp: str) -> tuple[dict, str]:
    rows = breakdown(scores, failure_policy=fp, empty_gt_policy=egp)
    return rows, markdown_table({"all": rows["all"], "Normal": rows["normal"], "Hard": rows["hard"]}, "subset")


def print_scores(run_dir: Path, failure_policy: str | None = None, empty_gt_policy: str | None = None, recount: bool = False, write: bool = True) -> None:
    """Print the run's header (backends, preset, overrides, policies, oracle use) and its table; save the scores."""
    from .report import run_header

    info = read_run_info(run_dir)
    fp, egp, fp_src, egp_src = policies_of(info, failure_policy, empty_gt_policy)
    scores, errored = scores_of(run_dir)
    if recount:
        scores = rescore(run_dir)
    rows, table = _scored_tables(run_dir, scores, fp, egp)
    header = run_header(run_dir, info, unique_results(run_dir), fp, egp, fp_src, egp_src, style="text")
    print("\n".join(header + ["", table]))
    if write:
        payload = dict(header=header, failure_policy=fp, empty_gt_policy=egp, errored=len(errored), rows={k: v.to_dict() for k, v in rows.items()})
        (Path(run_dir) / f"scores_{fp}_{egp}.json").write_text(json.dumps(payload, indent=2), encoding="utf-8")


def run_subcommand(name: str, argv: list[str], parser_class=argparse.ArgumentParser) -> int:
    """Run ``pap eval NAME ARGS``; returns the exit status (bad arguments raise ArgError)."""
    args = sub_parser(name, parser_class).parse_args(argv)
    try:
        if name == "merge":
            n = merge_runs(args.shards, args.out, allow_mismatch=args.allow_mismatch)
            print(f"merged {n} samples into {args.out}")
        elif name in ("score", "report"):
            if not is_run_dir(args.run_dir):
                raise ArgError(f"{args.run_dir}: not a run folder (no run.json); give the --out folder of 'pap eval'")
            if name == "score":
                print_scores(args.run_dir, args.failure_policy, args.empty_gt_policy, recount=args.recount)
            else:
                from .report import write_report

                paths = write_report(args.run_dir, args.failure_policy, args.empty_gt_policy, args.per_section)
                print("\n".join(f"{k}: {v}" for k, v in paths.items()))
        elif name == "synth":
            if args.height < 32:
                raise ArgError(f"--height {args.height}: must be >= 32")
            check_new_folder(args.out, "OUT")
            from .synth import generate

            generate(args.out, n_scenes=args.scenes, objects_per_scene=args.objects, erp_hw=(args.height, 2 * args.height), seed=args.seed)
            print(f"wrote PAP-Synth to {args.out}")
    except provenance.RunMismatch as e:
        raise ArgError(str(e)) from None
    except (ValueError, OSError) as e:
        raise ArgError(str(e)) from None
    return 0


def parse_oracle_error(text: str) -> tuple[float, float]:
    """``"DROP_FRACTION,RATE"`` with both in [0, 1]."""
    try:
        drop_fraction, drop_rate = (float(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"--oracle-error must be DROP_FRACTION,RATE (e.g. 0.15,0.5), got {text!r}") from None
    if not (0 <= drop_fraction <= 1 and 0 <= drop_rate <= 1):
        raise ValueError(f"--oracle-error {text}: both numbers must lie in [0, 1]")
    return drop_fraction, drop_rate


ORACLE_SMALL_FRACTION = 0.1


def oracle_identity(mode: str, error: str) -> dict:
    """The oracle part of a run's identity: the mode and the error model."""
    if mode == "none":
        return dict(mode="none")
    drop_fraction, drop_rate = parse_oracle_error(error)
    return dict(mode=mode, drop_fraction=drop_fraction, drop_rate=drop_rate, small_fraction=ORACLE_SMALL_FRACTION, seed="last 6 hex digits of the sample id")


ORACLE_BACKENDS = dict(
    vlm=dict(kind="oracle", answers="the grid cells the GT mask touches (error model: see oracle)"),
    detector=dict(kind="oracle-gt-view", answers="the box and a point of the GT as each view sees it"),
    segmenter=dict(kind="oracle-gt-view", answers="the GT as each view sees it"),
)


def oracle_factory(mode: str, error: str, real=None, method: str = "pap", grounder: str | None = None):
    """Backends per sample: oracles built from the GT, the object name and the config's grid, or the shared real ones.

    A baseline ``method`` gets an oracle VLM answering in its own format
    (`AnswerOracle`); with ``grounder`` and
    ``mode="all"`` the grounding stage is that method answering from the GT in each view.
    """
    from ..backends import GroundTruthView, OracleVLM
    from ..methods.oracles import answer_oracle, grounder_oracle

    drop_fraction, drop_rate = parse_oracle_error(error)

    def factory(sample, gt, config):
        name = sample.object.replace("_", " ")
        if method == "pap":
            vlm = OracleVLM.for_config(gt, name, config, small_fraction=ORACLE_SMALL_FRACTION, drop_fraction=drop_fraction, drop_rate=drop_rate, seed=int(sample.sample_id[-6:], 16))
        else:
            vlm = answer_oracle(gt, name, method)
        if mode == "all":
            view = GroundTruthView(gt)
            return vlm, grounder_oracle(gt, name, grounder) if grounder else view, view
        return vlm, real[1], real[2]

    return factory


def method_identity(args, method) -> dict:
    """The ``method`` part of a run's identity: the method's own, and the grounder's under ``--grounder``.

    A4-Agent's thinker request depends on the VLM's name (``thinker``: interface and settings).
    """
    from ..methods import get_method

    if getattr(args, "grounder", None):
        return dict(method.identity(), grounder=args.grounder, grounder_method=get_method(args.grounder).identity())
    ident = method.identity()
    if method.name == "a4-agent" and getattr(args, "oracle", "none") == "none" and not getattr(args, "scripted_vlm", None):
        from ..methods.a4_agent import thinker_choice
        from ..preflight import vlm_generation_config

        if args.vlm:
            ident["thinker"] = thinker_choice(args.vlm, "in-process")
        else:
            ident["thinker"] = thinker_choice(args.vlm_model or "", "http", vlm_generation_config(args))
    return ident


def _real_factory(args, build_backends, method_name: str, need_vlm: bool, need_detector: bool):
    """The backend factory of ``pap eval``'s model flags: the real backends (the VLM an oracle under ``--oracle vlm``)."""
    real = build_backends(args, need_vlm=need_vlm, need_detector=need_detector)
    return oracle_factory("vlm", args.oracle_error, real, method=method_name) if args.oracle == "vlm" else (lambda sample, gt, cfg: real)


def backend_factory(args, build_backends, executor, method_name: str = "pap", need_vlm: bool = True, need_detector: bool = True):
    """The run's backend factory: built here for local threads (which share it), in every actor for Ray.

    For Ray, servers are probed here first when no model loads in process, so an
    unreachable one is one line before any actor starts.
    """
    from ..executors import PerProcess, has_in_process_model

    if args.oracle == "all":
        return oracle_factory("all", args.oracle_error, method=method_name, grounder=args.grounder)
    make = functools.partial(_real_factory, args, build_backends, method_name, need_vlm, need_detector)
    if executor.kind == "local":
        return make()
    if not has_in_process_model(describe_backends(args, need_vlm=need_vlm, need_detector=need_detector)):
        build_backends(args, need_vlm=need_vlm, need_detector=need_detector)  # probes the servers; cheap stand-ins otherwise
    return PerProcess(make)


def run_command(args, config, build_backends) -> int:
    """``pap eval DATASET --out RUN_DIR``: every check first, then the models, then the samples.

    ``build_backends(args, need_vlm)`` loads the real models.
    """
    from ..preflight import check_model_args
    from .report import run_header

    root = Path(args.dataset).resolve()
    try:
        shard = parse_shard(args.shard)
    except ValueError as e:
        raise ArgError(f"--shard {args.shard}: {e}") from None
    try:
        oracle = oracle_identity(args.oracle, args.oracle_error)
    except ValueError as e:
        raise ArgError(str(e)) from None
    check_run_folder(args.out, root)
    from ..methods import get_method
    from ..preflight import check_method_args

    method = get_method(check_method_args(args), getattr(args, "method_input", "resized"))
    need_vlm, need_detector = "vlm" in method.needs and args.oracle == "none", "detector" in method.needs
    if args.oracle != "all":
        check_model_args(args, need_vlm=need_vlm, need_detector=need_detector)
    elif args.detector or args.segmenter or args.vlm or args.vlm_base_url or args.scripted_vlm:
        print("pap: warning: --oracle all answers from the ground truth; the model flags are ignored", file=sys.stderr)
    try:
        everything = load_dataset(root)
        samples = shard_samples(select_samples(everything, scene_types=args.scene_types, limit=args.limit, fraction=args.fraction, seed=args.seed), shard)
    except ValueError as e:
        raise ArgError(f"{args.dataset}: {e}") from None
    if not samples:
        raise ArgError(f"--shard {args.shard}: selects no samples of the {len(everything)} in {args.dataset}")
    from ..methods.oracles import oracle_backends

    oracles = oracle_backends(ORACLE_BACKENDS, method.name, args.grounder)
    backends = oracles if args.oracle == "all" else describe_backends(args, need_vlm=need_vlm, need_detector=need_detector)
    if args.oracle == "vlm":
        backends = dict(backends, vlm=oracles["vlm"])
    from .runner import default_identity, prepare_run_dir

    identity = default_identity(config, samples, backends=backends, oracle=oracle, dataset=provenance.dataset_fingerprint(everything, root), method=method_identity(args, method))
    selection = dict(dataset=str(root), shard=args.shard, limit=args.limit, scene_types=args.scene_types, fraction=args.fraction, seed=args.seed, samples=len(samples))
    invocation = dict(selection=selection, workers=args.workers, device=args.device, vlm_timeout=args.vlm_timeout, vlm_retries=args.vlm_retries, git_dirty=provenance.git_state()["dirty"])
    try:  # the run folder is checked before any model loads (written only once the run starts)
        prepare_run_dir(args.out, identity, invocation, args.allow_mismatch, dry_run=True)
    except provenance.RunMismatch as e:
        raise ArgError(f"--out {e}") from None
    invalid = check_inputs(samples)
    if invalid:
        first = next(iter(invalid.items()))
        print(f"pap: warning: {len(invalid)} of {len(samples)} samples have unusable files and are recorded as errored (first: {first[0]}: {first[1].message})", file=sys.stderr)
    executor = executor_from_args(args, backends)
    invocation["executor"] = executor.to_dict()
    factory = backend_factory(args, build_backends, executor, method.name, need_vlm, need_detector)
    try:
        outcome = run_eval(samples, args.out, config, factory, identity=identity, invocation=invocation, allow_mismatch=args.allow_mismatch, invalid=invalid, workers=args.workers, max_errors=args.max_errors, progress=not args.no_progress, executor=executor, method=method)
    except KeyboardInterrupt:
        done = {r["sample_id"] for r in unique_results(args.out) if not r.get("errored")}
        print(f"pap: interrupted: {sum(s.sample_id in done for s in samples)} of {len(samples)} samples have results in {args.out}; the same command resumes", file=sys.stderr)
        return EXIT_INTERRUPTED
    info = read_run_info(args.out)
    fp, egp, fp_src, egp_src = policies_of(info, None, None)
    scores, _ = scores_of(args.out)
    _, table = _scored_tables(Path(args.out), scores, fp, egp)
    print("\n".join(run_header(Path(args.out), info, unique_results(args.out), fp, egp, fp_src, egp_src, style="text") + ["", table]))
    print(f"{len(outcome.records)} of {len(samples)} selected samples recorded in {args.out} ({outcome.evaluated} evaluated now)")
    status = 0
    if outcome.stopped:
        print(f"pap: error: stopped early: {outcome.stopped}; fix the backend and run the same command again", file=sys.stderr)
        status = EXIT_ERRORED
    if outcome.errored:
        kinds = ", ".join(f"{k}: {n}" for k, n in sorted(outcome.error_counts().items()))
        print(f"pap: error: {len(outcome.errored)} of {len(samples)} samples errored ({kinds}); they are not results and not scored; the same command redoes them", file=sys.stderr)
        status = EXIT_ERRORED
    return status
