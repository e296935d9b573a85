"""The benchmarks' floor: ``cv2.remap`` with the sampling map computed beforehand, into outputs allocated once."""

from __future__ import annotations

import numpy as np

FLOOR = "cv2.remap (precomputed map)"
"""The floor row's name: OpenCV sampling with the same map computed beforehand (what any implementation pays)."""


def remap_floor(erp: np.ndarray, mu: np.ndarray, mv: np.ndarray):
    """A function sampling ``erp`` at every map of ``mu``, ``mv`` ``(N, h, w)`` float32 with ``cv2.remap`` (bilinear, columns wrapped).

    It writes into ``(N, h, w[, C])`` outputs allocated once (``dst=``), so the floor is the sampling
    alone: a fresh output of several MB per call is faulted in page by page when the process's
    memory is fragmented, as much as 40% of the call (16 float32 views: 8,300 page faults, issue 19),
    and how much depends on what ran before, not on the sampling.
    """
    import cv2

    out = np.empty(mu.shape + erp.shape[2:], erp.dtype)

    def floor() -> np.ndarray:
        for i in range(len(mu)):
            cv2.remap(erp, mu[i], mv[i], cv2.INTER_LINEAR, dst=out[i], borderMode=cv2.BORDER_WRAP)
        return out

    return floor
