"""Image handling that is not geometry: loading, resizing, overlays (OpenCV/Pillow)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from panogeo.io import image_info, read_image

__all__ = ["MASK_COLORS", "PanoramaSource", "as_source", "contrast_color", "draw_mask", "load_panorama", "resize", "overlay_mask", "read_image"]


def load_panorama(image) -> np.ndarray:
    """An RGB uint8 ``(H, W, 3)`` panorama from a path or an array; ValueError when unusable.

    Files decode by `panogeo.io`'s rules (16-bit scaled, palette expanded,
    alpha dropped). Arrays: grey ``(H, W)`` / ``(H, W, 1)`` is repeated, alpha
    dropped; uint16 scales to 8 bits like a 16-bit file, floats up to 1.0 are
    intensities in [0, 1]; other values outside 0..255 are refused.
    """
    if isinstance(image, (str, Path)):
        p = Path(image)
        if not p.is_file():
            raise ValueError(f"image file not found: {p}")
        arr = read_image(p, "RGB")
    else:
        arr = np.asarray(image)
        if arr.ndim == 3 and arr.shape[2] == 1:
            arr = arr[..., 0]
        if arr.ndim == 2:
            arr = np.repeat(arr[..., None], 3, axis=-1)
        if arr.ndim != 3 or arr.shape[2] not in (3, 4):
            raise ValueError(f"image must be (H, W, 3) RGB, got shape {arr.shape}")
        arr = arr[..., :3]
        if arr.dtype == np.uint16:
            arr = ((arr.astype(np.uint32) * 255 + 32767) // 65535).astype(np.uint8)
        elif arr.dtype == np.bool_:
            arr = arr.astype(np.uint8) * 255
        elif arr.dtype != np.uint8:
            if np.issubdtype(arr.dtype, np.floating) and arr.size and arr.max() <= 1.0:
                arr = np.rint(arr * 255)
            if arr.size and (arr.min() < 0 or arr.max() > 255):
                raise ValueError(f"image values must lie in 0..255 (or 0..1 for floats), got {arr.min()}..{arr.max()} ({arr.dtype})")
            arr = arr.astype(np.uint8)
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
            info = image_info(p)
            self.width, self.height = info.width, info.height
            # The DCT-scaled decode reads the pixels as stored: only for JPEGs without an EXIF rotation.
            self._jpeg = info.format == "JPEG" and not info.exif_rotated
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

    def check(self) -> None:
        """Decode the panorama once (at the coarsest scale) so that a truncated or corrupt file fails now; ValueError."""
        self.at_width(1)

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
    except ImportError:
        simplejpeg = None
    try:
        if simplejpeg is not None:
            img = simplejpeg.decode_jpeg(path.read_bytes(), colorspace="RGB", min_width=width, min_height=height)
        else:
            with _pil_image().open(path) as im:
                im.draft("RGB", (width, height))
                img = np.asarray(im.convert("RGB"))
    except (OSError, ValueError) as e:  # a truncated or corrupt file
        raise ValueError(f"cannot read image {path}: {e}") from e
    if (img.shape[1], img.shape[0]) != (width, height):
        img = resize(img, width, height)
    return img


def as_source(image) -> PanoramaSource:
    """``image`` as a `PanoramaSource` (paths, arrays and sources are accepted)."""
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


MASK_COLORS = ((255, 0, 255), (0, 230, 255), (255, 110, 0))
"""Colours a predicted mask may get in figures (magenta, cyan, orange): far apart, and apart from the
yellow, green and blue the figures use for footprints, boxes and points; always drawn with a dark halo."""


def contrast_color(img: np.ndarray, mask: np.ndarray, candidates=MASK_COLORS) -> tuple[int, int, int]:
    """The candidate colour that stands out most on the pixels under ``mask`` (the whole image when empty).

    Scores each candidate by the 10th percentile of its RGB distance to those
    pixels, so a striped or two-coloured object is judged by its closest part.
    """
    m = mask if mask.shape[:2] == img.shape[:2] else resize(mask.astype(bool), img.shape[1], img.shape[0])
    px = img[m] if m.any() else img.reshape(-1, img.shape[-1])
    px = px[:: max(1, len(px) // 4000), :3].astype(np.float32)  # a few thousand pixels decide
    cand = np.asarray(candidates, np.float32)
    dist = np.linalg.norm(px[None] - cand[:, None], axis=-1)  # (n_candidates, n_pixels)
    return tuple(int(c) for c in candidates[int(np.argmax(np.percentile(dist, 10, axis=1)))])


def draw_mask(img: np.ndarray, mask: np.ndarray, color=(255, 0, 255), alpha: float = 0.4, thickness: int = 2) -> np.ndarray:
    """Tint ``mask`` in ``color`` and outline it in that colour inside a dark halo, visible on any background.

    ``mask`` is resized (nearest) to the image when their sizes differ;
    ``thickness`` is the outline's width in pixels (0: tint only).
    """
    m = mask if mask.shape[:2] == img.shape[:2] else resize(mask.astype(bool), img.shape[1], img.shape[0])
    out = overlay_mask(img, m, color=color, alpha=alpha)
    if thickness > 0 and m.any():
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        out = np.ascontiguousarray(out)
        cv2.drawContours(out, contours, -1, (20, 20, 20), thickness + 2, lineType=cv2.LINE_AA)
        cv2.drawContours(out, contours, -1, tuple(int(c) for c in color), thickness, lineType=cv2.LINE_AA)
    return out


def mask_png(mask: np.ndarray) -> bytes:
    """A bool ``(H, W)`` mask as the bytes of a 0/255 grayscale PNG (the bytes ``panogeo.io.write_image`` writes)."""
    import io

    buf = io.BytesIO()
    _pil_image().fromarray(np.asarray(mask, bool).view(np.uint8) * np.uint8(255)).save(buf, format="PNG")
    return buf.getvalue()
