"""Fixed-size tiles: how the kernels cover views and ERP windows of any size with a bounded set of compiled shapes.

A jitted kernel compiles once per input shape. Views (``h x w``) and ERP
windows come in continuous sizes, so compiling per size would grow the jit
caches without bound. Instead a planner covers each rectangle of pixels with
``TILE x TILE`` tiles, row-major, starting at its first pixel; the kernel
computes a batch of tiles (each tile carries its own camera and origin) and
the host assembles the tiles and crops the padding (:func:`run_tiles`). Tiles are batched in
calls of :data:`TILES_PER_CALL` tiles (the last call of a job is padded with
repeats of its first tile), so a kernel compiles at most
``len(TILES_PER_CALL)`` times per image size, dtype and mode, whatever the
view and window sizes. Every pixel is computed exactly as at full size: the
output after cropping is identical.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

TILE = 128
"""Tile side in pixels."""

TILES_PER_CALL = (32,)
"""Tiles computed per kernel call: full calls of the largest size, then the rest in calls of the next sizes.

One size (the last call of a job padded) means one compile per panorama size, dtype and mode: every
compile costs about as much as a query (``benchmarks/compile_counts.py``), padding at most 31 tiles."""


@dataclasses.dataclass(frozen=True)
class TilePlan:
    """Tiles covering a list of rectangles of pixels (one per item: a view, or an ERP window).

    Attributes:
      item: ``(n,)`` int32, the rectangle each tile belongs to.
      origin: ``(n, 2)`` int32, (row, column) of each tile's first pixel,
        relative to its rectangle.
      grid: per item, the number of tile rows and columns.
      shapes: per item, the rectangle's ``(height, width)``.
      tile: the tile side.
    """

    item: np.ndarray
    origin: np.ndarray
    grid: tuple[tuple[int, int], ...]
    shapes: tuple[tuple[int, int], ...]
    tile: int = TILE

    @property
    def size(self) -> int:
        """Number of tiles."""
        return len(self.item)

    def calls(self) -> list[tuple[np.ndarray, int]]:
        """``(tile indices, real count)`` of each kernel call; see :func:`split_calls`."""
        return split_calls(self.size)



def plan_tiles(shapes, tile: int = TILE) -> TilePlan:
    """Cover rectangles of ``(height, width)`` pixels with ``tile x tile`` tiles, row-major."""
    items, origins, grid = [], [], []
    for k, (h, w) in enumerate(shapes):
        ny, nx = math.ceil(h / tile), math.ceil(w / tile)
        rows, cols = np.meshgrid(np.arange(ny) * tile, np.arange(nx) * tile, indexing="ij")
        origins.append(np.stack([rows.ravel(), cols.ravel()], -1))
        items.append(np.full(ny * nx, k))
        grid.append((ny, nx))
    return TilePlan(
        item=np.concatenate(items).astype(np.int32),
        origin=np.concatenate(origins).astype(np.int32).reshape(-1, 2),
        grid=tuple(grid),
        shapes=tuple((int(h), int(w)) for h, w in shapes),
        tile=tile,
    )


def split_calls(n: int) -> list[tuple[np.ndarray, int]]:
    """Indices ``0..n-1`` split into calls of the sizes in :data:`TILES_PER_CALL`.

    Returns ``(indices, count)`` per call: ``indices`` has one of those sizes,
    its first ``count`` entries are real and the rest repeat the first one.
    """
    out, start = [], 0
    sizes = sorted(TILES_PER_CALL, reverse=True)
    for i, k in enumerate(sizes):
        last = i == len(sizes) - 1
        while n - start >= k or (last and n > start):
            idx = np.arange(start, start + k)
            out.append((np.where(idx < n, idx, start).astype(np.int32), min(k, n - start)))
            start += k
    return out


def run_tiles(kernel, plan: TilePlan, *per_tile: np.ndarray, stacked: bool = False) -> list:
    """Run ``kernel`` over every call of ``plan`` and assemble each item's pixels on the host.

    Args:
      kernel: called with each ``per_tile`` array indexed by a call's tiles;
        returns an array or a tuple of arrays ``(K, tile, tile, ...)``.
      plan: the tile plan.
      per_tile: arrays with a leading axis of ``plan.size`` (tile parameters).
      stacked: all items have one shape: return one array per output,
        ``(items, height, width, ...)``, instead of a list per output.

    Returns:
      For each kernel output, one numpy array ``(height, width, ...)`` per
      item (a crop of its tile grid, written once from the kernel's output;
      padding tiles and pixels dropped), or the stacked array.
    """
    calls = plan.calls()
    # Dispatch every call before reading any result back, so the device never waits for the host.
    results = [kernel(*(a[idx] for a in per_tile)) for idx, _ in calls]
    t = plan.tile
    grids = None  # per output: one (items, rows * t, cols * t, ...) array when stacked, else a list per item
    for res, (idx, count) in zip(results, calls, strict=True):
        outs = [np.asarray(r) for r in (res if isinstance(res, tuple) else (res,))]
        if grids is None:
            if stacked:
                (ny, nx), n = plan.grid[0], len(plan.grid)
                grids = [np.empty((n, ny * t, nx * t) + o.shape[3:], o.dtype) for o in outs]
            else:
                grids = [[np.empty((ny * t, nx * t) + o.shape[3:], o.dtype) for ny, nx in plan.grid] for o in outs]
        sel = idx[:count]
        items = plan.item[sel]
        # Tiles are ordered by item: copy each item's run of tiles straight into its grid.
        starts = np.flatnonzero(np.diff(items, prepend=-1))
        for a, b in zip(starts, list(starts[1:]) + [count], strict=True):
            item = int(items[a])
            (ny, nx), rows, cols = plan.grid[item], plan.origin[sel[a:b], 0] // t, plan.origin[sel[a:b], 1] // t
            for o, g in zip(outs, grids, strict=True):
                grid = g[item].reshape((ny, t, nx, t) + o.shape[3:])
                grid[rows, :, cols, :] = o[a:b]
    if stacked:
        h, w = plan.shapes[0]
        return [g[:, :h, :w] for g in grids]
    return [[g[i][:h, :w] for i, (h, w) in enumerate(plan.shapes)] for g in grids]
