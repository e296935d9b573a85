"""Setting a tilted panorama upright: `upright` finds the rotation that makes vertical lines vertical.

The classical method (as HorizonNet's ``misc/pano_lsd_align.py`` does it in numpy): OpenCV's line
segment detector runs on perspective views around the horizon (`panogeo.gaze`); each segment
is the arc of a great circle on the sphere, given by its unit normal ``n``. Segments of vertical
structures (walls' corners, doors, poles, trunks) are arcs of great circles through the vertical
vanishing point ``v``, so ``n . v = 0`` for them. A batched vote over directions within
``max_tilt`` of the panorama's up finds ``v`` (each segment votes with its angular length where
``|n . v|`` is below ``sin(inlier_angle)``), and optimistix's Levenberg-Marquardt refines it on the
robust residuals ``c atan(n . v / c)`` of the segments near it.

The rotation keeps the panorama's yaw: the output's forward direction (lon 0, lat 0) is the
input's forward direction brought into the true horizontal plane.

Needs the ``fit`` extra (``pip install 'panogeo[fit]'``: OpenCV, optimistix).
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from .camera import Camera
from .conventions import rotation_from_ypr
from .views import gaze


@dataclasses.dataclass(frozen=True)
class UprightFit:
    """What `upright` found.

    Attributes:
      rotation: ``(3, 3)`` float64: ``panogeo.rotate_erp(erp, rotation=rotation)`` is upright, with
        the input's yaw kept.
      up: ``(3,)`` float64 unit vector: the true vertical in the input's frame (``rotation @ (0, 1, 0)``).
      tilt: degrees between ``up`` and the input's own up ``(0, 1, 0)``.
      confidence: in ``[0, 1]``: the angular length of the segments through the vertical vanishing
        point over that of every segment detected. Vertical structure is a large part of most
        scenes (0.2 to 0.6 on the fixtures); near 0 nothing vertical was seen and the rotation is a guess.
      segments: line segments used (at least ``min_length`` long).
      inliers: segments through the vertical vanishing point.
      seconds: wall time of the call.
    """

    rotation: np.ndarray
    up: np.ndarray
    tilt: float
    confidence: float
    segments: int
    inliers: int
    seconds: float


def _require_cv2():
    try:
        import cv2
        import optimistix  # noqa: F401
    except ImportError as e:  # pragma: no cover - exercised only without the extra
        raise ImportError(f"panogeo.upright needs the 'fit' extra: pip install 'panogeo[fit]' ({e})") from e
    return cv2


def upright_rotation(up) -> np.ndarray:
    """The rotation ``(3, 3)`` that `upright` returns for a true vertical ``up`` (``(3,)``, the input's frame).

    Its columns are ``up x f``, ``up`` and ``f``, where ``f`` is the input's forward direction
    ``(0, 0, 1)`` made perpendicular to ``up``: the output's up shows ``up`` and its forward
    direction keeps the input's yaw.

    Raises:
      ValueError: ``up`` not a finite 3-vector, or (anti)parallel to the forward direction.
    """
    u = np.asarray(up, np.float64)
    if u.shape != (3,) or not np.all(np.isfinite(u)) or np.linalg.norm(u) == 0:
        raise ValueError(f"up must be a finite non-zero 3-vector, got {up!r}")
    u = u / np.linalg.norm(u)
    f = np.array([0.0, 0.0, 1.0]) - u[2] * u
    if np.linalg.norm(f) < 1e-6:
        raise ValueError("up must not be the forward direction (0, 0, 1): the yaw would be undefined")
    f /= np.linalg.norm(f)
    return np.stack([np.cross(u, f), u, f], axis=-1)


def _segments(erp: np.ndarray, view_width: int, n_views: int, min_length: float, cv2) -> tuple[np.ndarray, np.ndarray]:
    """Great-circle normals ``(N, 3)`` and angular lengths ``(N,)`` of the line segments of views around the horizon."""
    yaws = np.arange(n_views) * (360.0 / n_views)
    cams = Camera.from_degrees(yaws, 0.0, 0.0, 100.0, width=view_width, height=view_width)
    views = np.asarray(gaze(erp, cams))
    if views.ndim == 4:
        views = np.stack([cv2.cvtColor(np.ascontiguousarray(v[..., :3]), cv2.COLOR_RGB2GRAY) for v in views])
    lsd = cv2.createLineSegmentDetector()
    rot = np.asarray(cams.rotation())
    f, c = float(np.asarray(cams.fx)[0]), cams.cx
    normals, lengths = [], []
    for i, v in enumerate(views):
        lines = lsd.detect(v)[0]
        if lines is None:
            continue
        x = lines.reshape(-1, 2, 2).astype(np.float64)  # (n, endpoint, (col, row))
        cam = np.stack([(x[..., 0] - c) / f, -(x[..., 1] - c) / f, np.ones(x.shape[:2])], -1)
        world = cam @ rot[i].T
        world /= np.linalg.norm(world, axis=-1, keepdims=True)
        n = np.cross(world[:, 0], world[:, 1])
        s = np.linalg.norm(n, axis=-1)
        length = np.arctan2(s, np.sum(world[:, 0] * world[:, 1], -1))
        keep = length >= math.radians(min_length)
        normals.append(n[keep] / s[keep, None])
        lengths.append(length[keep])
    if not normals:
        return np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(normals), np.concatenate(lengths)


def _cap_directions(max_tilt: float, step: float) -> np.ndarray:
    """Unit vectors ``(M, 3)`` within ``max_tilt`` degrees of up, about ``step`` degrees apart."""
    r = np.arange(-max_tilt, max_tilt + step / 2, step)
    p, q = np.meshgrid(np.deg2rad(r), np.deg2rad(r), indexing="ij")
    d = np.stack([np.tan(q.ravel()), np.ones(p.size), np.tan(p.ravel())], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d[d[:, 1] >= math.cos(math.radians(max_tilt))]


@jax.jit
def _votes(dirs: jax.Array, normals: jax.Array, weights: jax.Array, sin_thr: jax.Array) -> jax.Array:
    """Angular length of the segments through each candidate vanishing point ``(M,)``."""
    return jax.lax.map(lambda d: jnp.sum(jnp.where(jnp.abs(normals @ d) < sin_thr, weights, 0.0)), dirs, batch_size=512)


def _up_of(ab: jax.Array, base: jax.Array) -> jax.Array:
    """The direction ``base`` turned by pitch ``ab[0]`` and roll ``ab[1]`` (a chart of the sphere around ``base``)."""
    return rotation_from_ypr(jnp.zeros_like(ab[0]), ab[0], ab[1]) @ base


@jax.jit
def _refine(base: jax.Array, normals: jax.Array, weights: jax.Array, c: jax.Array):
    import optimistix as optx

    def residuals(ab, args):
        # atan bounds each segment's pull: segments far from the vanishing point (other directions) barely count.
        return jnp.sqrt(weights) * c * jnp.arctan((normals @ _up_of(ab, base)) / c)

    sol = optx.least_squares(residuals, optx.LevenbergMarquardt(rtol=1e-8, atol=1e-10), jnp.zeros(2), max_steps=50, throw=False)
    return _up_of(sol.value, base)


def upright(
    erp,
    *,
    max_tilt: float = 35.0,
    inlier_angle: float = 1.0,
    view_width: int = 512,
    views: int = 8,
    min_length: float = 1.5,
) -> UprightFit:
    """Find the rotation that sets a tilted panorama upright, keeping its yaw.

    Args:
      erp: ``(H, W)`` or ``(H, W, 3)`` uint8 panorama (other dtypes are scaled to uint8),
        ``W == 2 H``. A panorama wider than 4 view widths is resized first (area).
      max_tilt: degrees: the true vertical is searched within this of the input's up, in (0, 80).
      inlier_angle: degrees: a segment is through the vanishing point when its great circle
        passes within this of it.
      view_width: pixels of the square views (FoV 100 degrees) the segments are detected in.
      views: views around the horizon (every ``360 / views`` degrees of yaw), at least 4.
      min_length: degrees: shorter segments are dropped.

    Returns:
      An `UprightFit` (rotation, the true up, tilt, confidence, segment counts, time).

    Raises:
      ValueError: a non-2:1 or non-image ``erp``, NaN pixels, arguments out of range.
      ImportError: without the ``fit`` extra.
    """
    t0 = time.perf_counter()
    a = np.asarray(erp)
    if a.ndim not in (2, 3) or a.shape[1] != 2 * a.shape[0] or a.shape[0] < 16 or (a.ndim == 3 and a.shape[2] not in (1, 3, 4)):
        raise ValueError(f"erp must be a 2:1 equirectangular image (H, W[, 1|3|4]) with W == 2 H >= 32, got shape {a.shape}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise ValueError("erp must be finite (it has NaN or inf)")
    if not 0.0 < max_tilt < 80.0:
        raise ValueError(f"max_tilt must lie in (0, 80) degrees, got {max_tilt!r}")
    if not 0.0 < inlier_angle < 10.0:
        raise ValueError(f"inlier_angle must lie in (0, 10) degrees, got {inlier_angle!r}")
    if isinstance(view_width, bool) or not isinstance(view_width, int) or view_width < 32:
        raise ValueError(f"view_width must be an integer of at least 32, got {view_width!r}")
    if isinstance(views, bool) or not isinstance(views, int) or views < 4:
        raise ValueError(f"views must be an integer of at least 4, got {views!r}")
    if not min_length >= 0.0:
        raise ValueError(f"min_length must be a non-negative number of degrees, got {min_length!r}")
    cv2 = _require_cv2()
    if a.dtype != np.uint8:
        a = np.clip(a.astype(np.float32) * (255.0 if a.dtype.kind == "f" else 255.0 / max(1, np.iinfo(a.dtype).max)), 0, 255).astype(np.uint8)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim == 3 and a.shape[2] == 4:
        a = np.ascontiguousarray(a[..., :3])
    if a.shape[1] > 4 * view_width:
        a = cv2.resize(a, (4 * view_width, 2 * view_width), interpolation=cv2.INTER_AREA)
    normals, lengths = _segments(a, view_width, views, min_length, cv2)
    total = float(lengths.sum())
    if len(normals) < 2:
        up = np.array([0.0, 1.0, 0.0])
        return UprightFit(np.eye(3), up, 0.0, 0.0, len(normals), 0, time.perf_counter() - t0)
    sin_thr = math.sin(math.radians(inlier_angle))
    # Padded to a power of two (zero weight): the jitted vote and refinement compile once per size class.
    n_pad = max(256, 1 << (len(normals) - 1).bit_length())
    nj = jnp.asarray(np.concatenate([normals, np.tile([[1.0, 0.0, 0.0]], (n_pad - len(normals), 1))]), jnp.float32)
    wj = jnp.asarray(np.concatenate([lengths, np.zeros(n_pad - len(normals))]), jnp.float32)
    # Coarse vote (0.5 degrees apart) with a wider gate, then a fine one around the winner.
    coarse = _cap_directions(max_tilt, 0.5)
    votes = np.asarray(_votes(jnp.asarray(coarse, jnp.float32), nj, wj, jnp.float32(max(sin_thr, math.sin(math.radians(0.75))))))
    best = coarse[int(np.argmax(votes))]
    up = np.asarray(_refine(jnp.asarray(best, jnp.float32), nj, wj, jnp.float32(sin_thr)), np.float64)
    up /= np.linalg.norm(up)
    if math.degrees(math.acos(np.clip(up @ best, -1, 1))) > 2.0:  # the refinement ran off: keep the vote
        up = best
    inl = np.abs(normals @ up) < sin_thr
    tilt = math.degrees(math.acos(float(np.clip(up[1], -1.0, 1.0))))
    return UprightFit(rotation=upright_rotation(up), up=up, tilt=tilt, confidence=float(lengths[inl].sum() / total),
                      segments=int(len(normals)), inliers=int(inl.sum()), seconds=time.perf_counter() - t0)


__all__ = ["UprightFit", "upright", "upright_rotation"]
