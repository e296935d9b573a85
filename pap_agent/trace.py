"""Writing a prediction's outputs: mask, overlay, trace.json and the trace figure.

The trace figure reads top to bottom: the task and the outcome, a legend,
each routing round as the VLM saw it (chosen cells outlined), the panorama
with each view's footprint (numbered) and the predicted mask, then one
captioned tile per view (camera yaw / pitch / FoV, what the detector found),
then each ``follow_mask`` round: which views cut the mask (and on which
sides), the region framed again, the mask before (grey) and after with the
new views' footprints, and the new views with the prompts they were given.
The mask colour is picked per figure to stand out on the object it covers
and is always drawn with a dark halo (`draw_mask`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import panogeo as pg
from panogeo.io import write_image
from PIL import Image, ImageDraw, ImageFont

from .grid_prompt import _font, draw_grid
from .imaging import as_source, contrast_color, draw_mask, overlay_mask, resize

FIG_WIDTH = 1600
GUTTER = 16  # white space between view tiles and around panels
BACKGROUND = (255, 255, 255)
TEXT = (20, 20, 20)
FAIL_TEXT = (190, 0, 0)
FOOTPRINT = (255, 200, 0)
CELL_OUTLINE = (255, 230, 0)
BOX = (40, 235, 40)
POINT = (40, 120, 255)


def _figure_font(size: int, bold: bool = False) -> ImageFont.ImageFont:
    """DejaVu Sans when the system has it (wide Unicode coverage for task texts), else Pillow's bundled font."""
    try:
        return ImageFont.truetype("DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf", size)
    except OSError:
        return _font(size)


def _wrap(text: str, font, width: int) -> list[str]:
    """Greedy word wrap of ``text`` to ``width`` pixels (a word longer than the line is cut)."""
    lines: list[str] = []
    for para in text.splitlines() or [""]:
        line = ""
        for word in para.split(" "):
            cand = f"{line} {word}" if line else word
            if font.getlength(cand) <= width:
                line = cand
                continue
            if line:
                lines.append(line)
            while font.getlength(word) > width and len(word) > 1:  # cut an overlong word
                k = max(1, int(len(word) * width / font.getlength(word)))
                lines.append(word[:k])
                word = word[k:]
            line = word
        lines.append(line)
    return lines


def text_band(items: list[tuple[str, tuple[int, int, int], int, bool]], width: int = FIG_WIDTH) -> np.ndarray:
    """A white band holding wrapped lines; ``items`` are ``(text, colour, font size, bold)``."""
    pad = 8
    rendered = []
    for text, color, size, bold in items:
        font = _figure_font(size, bold)
        for line in _wrap(text, font, width - 2 * pad):
            rendered.append((line, color, font, round(size * 1.3)))
    h = pad * 2 + sum(r[3] for r in rendered)
    band = Image.new("RGB", (width, h), BACKGROUND)
    d = ImageDraw.Draw(band)
    y = pad
    for line, color, font, lh in rendered:
        d.text((pad, y), line, fill=color, font=font)
        y += lh
    return np.asarray(band)


def _legend(mask_color) -> np.ndarray:
    """Swatches for every mark the figure uses, in their real colours."""
    font = _figure_font(20)
    entries = [("cells the VLM chose", "cell"), ("what each gaze view covers (numbered)", "footprint"), ("predicted mask", "mask"), ("detector box", "box"), ("detector point", "point")]
    band = Image.new("RGB", (FIG_WIDTH, 44), BACKGROUND)
    d = ImageDraw.Draw(band)
    x = 10
    d.text((x, 12), "Legend:", fill=TEXT, font=_figure_font(20, True))
    x += 100
    for label, kind in entries:
        box = [x, 10, x + 36, 34]
        if kind == "cell":
            d.rectangle(box, outline=CELL_OUTLINE, width=4, fill=(200, 200, 200))
        elif kind == "footprint":
            d.rectangle(box, fill=(255, 230, 150), outline=FOOTPRINT, width=2)
        elif kind == "mask":
            tint = tuple(int(0.45 * c + 0.55 * 200) for c in mask_color)
            d.rectangle(box, fill=tint, outline=(20, 20, 20), width=4)
            d.rectangle([box[0] + 1, box[1] + 1, box[2] - 1, box[3] - 1], outline=tuple(mask_color), width=2)
        elif kind == "box":
            d.rectangle(box, outline=(20, 20, 20), width=4)
            d.rectangle([box[0] + 1, box[1] + 1, box[2] - 1, box[3] - 1], outline=BOX, width=2)
        else:
            d.ellipse([x + 10, 14, x + 26, 30], fill=POINT, outline=(255, 255, 255), width=2)
        d.text((x + 44, 12), label, fill=TEXT, font=font)
        x += 44 + int(font.getlength(label)) + 28
    return np.asarray(band)


