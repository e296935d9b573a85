"""Cameras that panogeo has never seen in this process: the benchmarks' `a new camera each call` rows."""

from __future__ import annotations

import itertools

import numpy as np

import panogeo as pg

_offsets = itertools.count(1)
"""Every camera made here is a thousandth of a degree past the last one, in every case of the process."""


def fresh_cameras(yaws, n: int = 100):
    """A cycle of ``n`` cameras (pitch 10, FoV 90, 1024x1024) at ``yaws``, each camera new to this process.

    Offsets come from one counter for the whole process: ``gaze`` keeps the taps of cameras it sees
    a second time, keyed by the camera, the panorama's size and the compute dtype, so a float32 and
    a uint8 case that drew the same offsets would time the second one's sightings as keeping taps
    (one float32 view in ``view_budget.py``: 13.0 ms, against 8.0 for a new camera). ``n`` exceeds what panogeo remembers
    (``views._seen_once``), so a cycle that comes round again is new again.
    """
    yaws = np.asarray(yaws, dtype=np.float64)
    return itertools.cycle([pg.Camera.from_degrees(yaws + 1e-3 * next(_offsets), 10.0, 0.0, 90.0, width=1024, height=1024) for _ in range(n)])
