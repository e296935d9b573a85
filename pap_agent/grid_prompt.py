"""Drawing the numbered grid of Visual Grid Prompting.

Two looks (``PapConfig.grid_look``):

``"paper"``
    Red lines at ``round(c * w / cols)``, white numbers outlined in black;
    line width and font size are given at 2000 px wide and scale with the
    image; Pillow's bundled scalable font unless ``grid_font`` names one.
``"authors"`` (EnVision-Research/PAP ``utils/pano_utils.py:240-286``)
    White lines at ``c * (w // cols)``, bold black numbers (stroked with
    their own colour, ``font_size // 25``) centred at
    ``(c * cell_w + cell_w // 2, r * cell_h + cell_h // 2)``; sizes are not
    scaled. The authors ship Comic Sans (``utils/fonts/Comic.ttf``), which
    cannot be redistributed: point ``grid_font`` at that file for their exact
    numbers; otherwise a system Comic Sans / Comic Neue, then DejaVu Sans Bold,
    then Pillow's bundled font is used (the trace records which).

``grid_style="text"`` draws nothing (the grid is described in the prompt).
"""

from __future__ import annotations

import functools
import shutil
import subprocess

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .config import PapConfig

_COLORS = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212), (0, 128, 128), (220, 190, 255)]
_AUTHORS_FONTS = ("Comic Sans MS:bold", "Comic Sans MS", "Comic Neue:bold", "DejaVu Sans:bold")


@functools.cache
def _system_font(pattern: str) -> str | None:
    """The file fontconfig resolves ``pattern`` to, when it matches that family (None otherwise)."""
    if shutil.which("fc-match") is None:
        return None
    try:
        out = subprocess.run(["fc-match", "-f", "%{family}\t%{file}", pattern], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    family, _, path = out.partition("\t")
    wanted = pattern.split(":")[0].lower()
    return path if path and wanted in family.lower() else None


@functools.cache
def grid_font(size: int, path: str = "", look: str = "paper") -> tuple[ImageFont.ImageFont, str]:
    """The font for cell numbers and a description of where it came from.

    ``path`` (a TrueType file) wins; the authors' look then tries its fallback
    chain (module docstring); otherwise Pillow's bundled scalable font.
    """
    candidates = [path] if path else []
    if look == "authors":
        candidates += [p for p in (_system_font(q) for q in _AUTHORS_FONTS) if p]
    for c in candidates:
        try:
            return ImageFont.truetype(c, size), c
        except OSError:
            if c == path:
                raise ValueError(f"grid_font {path!r} is not a readable TrueType font") from None
    try:
        return ImageFont.load_default(size=size), "Pillow default"
    except TypeError:  # pragma: no cover - Pillow < 10.1
        return ImageFont.load_default(), "Pillow default bitmap"


def grid_lines(size: int, n: int, look: str) -> list[int]:
    """Positions of the ``n + 1`` cell boundaries along an axis of ``size`` pixels."""
    if look == "authors":
        step = size // n
        return [i * step for i in range(n)] + [size]
    return [round(i * size / n) for i in range(n + 1)]


def draw_grid(image: np.ndarray, config: PapConfig, highlight: tuple[int, ...] = ()) -> np.ndarray:
    """Overlay the numbered ``grid_cols x grid_rows`` grid (cells 1.. in reading order).

    ``grid_style="blocks"`` tints each cell with its own colour
    (``block_alpha``) instead of drawing lines; ``"text"`` draws no grid.
    ``highlight`` cells get a thick yellow outline (for trace figures, drawn
    with every style).
    """
    h, w = image.shape[:2]
    authors = config.grid_look == "authors"
    scale = 1.0 if authors else w / 2000.0
    lw = max(1, round(config.line_width * scale))
    fs = max(8, round(config.font_size * scale))
    cols, rows = config.grid_cols, config.grid_rows
    xs, ys = grid_lines(w, cols, config.grid_look), grid_lines(h, rows, config.grid_look)
    canvas = Image.fromarray(np.ascontiguousarray(image[..., :3])).convert("RGB")
    if config.grid_style == "blocks":  # translucent tints first, then numbers on top
        layer = Image.new("RGBA", canvas.size, (0, 0, 0, 0))
        tint = ImageDraw.Draw(layer)
        a = round(255 * config.block_alpha)
        for r in range(rows):
            for c in range(cols):
                tint.rectangle([xs[c], ys[r], xs[c + 1] - 1, ys[r + 1] - 1], fill=_COLORS[(r * cols + c) % len(_COLORS)] + (a,))
        canvas = Image.alpha_composite(canvas.convert("RGBA"), layer).convert("RGB")
    draw = ImageDraw.Draw(canvas)  # opaque strokes go straight onto the image, as the authors draw them
    if config.grid_style == "lines":
        color = (255, 255, 255) if authors else (255, 0, 0)
        for x in xs[1:-1]:
            draw.line([(x, 0), (x, h)], fill=color, width=lw)
        for y in ys[1:-1]:
            draw.line([(0, y), (w, y)], fill=color, width=lw)
    if config.grid_style != "text":
        font, _ = grid_font(fs, config.grid_font, config.grid_look)
        for r in range(rows):
            for c in range(cols):
                n = str(r * cols + c + 1)
                if authors:
                    cw, ch = w // cols, h // rows
                    draw.text((c * cw + cw // 2, r * ch + ch // 2), n, fill=(0, 0, 0), font=font, anchor="mm", stroke_width=fs // 25)
                else:
                    centre = ((xs[c] + xs[c + 1]) / 2, (ys[r] + ys[r + 1]) / 2)
                    draw.text(centre, n, fill=(255, 255, 255), font=font, anchor="mm", stroke_width=max(1, fs // 12), stroke_fill=(0, 0, 0))
    for n in highlight:
        r, c = divmod(n - 1, cols)
        draw.rectangle([xs[c], ys[r], xs[c + 1] - 1, ys[r + 1] - 1], outline=(255, 230, 0), width=max(2, 2 * lw))
    return np.asarray(canvas)


def _font(size: int) -> ImageFont.ImageFont:
    """Pillow's bundled scalable font at ``size`` (captions of the trace figure)."""
    return grid_font(size)[0]
