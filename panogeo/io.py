"""Image reading and writing (Pillow), kept apart so the geometry needs only jax and numpy.

Decoding rules (one place for every image mode Pillow reads):

- 8-bit modes (``1``, ``L``, ``P``, ``RGB``, ``CMYK``, ``YCbCr``, with or without
  alpha) convert with Pillow; CMYK JPEGs (Adobe-inverted or not) come out
  as Pillow decodes them; alpha is dropped (the stored colour is kept).
- 16-bit modes (``I;16``, ``I;16B``, ...) scale to 8 bits, ``v -> round(v / 257)``
  (65535 -> 255); ``I`` (32-bit integer, e.g. 16-bit PGM) is read the same
  way when its values fit 0..65535.
- ``F`` (32-bit float) is read as intensities in [0, 1] (``v -> round(255 v)``).
- The EXIF orientation tag is applied, as image viewers do.
- Anything else (``I`` or ``F`` out of those ranges, modes Pillow cannot
  convert) raises a ValueError naming the file and the mode.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

_EXIF_ORIENTATION = 0x0112
_SIXTEEN_BIT = ("I;16", "I;16L", "I;16B", "I;16N")


def _pil():
    try:
        from PIL import Image
    except ImportError as e:  # pragma: no cover - exercised only without pillow
        raise ImportError("panogeo.io needs Pillow: pip install pillow") from e
    Image.MAX_IMAGE_PIXELS = None  # 12K panoramas exceed Pillow's bomb guard
    return Image


def _to_8bit(im, path: Path):
    """A Pillow image in an 8-bit mode (``L`` for the wide grey modes), by the module's rules."""
    image = _pil()
    if im.mode in _SIXTEEN_BIT or im.mode == "I":
        a = np.asarray(im).astype(np.int64)
        if a.size and (a.min() < 0 or a.max() > 65535):
            raise ValueError(f"cannot read image {path}: 32-bit integer values outside 0..65535 (mode {im.mode})")
        return image.fromarray(((a * 255 + 32767) // 65535).astype(np.uint8), "L")
    if im.mode == "F":
        a = np.asarray(im, np.float64)
        if a.size and not (np.isfinite(a).all() and a.min() >= 0.0 and a.max() <= 1.0):
            raise ValueError(f"cannot read image {path}: float values outside [0, 1] (mode F)")
        return image.fromarray(np.rint(a * 255).astype(np.uint8), "L")
    return im


@dataclasses.dataclass(frozen=True)
class ImageInfo:
    """What an image file's header says: size as `read_image` returns it, format, mode, EXIF rotation."""

    width: int
    height: int
    format: str | None  # Pillow's format name ("JPEG", "PNG", ...)
    mode: str  # Pillow's mode as stored ("RGB", "CMYK", "I;16", ...)
    exif_rotated: bool  # an EXIF orientation other than 1 (read_image applies it; width/height already do)


def image_info(path) -> ImageInfo:
    """The header of an image file (no pixel decoding); ValueError naming the file when it is not an image."""
    image = _pil()
    p = Path(path)
    try:
        with image.open(p) as im:
            w, h = im.size
            orientation = im.getexif().get(_EXIF_ORIENTATION, 1) or 1
            fmt, mode = im.format, im.mode
    except (OSError, ValueError) as e:
        raise ValueError(f"cannot read image {p}: {e}") from e
    if orientation in (5, 6, 7, 8):  # transposed: width and height swap
        w, h = h, w
    return ImageInfo(w, h, fmt, mode, orientation != 1)


def read_image(path, mode: str | None = "RGB") -> np.ndarray:
    """Read an image file as a uint8 array ``(H, W, 3)`` (``mode="RGB"``), ``(H, W)`` (``"L"``) or as stored (None).

    Every mode Pillow reads is decoded by the rules of the module docstring
    (16-bit scaled, palette expanded, alpha dropped, EXIF orientation applied).

    Raises:
      ValueError: the file is missing, truncated or corrupt, or its mode cannot
        be converted (the message names the file).
    """
    image = _pil()
    from PIL import ImageOps

    p = Path(path)
    try:
        with image.open(p) as im:
            im.load()
            if mode is None:
                return np.asarray(im)
            im = _to_8bit(ImageOps.exif_transpose(im), p)
            if im.mode == "P" and mode == "RGB":
                im = im.convert("RGBA")  # a palette with transparency converts through RGBA
            return np.asarray(im.convert(mode))
    except (OSError, ValueError) as e:
        if str(e).startswith("cannot read image"):
            raise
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
