"""Cameras that panogeo has never seen in this process: the benchmarks' `a new camera each call` rows."""

from __future__ import annotations

import itertools

import numpy as np

import panogeo as pg

_offsets = itertools.count(1)
"""Every camera made here is a thousandth of a degree past the last one, in every case of the process."""


def fresh_cameras(yaws, n: int = 100):
    """A cycle of ``n`` cameras (pitch 10, FoV 90, 1024x1024) at ``yaws``, each camera new to this process.

    panogeo keeps nothing between calls, so a new camera costs what any camera costs; the offsets
    keep the rows honest against libraries that cache by camera (py360convert's samplers).
    """
    yaws = np.asarray(yaws, dtype=np.float64)
    return itertools.cycle([pg.Camera.from_degrees(yaws + 1e-3 * next(_offsets), 10.0, 0.0, 90.0, width=1024, height=1024) for _ in range(n)])
