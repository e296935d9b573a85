"""Image reading and writing (Pillow), kept apart so the geometry needs only jax and numpy."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pil():
    try:
        from PIL import Image
    except ImportError as e:  # pragma: no cover - exercised only without pillow
        raise ImportError("panogeo.io needs Pillow: pip install pillow") from e
    Image.MAX_IMAGE_PIXELS = None  # 12K panoramas exceed Pillow's bomb guard
    return Image


def read_image(path, mode: str | None = "RGB") -> np.ndarray:
    """Read an image file as a uint8 array ``(H, W, 3)`` (``mode="RGB"``), ``(H, W)`` (``"L"``) or as stored (None).

    Raises ValueError with the path when the file cannot be read.
    """
    image = _pil()
    p = Path(path)
    try:
        with image.open(p) as im:
            im.load()
            return np.asarray(im.convert(mode) if mode else im)
    except (OSError, ValueError) as e:
        raise ValueError(f"cannot read image {p}: {e}") from e


def write_image(path, array) -> Path:
    """Write a uint8 ``(H, W)``/``(H, W, 3|4)`` array, or a bool mask (as 0/255), to ``path``; returns the path."""
    image = _pil()
    a = np.asarray(array)
    if a.dtype == np.bool_:
        a = a.astype(np.uint8) * 255
    if a.dtype != np.uint8:
        raise ValueError(f"write_image needs uint8 or bool, got {a.dtype}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    image.fromarray(a).save(p)
    return p
