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
view and window sizes; the views' chunked kernels once more for a large job in
one call (:data:`ONE_CALL_CHUNKS`), and twice each: each also has a version
writing into a dead buffer of an earlier call, :mod:`panogeo._donated`. Every pixel is computed exactly as at full size: the
output after cropping is identical.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._donated import DEAD
from ._recycled import RecycledResults

TILE = 128
"""Tile side in pixels."""

TILES_PER_CALL = (64, 8)
"""Tiles (or chunks) computed per kernel call: full calls of the largest size, then the rest in calls of the next sizes.

Two sizes mean at most two compiles per kernel version, panorama size, dtype and mode, and at most 7 chunks
of padding per job. Calls of 64 chunks (one 1024x1024 view) beat calls of 8 on a quiet 2-core
machine (one float32 view 19 ms against 25 ms, issue 19): fewer dispatches of the small per-call
work; the calls of 8 keep the padding of small views and of each job's tail small."""

KEPT_RESULT_BYTES = 256 << 20
"""Bytes of dropped job results kept for the next jobs' results (0 keeps none).

A job of several kernel calls (16 float32 views of 1024x1024: 201 MB) copies its calls' pixels into
one new array. Memory that large is mapped anew by every job and faulted in as it is written (tens of
ms of system time per such job, more once the process's memory is fragmented); a result of the same
size that the caller has dropped (no view of it left) lends its memory instead. Results under 32 MB
are plain ``np.empty`` (the C allocator reuses those itself)."""

_results = RecycledResults(KEPT_RESULT_BYTES)

ONE_CALL_CHUNKS = 1024
"""Chunks of the one kernel call that covers a whole job of more than 3/4 of it (:func:`split_calls`), for kernels that take it.

A job of 769 to 1024 chunks (12 to 16 views of 1024x1024) then returns its kernel output itself, with
nothing copied into a result: 16 float32 views in 0.69-0.74x the time of 16 calls of 64 chunks and their
copy into the result (`benchmarks/run.py`, issue 19). It pads the job by less than a third. Only kernels without large
XLA temporaries take it (:func:`plan_chunks`): a sampling kernel that keeps gathered pixels in
temporaries (uint8 colour, 16 bytes per pixel) would need 268 MB of them per call."""

KEPT_DEAD_OUTPUT_BYTES = 384 << 20
"""Bytes of dead kernel outputs kept for the next kernel calls of the same shape to write into (0 keeps none).

Each call of a multi-call job gets a new output buffer from XLA, which on CPU the C allocator often
maps anew and the kernel faults in (5k-27k page faults per 16-view float32 job in a script of repeated
jobs). Once a call's outputs are copied into the job's result, they are given to
:data:`panogeo._donated.DEAD`; the views' kernels donate them to their next calls of the same shape (a
16-view uint8 job keeps about 34 MB). A one-call job's output comes back once the caller drops the
result (:meth:`~panogeo._donated.DeadBuffers.lend`): a 16-view float32 job in one call
(:data:`ONE_CALL_CHUNKS`) keeps its 128 MB map and its 201 MB result for the next such job."""



def dead_buffers():
    """The process's pool of dead kernel outputs (:data:`panogeo._donated.DEAD`) under the current :data:`KEPT_DEAD_OUTPUT_BYTES`.

    Every path that lends a kernel output to a caller or gives one back takes the pool from here, so
    a budget set by the user holds for all of them.
    """
    DEAD.set_budget(KEPT_DEAD_OUTPUT_BYTES)
    return DEAD


CHUNK = TILE * TILE
"""Pixels per chunk of a view: the views' kernel computes runs of pixels in row-major order (see :class:`ChunkPlan`)."""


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



@dataclasses.dataclass(frozen=True)
class ChunkPlan:
    """Runs of :data:`CHUNK` pixels covering ``items`` images of one ``shape``, each in row-major order.

    A kernel call computes a batch of chunks, each one image's pixels ``start .. start + CHUNK - 1``
    (flat, row-major), so the calls' outputs laid end to end are the images themselves: no tile
    reordering on the host, and the padding is only the end of each image's last chunk.

    Attributes:
      item: ``(n,)`` int32, the image each chunk belongs to.
      origin: ``(n, 2)`` int32, (row, column) of the chunk's first pixel in its image.
      shape: the images' ``(height, width)``.
      per_item: chunks per image.
      chunk: pixels per chunk.
      one_call: the size of a call covering a whole job that fills more than 3/4 of it (0: none).
    """

    item: np.ndarray
    origin: np.ndarray
    shape: tuple[int, int]
    per_item: int
    chunk: int = CHUNK
    one_call: int = 0

    @property
    def size(self) -> int:
        """Number of chunks."""
        return len(self.item)

    def calls(self) -> list[tuple[np.ndarray, int]]:
        """``(chunk indices, real count)`` of each kernel call; see :func:`split_calls`."""
        return split_calls(self.size, self.one_call)


