"""Image handling that is not geometry: loading, resizing, overlays (OpenCV/Pillow)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from panogeo.io import read_image

__all__ = ["PanoramaSource", "as_source", "load_panorama", "resize", "overlay_mask", "read_image"]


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


class PanoramaSource:
    """A panorama that is decoded only as finely as each stage needs.

    JPEG files are decoded with libjpeg's DCT scaling (1/2, 1/4, 1/8), which is
    several times faster than a full decode of a 12K panorama; routing needs a
    2000 px image and a wide gaze view rarely needs more than half the
    resolution. The full size comes from the header, so masks are always made
    at the full resolution.
    """

    def __init__(self, image):
        self._cache: dict[int, np.ndarray] = {}
        self.path: Path | None = None
        if isinstance(image, (str, Path)):
            p = Path(image)
            if not p.is_file():
                raise ValueError(f"image file not found: {p}")
            self.path = p
            pil = _pil_image()
            try:
                with pil.open(p) as im:
                    self.width, self.height = im.size
                    self._jpeg = im.format == "JPEG"
            except (OSError, ValueError) as e:
                raise ValueError(f"cannot read image {p}: {e}") from e
        else:
            full = load_panorama(image)
            self.height, self.width = full.shape[:2]
            self._jpeg = False
            self._cache[1] = full
        if self.width != 2 * self.height:
            raise ValueError(f"image must be a 2:1 equirectangular panorama, got {self.width}x{self.height}")

    @property
    def shape(self) -> tuple[int, int]:
        """Full-resolution ``(H, W)``."""
        return self.height, self.width

    def full(self) -> np.ndarray:
        """The full-resolution RGB array."""
        return self.at_width(self.width)

    def at_width(self, min_width: float) -> np.ndarray:
        """The panorama at the coarsest of scales 1, 1/2, 1/4, 1/8 that is at least ``min_width`` wide.

        A 5% shortfall is accepted (a 1% upsampling is invisible; a full decode is not free).
        """
        scale = 1
        while scale < 8 and self.width // (scale * 2) >= 0.95 * min_width:
            scale *= 2
        if scale in self._cache:
            return self._cache[scale]
        if self.path is None or not self._jpeg:
            full = self._cache.get(1)
            if full is None:
                full = self._cache[1] = load_panorama(self.path)
            img = full if scale == 1 else resize(full, self.width // scale, self.height // scale)
        else:
            img = _decode_jpeg(self.path, self.width // scale, self.height // scale)
        self._cache[scale] = img
        return img


def _decode_jpeg(path: Path, width: int, height: int) -> np.ndarray:
    """Decode a JPEG at (at least) ``width x height`` with libjpeg's DCT scaling, then fit exactly.

    Uses simplejpeg (libjpeg-turbo, several times faster on 12K files) when
    installed, else Pillow's draft mode.
    """
    try:
        import simplejpeg

        img = simplejpeg.decode_jpeg(path.read_bytes(), colorspace="RGB", min_width=width, min_height=height)
    except ImportError:
        pil = _pil_image()
        with pil.open(path) as im:
            im.draft("RGB", (width, height))
            img = np.asarray(im.convert("RGB"))
    except ValueError as e:  # simplejpeg's error for a broken file
        raise ValueError(f"cannot read image {path}: {e}") from e
    if (img.shape[1], img.shape[0]) != (width, height):
        img = resize(img, width, height)
    return img


def as_source(image) -> PanoramaSource:
    """``image`` as a :class:`PanoramaSource` (paths, arrays and sources are accepted)."""
    return image if isinstance(image, PanoramaSource) else PanoramaSource(image)


def _pil_image():
    from PIL import Image

    Image.MAX_IMAGE_PIXELS = None
    return Image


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
