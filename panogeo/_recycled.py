"""Large result arrays whose memory a later job reuses once the caller has dropped every view of them.

A job of many views returns one large array (16 float32 views of 1024x1024: 201 MB). Fresh memory
that large is mapped anew by every job and faulted in page by page as the kernels' pixels are copied
in: zeroed huge pages at best, and 4K pages once the process's memory is fragmented (after a peer
library's large temporaries: 25k page faults per job, issue 19). Memory of a dropped result of the
same size is reused instead.

A result is handed out as a numpy array over a *lease*, a small object that every view of the array
keeps alive (numpy's ``base`` chain); when the last view is gone the lease is collected and its memory
goes back to a pool of at most ``budget`` idle bytes, the oldest dropped first. Memory is never
reused while any view of it is alive, and the arrays are ordinary writable numpy arrays.
"""

from __future__ import annotations

import collections
import itertools
import weakref

import numpy as np

from ._kept import KeptLRU

MIN_BYTES = 32 << 20
"""Results smaller than this are plain ``np.empty``: the C allocator reuses memory of that size itself (glibc maps anew only above 32 MB)."""


class _Lease:
    """Memory at ``pointer`` as an array of ``shape`` and ``dtype`` (numpy's array interface); every view of the array keeps it alive."""

    def __init__(self, pointer: int, shape: tuple[int, ...], dtype: np.dtype):
        self.__array_interface__ = {"data": (pointer, False), "shape": shape, "typestr": dtype.str, "version": 3}


class Returns:
    """Lends memory as numpy arrays and gets back an object for each once every view of its array is gone."""

    def __init__(self):
        self._queue: collections.deque = collections.deque()  # filled by finalizers: an atomic append, no lock (they run inside any allocation)

    def lend(self, pointer: int, shape: tuple[int, ...], dtype, owner) -> np.ndarray:
        """A writable numpy array over ``owner``'s memory at ``pointer``; ``owner`` is kept alive until every view is gone, then returned."""
        lease = _Lease(pointer, tuple(shape), np.dtype(dtype))
        weakref.finalize(lease, self._queue.append, owner)
        return np.asarray(lease)

    def drain(self, put) -> None:
        """Call ``put`` on each returned owner (no view of its memory is left)."""
        while True:
            try:
                owner = self._queue.popleft()
            except IndexError:  # empty (another thread may have taken the last one)
                return
            put(owner)


class RecycledResults:
    """A pool of result memory: :meth:`empty` hands out arrays, and their memory comes back when they are dropped."""

    def __init__(self, budget: int):
        self._idle = KeptLRU(budget)  # raw uint8 buffers under (nbytes, serial), oldest dropped first
        self._returned = Returns()
        self._serial = itertools.count()

    def empty(self, shape: tuple[int, ...], dtype) -> np.ndarray:
        """An uninitialised writable array, like ``np.empty``; its memory is a dropped result's when one of its size is idle."""
        dtype = np.dtype(dtype)
        shape = tuple(int(s) for s in shape)
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if nbytes < MIN_BYTES or self._idle.budget <= 0 or dtype.hasobject:
            return np.empty(shape, dtype)
        self._collect()
        raw = self._idle.take(lambda key: key[0] == nbytes)
        if raw is None:
            raw = np.empty(nbytes, np.uint8)
        return self._returned.lend(raw.ctypes.data, shape, dtype, raw)

    def _collect(self) -> None:
        """Move the returned buffers into the idle store (which drops the oldest beyond the budget)."""
        self._returned.drain(lambda raw: self._idle.put((raw.nbytes, next(self._serial)), raw, raw.nbytes))

    def idle_bytes(self) -> int:
        """Bytes of dropped results kept for reuse."""
        self._collect()
        return self._idle.used

    def clear(self) -> None:
        """Drop every idle buffer (results still in use are not touched)."""
        self._collect()
        self._idle.clear()

    def set_budget(self, budget: int) -> None:
        """Change the budget of idle bytes, dropping the oldest beyond it (0 keeps none and reuses nothing)."""
        self._idle.set_budget(budget)
        self._collect()
