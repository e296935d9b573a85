"""Spherical boxes (BFoV and rotated BFoV) as panogeo cameras: exact IoU, NMS, solid angle, masks.

A BFoV (bounding field of view) is the box 360-degree object detection labels
objects with: ``(lon, lat, fov_x, fov_y)`` or, rotated, ``(lon, lat, fov_x,
fov_y, roll)``, in degrees. panogeo defines it as the footprint on the sphere
of the pinhole camera ``Camera.from_degrees(lon, lat, roll, fov_x, fov_y)``
(``bfov_camera``): the directions ``d`` whose camera coordinates satisfy
``|X_c| <= tan(fov_x / 2) Z_c`` and ``|Y_c| <= tan(fov_y / 2) Z_c``. Its four
sides are great-circle arcs, so it is a convex spherical quadrilateral and
its solid angle is ``4 asin(sin(fov_x / 2) sin(fov_y / 2))``
(``bfov_solid_angle``).

``bfov_iou`` is the exact IoU of two such boxes. Everything is expressed in
the first box's camera frame (only the longitude difference enters, so the
seam plays no part; the poles are ordinary points there). The boundary of the
intersection is made of the parts of each box's four sides that lie inside
the other box: each side, a great-circle arc ``p -> q``, is clipped by the
other box's four great circles as an interval of ``t`` on ``(1 - t) p + t q``
(Liang-Barsky on the sphere: fixed shapes, no vertex lists, so it traces
under ``jit``/``vmap``/``grad``), and the area is the spherical excess of the
triangles fanned from the second box's centre over those arcs, each by the
Van Oosterom-Strackee formula ``tan(E / 2) = a . (b x c) / (1 + a.b + b.c +
c.a)``. A side shared by both boxes counts once; touching boxes give 0.

Valid range: both FoVs strictly between 0 and 180 degrees (a pinhole's
footprint degenerates into a lune at 180). Concrete out-of-range values raise
ValueError; traced values (under ``jit``/``grad``) are clipped into
``[MIN_FOV_DEG, MAX_FOV_DEG]``. Boxes are float32 unless jax's x64 mode is on;
in float32, two half-overlapping boxes 0.1 degree across give 1/3 to within
0.002 (tests/test_bfov.py).

Peer parameterisation (AntXinyuan/sph2pob, the unbiased IoU of
tdsuper/SphericalObjectDetection it ships): ``(theta, phi, alpha, beta[,
gamma])`` in degrees with ``theta = lon + 180`` in ``[0, 360)``, ``phi = 90 -
lat`` (colatitude, 0 at the north pole) and ``gamma = -roll``; see
``from_sph2pob`` and ``to_sph2pob``.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .conventions import lonlat_to_vec, rot_x, rot_y, rot_z, rotation_from_ypr, vec_to_lonlat, world_to_camera
from .spherical import erp_grid_lonlat

MIN_FOV_DEG = 1e-4
"""Narrowest FoV (degrees) a traced box is clipped to; concrete boxes must have FoVs above 0."""

MAX_FOV_DEG = 179.9
"""Widest FoV (degrees) a traced box is clipped to; concrete boxes must have FoVs below 180."""



# ---------------------------------------------------------------------------
# Boxes: parsing, validation, cameras
# ---------------------------------------------------------------------------


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _boxes(boxes, name: str) -> Array:
    """``boxes`` as a float jax array ``(..., 5)`` (roll 0 appended to 4-column boxes), validated when concrete."""
    if _is_concrete(boxes):
        arr = np.asarray(boxes)
        if arr.ndim < 1 or arr.shape[-1] not in (4, 5):
            raise ValueError(f"{name} must have shape (..., 4) or (..., 5) (lon, lat, fov_x, fov_y[, roll]), got {arr.shape}")
        if arr.size and not np.all(np.isfinite(arr.astype(np.float64))):
            raise ValueError(f"{name} must be finite")
        fov = arr[..., 2:4].astype(np.float64)
        if fov.size and (fov.min() <= 0 or fov.max() >= 180):
            raise ValueError(f"{name}: fov_x and fov_y must lie strictly between 0 and 180 degrees, got [{fov.min()}, {fov.max()}]")
    b = jnp.asarray(boxes)
    b = b.astype(jnp.result_type(b.dtype, float))
    if b.ndim < 1 or b.shape[-1] not in (4, 5):
        raise ValueError(f"{name} must have shape (..., 4) or (..., 5), got {b.shape}")
    if b.shape[-1] == 4:
        b = jnp.concatenate([b, jnp.zeros_like(b[..., :1])], -1)
    fov = jnp.clip(b[..., 2:4], MIN_FOV_DEG, MAX_FOV_DEG)
    return jnp.concatenate([b[..., :2], fov, b[..., 4:]], -1)


def bfov_camera(boxes, *, width: int = 1024, height: int | None = None):
    """The panogeo camera whose footprint is each box: ``Camera.from_degrees(lon, lat, roll, fov_x, fov_y)``.

    Args:
      boxes: ``(..., 4)`` ``(lon, lat, fov_x, fov_y)`` or ``(..., 5)`` with roll, degrees.
      width: the camera's width in pixels (its FoV spans the pixel edges).
      height: the camera's height (default ``width``); the FoVs are the boxes'
        whatever the pixel aspect.

    Returns:
      A ``panogeo.Camera`` of batch shape ``boxes.shape[:-1]``.
    """
    from .camera import Camera

    xp = np if _is_concrete(boxes) and not isinstance(boxes, jax.Array) else jnp
    b = xp.asarray(boxes, dtype=np.float64) if xp is np else jnp.asarray(boxes)
    if b.ndim < 1 or b.shape[-1] not in (4, 5):
        raise ValueError(f"boxes must have shape (..., 4) or (..., 5), got {b.shape}")
    roll = b[..., 4] if b.shape[-1] == 5 else 0.0 * b[..., 0]
    return Camera.from_degrees(b[..., 0], b[..., 1], roll, b[..., 2], b[..., 3], width=width, height=height)


def bfov_from_camera(camera) -> Array:
    """The ``(..., 5)`` box ``(lon, lat, fov_x, fov_y, roll)`` in degrees of a camera's footprint (inverse of ``bfov_camera``)."""
    fields = [camera.yaw, camera.pitch, camera.fov_x, camera.fov_y, camera.roll]
    xp = jnp if any(isinstance(f, jax.Array) for f in fields) else np
    shape = camera.batch_shape
    return xp.rad2deg(xp.stack([xp.broadcast_to(xp.asarray(f), shape) for f in fields], -1))


