"""What panogeo keeps between concrete calls to make the next ones faster, and how to let it go.

Each store has its own budget, documented where it lives:

- ``"view_samplers"``: the taps of cameras :func:`panogeo.gaze` saw a second time
  (:data:`panogeo.views.KEPT_VIEW_PIXELS`);
- ``"dead_buffers"``: kernel outputs no caller can see any more, which the next kernel call of
  their shape writes into (:data:`panogeo.tiles.KEPT_DEAD_OUTPUT_BYTES`; a 16-view float32 job of
  1024x1024 views leaves 329 MB there once its result is dropped);
- ``"recycled_results"``: the memory of dropped multi-call results (:data:`panogeo.tiles.KEPT_RESULT_BYTES`);
- ``"padded_panoramas"``: the padded copies of the last two jax panoramas sampled.

:func:`release_kept_memory` also empties :func:`panogeo.e2c`'s and :func:`panogeo.c2e`'s kept
samplers (the last four sizes each), which :func:`kept_bytes` does not count. Arrays a caller
holds are never touched: a result still in use stays the caller's, and only joins a store once
every view of it is gone.
"""

from __future__ import annotations

import jax

from . import cubemap, sampling, tiles, views
from ._donated import DEAD


def _nbytes(tree) -> int:
    return sum(int(a.nbytes) for a in jax.tree.leaves(tree) if hasattr(a, "nbytes"))


def kept_bytes() -> dict[str, int]:
    """Bytes each store holds now: ``{"view_samplers", "dead_buffers", "recycled_results", "padded_panoramas"}`` (see the module docstring)."""
    return {
        "view_samplers": _nbytes(views._kept_taps.values()),
        "dead_buffers": DEAD.idle_bytes,
        "recycled_results": tiles._results.idle_bytes(),
        "padded_panoramas": _nbytes(sampling._kept_padded()),
    }


def release_kept_memory() -> int:
    """Drop everything panogeo keeps between calls; returns the bytes :func:`kept_bytes` counted before.

    The next calls compute their samplers and get their memory anew, like a process's first calls;
    their pixels are the same. Compiled kernels are kept (they are JAX's, see
    :func:`panogeo.enable_compilation_cache`).
    """
    released = sum(kept_bytes().values())
    views._kept_taps.clear()
    views._seen_once.clear()
    DEAD.clear()
    tiles._results.clear()
    sampling._release_padded()
    cubemap._cached_e2c_taps.cache_clear()
    cubemap._cached_c2e_map.cache_clear()
    return released


__all__ = ["kept_bytes", "release_kept_memory"]
