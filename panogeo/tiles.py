"""Fixed-size tiles: how the kernels cover views and ERP windows of any size with a bounded set of compiled shapes.

A jitted kernel compiles once per input shape. Views (``h x w``) and ERP
windows come in continuous sizes, so compiling per size would grow the jit
caches without bound. Instead a planner covers each rectangle of pixels with
``TILE x TILE`` tiles, row-major, starting at its first pixel; the kernel
computes a batch of tiles (each tile carries its own camera and origin) and
the host assembles the tiles and crops the padding (`run_tiles`). Tiles are batched in
calls of `TILES_PER_CALL` tiles (the last call of a job is padded with
repeats of its first tile), so a kernel compiles at most
``len(TILES_PER_CALL)`` times per image size, dtype and mode, whatever the
window sizes. Every pixel is computed exactly as at full size: the output after
cropping is identical.

The views' kernel walks its job in runs of consecutive pixels instead (`RunPlan`):
`plan_runs` when called eagerly (the view size is data, the number of runs rounded),
`plan_rows` under a caller's trace (whole rows, no padding).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

TILE = 128
"""Tile side in pixels."""

TILES_PER_CALL = (64, 8)
"""Tiles computed per kernel call of `run_tiles`: full calls of the largest size, then the rest in calls of the next sizes.

Two sizes mean at most two compiles per kernel, panorama size, dtype and mode, and at most 7 tiles of
padding per job."""

CHUNK = TILE * TILE
"""Pixels per run of the views' kernel called eagerly (`plan_runs`)."""

RUNS_PER_CALL = 8
"""Runs of `CHUNK` pixels per loop iteration of the views' kernel called eagerly: the temporaries of one iteration."""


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
        """``(tile indices, real count)`` of each kernel call; see `split_calls`."""
        return split_calls(self.size)



def _one_call_ahead(kernel, calls, arrays):
    """Yield ``(outputs, indices, count)`` of each call in order, the next call dispatched before a call is yielded.

    The next call runs while the caller copies this one's pixels.
    """
    def dispatch(idx):
        r = kernel(*(a[idx] for a in arrays))
        return r if isinstance(r, tuple) else (r,)

    ahead = dispatch(calls[0][0]) if calls else None
    for k, (idx, count) in enumerate(calls):
        res, ahead = ahead, (dispatch(calls[k + 1][0]) if k + 1 < len(calls) else None)
        yield res, idx, count
        del res


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """How the views' kernel walks a job of ``items`` views of one ``shape``: runs of ``run`` consecutive pixels.

    The views are laid end to end, row-major, every ``stride`` pixels of the kernel's outputs (then
    padding): where ``stride`` is a view's pixel count (views of at least ``run`` pixels) the
    result is the outputs' first ``pixels`` values, reshaped; smaller views start a run each, and the
    result takes each view's first pixels of its run. Either way a run reaches at most into the next
    view, which is what the kernel's pixel formula assumes.

    Attributes:
      starts: ``(calls, runs_per_call, 3)`` int32 ``(view, row, column)`` of each run's first pixel
        (padding runs repeat the first).
      run: pixels per run.
      views: rows of the kernel's view table (at least ``items``; padded with repeats of the first view).
      pixels: the job's pixels, ``items * height * width``.
      items: the job's views.
      stride: pixels of the outputs per view (``height * width``, or ``run`` for smaller views).
    """

    starts: np.ndarray
    run: int
    views: int
    pixels: int
    items: int
    stride: int


