"""Writing a prediction's outputs: mask, overlay, trace.json and the trace figure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import panogeo as pg
from panogeo.io import write_image
from PIL import Image, ImageDraw

from .grid_prompt import draw_grid
from .imaging import as_source, overlay_mask, resize

FIG_WIDTH = 1600


def footprint_overlay(erp_small: np.ndarray, cameras: pg.Camera | None, windows=()) -> np.ndarray:
    """Tint in yellow the part of a (small) ERP each gaze view or ERP crop covers (the paper's coverage figure)."""
    h, w = erp_small.shape[:2]
    cover = np.zeros((h, w), bool)
    if cameras is not None:
        for i in range(cameras.batch_shape[0]):
            cam = cameras[i]
            res = pg.backproject_window(np.ones((cam.height, cam.width), bool), cam, (h, w))
            res.window.paste(res.valid, out=cover, where=res.valid)
    for win in windows:
        scaled = win.scaled_to((h, w))
        scaled.paste(np.ones((scaled.height, scaled.width), bool), out=cover)
    return overlay_mask(erp_small, cover, color=(255, 220, 0), alpha=0.35)


def _draw_detections(img: np.ndarray, grounding) -> np.ndarray:
    out = overlay_mask(img, grounding.mask, color=(255, 40, 40), alpha=0.45)
    pil = Image.fromarray(out)
    d = ImageDraw.Draw(pil)
    lw = max(2, img.shape[1] // 300)
    for x0, y0, x1, y1 in grounding.detections.boxes:
        d.rectangle([x0, y0, x1, y1], outline=(40, 255, 40), width=lw)
    r = max(4, img.shape[1] // 150)
    for x, y in grounding.detections.points:
        d.ellipse([x - r, y - r, x + r, y + r], fill=(40, 120, 255), outline=(255, 255, 255))
    return np.asarray(pil)


def _fit(img: np.ndarray, width: int) -> np.ndarray:
    h, w = img.shape[:2]
    return resize(img, width, max(1, round(h * width / w)))


def _label(text: str) -> np.ndarray:
    """A white band with a caption, as wide as the figure."""
    from .grid_prompt import _font

    band = Image.new("RGB", (FIG_WIDTH, 34), (255, 255, 255))
    ImageDraw.Draw(band).text((8, 6), text, fill=(20, 20, 20), font=_font(20))
    return np.asarray(band)


def trace_figure(pred, erp: np.ndarray) -> np.ndarray:
    """One picture of the whole query: grid prompts with the chosen cells, footprints on the ERP, each view with boxes, points and mask."""
    panels: list[np.ndarray] = []
    cfg = pred.config
    for rnd in pred.routing.rounds:
        chosen = rnd.decision.cells if rnd.decision else ()
        said = f"cells {list(chosen)}, object '{rnd.decision.object_name}', small={rnd.decision.small}" if rnd.decision else f"failed: {rnd.failure}"
        panels.append(_label(f"Routing round {rnd.depth + 1} ({rnd.image.shape[1]}x{rnd.image.shape[0]}): {said}"[:140]))
        # Outline the chosen cells on the image the VLM saw.
        panels.append(_fit(draw_grid(rnd.image, cfg, highlight=chosen), FIG_WIDTH))
    small = resize(erp, FIG_WIDTH, FIG_WIDTH // 2)
    cov = footprint_overlay(small, pred.gaze.cameras, [v.window for v in pred.views if v.window is not None])
    panels.append(_label(f"Gaze: {pred.gaze.reason}. Yellow: what the views cover; red: the predicted mask"[:140]))
    panels.append(overlay_mask(cov, pred.mask, color=(255, 40, 40), alpha=0.55))
    views = [_draw_detections(v.image, v.grounding) for v in pred.views]
    if views:
        panels.append(_label("Views: detector boxes (green), points (blue), segmentation (red)"))
        tile_w = FIG_WIDTH // max(1, min(len(views), 4))
        tiles = [_fit(v, tile_w) for v in views]
        th = max(t.shape[0] for t in tiles)
        for start in range(0, len(tiles), 4):
            row = np.zeros((th, FIG_WIDTH, 3), np.uint8)
            for j, t in enumerate(tiles[start : start + 4]):
                row[: t.shape[0], j * tile_w : j * tile_w + t.shape[1]] = t
            panels.append(row)
    gap = np.full((8, FIG_WIDTH, 3), 255, np.uint8)
    out = []
    for p in panels:
        out += [p, gap]
    return np.concatenate(out[:-1], axis=0)


def write_outputs(pred, image, out_dir: Path) -> dict[str, Path]:
    """Write ``mask.png`` (ERP size, 0/255), ``overlay.png`` (at most 4096 px wide), ``trace.json`` and ``trace.png``.

    ``image`` is the panorama (array, path or :class:`PanoramaSource`).
    """
    src = as_source(image)
    erp = src.at_width(min(4096, src.width))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = dict(mask=out_dir / "mask.png", overlay=out_dir / "overlay.png", trace=out_dir / "trace.json", figure=out_dir / "trace.png")
    write_image(paths["mask"], pred.mask)
    write_image(paths["overlay"], overlay_mask(erp, pred.mask))
    tmp = paths["trace"].with_suffix(".json.tmp")
    tmp.write_text(json.dumps(pred.trace(), indent=2))
    tmp.replace(paths["trace"])
    write_image(paths["figure"], trace_figure(pred, erp))
    return paths