def plan_chunks(items: int, shape: tuple[int, int], chunk: int = CHUNK, one_call: bool = False) -> ChunkPlan:
    """Cover ``items`` images of ``(height, width)`` pixels with runs of ``chunk`` pixels.

    ``one_call``: a job of more than 3/4 of :data:`ONE_CALL_CHUNKS` chunks, and at most that, is one
    call of that many (for kernels without large XLA temporaries); otherwise calls of :data:`TILES_PER_CALL`.
    """
    h, w = (int(a) for a in shape)
    per_item = math.ceil(h * w / chunk)
    start = np.arange(per_item, dtype=np.int64) * chunk
    return ChunkPlan(
        item=np.repeat(np.arange(items), per_item).astype(np.int32),
        origin=np.tile(np.stack([start // w, start % w], -1), (items, 1)).astype(np.int32),
        shape=(h, w),
        per_item=per_item,
        chunk=chunk,
        one_call=ONE_CALL_CHUNKS if one_call else 0,
    )


def chunk_rows_cols(origin, width, chunk: int):
    """(row, column) int32 of ``chunk`` consecutive pixels of a row-major image ``width`` wide, from ``origin`` (row, column) on (jax, traceable).

    The row offset is ``floor((k + 0.5) / width)`` from a float product: ``(k + 0.5) / width``
    lies at least ``0.5 / width`` from an integer and the product's relative error is below
    ``2**-23``, so the floor is exact while ``width + chunk < 2**22`` (no vector integer division,
    no correction steps).
    """
    import jax.numpy as jnp

    from ._math import small_int

    k = origin[1] + jnp.arange(chunk, dtype=jnp.int32)  # flat index from the start of the origin's row
    w = jnp.asarray(width).astype(jnp.int32)
    q = small_int(jnp.floor((k.astype(jnp.float32) + 0.5) * (1.0 / w.astype(jnp.float32))))
    return origin[0] + q, k - q * w


def run_chunks(kernel, plan: ChunkPlan, *per_chunk: np.ndarray) -> list[np.ndarray]:
    """Run ``kernel`` over every call of ``plan``; one array ``(items, height, width, ...)`` per kernel output.

    Args:
      kernel: called with each ``per_chunk`` array indexed by a call's chunks; returns an array
        or a tuple of arrays ``(K, chunk, ...)``.
      plan: the chunk plan.
      per_chunk: arrays with a leading axis of ``plan.size``.

    Returns:
      Writable numpy arrays, each written once from the kernel outputs (when one call covers the
      job, a view of its output, whose memory a later call writes into once every view of it is
      dropped, :data:`KEPT_DEAD_OUTPUT_BYTES`; else in memory of a dropped earlier result when one
      of the size is kept, :data:`KEPT_RESULT_BYTES`). At most two calls are in flight: each call is
      dispatched while the one before is copied.
    """
    calls = plan.calls()
    _results.set_budget(KEPT_RESULT_BYTES)
    dead = dead_buffers()
    dead.new_job()
    n_items, (h, w) = plan.size // plan.per_item, plan.shape
    if len(calls) == 1:
        (res, _, _), = _one_call_ahead(kernel, calls, per_chunk)
        flats = [dead.lend(r).reshape((-1,) + r.shape[2:])[: plan.size * plan.chunk] for r in res]  # a later call's buffer once dropped
    else:
        flats = None
        for res, idx, count in _one_call_ahead(kernel, calls, per_chunk):
            if flats is None:
                flats = [_results.empty((plan.size * plan.chunk,) + r.shape[2:], r.dtype) for r in res]
            first = int(idx[0]) * plan.chunk
            for r, flat in zip(res, flats, strict=True):
                flat[first : first + count * plan.chunk] = np.asarray(r)[:count].reshape((-1,) + flat.shape[1:])
            dead.give(*res)  # copied: a later call writes into them
    return [flat.reshape((n_items, plan.per_item * plan.chunk) + flat.shape[1:])[:, : h * w].reshape((n_items, h, w) + flat.shape[1:]) for flat in flats]


def _one_call_ahead(kernel, calls, arrays):
    """Yield ``(outputs, indices, count)`` of each call in order, the next call dispatched before a call is yielded.

    The next call runs while the caller copies this one's pixels, and each finished call's buffers
    are freed for the later ones: with every call in flight at once, a job of 16 float views
    faulted in 160 MB of fresh buffers (219 ms against 142, issue 19).
    """
    def dispatch(idx):
        r = kernel(*(a[idx] for a in arrays))
        return r if isinstance(r, tuple) else (r,)

    ahead = dispatch(calls[0][0]) if calls else None
    for k, (idx, count) in enumerate(calls):
        res, ahead = ahead, (dispatch(calls[k + 1][0]) if k + 1 < len(calls) else None)
        yield res, idx, count
        del res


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


def split_calls(n: int, one_call: int = 0) -> list[tuple[np.ndarray, int]]:
    """Indices ``0..n-1`` split into calls of the sizes in :data:`TILES_PER_CALL`, or one call of ``one_call`` for ``3/4 one_call < n <= one_call``.

    Returns ``(indices, count)`` per call: ``indices`` has one of those sizes,
    its first ``count`` entries are real and the rest repeat the first one.
    """
    if one_call and 3 * one_call < 4 * n <= 4 * one_call:
        idx = np.arange(one_call)
        return [(np.where(idx < n, idx, 0).astype(np.int32), n)]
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
    t = plan.tile
    grids = None  # per output: one (items, rows * t, cols * t, ...) array when stacked, else a list per item
    for res, idx, count in _one_call_ahead(kernel, plan.calls(), per_tile):
        outs = [np.asarray(r) for r in res]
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
