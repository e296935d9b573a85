"""Numerical helpers: the array namespace of inputs, NaN-free gradients and a fast, accurate atan2.

Each helper computes in numpy (float64) for host inputs and in ``jax.numpy``
for jax arrays and tracers (see `namespace`). XLA's CPU ``atan2`` is
several times slower than a polynomial; the jax path keeps float32 accuracy
(max error ~3e-7 rad, about 5e-4 px on a 12K panorama) and its gradient is
finite everywhere, including ``(0, 0)``.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

_TAN_PI_8 = math.tan(math.pi / 8)


def namespace(*xs: Any) -> ModuleType:
    """The array namespace of the arguments: ``jax.numpy`` if any is a jax array or tracer, else ``numpy``.

    Python numbers and numpy arrays give numpy, so host code computes in
    float64 without dispatching to a device.
    """
    return jnp if any(isinstance(x, jax.Array) for x in xs) else np


def atan2(y, x):
    """Elementwise ``atan2(y, x)`` in ``[-pi, pi]``; 0 (with finite gradient) at the origin.

    Host inputs use ``numpy.arctan2``; jax float64 XLA's exact ``atan2``
    (guarded at the origin); other jax inputs the fast polynomial.
    """
    if namespace(y, x) is np:
        return np.arctan2(y, x)
    y, x = jnp.asarray(y), jnp.asarray(x)
    if jnp.result_type(y, x) == jnp.float64:
        origin = (x == 0) & (y == 0)
        return jnp.where(origin, 0.0, jnp.arctan2(y, jnp.where(origin, 1.0, x)))
    ax = jnp.abs(x)
    ay = jnp.abs(y)
    # Selects, not maximum/minimum: those propagate NaN and order -0 < +0, several ops each on CPU.
    swap = ay > ax
    hi = jnp.where(swap, ay, ax)
    lo = jnp.where(swap, ax, ay)
    # t = lo / hi in [0, 1]; atan(t) = pi/4 + atan((t - 1) / (t + 1)) brings t into [0, tan(pi/8)].
    big = lo > _TAN_PI_8 * hi
    num = jnp.where(big, lo - hi, lo)
    den = jnp.where(big, lo + hi, jnp.where(hi == 0, jnp.ones_like(hi), hi))
    # One division, and its only user a no-op clamp (r >= -0.42): XLA will not duplicate an
    # expensive op with several users into their fusions, and would then cut the whole
    # per-pixel map into several loops with their intermediates in memory.
    r = jnp.maximum(num / den, -1.0)
    s = r * r
    # Cephes atanf minimax polynomial on [-tan(pi/8), tan(pi/8)].
    p = (((8.05374449538e-2 * s - 1.38776856032e-1) * s + 1.99777106478e-1) * s - 3.33329491539e-1) * s * r + r
    a = jnp.where(big, math.pi / 4 + p, p)
    a = jnp.where(swap, math.pi / 2 - a, a)
    a = jnp.where(x < 0, math.pi - a, a)
    return jnp.where(y < 0, -a, a)


def safe_sqrt(x, eps: float = 1e-30):
    """``sqrt(x)`` for ``x >= 0`` whose gradient at 0 is 0 instead of inf."""
    if namespace(x) is np:
        return np.sqrt(x)
    pos = x > eps
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def safe_norm(v, axis: int = -1, keepdims: bool = False):
    """Euclidean norm with a finite gradient at the zero vector."""
    xp = namespace(v)
    return safe_sqrt(xp.sum(v * v, axis=axis, keepdims=keepdims))


def small_int(f):
    """int32 of integral float values ``|f| < 2**22`` (jax): a float add and a bit cast.

    XLA's float-to-int convert saturates and maps NaN to 0, several ops per value in a
    per-pixel loop; adding ``1.5 * 2**23`` puts the integer in the low mantissa bits instead.
    """
    return jax.lax.bitcast_convert_type(jnp.asarray(f).astype(jnp.float32) + 12582912.0, jnp.int32) - 0x4B400000
