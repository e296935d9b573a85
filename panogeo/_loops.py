"""A loop that keeps a per-pixel map apart from the sampling that reads it: the kernels' one trick against XLA's fusion.

Used by the views (`panogeo.views`) and by `panogeo.c2e`: each computes a map (where every output
pixel reads) and samples the image there, block by block.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax


def pipelined(first, second, xs, carry_like):
    """``[second(first(x)) for x in xs]`` stacked, ``(n, ...)`` (``(2, ...)`` for one ``x``: a spare last entry); the maps are loop state.

    In one XLA module a per-pixel map is fused into the sampling loop that reads it and recomputed
    there for every tap (3-4x the time of two kernels; an optimization barrier does not stop it on
    the CPU). So the loop is software-pipelined, and loop state is always materialised: the step at
    ``k`` samples call ``k``'s map, which came as loop state, and computes call ``k + 1``'s (the last
    step computes call 0's again, unused); call 0's map is computed before the loop, by the same
    function. The stacked samples are then the job itself: no spare entry, no copy under a trace. A
    loop of one step would be inlined into the module (and its map fused into the sampling), so a
    single call gets a spare step instead: it samples the zero map ``carry_like`` into a last entry.
    """
    if xs.shape[0] == 1:
        steps = jnp.concatenate([xs, xs])  # walked backwards: step 1 samples the zero map into entry 1 and computes call 0's map
        return lax.scan(lambda carry, x: (first(x), second(carry)), carry_like, steps, reverse=True)[1]
    steps = jnp.roll(xs, -1, axis=0)  # step k computes the map of call k + 1
    return lax.scan(lambda carry, x: (first(x), second(carry)), first(xs[0]), steps)[1]