def from_sph2pob(boxes):
    """Boxes in sph2pob's ``(theta, phi, alpha, beta[, gamma])`` (degrees) as panogeo's ``(lon, lat, fov_x, fov_y[, roll])``.

    sph2pob (and the unbiased IoU it ships) take ``theta`` in ``[0, 360)``
    with ``theta = lon + 180`` (sphdet/bbox/box_formator.py:51-55, geo2sph),
    ``phi`` in ``[0, 180]`` the colatitude ``90 - lat``, ``alpha``/``beta``
    the FoVs of the tangent-plane box (sphdet/iou/unbiased_iou_bfov.py:14-31)
    and ``gamma`` a rotation about the box centre (unbiased_iou_rbfov.py:10-40,
    71-74) that is panogeo's ``-roll`` (the same ERP pixels; tests/test_bfov.py).

    Args:
      boxes: ``(..., 4)`` or ``(..., 5)`` array (numpy or jax).

    Returns:
      The same shape in panogeo's convention, ``lon`` in ``[-180, 180)``.
    """
    xp = jnp if isinstance(boxes, jax.Array) else np
    b = xp.asarray(boxes)
    out = [xp.mod(b[..., 0], 360.0) - 180.0, 90.0 - b[..., 1], b[..., 2], b[..., 3]]
    if b.shape[-1] == 5:
        out.append(-b[..., 4])
    return xp.stack(out, -1)


def to_sph2pob(boxes):
    """panogeo boxes ``(..., 4|5)`` in sph2pob's ``(theta, phi, alpha, beta[, gamma])`` degrees; inverse of ``from_sph2pob``."""
    xp = jnp if isinstance(boxes, jax.Array) else np
    b = xp.asarray(boxes)
    out = [xp.mod(b[..., 0] + 180.0, 360.0), 90.0 - b[..., 1], b[..., 2], b[..., 3]]
    if b.shape[-1] == 5:
        out.append(-b[..., 4])
    return xp.stack(out, -1)


