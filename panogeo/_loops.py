"""A loop whose steps compute a per-pixel map and then sample at it, each as XLA runs it best: the kernels' one trick against XLA's fusion.

Used by the views (`panogeo.views`, `panogeo.ViewSampler`), `panogeo.remap` and `panogeo.c2e`: each
computes a map (where every output pixel reads), or takes one, and samples the image there, block by block.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import lax


def map_then_sample(first, second, xs):
    """``[second(first(x)) for x in xs]`` stacked, ``(n, ...)``: one loop step per ``x`` (the leading axis of every leaf of ``xs``).

    Written plainly, XLA's CPU backend fuses both functions into the loop's in-place update of the
    stacked result: the map is recomputed for every tap it feeds (3-4x the time of two kernels; an
    optimization barrier does not stop it), and that update runs on one thread (a float32 blend of
    131072 pixels in 2.5 ms, 0.6 ms alone). So each step calls ``second`` through a conditional
    whose two branches are ``second`` itself: its operand, the map, is materialised, its body is a
    computation of its own, fused and run as when called alone, and the loop copies its result into
    the stacked output (1.5 MB per step for float32 RGB: a tenth of the blend). Measured against the
    software-pipelined loop this replaces (the map carried as loop state), with identical pixels:
    0.64-0.91x the time of 16 views, an e2c or a c2e (`benchmarks/run.py --before`), 0.77-0.87x for
    one float32 view in interleaved A/B scripts (1.04x in one run).
    """

    def step(x):
        # Both branches are `second`, so the predicate picks nothing: it is a value of the data only so
        # that XLA cannot fold the conditional away.
        return lax.cond(jax.tree.leaves(x)[0].ravel()[0] == 0, second, second, first(x))

    return lax.map(step, xs)


def in_steps(a, steps: int, chunk: int):
    """A flat job's array ``(pixels,)`` as ``(steps, chunk)`` loop blocks (`panogeo.tiles.plan_steps`), zero-padded at the end."""
    return jnp.pad(a, (0, steps * chunk - a.shape[0])).reshape(steps, chunk)


def sample_in_steps(sample, blocks, shape: tuple[int, ...]):
    """``sample`` of each step of `in_steps` blocks (one array or a tuple) by `map_then_sample`, as ``(*shape, ...)``.

    Where the job fills its steps exactly, the loop's output is the result itself; otherwise the result is its prefix.
    """
    raw = map_then_sample(lambda b: b, sample, blocks)
    flat = raw.reshape((-1,) + raw.shape[2:])
    pixels = math.prod(shape)
    if flat.shape[0] != pixels:
        flat = flat[:pixels]
    return flat.reshape(tuple(shape) + raw.shape[2:])
