"""Geometry ceilings on PAP-Synth: oracle VLM (with the paper's error model) + GT-as-seen-by-the-view grounding.

Any IoU lost here is the pipeline's geometry: which cells are routed, what the
gaze views cover, and resampling to and from the views. Runs the presets
``paper`` and ``official`` and the paper's ablations (no adaptive gaze: the
detector on the ERP crop; no recursion; no margin; no chain of thought; the
grid described in text), Hard and Normal, and writes a section of
benchmarks/RESULTS.md.

``--follow`` instead measures ``paper`` against ``best`` (``follow_mask``)
under three routing error models (none, the paper's, and the harsh
``0.5,1.0``: every cell holding less than half of the object is left out),
with views per query, into the ``follow`` section.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _results import replace_section  # noqa: E402
from pap_agent import get_preset  # noqa: E402
from pap_agent.eval.commands import oracle_factory  # noqa: E402
from pap_agent.eval.dataset import load_dataset  # noqa: E402
from pap_agent.eval.metrics import breakdown  # noqa: E402
from pap_agent.eval.runner import run_eval, scores_of, unique_results  # noqa: E402
from pap_agent.eval.synth import generate  # noqa: E402

MARKER = "<!-- ceilings -->"
CONFIGS = {
    "paper (adaptive gaze, recursion)": get_preset("paper"),
    "official (authors' code)": get_preset("official"),
    "paper without adaptive gaze (ERP crop)": get_preset("paper", gaze="none"),
    "paper without recursion": get_preset("paper", max_depth=1),
    "paper, no margin": get_preset("paper", margin_deg=0.0),
    "paper without chain of thought": get_preset("paper", chain_of_thought=False),
    "paper, grid described in text": get_preset("paper", grid_style="text"),
}
NOTES = {
    "official (authors' code)": "failure policy `zero` here for comparison; the authors' metric excludes failed samples (row below)",
    "paper without chain of thought": "the oracle VLM does not read the prompt: equal to `paper` by construction (a prompt ablation needs a real VLM)",
    "paper, grid described in text": "the oracle VLM does not read the image: equal to `paper` by construction",
}


FOLLOW_MARKERS = {2976: "<!-- follow-2976 -->"}  # the evaluation ceilings' height (docs/evaluation.md) keeps its own section; any other height goes to "<!-- follow -->"
FOLLOW_CONFIGS = {"paper": get_preset("paper"), "best": get_preset("best")}
ERROR_MODELS = {"none": ("none", "0,0"), "paper": ("the paper's (--error)", None), "harsh": ("harsh", "0.5,1.0")}  # None: --error


def follow_table(samples, args, data) -> str:
    """The ``follow`` section: paper vs best under three error models, with views per query."""
    n_hard = None
    lines = []
    for key in args.error_models.split(","):
        ename, err = ERROR_MODELS[key]
        err = err or args.error
        for name, cfg in FOLLOW_CONFIGS.items():
            run = args.work / f"follow_{args.height}_{name}_{err.replace(',', '_')}"
            run_eval(samples, run, cfg, oracle_factory("all", err), progress=True)
            scores = scores_of(run)[0]
            b = breakdown(scores)
            n_hard = b["hard"].n
            views = [r.get("views", 0) for r in unique_results(run) if not r.get("errored")]
            rounds = [r.get("follow_rounds", 0) for r in unique_results(run) if not r.get("errored")]
            lines.append(
                f"| {ename} (`{err}`) | `{name}` | {b['all'].giou:.2f} | {b['normal'].giou:.2f} | {b['hard'].giou:.2f} | {b['all'].ciou:.2f} | {b['normal'].ciou:.2f} | {b['hard'].ciou:.2f} "
                f"| {sum(views) / max(1, len(views)):.2f} | {max(views, default=0)} | {sum(1 for r in rounds if r)} | {b['all'].failed} |"
            )
    head = [FOLLOW_MARKERS.get(args.height, "<!-- follow -->"), f"## Following the mask out of the view: `paper` against `best` on PAP-Synth ({args.scenes} scenes, {len(samples)} samples, {n_hard} Hard; ERP {2 * args.height}x{args.height})", "",
            "GT oracle: the VLM answers from the GT with the error model named (a cell holding less than DROP of the object is left out with probability RATE), the detector and segmenter return the GT as each view sees it. "
            f"`best` = `paper` + `follow_mask {get_preset('best').follow_mask}`. Views: images grounded per query (gaze views and follow views; at most 6 per query in all, the cap of one gaze). "
            f"Regenerate: `python benchmarks/synth_ceilings.py --follow --scenes {args.scenes} --height {args.height}" + ("" if args.error_models == "none,paper,harsh" else f" --error-models {args.error_models}") + "`.", "",
            "| routing error | preset | gIoU all | gIoU Normal | gIoU Hard | cIoU all | cIoU Normal | cIoU Hard | views / query | max views | queries followed | failed |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    return "\n".join(head + lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=12)
    ap.add_argument("--height", type=int, default=2048, help="ERP height of the generated panoramas")
    ap.add_argument("--error", default="0.15,0.5", help="oracle VLM error model DROP_FRACTION,RATE")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "pap_synth_ceilings")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "RESULTS.md")
    ap.add_argument("--follow", action="store_true", help="measure paper against best (follow_mask) under three error models instead")
    ap.add_argument("--error-models", default="none,paper,harsh", help=f"with --follow: which of {sorted(ERROR_MODELS)} (comma-separated)")
    args = ap.parse_args(argv)
    data = args.work / f"synth_{args.scenes}_{args.height}"
    if not (data / "synth_info.jsonl").is_file():
        generate(data, n_scenes=args.scenes, objects_per_scene=3, erp_hw=(args.height, 2 * args.height), seed=0)
    samples = load_dataset(data)
    if args.follow:
        section = follow_table(samples, args, data)
        replace_section(args.out, FOLLOW_MARKERS.get(args.height, "<!-- follow -->"), section)
        print(section)
        return
    rows = []
    for i, (name, cfg) in enumerate(CONFIGS.items()):
        run = args.work / f"run_{args.height}_{i}_{args.error.replace(',', '_')}"
        run_eval(samples, run, cfg, oracle_factory("all", args.error), progress=True)
        scores = scores_of(run)[0]
        rows.append((name, breakdown(scores)))
        if cfg.failure_policy != "zero":
            rows.append((f"{name}, failed samples excluded (its metric script)", breakdown(scores, failure_policy=cfg.failure_policy)))
    n_hard = rows[0][1]["hard"].n
    lines = [MARKER, f"## Geometry ceilings on PAP-Synth ({args.scenes} scenes, {len(samples)} samples, {n_hard} Hard; ERP {2 * args.height}x{args.height})", "",
             f"Oracle VLM with the paper's error model (a cell holding < {args.error.split(',')[0]} of the object is left out with probability {args.error.split(',')[1]}); "
             "detector and segmenter return the GT as each view sees it. Regenerate: `python benchmarks/synth_ceilings.py`.", "",
             "| configuration | gIoU all | gIoU Normal | gIoU Hard | cIoU all | P50 all | P50-95 all | failed | note |", "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for name, b in rows:
        a = b["all"]
        lines.append(f"| {name} | {a.giou:.2f} | {b['normal'].giou:.2f} | {b['hard'].giou:.2f} | {a.ciou:.2f} | {a.p50:.2f} | {a.p50_95:.2f} | {a.failed} | {NOTES.get(name, '')} |")
    section = "\n".join(lines) + "\n"
    replace_section(args.out, MARKER, section)
    print(section)


if __name__ == "__main__":
    main()