# ---------------------------------------------------------------------------
# Solid angle
# ---------------------------------------------------------------------------


def bfov_solid_angle(boxes) -> Array:
    """Solid angle (steradians) of each box: ``4 asin(sin(fov_x / 2) sin(fov_y / 2))``.

    Args:
      boxes: ``(..., 4)`` or ``(..., 5)`` boxes in degrees (roll and centre do not matter).

    Returns:
      ``(...)`` float array.
    """
    b = _boxes(boxes, "boxes")
    hx, hy = jnp.deg2rad(b[..., 2]) / 2, jnp.deg2rad(b[..., 3]) / 2
    return 4.0 * jnp.arcsin(jnp.sin(hx) * jnp.sin(hy))


# ---------------------------------------------------------------------------
# Exact IoU
# ---------------------------------------------------------------------------


def _matmul(x, y):
    """``x @ y`` for ``(..., 3, 3)`` stacks as elementwise products (fused by XLA, unlike tiny batched dots)."""
    return jnp.sum(x[..., :, :, None] * y[..., None, :, :], -2)


# Vectors as (x, y, z) tuples of arrays, the box's four corners / sides / planes on a trailing axis of 4: every step
# is elementwise on small axes, so XLA fuses the IoU into a few loops over the batch (a trailing axis of 3 for
# the components vectorises poorly on CPU), and the graph stays small (quick to compile).


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _normalize(v):
    inv = jax.lax.rsqrt(jnp.maximum(_dot(v, v), 1e-30))
    return (v[0] * inv, v[1] * inv, v[2] * inv)


def _where(c, a, b):
    return tuple(jnp.where(c, x, y) for x, y in zip(a, b))


def _axis(v, axis):
    return tuple(jnp.expand_dims(c, axis) for c in v)


def _apply(r, v):
    """``R @ v`` with ``R`` ``(..., 3, 3)`` and ``v`` a component tuple of ``(..., 4)`` arrays."""
    return tuple(r[..., i, 0, None] * v[0] + r[..., i, 1, None] * v[1] + r[..., i, 2, None] * v[2] for i in range(3))


def _local_geometry(hx, hy):
    """Corners (unit; top-right, top-left, bottom-left, bottom-right) and inward side normals (right, left, top,
    bottom) of boxes in their own camera frame: component tuples of ``(..., 4)`` arrays."""
    sx, cx, sy, cy = jnp.sin(hx), jnp.cos(hx), jnp.sin(hy), jnp.cos(hy)
    # (tan hx, tan hy, 1) times cos hx cos hy: finite up to 90-degree half-angles.
    a, b, c = sx * cy, cx * sy, cx * cy
    inv = jax.lax.rsqrt(a * a + b * b + c * c)
    a, b, c = a * inv, b * inv, c * inv
    corners = (jnp.stack([a, -a, -a, a], -1), jnp.stack([b, b, -b, -b], -1), jnp.stack([c, c, c, c], -1))
    o = jnp.zeros_like(sx)
    normals = (jnp.stack([-cx, cx, o, o], -1), jnp.stack([o, o, -cy, cy], -1), jnp.stack([sx, sx, sy, sy], -1))
    return corners, normals


def _triangle(m, p, q):
    """Signed excess of spherical triangles ``(m, p, q)`` (unit vectors), Van Oosterom-Strackee.

    The triple product is taken of the differences to ``m`` (equal in exact
    arithmetic; small for small triangles, so float32 keeps its relative precision).
    """
    dp = (p[0] - m[0], p[1] - m[1], p[2] - m[2])
    dq = (q[0] - m[0], q[1] - m[1], q[2] - m[2])
    num = _dot(m, _cross(dp, dq))
    den = 1.0 + _dot(m, p) + _dot(p, q) + _dot(q, m)
    return 2.0 * jnp.arctan2(num, den)


_EDGE_NORMAL = (2, 1, 3, 0)  # side k (corner k -> k + 1) is the top, left, bottom, right side


