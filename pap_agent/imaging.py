"""Image handling that is not geometry: loading, resizing, overlays (OpenCV/Pillow)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from panogeo.io import read_image

__all__ = ["load_panorama", "resize", "overlay_mask", "read_image"]


def load_panorama(image) -> np.ndarray:
    """An RGB uint8 ``(H, W, 3)`` panorama from a path or an array; ValueError when unusable."""
    if isinstance(image, (str, Path)):
        p = Path(image)
        if not p.is_file():
            raise ValueError(f"image file not found: {p}")
        arr = read_image(p, "RGB")
    else:
        arr = np.asarray(image)
        if arr.ndim == 2:
            arr = np.repeat(arr[..., None], 3, axis=-1)
        if arr.ndim != 3 or arr.shape[2] not in (3, 4):
            raise ValueError(f"image must be (H, W, 3) RGB, got shape {arr.shape}")
        arr = arr[..., :3]
        if arr.dtype != np.uint8:
            if np.issubdtype(arr.dtype, np.floating) and arr.max() <= 1.0:
                arr = arr * 255
            arr = np.clip(arr, 0, 255).astype(np.uint8)
    h, w = arr.shape[:2]
    if w != 2 * h:
        raise ValueError(f"image must be a 2:1 equirectangular panorama, got {w}x{h}")
    return np.ascontiguousarray(arr)


def resize(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """Resize with area averaging when shrinking (no aliasing) and bilinear when enlarging."""
    h, w = img.shape[:2]
    if (w, h) == (width, height):
        return img
    interp = cv2.INTER_AREA if width < w and height < h else cv2.INTER_LINEAR
    src = img.view(np.uint8) if img.dtype == np.bool_ else img
    out = cv2.resize(src, (width, height), interpolation=interp if img.dtype != np.bool_ else cv2.INTER_NEAREST)
    return out.astype(bool) if img.dtype == np.bool_ else out


def overlay_mask(img: np.ndarray, mask: np.ndarray, color=(255, 40, 40), alpha: float = 0.5) -> np.ndarray:
    """Blend a colour into ``img`` where ``mask`` is set (sizes may differ: the mask is resized)."""
    m = mask if mask.shape[:2] == img.shape[:2] else resize(mask.astype(bool), img.shape[1], img.shape[0])
    out = img.copy()
    out[m] = (out[m] * (1 - alpha) + np.asarray(color) * alpha).astype(np.uint8)
    return out
