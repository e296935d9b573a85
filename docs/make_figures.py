"""Make the README's and the docs' pictures from generated scenes (no external images): python docs/make_figures.py"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import panogeo as pg  # noqa: E402
from pap_agent import get_preset, predict  # noqa: E402
from pap_agent.backends import BoxSegmenter, ColorDetector, OracleVLM  # noqa: E402
from pap_agent.imaging import resize  # noqa: E402
from pap_agent.synth import SynthObject, make_scene  # noqa: E402
from pap_agent.trace import footprint_overlay, trace_figure  # noqa: E402

OUT = Path(__file__).resolve().parent / "img"


def save(name: str, img: np.ndarray, width: int = 800) -> None:
    """A palette PNG, small enough to commit."""
    from PIL import Image

    img = resize(img, width, round(img.shape[0] * width / img.shape[1]))
    Image.fromarray(img).quantize(colors=128).save(OUT / name, optimize=True)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    objects = [
        SynthObject("red chair", 178, -15, 30, 25, color=(220, 40, 40)),
        SynthObject("blue screen", -60, 5, 6, 4, color=(40, 60, 220)),
        SynthObject("green lamp", 60, 70, 20, 20, color=(40, 200, 60)),
    ]
    erp, masks = make_scene((1024, 2048), objects)
    # 1. One image, many views (one batched call); the seam-split chair is whole in the yaw-180 view.
    cams = pg.Camera.from_degrees(np.array([180.0, -60.0, 60.0]), np.array([-15.0, 5.0, 70.0]), 0.0, np.array([60.0, 20.0, 60.0]), width=320, height=240)
    views = np.asarray(pg.gaze(erp, cams))
    footprints = footprint_overlay(resize(erp, 960, 480), cams)
    strip = np.concatenate([v for v in views], axis=1)
    save("gaze_views.png", np.concatenate([resize(footprints, 960, 480), resize(strip, 960, 240)], axis=0))
    # 2. Cells 8 and 5 (neighbours across the seam): their union and its three overlapping adaptive views.
    region = pg.Grid().union([5, 8])
    cams2 = pg.region_cameras(region, size=400)
    save("region_cameras.png", footprint_overlay(resize(erp, 960, 480), cams2))
    # 3. The pipeline's trace figure for the seam-split chair.
    pred = predict(erp, "I want to sit down.", get_preset("paper"), vlm=OracleVLM(masks["red chair"], "red chair"), detector=ColorDetector((220, 40, 40)), segmenter=BoxSegmenter())
    fig = trace_figure(pred, erp)
    save("trace_chair.png", fig)
    print("wrote", sorted(p.name for p in OUT.glob("*.png")))


if __name__ == "__main__":
    main()
