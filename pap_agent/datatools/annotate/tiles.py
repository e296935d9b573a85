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


def _nbytes(value) -> int:
    return int(getattr(value, "nbytes", None) or len(value))


class _Flight:
    """One computation that other threads asking for the same key wait on."""

    def __init__(self):
        self.done = threading.Event()
        self.value = self.error = None


class ByteCache:
    """``key -> value`` kept while the values' bytes fit ``max_bytes`` (least recently used dropped first).

    Concurrent misses of one key run ``make`` once: the first caller computes,
    the others wait for its value (or its error). ``make`` runs outside the
    cache's lock, so misses of different keys proceed in parallel. A value larger
    than the whole budget is returned but not kept.
    """

    def __init__(self, max_bytes: int):
        if max_bytes < 0:
            raise ValueError(f"max_bytes must be >= 0, got {max_bytes}")
        self.max_bytes, self.bytes = int(max_bytes), 0
        self.items: OrderedDict = OrderedDict()
        self.lock = threading.Lock()
        self._flights: dict = {}
        self.makes = 0  # values computed (a test reads it: one decode per level)

    def get(self, key, make):
        """The value for ``key``, made by ``make()`` when not held."""
        with self.lock:
            if key in self.items:
                self.items.move_to_end(key)
                return self.items[key]
            flight = self._flights.get(key)
            leader = flight is None
            if leader:
                flight = self._flights[key] = _Flight()
        if not leader:
            flight.done.wait()
            if flight.error is not None:
                raise flight.error
            return flight.value
        try:
            value = make()
        except BaseException as e:
            flight.error = e
            with self.lock:
                del self._flights[key]
            flight.done.set()
            raise
        with self.lock:
            self.makes += 1
            size = _nbytes(value)
            if size <= self.max_bytes:
                self.items[key] = value
                self.bytes += size
                while self.bytes > self.max_bytes:
                    _, old = self.items.popitem(last=False)
                    self.bytes -= _nbytes(old)
            del self._flights[key]
        flight.value = value
        flight.done.set()
        return value


_LRU = ByteCache  # a budget in bytes (masks: one level per entry)


def memory_budget(fraction: float = 0.125, low: int = 256 << 20, high: int = 4 << 30) -> int:
    """``fraction`` of the machine's physical memory in bytes, clamped to ``[low, high]``."""
    import os

    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        total = 8 << 30
    return int(min(high, max(low, fraction * total)))


class ImagePyramid:
    """JPEG tiles of a panorama; each level decoded (JPEG DCT scaling) or resized once, on first use.

    ``levels`` and ``tiles`` are caches shared by every panorama of a server (a
    budget in bytes over all of them); by default each pyramid gets its own.
    A level is decoded from a fresh reader of the file, so ``source`` keeps no
    pixels for the tiles (its own cache serves the segmenter).
    """

    def __init__(self, source: PanoramaSource, tile: int = TILE, quality: int = 88, levels: ByteCache | None = None, tiles: ByteCache | None = None):
        self.source, self.tile, self.quality = source, tile, quality
        self.sizes = level_sizes(source.width, source.height, tile)
        self._key = str(source.path) if source.path is not None else id(self)
        self._levels = levels if levels is not None else ByteCache(1 << 30)
        self._tiles = tiles if tiles is not None else ByteCache(64 << 20)

    def level(self, k: int) -> np.ndarray:
        """The ``(h, w, 3)`` uint8 image of level ``k``."""
        if not 0 <= k < len(self.sizes):
            raise ValueError(f"level must be in 0..{len(self.sizes) - 1}, got {k}")
        w, h = self.sizes[k]

        def make():
            path = self.source.path
            # JPEG: levels 0..3 straight from the file (libjpeg's DCT scaling); coarser ones, and every level of
            # other formats, from the level above (decoding a 12K PNG again per level would be the slow part).
            if k > 0 and not (path is not None and path.suffix.lower() in (".jpg", ".jpeg") and 2**k <= 8):
                return resize(self.level(k - 1), w, h)
            src = PanoramaSource(path) if path is not None else self.source
            return resize(src.at_width(w), w, h)

        return self._levels.get((self._key, k), make)

    def tile_jpeg(self, k: int, tx: int, ty: int) -> bytes:
        """The JPEG bytes of one tile."""

        def make() -> bytes:
            img = self.level(k)
            rows, cols = _tile_slice(img.shape[:2], tx, ty, self.tile)
            _, buf = cv2.imencode(".jpg", np.ascontiguousarray(img[rows, cols, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            return buf.tobytes()

        return self._tiles.get((self._key, k, tx, ty), make)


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
        self._levels = ByteCache(2 * mask.size)  # every level (they sum to under 4/3 of level 0)
        self.empty = not mask.any()

    def level(self, k: int) -> np.ndarray:
        """Coverage ``(h, w)`` uint8 (255 = inside) of level ``k``."""
        if not 0 <= k < len(self.sizes):
            raise ValueError(f"level must be in 0..{len(self.sizes) - 1}, got {k}")
        w, h = self.sizes[k]
        return self._levels.get(k, lambda: cv2.resize(self.mask.view(np.uint8) * np.uint8(255), (w, h), interpolation=cv2.INTER_AREA) if k else self.mask.view(np.uint8) * np.uint8(255))

    def tile_png(self, k: int, tx: int, ty: int) -> bytes:
        """The RGBA PNG bytes of one tile (transparent where the mask is empty).

        The outline is computed with the neighbouring tiles' pixels (one pixel
        around the tile, wrapping across the seam, the top and bottom rows
        repeated), so it is the whole mask's outline cut into tiles: none is
        drawn along a tile edge inside the mask, and none is missing where the
        mask's edge runs along a tile edge.
        """
        if not 0 <= k < len(self.sizes):
            raise ValueError(f"level must be in 0..{len(self.sizes) - 1}, got {k}")
        w, h = self.sizes[k]
        rows, cols = _tile_slice((h, w), tx, ty, self.tile)
        shape = (rows.stop - rows.start, cols.stop - cols.start)
        if self.empty:
            return _empty_png(*shape)
        ri = np.clip(np.arange(rows.start - 1, rows.stop + 1), 0, h - 1)
        ci = np.arange(cols.start - 1, cols.stop + 1) % w
        around = self.level(k)[np.ix_(ri, ci)]
        if not around.any():
            return _empty_png(*shape)
        c = around[1:-1, 1:-1]
        rgba = np.empty(c.shape + (4,), np.uint8)
        rgba[..., :3] = self.bgr
        rgba[..., 3] = (c.astype(np.float32) * self.alpha).astype(np.uint8)
        # A white line inside the border and a black one outside it: the outline shows on any colour.
        inside = (around > 127).astype(np.uint8)
        kernel = np.ones((3, 3), np.uint8)
        eroded, dilated, inside = cv2.erode(inside, kernel)[1:-1, 1:-1], cv2.dilate(inside, kernel)[1:-1, 1:-1], inside[1:-1, 1:-1]
        rgba[(inside > 0) & (eroded == 0)] = (255, 255, 255, 255)
        rgba[(inside == 0) & (dilated > 0)] = (0, 0, 0, 200)
        return cv2.imencode(".png", rgba, [cv2.IMWRITE_PNG_COMPRESSION, 1])[1].tobytes()
