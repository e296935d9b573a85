"""Dead kernel outputs that the next kernel call of the same shape writes into (XLA buffer donation).

A job of several kernel calls (16 float32 views of 1024x1024: 16 sampling calls of 12.6 MB and 16
maps of 8.4 MB) gets a new output buffer from XLA for every call. On CPU those come from the C
allocator, which often maps buffers of that size anew, and the kernel then faults them in page by
page: 5k-27k page faults per 16-view float32 job in a script of repeated jobs, up to a quarter of
its time (issue 19). Once a call's output is dead (copied into the job's result, or read by the next kernel),
:meth:`DeadBuffers.give` keeps it, and a :class:`DonatingKernel` call whose output has its shape,
dtype and devices donates it to XLA (``donate_argnums``), which writes the output there: the
memory is already mapped and warm. Only buffers nothing else refers to are given: jax copies into
new memory instead when a numpy view of a donated buffer is still alive, so a donation never
changes what a caller holds.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable

import jax
import numpy as np

from ._kept import KeptLRU
from ._recycled import Returns


def _devices(a) -> frozenset:
    return frozenset(a.devices())


def on_cpu(a: jax.Array) -> bool:
    """Whether every device holding ``a`` is a CPU (numpy can then view its memory in place)."""
    return all(d.platform == "cpu" for d in a.devices())


class DeadBuffers:
    """Dead jax arrays kept under a budget of bytes (the oldest dropped first), taken back by shape, dtype and devices."""

    def __init__(self, budget: int):
        self._idle = KeptLRU(budget)  # arrays under (shape, dtype, devices, serial, job)
        self._serial = itertools.count()
        self._job = 0
        self._returned = Returns()  # lent arrays come back here once their last view is gone

    def lend(self, a: jax.Array) -> np.ndarray:
        """``a`` as a writable numpy array in its own memory (on CPU; elsewhere a host copy), ``a`` given back once every view of it is gone.

        A kernel output handed to a caller (the result of a one-call job) is new memory XLA faults
        in when it maps it anew; lent instead, its memory serves a later call once the caller has
        dropped the result. The array sits on a small object that every numpy view keeps alive
        (``base``), and its finalizer returns ``a``; it joins the store at the next :meth:`take`, when
        no view of it can be left.
        """
        if not on_cpu(a) or a.dtype.hasobject:
            out = np.asarray(a)
            self.give(a)  # the host copy is the caller's; the device buffer is dead
            return out
        # The pointer does not wait for the kernel (numpy must not read before it is done), and it is not
        # a numpy view made by jax: jax counts those as outside references and would copy, not donate, later.
        return self._returned.lend(a.block_until_ready().unsafe_buffer_pointer(), a.shape, a.dtype, a)

    def _collect(self) -> None:
        self._returned.drain(lambda a: self._put(a, job=-1))  # no view left and done before it was lent: idle

    def set_budget(self, budget: int) -> None:
        """Change the budget of idle bytes (0 keeps none: every call gets new memory from XLA)."""
        self._idle.set_budget(budget)

    def new_job(self) -> None:
        """Mark the start of a job: buffers given before it are idle (every job waits for its calls before it returns)."""
        self._job += 1

    def give(self, *arrays) -> None:
        """Keep ``arrays`` (jax arrays the caller will not use again; anything else is ignored) for later calls."""
        for a in arrays:
            self._put(a, self._job)

    def _put(self, a, job: int) -> None:
        if isinstance(a, jax.Array) and not a.is_deleted() and a.is_fully_addressable:
            self._idle.put((a.shape, a.dtype, _devices(a), next(self._serial), job), a, a.nbytes)

    def take(self, shape: tuple[int, ...], dtype, devices: frozenset) -> jax.Array | None:
        """The oldest kept array of ``shape``, ``dtype`` on ``devices``, removed from the store, or ``None``.

        The newest such array is not taken when it was given during the current job (:meth:`new_job`):
        it may be an input of the computation dispatched last (a map given as soon as its sampling is
        dispatched), and a call writing into it would wait for that computation instead of running
        beside it. So within a job two buffers of a shape take turns; a one-call job reuses the one
        buffer of each shape that the job before it left.
        """
        dtype = np.dtype(dtype)
        self._collect()
        job = self._job
        return self._idle.take(lambda key: key[0] == shape and key[1] == dtype and key[2] == devices,
                               spare_newest=lambda key: key[4] == job)

    def clear(self) -> None:
        """Drop every kept buffer (lent arrays still in use are not touched; they are dropped when they come back)."""
        self._collect()
        self._idle.clear()

    @property
    def idle_bytes(self) -> int:
        """Bytes of dead buffers kept now (lent arrays count once their last view is gone)."""
        self._collect()
        return self._idle.used


DEAD = DeadBuffers(384 << 20)
"""The process's dead kernel outputs: ``panogeo.tiles.run_chunks`` gives each call's outputs once copied and sets the
budget (``panogeo.tiles.KEPT_DEAD_OUTPUT_BYTES``)."""


def _default_devices() -> frozenset:
    """The devices of a computation whose inputs are all host arrays (jax's default device)."""
    d = jax.config.jax_default_device
    if d is None:
        d = jax.devices()[0]
    elif isinstance(d, str):
        d = jax.devices(d)[0]
    return frozenset([d])


class DonatingKernel:
    """A jitted one-output function that writes its output into a dead buffer from :data:`DEAD` when one fits.

    ``kernel(*arrays, **static)`` returns exactly what ``jax.jit(fn, static_argnames=...)`` returns
    (array arguments by position, static ones by name). Each argument signature has two compiled
    versions, made together on its first call: the plain one (XLA allocates the output) and one
    that takes a buffer of the output's shape, dtype and devices as a donated, unused argument
    (XLA aliases it to the output). A call runs the second when :data:`DEAD` has such a buffer, so
    which version runs never makes a later call compile.
    """

    def __init__(self, fn: Callable, static_argnames: tuple[str, ...]):
        self._static = frozenset(static_argnames)
        self.plain = jax.jit(fn, static_argnames=static_argnames)

        def into(donated, *arrays, **static):
            del donated  # only its memory is used, as the output's
            return fn(*arrays, **static)

        self._into = jax.jit(into, static_argnames=static_argnames, donate_argnums=0, keep_unused=True)
        self._out: dict = {}  # (static arguments, argument structure, shapes and dtypes, devices) -> (output shape, dtype, donating executable)
        functools.update_wrapper(self, fn)

    def __call__(self, *arrays, **static):
        if static.keys() - self._static:
            raise TypeError(f"{self.__name__}: {sorted(static.keys() - self._static)} are not static arguments; pass arrays by position")
        leaves, tree = jax.tree.flatten(arrays)
        on = next((a for a in leaves if isinstance(a, jax.Array)), None)
        devices = _devices(on) if on is not None else _default_devices()
        # Host arrays by their canonical dtype: float64 runs as float32 unless x64 is on (the executables differ).
        key = (tuple(static.items()), tree, devices,
               *((a.shape, a.dtype if isinstance(a, jax.Array) else jax.dtypes.canonicalize_dtype(a.dtype)) if hasattr(a, "dtype") else (np.shape(a), type(a))
                 for a in leaves))
        known = self._out.get(key)
        if known is None:
            out = self.plain(*arrays, **static)  # compiles the plain version
            buffer = jax.ShapeDtypeStruct(out.shape, out.dtype, sharding=out.sharding)
            self._out[key] = (tuple(out.shape), np.dtype(out.dtype), self._into.lower(buffer, *arrays, **static).compile())
            return out
        shape, dtype, into = known
        buf = DEAD.take(shape, dtype, devices)
        if buf is None:
            return self.plain(*arrays, **static)
        return into(buf, *arrays)

    def lower(self, *arrays, **static):
        """``jax.jit(fn).lower``: the plain version's lowering (the donating one compiles the same computation)."""
        return self.plain.lower(*arrays, **static)

    def _cache_size(self) -> int:
        """Compiled versions held: the plain jit's cache and the donating executables."""
        return self.plain._cache_size() + len(self._out)
