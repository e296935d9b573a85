"""Geometry ceilings on PAP-Synth: oracle VLM (with the paper's error model) + GT-as-seen-by-the-view grounding.

Any IoU lost here is the pipeline's geometry: which cells are routed, what the
gaze views cover, and resampling to and from the views. Runs the presets
``paper`` and ``official`` and the paper's ablations (no adaptive gaze: the
detector on the ERP crop; no recursion; no margin; no chain of thought; the
grid described in text), Hard and Normal, and writes a section of
benchmarks/RESULTS.md.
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
from pap_agent.eval.runner import run_eval, scores_of  # noqa: E402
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


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=12)
    ap.add_argument("--height", type=int, default=2048, help="ERP height of the generated panoramas")
    ap.add_argument("--error", default="0.15,0.5", help="oracle VLM error model DROP_FRACTION,RATE")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "pap_synth_ceilings")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "RESULTS.md")
    args = ap.parse_args(argv)
    data = args.work / f"synth_{args.scenes}_{args.height}"
    if not (data / "synth_info.jsonl").is_file():
        generate(data, n_scenes=args.scenes, objects_per_scene=3, erp_hw=(args.height, 2 * args.height), seed=0)
    samples = load_dataset(data)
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
