"""`make demo`: the full pipeline on a generated panorama, with the oracle VLM and stand-in detector/segmenter.

Real models need weights (see the README); this runs anywhere and shows every output.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .backends.oracle import GroundTruthView, OracleVLM
from .backends.scripted import BoxSegmenter, ColorDetector
from .config import PRESETS, get_preset
from .pipeline import predict
from .synth import SynthObject, make_scene
from .trace import write_outputs


def main(argv=None) -> int:
    """Run the demo queries and write their outputs under ``--out``."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("out/demo"))
    ap.add_argument("--preset", choices=sorted(PRESETS), default="paper")
    args = ap.parse_args(argv)
    objects = [
        SynthObject("red chair", yaw_deg=178, pitch_deg=-15, width_deg=30, height_deg=25, color=(220, 40, 40)),
        SynthObject("blue screen", yaw_deg=-60, pitch_deg=5, width_deg=6, height_deg=4, color=(40, 60, 220)),
    ]
    erp, masks = make_scene((1024, 2048), objects)
    config = get_preset(args.preset)
    for obj in objects:
        vlm = OracleVLM.for_config(masks[obj.name], obj.name, config)
        pred = predict(erp, f"I need the {obj.name}.", config, vlm=vlm, detector=ColorDetector(obj.color), segmenter=BoxSegmenter())
        gt = masks[obj.name]
        iou = (pred.mask & gt).sum() / max(1, (pred.mask | gt).sum())
        paths = write_outputs(pred, erp, args.out / obj.name.replace(" ", "_"))
        # The same query with grounding that returns the GT as each view sees it: the geometry's ceiling.
        oracle = GroundTruthView(gt)
        ceil = predict(erp, f"I need the {obj.name}.", config, vlm=OracleVLM.for_config(gt, obj.name, config), detector=oracle, segmenter=oracle)
        ceil_iou = (ceil.mask & gt).sum() / max(1, (ceil.mask | gt).sum())
        print(
            f"{obj.name}: cells {list(pred.routing.cells)} after {len(pred.routing.rounds)} round(s), {len(pred.views)} view(s); "
            f"IoU {iou:.3f} with the box stand-in segmenter, {ceil_iou:.3f} with GT grounding -> {paths['figure']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
