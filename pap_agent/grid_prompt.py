"""Drawing the numbered grid of Visual Grid Prompting."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .config import PapConfig

_COLORS = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212), (0, 128, 128), (220, 190, 255)]


def _font(size: int) -> ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=size)  # Pillow's bundled scalable font
    except TypeError:  # pragma: no cover - Pillow < 10.1
        return ImageFont.load_default()


def draw_grid(image: np.ndarray, config: PapConfig, highlight: tuple[int, ...] = ()) -> np.ndarray:
    """Overlay a ``grid_cols x grid_rows`` numbered grid (cells 1.. in reading order).

    Line width and font size are given at 2000 px wide and scale with the
    image. ``grid_style="blocks"`` tints each cell with its own colour
    (``block_alpha``) instead of drawing lines. ``highlight`` cells get a
    thick yellow outline (for trace figures).
    """
    h, w = image.shape[:2]
    scale = w / 2000.0
    lw = max(1, round(config.line_width * scale))
    fs = max(8, round(config.font_size * scale))
    cols, rows = config.grid_cols, config.grid_rows
    xs = [round(c * w / cols) for c in range(cols + 1)]
    ys = [round(r * h / rows) for r in range(rows + 1)]
    base = Image.fromarray(np.ascontiguousarray(image[..., :3])).convert("RGBA")
    layer = Image.new("RGBA", base.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    if config.grid_style == "blocks":
        a = round(255 * config.block_alpha)
        for r in range(rows):
            for c in range(cols):
                color = _COLORS[(r * cols + c) % len(_COLORS)]
                draw.rectangle([xs[c], ys[r], xs[c + 1] - 1, ys[r + 1] - 1], fill=color + (a,))
    else:
        for x in xs[1:-1]:
            draw.line([(x, 0), (x, h)], fill=(255, 0, 0, 255), width=lw)
        for y in ys[1:-1]:
            draw.line([(0, y), (w, y)], fill=(255, 0, 0, 255), width=lw)
    font = _font(fs)
    for r in range(rows):
        for c in range(cols):
            n = r * cols + c + 1
            cx, cy = (xs[c] + xs[c + 1]) / 2, (ys[r] + ys[r + 1]) / 2
            draw.text((cx, cy), str(n), fill=(255, 255, 255, 255), font=font, anchor="mm", stroke_width=max(1, fs // 12), stroke_fill=(0, 0, 0, 255))
    for n in highlight:
        r, c = divmod(n - 1, cols)
        draw.rectangle([xs[c], ys[r], xs[c + 1] - 1, ys[r + 1] - 1], outline=(255, 230, 0, 255), width=max(2, 2 * lw))
    return np.asarray(Image.alpha_composite(base, layer).convert("RGB"))