def _edge_terms(corners, own_normals, planes, m, eps, keep_shared: bool):
    """Signed excess from ``m`` of the parts of a box's four sides inside the other box.

    A side (great-circle arc ``p -> q``) is clipped by each of the other box's
    planes as an interval of ``t`` on ``(1 - t) p + t q`` (the plane's value is
    linear in ``t``: Liang-Barsky on the sphere, no vertex lists). A side lying
    on one of those planes (both ends within ``eps``) is kept only when
    ``keep_shared`` and the two boxes lie on the same side of it: a shared
    boundary then counts once, from one box, and touching boxes add nothing.
    """
    p = corners
    q = tuple(jnp.roll(c, -1, axis=-1) for c in corners)
    pl = _axis(planes, -2)  # (..., 1, plane)
    sp, sq = _dot(_axis(p, -1), pl), _dot(_axis(q, -1), pl)  # (..., side, plane)
    sp = jnp.where(jnp.abs(sp) <= eps, 0.0, sp)
    sq = jnp.where(jnp.abs(sq) <= eps, 0.0, sq)
    on = (sp == 0) & (sq == 0)
    if keep_shared:
        normal = tuple(jnp.stack([c[..., i] for i in _EDGE_NORMAL], -1) for c in own_normals)
        shared_ok = _dot(_axis(normal, -1), pl) > 0
    else:
        shared_ok = jnp.zeros_like(on)
    outside = jnp.where(on, ~shared_ok, (sp <= 0) & (sq <= 0))
    denom = sp - sq
    t = sp / jnp.where(denom != 0, denom, 1.0)
    t_lo = jnp.max(jnp.where((sp < 0) & (sq > 0), t, 0.0), -1)
    t_hi = jnp.min(jnp.where((sp > 0) & (sq < 0), t, 1.0), -1)
    empty = jnp.any(outside, -1) | (t_lo >= t_hi)
    r_lo = _where(t_lo > 0, _normalize(tuple((1 - t_lo) * u + t_lo * v for u, v in zip(p, q))), p)
    r_hi = _where(t_hi < 1, _normalize(tuple((1 - t_hi) * u + t_hi * v for u, v in zip(p, q))), q)
    r_hi = _where(empty, r_lo, r_hi)  # a zero triangle where nothing is left (finite gradients)
    return jnp.sum(jnp.where(empty, 0.0, _triangle(m, r_lo, r_hi)), -1)


def bfov_intersection(a, b) -> Array:
    """Solid angle (steradians) of the intersection of two boxes, exact; see ``bfov_iou``.

    Args:
      a: ``(..., 4)`` or ``(..., 5)`` boxes in degrees.
      b: boxes broadcastable against ``a``.

    Returns:
      ``(...)``: the broadcast batch shape of ``a`` and ``b``.
    """
    a, b = _boxes(a, "a"), _boxes(b, "b")
    a, b = jnp.broadcast_arrays(a, b)
    return _intersection(a, b)


@jax.jit  # one compiled kernel, not hundreds of eager ops (inlined when the caller is traced)
def _intersection(a, b):
    ra = jnp.deg2rad(a)
    rb = jnp.deg2rad(b)
    eps = 8.0 * jnp.finfo(ra.dtype).eps
    # Everything in A's camera frame; only the longitude difference enters (the seam plays no part).
    rel = _matmul(_matmul(_matmul(_matmul(rot_z(-ra[..., 4]), rot_x(-ra[..., 1])), rot_y(rb[..., 0] - ra[..., 0])), rot_x(rb[..., 1])), rot_z(rb[..., 4]))
    corners_a, normals_a = _local_geometry(ra[..., 2] / 2, ra[..., 3] / 2)
    corners_b, normals_b = _local_geometry(rb[..., 2] / 2, rb[..., 3] / 2)
    corners_b, normals_b = _apply(rel, corners_b), _apply(rel, normals_b)
    # Fan from B's centre: the intersection lies in B, so in the open hemisphere around it.
    m = (rel[..., 0, 2, None], rel[..., 1, 2, None], rel[..., 2, 2, None])
    inter = _edge_terms(corners_b, normals_b, normals_a, m, eps, True) + _edge_terms(corners_a, normals_a, normals_b, m, eps, False)
    own = jnp.sum(_triangle(m, corners_b, tuple(jnp.roll(c, -1, axis=-1) for c in corners_b)), -1)
    inter, own = jnp.abs(inter), jnp.abs(own)
    # Measured against B's own polygon (the same arithmetic), so a box inside the other, or equal to it, gives
    # exactly B's solid angle.
    hx, hy = rb[..., 2] / 2, rb[..., 3] / 2
    solid_b = 4.0 * jnp.arcsin(jnp.sin(hx) * jnp.sin(hy))
    ratio = jnp.where(own > 0, inter / jnp.where(own > 0, own, 1.0), 0.0)
    return solid_b * jnp.clip(ratio, 0.0, 1.0)


