"""The ``pap eval`` commands: run, merge, score, report, synth."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .dataset import load_dataset
from .metrics import breakdown, markdown_table
from .runner import merge_runs, parse_shard, rescore, run_eval, scores_of, shard_samples

SUBCOMMANDS = ("merge", "score", "report", "synth")


def _policy_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--failure-policy", choices=["zero", "exclude"], default="zero", help="failed samples: count as IoU 0 (zero, default) or drop them (exclude, the authors' script)")
    p.add_argument("--empty-gt-policy", choices=["zero", "one", "exclude"], default="zero", help="empty GT: IoU 0 (authors), 1 if the prediction is empty too (LISA), or drop")


def sub_parser(name: str) -> argparse.ArgumentParser:
    """The parser of ``pap eval NAME`` (merge, score, report, synth)."""
    p = argparse.ArgumentParser(prog=f"pap eval {name}")
    if name == "merge":
        p.description = "Join shard run folders into one."
        p.add_argument("shards", nargs="+", type=Path, help="shard run folders")
        p.add_argument("--out", type=Path, required=True, help="merged run folder")
    elif name == "score":
        p.description = "Re-score a run from its saved masks under any policy (no model runs)."
        p.add_argument("run_dir", type=Path)
        p.add_argument("--recount", action="store_true", help="recount intersections from the saved mask PNGs and the GT files")
        _policy_flags(p)
    elif name == "report":
        p.description = "Write report.md, report.html and a gallery of overlays into the run folder."
        p.add_argument("run_dir", type=Path)
        p.add_argument("--per-section", type=int, default=8, help="gallery images per section")
        _policy_flags(p)
    elif name == "synth":
        p.description = "Generate PAP-Synth (exact masks, PAP-12K layout) from a seed."
        p.add_argument("out", type=Path)
        p.add_argument("--scenes", type=int, default=6)
        p.add_argument("--objects", type=int, default=3, help="objects per scene")
        p.add_argument("--height", type=int, default=512, help="ERP height (width is twice)")
        p.add_argument("--seed", type=int, default=0)
    return p


def _fail(message: str) -> int:
    print(f"pap eval: error: {message}", file=sys.stderr)
    return 2


def run_subcommand(name: str, argv: list[str]) -> int:
    """Run ``pap eval NAME ARGS``; returns the exit status."""
    args = sub_parser(name).parse_args(argv)
    try:
        if name == "merge":
            n = merge_runs(args.shards, args.out)
            print(f"merged {n} samples into {args.out}")
        elif name == "score":
            scores = rescore(args.run_dir) if args.recount else scores_of(args.run_dir)[0]
            rows = breakdown(scores, failure_policy=args.failure_policy, empty_gt_policy=args.empty_gt_policy)
            print(markdown_table({"all": rows["all"], "Normal": rows["normal"], "Hard": rows["hard"]}, "subset"))
            (Path(args.run_dir) / f"scores_{args.failure_policy}_{args.empty_gt_policy}.json").write_text(json.dumps({k: v.to_dict() for k, v in rows.items()}, indent=2))
        elif name == "report":
            from .report import write_report

            paths = write_report(args.run_dir, args.failure_policy, args.empty_gt_policy, args.per_section)
            print("\n".join(f"{k}: {v}" for k, v in paths.items()))
        elif name == "synth":
            from .synth import generate

            generate(args.out, n_scenes=args.scenes, objects_per_scene=args.objects, erp_hw=(args.height, 2 * args.height), seed=args.seed)
            print(f"wrote PAP-Synth to {args.out}")
    except (ValueError, OSError) as e:
        return _fail(str(e))
    return 0


def oracle_factory(mode: str, error: str, real=None):
    """Backends per sample: oracles built from the GT (and the object name), or the shared real ones."""
    from ..backends import GroundTruthView, OracleVLM

    try:
        drop_fraction, drop_rate = (float(x) for x in error.split(","))
    except ValueError:
        raise ValueError(f"--oracle-error must be DROP_FRACTION,RATE, got {error!r}") from None

    def factory(sample, gt):
        name = sample.object.replace("_", " ")
        vlm = OracleVLM(gt, name, drop_fraction=drop_fraction, drop_rate=drop_rate, seed=int(sample.sample_id[-6:], 16))
        if mode == "all":
            view = GroundTruthView(gt)
            return vlm, view, view
        return vlm, real[1], real[2]

    return factory


def run_command(args, config, make_backends) -> int:
    """``pap eval DATASET --out RUN_DIR``."""
    try:
        shard = parse_shard(args.shard)
        samples = load_dataset(args.dataset, scene_types=args.scene_types, limit=args.limit, fraction=args.fraction, seed=args.seed)
        samples = shard_samples(samples, shard)
        if args.oracle == "all":
            factory = oracle_factory("all", args.oracle_error)
        else:
            real = make_backends(args, need_vlm=args.oracle == "none")
            factory = oracle_factory("vlm", args.oracle_error, real) if args.oracle == "vlm" else (lambda sample, gt: real)
        info = dict(dataset=str(args.dataset), shard=args.shard, oracle=args.oracle, oracle_error=args.oracle_error, limit=args.limit, scene_types=args.scene_types, fraction=args.fraction, seed=args.seed)
        recs = run_eval(samples, args.out, config, factory, workers=args.workers, run_info=info, progress=not args.no_progress)
    except (ValueError, OSError) as e:
        return _fail(str(e))
    scores, invalid = scores_of(args.out)
    rows = breakdown(scores)
    print(markdown_table({"all": rows["all"], "Normal": rows["normal"], "Hard": rows["hard"]}, "subset"))
    if invalid:
        print(f"{len(invalid)} sample(s) had an unreadable GT mask and were not scored (see results.jsonl)", file=sys.stderr)
    print(f"{len(recs)} results in {args.out}")
    return 0