def footprint_overlay(erp_small: np.ndarray, cameras: pg.Camera | None, windows=()) -> np.ndarray:
    """Tint in yellow the part of a (small) ERP each gaze view or ERP crop covers (the paper's coverage figure)."""
    return _footprints(erp_small, cameras, list(windows))[0]


def _footprints(erp_small: np.ndarray, cameras: pg.Camera | None, windows: list) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """The ERP with each footprint tinted and outlined, and each footprint's label position ``(x, y)``."""
    h, w = erp_small.shape[:2]
    masks, anchors = [], []
    if cameras is not None:
        for i in range(cameras.batch_shape[0]):
            cam = cameras[i]
            res = pg.backproject_window(np.ones((cam.height, cam.width), bool), cam, (h, w))
            masks.append(res.window.paste(res.valid, fill=False))
            u, _ = pg.lonlat_to_pixel(float(np.asarray(cam.yaw)), float(np.asarray(cam.pitch)), (h, w))
            anchors.append(float(u))
    for win in windows:
        scaled = win.scaled_to((h, w))
        masks.append(scaled.paste(np.ones((scaled.height, scaled.width), bool), fill=False))
        anchors.append(float((scaled.col0 + scaled.width / 2) % w))
    cover = np.zeros((h, w), bool)
    for m in masks:
        cover |= m
    out = overlay_mask(erp_small, cover, color=FOOTPRINT, alpha=0.3)
    for m in masks:
        out = draw_mask(out, m, FOOTPRINT, alpha=0.0, thickness=2)
    # Each label sits just inside the top edge of its footprint, above the view's centre (not on the object).
    labels = []
    for m, u in zip(masks, anchors, strict=True):
        col = min(w - 1, max(0, int(round(u))))
        rows = np.flatnonzero(m[:, col])
        labels.append((u, (rows[0] if rows.size else h // 2) + 20))
    return out, labels


def _label_points(img: np.ndarray, anchors: list[tuple[float, float]]) -> np.ndarray:
    """Numbered discs (1, 2, ...) at the anchors, matching the view tiles."""
    pil = Image.fromarray(img)
    d = ImageDraw.Draw(pil)
    font = _figure_font(22, True)
    h, w = img.shape[:2]
    for i, (x, y) in enumerate(anchors, 1):
        r = 15
        x, y = min(max(x, r + 2), w - r - 3), min(max(y, r + 2), h - r - 3)  # a disc on the seam stays whole
        d.ellipse([x - r, y - r, x + r, y + r], fill=(20, 20, 20), outline=FOOTPRINT, width=3)
        d.text((x, y), str(i), fill=(255, 255, 255), font=font, anchor="mm")
    return np.asarray(pil)


def _draw_detections(img: np.ndarray, grounding, mask_color) -> np.ndarray:
    out = draw_mask(img, grounding.mask, mask_color, alpha=0.5, thickness=max(2, img.shape[1] // 400))
    pil = Image.fromarray(out)
    d = ImageDraw.Draw(pil)
    lw = max(2, img.shape[1] // 300)
    for x0, y0, x1, y1 in grounding.detections.boxes:
        d.rectangle([x0 - 1, y0 - 1, x1 + 1, y1 + 1], outline=(20, 20, 20), width=lw + 2)
        d.rectangle([x0, y0, x1, y1], outline=BOX, width=lw)
    r = max(5, img.shape[1] // 120)
    for x, y in grounding.detections.points:
        d.ellipse([x - r, y - r, x + r, y + r], fill=POINT, outline=(255, 255, 255), width=max(1, r // 3))
    return np.asarray(pil)


def _fit(img: np.ndarray, width: int) -> np.ndarray:
    h, w = img.shape[:2]
    return resize(img, width, max(1, round(h * width / w)))


def _view_caption(i: int, n: int, v) -> list[tuple[str, tuple[int, int, int], int, bool]]:
    if v.camera is not None:
        c = v.camera.to_dict()
        where = f"View {i}/{n} · yaw {c['yaw_deg']:.1f}° · pitch {c['pitch_deg']:.1f}° · FoV {c['fov_x_deg']:.0f}°x{c['fov_y_deg']:.0f}°"
    else:
        win = v.window
        lon0 = -180 + 360 * win.col0 / win.erp_hw[1]
        lat0 = 90 - 180 * win.row0 / win.erp_hw[0]
        where = f"View {i}/{n} · ERP crop, lon {lon0:.0f}° + {360 * win.width / win.erp_hw[1]:.0f}°, lat {lat0:.0f}° - {180 * win.height / win.erp_hw[0]:.0f}°"
    g = v.grounding
    det = g.detections
    found = f"{len(det.boxes)} box(es), {len(det.points)} point(s) for '{det.query}'; mask {int(g.mask.sum()):,} px"
    lines = [(where, TEXT, 18, True), (found, TEXT, 16, False)]
    if g.failure is not None:
        lines.append((f"{g.failure.kind.value}: {g.failure.message}", FAIL_TEXT, 16, False))
    return lines


def _view_rows(views, mask_color) -> list[np.ndarray]:
    """Rows of captioned view tiles separated by gutters."""
    n = len(views)
    cols = 3 if n >= 3 else 2  # a lone view takes half the width, not a full-width square
    tile_w = (FIG_WIDTH - (cols + 1) * GUTTER) // cols
    tiles = []
    for i, v in enumerate(views, 1):
        img = np.array(_fit(_draw_detections(v.image, v.grounding, mask_color), tile_w))
        img[[0, -1], :] = img[:, [0, -1]] = 150  # a thin grey frame keeps neighbouring views apart
        tiles.append((text_band(_view_caption(i, n, v), tile_w), img))
    rows = []
    for start in range(0, n, cols):
        group = tiles[start : start + cols]
        cap_h = max(c.shape[0] for c, _ in group)  # captions padded to one height: the images line up
        th = cap_h + max(im.shape[0] for _, im in group)
        row = np.full((th, FIG_WIDTH, 3), 255, np.uint8)
        for j, (cap, im) in enumerate(group):
            x = GUTTER + j * (tile_w + GUTTER)
            row[: cap.shape[0], x : x + tile_w] = cap
            row[cap_h : cap_h + im.shape[0], x : x + tile_w] = im
        rows.append(row)
    return rows


def _outcome_line(pred) -> tuple[str, tuple[int, int, int]]:
    frac = 100 * float(pred.mask.mean())
    cells = list(pred.routing.cells)
    follow = f" (+{len(pred.follow_views)} following the mask)" if pred.follow_views else ""
    head = f"Object '{pred.object_name or '-'}', cells {cells}, {len(pred.views)} view(s){follow}; mask {int(pred.mask.sum()):,} px ({frac:.2f}% of the panorama)"
    if pred.failure is not None:
        return f"{head}. FAILED: {pred.failure}", FAIL_TEXT
    if pred.errors:
        return f"{head}. Backend error(s), the mask may be incomplete: {pred.errors[0]}", FAIL_TEXT
    return head, TEXT


BEFORE = (150, 150, 150)  # the mask before a follow round


def _cut_text(touched: dict) -> str:
    return ", ".join(f"view {i + 1} ({'/'.join(sides)})" for i, sides in sorted(touched.items()))


def _follow_panels(pred, small: np.ndarray, mask_color) -> list[np.ndarray]:
    """One block per follow round: what was cut, the region framed again, the mask before and after, the new views."""
    if not pred.follow:
        return []
    panels: list[np.ndarray] = []
    first = pred.follow[0]
    if len(pred.follow) == 1:
        return [text_band([(f"Follow the mask (follow_mask {pred.config.follow_mask}): {first.stop}.", TEXT, 20, False)])]
    for k in range(1, len(pred.follow)):
        prev, rnd = pred.follow[k - 1], pred.follow[k]
        reg = rnd.region.to_degrees()
        lon_max = (reg["lon_max"] + 180) % 360 - 180 if rnd.region.lon_width < 2 * np.pi - 1e-9 else reg["lon_max"]
        seam = " across the seam" if rnd.region.crosses_seam else ""
        where = f"lon {reg['lon_min']:.0f}° to {lon_max:.0f}°{seam}, lat {reg['lat_min']:.0f}° to {reg['lat_max']:.0f}°"
        head = (f"Follow round {k}: the border of {_cut_text(prev.touched)} of the {'gaze views' if k == 1 else f'round {k - 1} views'} cut the mask; "
                f"framed again on the mask's extent pushed past the cut ({where}): {len(rnd.cameras)} new view(s). "
                f"Mask {int(rnd.mask_before.sum()):,} -> {int(rnd.mask_after.sum()):,} px at {rnd.mask_after.shape[1]} px wide.")
        lines = [(head, TEXT, 20, False), ("Grey: the mask before this round; coloured: after it; yellow: the new views (numbers match the tiles below).", (90, 90, 90), 16, False)]
        if rnd.stop:
            lines.append((f"Stopped: {rnd.stop}.", TEXT, 18, True))
        elif rnd.touched:
            lines.append((f"Still cut: {_cut_text(rnd.touched)}.", TEXT, 18, False))
        shown = [v for v in (rnd.groundings or []) if v is not None]  # views the carried mask reached (the others were not gazed)
        if len(shown) < len(rnd.cameras):
            lines.append((f"{len(rnd.cameras) - len(shown)} of the {len(rnd.cameras)} views framed saw nothing of the mask and were left out.", (90, 90, 90), 16, False))
        panels.append(text_band(lines))
        cov, anchors = _footprints(small, pg.Camera.stack([v.camera for v in shown]) if shown else None, [])
        cov = draw_mask(cov, rnd.mask_before, BEFORE, alpha=0.5, thickness=2)
        cov = draw_mask(cov, rnd.mask_after & ~resize(rnd.mask_before, rnd.mask_after.shape[1], rnd.mask_after.shape[0]), mask_color, alpha=0.5, thickness=2)
        panels.append(_label_points(cov, anchors))
        if shown:
            panels += _view_rows(shown, mask_color)
    return panels


def trace_figure(pred, erp: np.ndarray) -> np.ndarray:
    """One picture of the whole query (module docstring): ``(H, FIG_WIDTH, 3)`` uint8."""
    cfg = pred.config
    small = resize(erp, FIG_WIDTH, FIG_WIDTH // 2)
    mask_small = resize(pred.mask, FIG_WIDTH, FIG_WIDTH // 2)
    lit = next((v for v in pred.views if v.grounding.mask.any()), None)
    mask_color = contrast_color(small, mask_small) if mask_small.any() else (contrast_color(lit.image, lit.grounding.mask) if lit else (255, 0, 255))
    outcome, outcome_color = _outcome_line(pred)
    panels: list[np.ndarray] = [text_band([(f"Task: “{pred.task}”", TEXT, 28, True), (outcome, outcome_color, 20, False), (f"preset {cfg.preset}, grid {cfg.grid_cols}x{cfg.grid_rows}", (90, 90, 90), 16, False)]), _legend(mask_color)]
    for rnd in pred.routing.rounds:
        if rnd.decision:
            d = rnd.decision
            said = f"answered cells {list(d.cells)}, object '{d.object_name}'" + (f", part '{d.object_part}'" if d.object_part and d.object_part != d.object_name else "") + f", small: {'yes' if d.small else 'no'}"
            color = TEXT
        else:
            said, color = f"no usable answer: {rnd.failure}", FAIL_TEXT
        panels.append(text_band([(f"Routing round {rnd.depth + 1}: the VLM saw this {rnd.image.shape[1]}x{rnd.image.shape[0]} image and {said}", color, 20, False)]))
        chosen = rnd.decision.cells if rnd.decision else ()
        panels.append(_fit(draw_grid(rnd.image, cfg, highlight=chosen), FIG_WIDTH))
    cov, anchors = _footprints(small, pred.gaze.cameras, [v.window for v in pred.views if v.window is not None])
    cov = _label_points(draw_mask(cov, mask_small, mask_color, alpha=0.45, thickness=2), anchors)
    panels.append(text_band([(f"Gaze: {pred.gaze.reason}. Yellow: what each view covers (numbers match the views below); the predicted mask is outlined.", TEXT, 20, False)]))
    panels.append(cov)
    if pred.views:
        panels.append(text_band([("Views: what the detector and the segmenter saw", TEXT, 20, True)]))
        panels += _view_rows(pred.views, mask_color)
    panels += _follow_panels(pred, small, mask_color)
    gap = np.full((GUTTER, FIG_WIDTH, 3), 255, np.uint8)
    out = []
    for p in panels:
        out += [p, gap]
    return np.concatenate(out[:-1], axis=0)


def write_outputs(pred, image, out_dir: Path) -> dict[str, Path]:
    """Write ``mask.png`` (ERP size, 0/255), ``overlay.png`` (at most 4096 px wide), ``trace.json`` and ``trace.png``.

    ``image`` is the panorama (array, path or `PanoramaSource`). A
    baseline method's prediction (`MethodPrediction`)
    has no routing or views: no ``trace.png``.
    """
    src = as_source(image)
    erp = src.at_width(min(4096, src.width))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = dict(mask=out_dir / "mask.png", overlay=out_dir / "overlay.png", trace=out_dir / "trace.json", figure=out_dir / "trace.png")
    if not hasattr(pred, "views"):
        del paths["figure"]
    write_image(paths["mask"], pred.mask)
    write_image(paths["overlay"], draw_mask(erp, pred.mask, contrast_color(erp, pred.mask), alpha=0.45, thickness=max(2, erp.shape[1] // 1000)))
    tmp = paths["trace"].with_suffix(".json.tmp")
    tmp.write_text(json.dumps(pred.trace(), indent=2))
    tmp.replace(paths["trace"])
    if "figure" in paths:
        write_image(paths["figure"], trace_figure(pred, erp))
    return paths