def _rounded_calls(n: int) -> int:
    """The smallest of 1, 2, 3 and ``m * 2**e`` (``m`` in 4..7) at least ``n``: at most a quarter of padding, few distinct sizes."""
    if n <= 4:
        return max(n, 1)
    e = (n - 1).bit_length() - 3
    return -(-n // (1 << e)) << e


def plan_runs(items: int, shape: tuple[int, int], run: int = CHUNK, per_call: int = RUNS_PER_CALL) -> RunPlan:
    """The eager plan: runs of ``run`` pixels over the whole job, in a rounded number of calls of ``per_call`` runs.

    The kernel's shapes depend on the number of calls alone (the view size is data), so a sequence
    of views of any sizes compiles it a few times.
    """
    h, w = (int(a) for a in shape)
    npix = h * w
    total = items * npix
    stride = max(npix, run)  # a view smaller than a run starts a run of its own
    n_runs = -(-items * stride // run)
    calls = _rounded_calls(-(-n_runs // per_call))
    first = np.arange(calls * per_call, dtype=np.int64) * run
    first = np.where(first < items * stride, first, 0)
    view, rest = np.divmod(first, stride)
    starts = np.stack([view, rest // w, rest % w], -1).astype(np.int32).reshape(calls, per_call, 3)
    return RunPlan(starts=starts, run=run, views=calls * per_call, pixels=total, items=items, stride=stride)


def largest_divisor(n: int, at_most: int) -> int:
    """The largest divisor of ``n`` that is at most ``at_most`` (1 when ``at_most < 1``): how the whole-row and kept-tap plans cut a job into equal steps."""
    for d in range(min(n, at_most), 1, -1):
        if n % d == 0:
            return d
    return 1


STEP_PIXELS = 1 << 17
"""Pixels per loop step, at most, of `plan_steps` by default (a `panogeo.ViewSampler`'s kept taps; `panogeo.remap` asks for 2**20): the temporaries of one step."""


def plan_steps(pixels: int, at_most: int = STEP_PIXELS) -> tuple[int, int]:
    """``(steps, chunk)`` covering a flat job of ``pixels``: exactly, by the largest divisor of at most ``at_most`` when it is 4096 or more (or the whole job), so the loop's output is the result itself; else chunks of 16384 and padding."""
    chunk = largest_divisor(pixels, at_most)
    if chunk >= 4096 or chunk == pixels:
        return pixels // chunk, chunk
    return -(-pixels // 16384), 16384


def plan_rows(items: int, shape: tuple[int, int], max_run: int = RUNS_PER_CALL * CHUNK) -> RunPlan:
    """The traced plan (static shapes): each run is ``r`` whole rows of one view, ``r`` the largest divisor of the height with ``r * width <= max_run``.

    The runs cover the job exactly (no padding), so the outputs reshape into the views for free.
    """
    h, w = (int(a) for a in shape)
    r = largest_divisor(h, max_run // w)
    view, block = np.divmod(np.arange(items * (h // r)), h // r)
    starts = np.stack([view, block * r, np.zeros_like(view)], -1).astype(np.int32).reshape(-1, 1, 3)
    return RunPlan(starts=starts, run=r * w, views=items, pixels=items * h * w, items=items, stride=h * w)


def exact_result(out, plan: RunPlan, shape: tuple[int, ...]):
    """The job's pixels of a kernel output ``(steps, runs, run, ...)`` (its first ``plan.pixels`` values) as a ``jax.Array`` ``(*shape, ...)``.

    On a CPU a concrete output's first pixels are a contiguous prefix of its buffer (views of at
    least a run's pixels): the result is that memory (a zero-copy numpy view given back to jax), not
    a copy and not a compiled slice. Smaller views are copied out of their runs.
    """
    import jax.numpy as jnp

    tail = tuple(out.shape[3:])
    items = plan.items

    def job(flat):
        if flat.shape[0] != items * plan.stride:
            flat = flat[: items * plan.stride]
        if plan.stride * items != plan.pixels:  # small views: each view's pixels start its run
            flat = flat.reshape((items, plan.stride) + tail)[:, : plan.pixels // items]
        return flat.reshape(tuple(shape) + tail)

    host = host_view(out)
    if host is None:
        return job(jnp.reshape(out, (-1,) + tail))
    return to_device_of(job(host.reshape((-1,) + tail)), out)


def host_view(a):
    """``a``'s own memory as a numpy array (no copy) when ``a`` is a concrete jax array on a CPU, else ``None``.

    Arrays made of it go back to jax with `to_device_of`, which on a CPU takes a view of a jax
    buffer (or a 64-byte-aligned numpy buffer) as it is.
    """
    import jax

    if isinstance(a, jax.core.Tracer) or not _on_cpu(a):
        return None
    return np.asarray(a)


def to_device_of(host: np.ndarray, a):
    """``host`` as a ``jax.Array`` on ``a``'s device (see `host_view`)."""
    import jax

    return jax.device_put(host, next(iter(a.devices())))


def _on_cpu(a) -> bool:
    return all(d.platform == "cpu" for d in a.devices())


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
    """Indices ``0..n-1`` split into calls of the sizes in `TILES_PER_CALL`.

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
