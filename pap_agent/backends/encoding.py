"""How an image travels to a model: lossless PNG or JPEG at a given quality.

An encoding is a short string: ``"png"`` (lossless, the default) or
``"jpeg:Q"`` with quality ``Q`` in 1..100 (the PAP authors send PIL's default,
``"jpeg:75"``). HTTP backends send the encoded bytes; in-process backends apply
the same round trip so that every backend sees the same pixels.
"""

from __future__ import annotations

import base64
import io

import numpy as np


def parse_image_encoding(spec: str) -> tuple[str, int | None]:
    """``"png"`` -> ``("png", None)``; ``"jpeg:75"`` -> ``("jpeg", 75)``; ValueError otherwise."""
    text = str(spec).strip().lower()
    if text == "png":
        return "png", None
    kind, _, q = text.partition(":")
    if kind in ("jpeg", "jpg"):
        try:
            quality = int(q) if q else 75
        except ValueError:
            quality = -1
        if 1 <= quality <= 100:
            return "jpeg", quality
    raise ValueError(f"image encoding must be 'png' or 'jpeg:Q' with Q in 1..100, got {spec!r}")


def encode_image(image: np.ndarray, spec: str = "png") -> tuple[bytes, str]:
    """The encoded bytes of an RGB uint8 ``(h, w, 3)`` image and their MIME type."""
    from PIL import Image

    kind, quality = parse_image_encoding(spec)
    buf = io.BytesIO()
    pil = Image.fromarray(np.ascontiguousarray(np.asarray(image, np.uint8)[..., :3]))
    if kind == "png":
        pil.save(buf, format="PNG", compress_level=1)  # fast; PNG is lossless at any level
        return buf.getvalue(), "image/png"
    pil.save(buf, format="JPEG", quality=quality)
    return buf.getvalue(), "image/jpeg"


def image_data_url(image: np.ndarray, spec: str = "png") -> str:
    """A base64 data URL of the encoded image (what the OpenAI chat API takes)."""
    data, mime = encode_image(image, spec)
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")


def roundtrip(image: np.ndarray, spec: str = "png") -> np.ndarray:
    """The pixels a model sees after the encoding: unchanged for PNG, JPEG-decoded otherwise."""
    kind, _ = parse_image_encoding(spec)
    if kind == "png":
        return image
    from PIL import Image

    data, _ = encode_image(image, spec)
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
