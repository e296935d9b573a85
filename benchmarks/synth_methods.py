"""PAP-Synth rows for the paper's baselines: what each method's geometry costs, with oracles in its own format.

Each perspective method runs as its official code does on the ERP resized as the
paper's appendix says (VisionReasoner and Affordance-R1: 840x840; A4-Agent:
2000x1000), with an oracle VLM answering in the method's own format (the GT's
box and a point of it, in pixels of the image it was sent) and the GT, as that
image shows it, as detector and segmenter: the IoU lost is the resize of the
whole ERP and back. The same methods as PAP's grounding stage (``--grounder``)
answer from the GT as each gaze view shows it, after PAP's oracle routing (with
the paper's error model). VisionReasoner and Affordance-R1 run twice: handed the ERP at
840x840 (``--method-input resized``, SAM-2 on that image) and handed the full ERP
(``--method-input original``: the VLM still at 840x840, SAM-2 on the full ERP with the
boxes scaled up). Writes a section of benchmarks/RESULTS.md.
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
from pap_agent.methods import get_method  # noqa: E402

MARKER = "<!-- methods -->"
GROUNDER_CONFIG = dict(point_pairing="zip", multimask="best")  # what --grounder sets: the methods' own SAM-2 call
ROWS = {  # label: (method, grounder, config[, method_input])
    "`pap` (paper preset: routing, adaptive gaze, Rex-Omni + SAM-2 oracle)": ("pap", None, get_preset("paper")),
    "`--method vision-reasoner` (ERP resized to 840x840)": ("vision-reasoner", None, get_preset("paper")),
    "`--method affordance-r1` (ERP resized to 840x840)": ("affordance-r1", None, get_preset("paper")),
    "`--method a4-agent` (ERP resized to 2000x1000)": ("a4-agent", None, get_preset("paper")),
    "`pap --grounder vision-reasoner` (its boxes and points in each gaze view)": ("pap", "vision-reasoner", get_preset("paper", **GROUNDER_CONFIG)),
    "`pap --grounder affordance-r1`": ("pap", "affordance-r1", get_preset("paper", **GROUNDER_CONFIG)),
    "`--method vision-reasoner --method-input original` (VLM at 840x840, SAM-2 on the full ERP)": ("vision-reasoner", None, get_preset("paper"), "original"),
    "`--method affordance-r1 --method-input original`": ("affordance-r1", None, get_preset("paper"), "original"),
}


NOTES = (
    "VisionReasoner and Affordance-R1 send the same 840x840 image and the oracle reads neither prompt: their rows are equal by construction. "
    "The segmenter oracle returns the GT whatever its prompts, so a `--grounder` row equals `pap` whenever the method's answer in every view "
    "finds the object (here always): it shows that the gaze geometry is the method's too, not what the method's boxes cost (that needs real models). "
    "Per sample (4 scenes, 2976 px high): the resize of the whole ERP and back costs each normal object 2-6 IoU points at its border and the one "
    "tiny object (0.002% of the pixels) 46 points at 840x840, 32 at 2000x1000; cIoU, dominated by the huge objects, barely moves. "
    "PAP's only sample below IoU 0.99 is a huge object (0.905). "
    "With `--method-input original` the VLM still sees 840x840 but SAM-2 segments the full-resolution ERP with the boxes scaled up "
    "(the other reading of 'resized the input'); the GT segmenter then returns the GT at full resolution whatever the prompts, so those rows "
    "are 100 by construction: they show the 840x840 round trip of the mask is the whole loss above, not what the scaled boxes cost a real SAM-2."
)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--height", type=int, default=2976, help="ERP height of the generated panoramas")
    ap.add_argument("--error", default="0.15,0.5", help="PAP's oracle routing error model DROP_FRACTION,RATE")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "pap_synth_methods")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "RESULTS.md")
    ap.add_argument("--reuse", action="store_true", help="score the run folders already in --work without running them again")
    args = ap.parse_args(argv)
    data = args.work / f"synth_{args.scenes}_{args.height}"
    if not (data / "synth_info.jsonl").is_file():
        generate(data, n_scenes=args.scenes, objects_per_scene=3, erp_hw=(args.height, 2 * args.height), seed=0)
    samples = load_dataset(data)
    rows = []
    for i, (label, (method, grounder, cfg, *method_input)) in enumerate(ROWS.items()):
        run = args.work / f"run_{args.height}_{i}_{args.error.replace(',', '_')}"
        if not (args.reuse and (run / "results.jsonl").is_file()):
            run_eval(samples, run, cfg, oracle_factory("all", args.error, method=method, grounder=grounder), method=get_method(method, *method_input), progress=True)
        rows.append((label, breakdown(scores_of(run)[0])))
    n_hard = rows[0][1]["hard"].n
    lines = [MARKER, f"## Baselines on PAP-Synth: what each method's geometry costs ({args.scenes} scenes, {len(samples)} samples, {n_hard} Hard; ERP {2 * args.height}x{args.height})", "",
             "Oracles answer in each method's own format (the GT's box and a point of it, in pixels of the image the method was sent); "
             "the segmenter returns the GT as that image shows it; PAP's routing oracle has the paper's error model "
             f"({args.error}). Failed samples count as IoU 0. Regenerate: `python benchmarks/synth_methods.py --scenes {args.scenes} --height {args.height}`.", "",
             "| method | gIoU all | gIoU Normal | gIoU Hard | cIoU all | cIoU Normal | cIoU Hard | failed |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for label, b in rows:
        lines.append(f"| {label} | {b['all'].giou:.2f} | {b['normal'].giou:.2f} | {b['hard'].giou:.2f} | {b['all'].ciou:.2f} | {b['normal'].ciou:.2f} | {b['hard'].ciou:.2f} | {b['all'].failed} |")
    lines += ["", NOTES]
    section = "\n".join(lines) + "\n"
    replace_section(args.out, MARKER, section)
    print(section)


if __name__ == "__main__":
    main()