def bfov_iou(a, b) -> Array:
    """Exact spherical IoU of boxes (BFoV or rotated BFoV), batched and differentiable.

    The intersection is computed as the module docstring says and
    the union ``area(a) + area(b) - intersection`` with the areas of
    ``bfov_solid_angle``. Identical boxes give exactly 1, disjoint ones
    exactly 0; the result does not depend on where the seam is, and its
    gradient is finite everywhere (also at touching boxes, where it is a
    one-sided derivative).

    Args:
      a: ``(..., 4)`` ``(lon, lat, fov_x, fov_y)`` or ``(..., 5)`` with roll,
        degrees (the footprint of ``Camera.from_degrees(lon, lat, roll,
        fov_x, fov_y)``); FoVs strictly between 0 and 180.
      b: boxes broadcastable against ``a`` (``a[:, None]`` and ``b[None]`` give
        the pairwise matrix); 4 and 5 columns may be mixed.

    Returns:
      ``(...)`` IoU in ``[0, 1]``, the broadcast batch shape of ``a`` and ``b``.

    Raises:
      ValueError: a concrete box has the wrong shape, a non-finite value or a
        FoV outside (0, 180) degrees.
    """
    a, b = _boxes(a, "a"), _boxes(b, "b")
    return _iou(*jnp.broadcast_arrays(a, b))


@jax.jit
def _iou(a, b):
    inter = _intersection(a, b)
    ha, hb = jnp.deg2rad(a[..., 2:4]) / 2, jnp.deg2rad(b[..., 2:4]) / 2
    area_a = 4.0 * jnp.arcsin(jnp.sin(ha[..., 0]) * jnp.sin(ha[..., 1]))
    area_b = 4.0 * jnp.arcsin(jnp.sin(hb[..., 0]) * jnp.sin(hb[..., 1]))
    inter = jnp.minimum(inter, jnp.minimum(area_a, area_b))
    return inter / (area_a + area_b - inter)


# ---------------------------------------------------------------------------
# NMS
# ---------------------------------------------------------------------------


def bfov_nms(boxes, scores, iou_threshold: float) -> Array:
    """Greedy non-maximum suppression with the exact spherical IoU.

    In descending score order, a box is kept unless its IoU with an already
    kept box exceeds ``iou_threshold`` (ties in score keep the lower index
    first). Fixed shapes: works under ``jit``.

    Args:
      boxes: ``(N, 4)`` or ``(N, 5)`` boxes in degrees.
      scores: ``(N,)`` scores.
      iou_threshold: a box overlapping a kept one by more than this is dropped.

    Returns:
      ``(N,)`` bool, True for the kept boxes (in the input order; take
      ``np.flatnonzero`` outside jit for indices).
    """
    b = _boxes(boxes, "boxes")
    if b.ndim != 2:
        raise ValueError(f"boxes must have shape (N, 4) or (N, 5), got {b.shape}")
    s = jnp.asarray(scores)
    if s.shape != b.shape[:1]:
        raise ValueError(f"scores must have shape ({b.shape[0]},), got {s.shape}")
    n = b.shape[0]
    if n == 0:
        return jnp.zeros((0,), bool)
    order = jnp.argsort(-s, stable=True)
    sb = b[order]
    iou = bfov_iou(sb[:, None], sb[None, :])
    over = iou > iou_threshold

    def step(i, keep):
        suppressed = jnp.any(keep & over[i] & (jnp.arange(n) < i))
        return keep.at[i].set(~suppressed)

    keep_sorted = jax.lax.fori_loop(0, n, step, jnp.zeros((n,), bool))
    return jnp.zeros((n,), bool).at[order].set(keep_sorted)


