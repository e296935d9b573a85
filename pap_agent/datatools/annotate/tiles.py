"""Tile pyramids of a panorama and of a mask, for smooth zoom and pan at full detail in the browser.

Level ``k`` is the image shrunk by ``2**k`` (``ceil(W / 2**k) x ceil(H / 2**k)``);
level 0 is the full resolution. Levels stop at the first one that fits in one
tile. Tiles are ``tile x tile`` pixels from the top-left, the last row and
column smaller. This is the geometry of OpenSeadragon's tile sources (its
level ``L`` is our level ``max_level - L``, ``max_level = ceil(log2(max(W, H)))``).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict

import cv2
import numpy as np

from ...imaging import PanoramaSource, resize

TILE = 512


def level_sizes(width: int, height: int, tile: int = TILE) -> list[tuple[int, int]]:
    """``(w, h)`` of every level, level 0 first."""
    sizes, k = [], 0
    while True:
        w, h = math.ceil(width / 2**k), math.ceil(height / 2**k)
        sizes.append((w, h))
        if max(w, h) <= tile:
            return sizes
        k += 1


def _tile_slice(level_hw: tuple[int, int], tx: int, ty: int, tile: int) -> tuple[slice, slice]:
    h, w = level_hw
    if not (0 <= tx < math.ceil(w / tile) and 0 <= ty < math.ceil(h / tile)):
        raise ValueError(f"no tile {tx},{ty} at this level ({math.ceil(w / tile)}x{math.ceil(h / tile)} tiles)")
    return slice(ty * tile, min(h, (ty + 1) * tile)), slice(tx * tile, min(w, (tx + 1) * tile))


class _LRU:
    def __init__(self, size: int):
        self.size, self.items, self.lock = size, OrderedDict(), threading.Lock()

    def get(self, key, make):
        with self.lock:
            if key in self.items:
                self.items.move_to_end(key)
                return self.items[key]
        value = make()
        with self.lock:
            self.items[key] = value
            while len(self.items) > self.size:
                self.items.popitem(last=False)
        return value


class ImagePyramid:
    """JPEG tiles of a panorama; each level decoded (JPEG DCT scaling) or resized once, on first use."""

    def __init__(self, source: PanoramaSource, tile: int = TILE, quality: int = 88):
        self.source, self.tile, self.quality = source, tile, quality
        self.sizes = level_sizes(source.width, source.height, tile)
        self._levels = _LRU(4)
        self._tiles = _LRU(512)

    def level(self, k: int) -> np.ndarray:
        """The ``(h, w, 3)`` uint8 image of level ``k``."""
        if not 0 <= k < len(self.sizes):
            raise ValueError(f"level must be in 0..{len(self.sizes) - 1}, got {k}")
        w, h = self.sizes[k]
        return self._levels.get(k, lambda: resize(self.source.at_width(w), w, h))

    def tile_jpeg(self, k: int, tx: int, ty: int) -> bytes:
        """The JPEG bytes of one tile."""

        def make() -> bytes:
            img = self.level(k)
            rows, cols = _tile_slice(img.shape[:2], tx, ty, self.tile)
            _, buf = cv2.imencode(".jpg", np.ascontiguousarray(img[rows, cols, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            return buf.tobytes()

        return self._tiles.get((k, tx, ty), make)


_EMPTY = {}


def _empty_png(h: int, w: int) -> bytes:
    """A transparent PNG of the tile's size (drawers crop tiles by their size: a 1x1 stand-in would not do)."""
    if (h, w) not in _EMPTY:
        _EMPTY[(h, w)] = cv2.imencode(".png", np.zeros((h, w, 4), np.uint8), [cv2.IMWRITE_PNG_COMPRESSION, 9])[1].tobytes()
    return _EMPTY[(h, w)]


class MaskPyramid:
    """Coloured, semi-transparent PNG tiles of a full-resolution bool mask (area-averaged at coarse levels)."""

    def __init__(self, mask: np.ndarray, tile: int = TILE, color=(255, 190, 0), alpha: float = 0.45):
        self.mask, self.tile = mask, tile
        self.sizes = level_sizes(mask.shape[1], mask.shape[0], tile)
        self.bgr, self.alpha = np.array(color[::-1], np.uint8), alpha
        self._levels = _LRU(len(self.sizes))
        self.empty = not mask.any()

    def level(self, k: int) -> np.ndarray:
        """Coverage ``(h, w)`` uint8 (255 = inside) of level ``k``."""
        if not 0 <= k < len(self.sizes):
            raise ValueError(f"level must be in 0..{len(self.sizes) - 1}, got {k}")
        w, h = self.sizes[k]
        return self._levels.get(k, lambda: cv2.resize(self.mask.view(np.uint8) * np.uint8(255), (w, h), interpolation=cv2.INTER_AREA) if k else self.mask.view(np.uint8) * np.uint8(255))

    def tile_png(self, k: int, tx: int, ty: int) -> bytes:
        """The RGBA PNG bytes of one tile (transparent where the mask is empty)."""
        if not 0 <= k < len(self.sizes):
            raise ValueError(f"level must be in 0..{len(self.sizes) - 1}, got {k}")
        rows, cols = _tile_slice(self.sizes[k][::-1], tx, ty, self.tile)
        shape = (rows.stop - rows.start, cols.stop - cols.start)
        if self.empty:
            return _empty_png(*shape)
        c = self.level(k)[rows, cols]
        if not c.any():
            return _empty_png(*shape)
        rgba = np.empty(c.shape + (4,), np.uint8)
        rgba[..., :3] = self.bgr
        rgba[..., 3] = (c.astype(np.float32) * self.alpha).astype(np.uint8)
        # A white line inside the border and a black one outside it: the outline shows on any colour.
        inside = (c > 127).astype(np.uint8)
        kernel = np.ones((3, 3), np.uint8)
        rgba[(inside > 0) & (cv2.erode(inside, kernel) == 0)] = (255, 255, 255, 255)
        rgba[(inside == 0) & (cv2.dilate(inside, kernel) > 0)] = (0, 0, 0, 200)
        return cv2.imencode(".png", rgba, [cv2.IMWRITE_PNG_COMPRESSION, 1])[1].tobytes()