# ---------------------------------------------------------------------------
# Masks
# ---------------------------------------------------------------------------


def bfov_mask(boxes, erp_hw: tuple[int, int]) -> Array:
    """The ERP mask of each box: the pixels whose centre lies in the box.

    Args:
      boxes: ``(..., 4)`` or ``(..., 5)`` boxes in degrees.
      erp_hw: ``(H, W)`` of the ERP (static).

    Returns:
      ``(..., H, W)`` bool (jax).
    """
    h, w = int(erp_hw[0]), int(erp_hw[1])
    if h < 1 or w < 1:
        raise ValueError(f"erp_hw must be positive, got {erp_hw}")
    return _mask(_boxes(boxes, "boxes"), h, w)


@partial(jax.jit, static_argnums=(1, 2))
def _mask(boxes, h: int, w: int):
    b = jnp.deg2rad(boxes)
    lon, lat = erp_grid_lonlat((h, w))
    d = lonlat_to_vec(lon.astype(b.dtype), lat.astype(b.dtype))  # (H, W, 3)
    r = rotation_from_ypr(b[..., 0], b[..., 1], b[..., 4])[..., None, None, :, :]
    cam = world_to_camera(r, d)
    hx, hy = (b[..., 2] / 2)[..., None, None], (b[..., 3] / 2)[..., None, None]
    x, y, z = cam[..., 0], cam[..., 1], cam[..., 2]
    return (z > 0) & (jnp.abs(x) * jnp.cos(hx) <= z * jnp.sin(hx)) & (jnp.abs(y) * jnp.cos(hy) <= z * jnp.sin(hy))


def _erp_boundary_corners(m: np.ndarray) -> np.ndarray:
    """Unit vectors ``(n, 3)`` of the pixel-area corners of an ERP mask's boundary pixels (float64)."""
    h, w = m.shape
    inner = m.copy()
    inner[1:-1] &= m[:-2] & m[2:]
    inner[[0, -1]] = False  # the pole rows: always boundary
    inner &= np.roll(m, 1, 1) & np.roll(m, -1, 1)  # longitude wraps
    ys, xs = np.nonzero(m & ~inner)
    u = np.concatenate([xs + dx for dx in (-0.5, 0.5) for _ in (0, 1)]).astype(np.float64)
    v = np.concatenate([ys + dy for _ in (0, 1) for dy in (-0.5, 0.5)]).astype(np.float64)
    lon = (u + 0.5) * (2 * math.pi / w) - math.pi
    lat = math.pi / 2 - (v + 0.5) * (math.pi / h)
    return lonlat_to_vec(lon, lat)


def _fit(points: np.ndarray, direction: np.ndarray, roll: float, iters: int = 30) -> tuple[np.ndarray, float, float] | None:
    """Centre the box of a fixed roll on the points until its extents are symmetric; ``(direction, fov_x, fov_y)`` radians.

    The FoVs are twice the largest extent either side of the final centre, so the box holds every point however far
    the re-centring got.
    """
    for i in range(iters + 1):
        yaw, pitch = vec_to_lonlat(direction)
        rot = rotation_from_ypr(yaw, pitch, roll)
        cam = world_to_camera(rot, points)
        if np.any(cam[:, 2] <= 1e-9):
            return None
        ax, ay = np.arctan2(cam[:, 0], cam[:, 2]), np.arctan2(cam[:, 1], cam[:, 2])
        mx, my = (ax.max() + ax.min()) / 2, (ay.max() + ay.min()) / 2
        if i == iters or (abs(mx) < 1e-13 and abs(my) < 1e-13):
            break
        d = rot @ np.array([math.tan(mx), math.tan(my), 1.0])
        direction = d / np.linalg.norm(d)
    return direction, 2 * float(np.abs(ax).max()), 2 * float(np.abs(ay).max())


def bfov_from_mask(mask, *, roll: bool = False, roll_steps: int = 36) -> np.ndarray | None:
    """The tight BFoV of an ERP mask (host code, float64): a box holding every mask pixel, touching it on all four sides.

    The box holds every corner of every mask pixel (so the pixel centres too:
    ``bfov_mask(bfov_from_mask(m), m.shape)`` covers ``m``). Its centre is found
    by re-centring on the mask's extents in the box's own angles
    ``atan2(X_c, Z_c)`` and ``atan2(Y_c, Z_c)`` until they are symmetric,
    starting from the mask's mean direction; across the seam and over the
    poles alike.

    Args:
      mask: ``(H, W)`` ERP mask (bool, or numbers where ``> 0`` is inside).
      roll: also choose the roll, the one of ``roll_steps`` rolls in
        ``[-90, 90)`` degrees (refined by golden-section search) whose box has
        the least solid angle, returned as the equal box with roll in
        ``[-45, 45]`` (a quarter turn swaps the FoVs); without it the roll is 0.
      roll_steps: rolls tried when ``roll`` is True.

    Returns:
      ``(5,)`` float64 ``(lon, lat, fov_x, fov_y, roll)`` in degrees, or None
      for an empty mask.

    Raises:
      ValueError: the mask is not 2-D, or no box narrower than 180 degrees holds it.
    """
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask must be 2-D (H, W), got shape {m.shape}")
    m = m if m.dtype == np.bool_ else m > 0
    if not m.any():
        return None
    h, w = m.shape
    points = _erp_boundary_corners(m)
    ys, xs = np.nonzero(m)
    lon = (xs + 0.5) * (2 * math.pi / w) - math.pi
    lat = math.pi / 2 - (ys + 0.5) * (math.pi / h)
    mean = np.sum(lonlat_to_vec(lon, lat) * np.cos(lat)[:, None], 0)  # weighted by each pixel's solid angle
    if np.linalg.norm(mean) < 1e-9:
        raise ValueError("mask: no box narrower than 180 degrees holds it (it surrounds the sphere's centre)")
    start = mean / np.linalg.norm(mean)

    # The roll search fits an even subsample of the boundary; the returned box is fitted to every point.
    sample = points[:: max(1, len(points) // 4000)]

    def fit(r, pts=sample):
        out = _fit(pts, start, r)
        if out is None or max(out[1], out[2]) >= math.radians(MAX_FOV_DEG):
            return None
        return out

    def area(r):
        out = fit(r)
        return math.inf if out is None else 4 * math.asin(math.sin(out[1] / 2) * math.sin(out[2] / 2))

    best = 0.0
    if roll:
        grid = np.linspace(-math.pi / 2, math.pi / 2, int(roll_steps), endpoint=False)
        areas = [area(r) for r in grid]
        i = int(np.argmin(areas))
        lo, hi = grid[i] - math.pi / roll_steps, grid[i] + math.pi / roll_steps
        g = (math.sqrt(5) - 1) / 2
        for _ in range(30):
            a, b = hi - g * (hi - lo), lo + g * (hi - lo)
            if area(a) < area(b):
                hi = b
            else:
                lo = a
        best = (lo + hi) / 2 if area((lo + hi) / 2) <= areas[i] else float(grid[i])
    out = fit(best, points)
    if out is None:
        raise ValueError("mask: no box narrower than 180 degrees holds it")
    direction, fx, fy = out
    if best >= math.pi / 4 or best < -math.pi / 4:  # the same box with |roll| <= 45: turned a quarter, FoVs swapped
        best, fx, fy = best - math.copysign(math.pi / 2, best), fy, fx
    lon_c, lat_c = vec_to_lonlat(direction)
    # A hair wider than the extents: the box then holds the corners it touches despite rounding.
    pad = 1e-9
    return np.array([math.degrees(lon_c), math.degrees(lat_c), math.degrees(fx) + pad, math.degrees(fy) + pad, math.degrees(best)])


__all__ = [
    "MAX_FOV_DEG", "MIN_FOV_DEG", "bfov_camera", "bfov_from_camera", "bfov_from_mask", "bfov_intersection", "bfov_iou",
    "bfov_mask", "bfov_nms", "bfov_solid_angle", "from_sph2pob", "to_sph2pob",
]
