"""Placing a photo in its panorama: `fit_camera` finds the camera (yaw, pitch, roll, FoV) that sees it.

The fit is photometric registration on the sphere, differentiable end to end through
`panogeo.gaze`: the photo and the panorama are turned grey, blurred and resized into a pyramid
of levels (coarse to fine), and at each level optimistix's Levenberg-Marquardt solver minimises
``|| zn(gaze(erp, camera)) - zn(photo) ||^2`` over ``(yaw, pitch, roll, log tan(fov_x / 2))``,
where ``zn`` makes an image zero-mean and unit-norm. That sum is ``2 - 2 ZNCC`` (zero-mean
normalised cross-correlation), so gain, offset and, to first order, white balance and gamma do not
move the minimum. Without an initial camera, a batched search scores a grid of cameras over yaw,
pitch and FoV by ZNCC at low resolution, refines the best few at the coarse levels and keeps the
best.

``1 - ZNCC`` of the final, finest level is the loss; near 0 when the photo was found (0.001 to 0.009
on the benchmark's photos), and far above when it was not (a photo from another panorama, a wrong
FoV), so `CameraFit.confidence` (the ZNCC) tells a fit from a failure.

Needs the ``fit`` extra (``pip install 'panogeo[fit]'``: optimistix, OpenCV); ``import panogeo``
does not import them.
"""

from __future__ import annotations

import dataclasses
import math
import time
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .camera import Camera
from .conventions import matching_fov
from .rotation import rotation_from_ypr
from .spherical import angular_distance
from .views import gaze

LEVEL_WIDTHS: tuple[int, ...] = (40, 80, 160, 320)
"""Photo widths of the refinement pyramid, coarse to fine (levels wider than the photo are dropped)."""

SEARCH_WIDTH = 32
"""Photo width of the search from no initial camera (its ERP is the nearest power of two that matches)."""


def _require_fit_extra():
    """optimistix and cv2, or an ImportError that names the extra."""
    try:
        import cv2
        import optimistix
    except ImportError as e:  # pragma: no cover - exercised only without the extra
        raise ImportError(f"panogeo.fit_camera and panogeo.upright need the 'fit' extra: pip install 'panogeo[fit]' ({e})") from e
    return optimistix, cv2


@dataclasses.dataclass(frozen=True)
class CameraFit:
    """What `fit_camera` found.

    Attributes:
      camera: the photo's camera, a `Camera` of the photo's size (host float64 fields;
        ``fov_y`` is the FoV that gives square pixels for ``fov_x``).
      loss: ``1 - ZNCC`` between the photo and ``gaze(erp, camera)`` at the finest level (grey,
        lightly blurred): 0 is a perfect match, 1 no correlation.
      confidence: the ZNCC itself, clipped to ``[0, 1]`` (``1 - loss``): 0.99 and above for the
        benchmark's found photos, 0.48 to 0.80 for photos of another panorama.
      iterations: solver steps over every level (and every refined search candidate).
      candidates: cameras scored by the search (0 when an initial camera was given).
      seconds: wall time of the call.
    """

    camera: Camera
    loss: float
    confidence: float
    iterations: int
    candidates: int
    seconds: float


# ---------------------------------------------------------------------------
# Preprocessing (host, OpenCV): grey, blurred, resized levels
# ---------------------------------------------------------------------------


def _grey(img: np.ndarray, cv2) -> np.ndarray:
    """Float32 grey ``(h, w)`` in [0, 1] of a grey or RGB(A) image of any dtype."""
    a = np.asarray(img)
    if a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] in (3, 4):
        return cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_RGB2GRAY if a.shape[2] == 3 else cv2.COLOR_RGBA2GRAY).astype(np.float32) / 255.0
    scale = 255.0 if a.dtype == np.uint8 else 65535.0 if a.dtype == np.uint16 else 1.0
    a = a.astype(np.float32) / scale
    if a.ndim == 3:
        a = a[..., :3] @ np.array([0.299, 0.587, 0.114], np.float32) if a.shape[2] >= 3 else a[..., 0]
    return np.ascontiguousarray(a)


def _resize(img: np.ndarray, w: int, h: int, cv2) -> np.ndarray:
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if w < img.shape[1] else cv2.INTER_LINEAR)


def _blur_erp(erp: np.ndarray, sigma: float, cv2) -> np.ndarray:
    """Gaussian blur of an ERP with the longitude wrapped (OpenCV's filters have no wrap border)."""
    if sigma <= 0:
        return erp
    pad = int(math.ceil(3 * sigma)) + 1
    wrapped = np.concatenate([erp[:, -pad:], erp, erp[:, :pad]], axis=1)
    return np.ascontiguousarray(cv2.GaussianBlur(wrapped, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)[:, pad:-pad])


def _erp_width_for(view_width: int, erp_width: int) -> int:
    """ERP width of a pyramid level: the power of two at or above ``2 pi f`` for a 75-degree view ``view_width`` wide, capped at the input's.

    Fixed per level (not per FoV) so that each level compiles once whatever the photo's FoV; the
    ERP is blurred to the view's scale instead (`_ErpLevels`).
    """
    f = view_width / (2.0 * math.tan(math.radians(75.0) / 2.0))
    w = 2 ** int(math.ceil(math.log2(max(2 * math.pi * f, 64.0))))
    return int(min(w, erp_width - erp_width % 2))


class _ErpLevels:
    """The grey panorama resized to the widths asked for and blurred (kept for one call: the levels of a fit share them)."""

    def __init__(self, erp: np.ndarray, max_width: int, cv2):
        if erp.shape[1] > max_width:  # resize before going grey: a 8K panorama is 100M values
            erp = _resize(np.ascontiguousarray(erp), max_width, max_width // 2, cv2)
        self._grey = _grey(erp, cv2)
        self._cv2, self._resized, self._blurred = cv2, {}, {}

    def at(self, width: int, view_width: int, fov_x: float, sigma: float) -> jax.Array:
        """The level ``width`` wide, blurred by ``sigma`` pixels of a view ``view_width`` wide with FoV ``fov_x``.

        The blur in ERP pixels is ``sigma`` times the ERP's pixels per view pixel (at the view's
        centre), at least 0.5: views of a finer ERP are not aliased.
        """
        if width not in self._resized:
            g = self._grey if width == self._grey.shape[1] else _resize(self._grey, width, width // 2, self._cv2)
            self._resized[width] = g
        f = view_width / (2.0 * math.tan(fov_x / 2.0))
        s = round(max(0.5, sigma * width / (2 * math.pi * f)) * 4) / 4  # quarter pixels: search candidates share levels
        if (width, s) not in self._blurred:
            self._blurred[(width, s)] = jnp.asarray(_blur_erp(self._resized[width], s, self._cv2))
        return self._blurred[(width, s)]


def _photo_level(grey: np.ndarray, width: int, sigma: float, cv2) -> np.ndarray:
    h = max(2, int(round(width * grey.shape[0] / grey.shape[1])))
    g = _resize(grey, width, h, cv2)
    return cv2.GaussianBlur(g, (0, 0), sigma, borderType=cv2.BORDER_REFLECT) if sigma > 0 else g


# ---------------------------------------------------------------------------
# The loss (jax, differentiable)
# ---------------------------------------------------------------------------


def _zero_mean_unit(x: jax.Array) -> jax.Array:
    z = x - jnp.mean(x)
    return z / jnp.sqrt(jnp.sum(z * z) + 1e-12)


def _camera_of(theta: jax.Array, width: int, height: int) -> Camera:
    """Camera of the parameters ``(yaw, pitch, roll, log tan(fov_x / 2))``: every real value is a valid FoV."""
    fov_x = 2.0 * jnp.arctan(jnp.exp(theta[3]))
    return Camera(yaw=theta[0], pitch=theta[1], roll=theta[2], fov_x=fov_x,
                  fov_y=matching_fov(fov_x, width, height), width=width, height=height)


def _theta_of(camera: Camera) -> np.ndarray:
    return np.array([float(camera.yaw), float(camera.pitch), float(camera.roll), math.log(math.tan(float(camera.fov_x) / 2))])


def _residuals(theta: jax.Array, args) -> jax.Array:
    """``zn(view) - zn(photo)``, flat: its squared norm is ``2 - 2 ZNCC``."""
    photo_n, erp = args
    h, w = photo_n.shape
    view = gaze(erp, _camera_of(theta, w, h))
    return (_zero_mean_unit(view) - photo_n).reshape(-1)


@jax.jit
def _level_loss(theta: jax.Array, photo_n: jax.Array, erp: jax.Array) -> jax.Array:
    """``1 - ZNCC`` of one level (``photo_n`` already zero-mean and unit-norm)."""
    r = _residuals(theta, (photo_n, erp))
    return 0.5 * jnp.sum(r * r)


def photo_loss(photo, erp, camera: Camera) -> jax.Array:
    """``1 - ZNCC`` between a grey photo and the view of ``camera``: the loss `fit_camera` minimises.

    Differentiable in the camera's angles and FoV (and in both images): ``jax.grad`` of it through
    `panogeo.gaze` gives the gradients the fit uses. Nothing is resized or blurred here;
    pass images at matching resolutions.

    Args:
      photo: ``(h, w)`` float grey image; ``camera.width`` and ``camera.height`` must be ``w`` and ``h``.
      erp: ``(H, W)`` float grey panorama, ``W == 2 H``.
      camera: an unbatched `Camera`.

    Returns:
      Scalar float32: 0 for views equal up to gain and offset, 1 for uncorrelated ones, 2 for inverted ones.

    Raises:
      ValueError: images that are not 2-D, a non-2:1 panorama, or a camera whose size is not the photo's.
    """
    photo, erp = jnp.asarray(photo, jnp.float32), jnp.asarray(erp, jnp.float32)
    if photo.ndim != 2 or erp.ndim != 2:
        raise ValueError(f"photo and erp must be 2-D grey images, got shapes {photo.shape} and {erp.shape}")
    _check_erp_shape(erp.shape)
    if (camera.height, camera.width) != photo.shape:
        raise ValueError(f"camera must have the photo's size {photo.shape[::-1]} (width, height), got {(camera.width, camera.height)}")
    view = gaze(erp, camera)
    return 1.0 - jnp.sum(_zero_mean_unit(view) * _zero_mean_unit(photo))


# ---------------------------------------------------------------------------
# Solvers (optimistix) and the search
# ---------------------------------------------------------------------------


@partial(jax.jit, static_argnames=("max_steps",))
def _solve(theta0: jax.Array, photo_n: jax.Array, erp: jax.Array, max_steps: int):
    import optimistix as optx

    solver = optx.LevenbergMarquardt(rtol=1e-6, atol=1e-7)
    sol = optx.least_squares(_residuals, solver, theta0, args=(photo_n, erp), max_steps=max_steps, throw=False)
    return sol.value, sol.stats["num_steps"], _level_loss(sol.value, photo_n, erp)


@jax.jit
def _search_scores(params: jax.Array, photo_n: jax.Array, erp: jax.Array) -> jax.Array:
    """ZNCC of each candidate ``(N, 4)`` parameter row, in batches (bounded memory)."""
    h, w = photo_n.shape

    def score(theta):
        return jnp.sum(_zero_mean_unit(gaze(erp, _camera_of(theta, w, h))) * photo_n)

    return jax.lax.map(score, params, batch_size=256)


def _search_grid(fov_range: tuple[float, float], pitch_range: tuple[float, float], yaw_step: float, pitch_step: float,
                 n_fov: int) -> np.ndarray:
    """Candidate parameters ``(N, 4)`` (radians; roll 0): yaw all round, pitch and FoV (log-spaced) over their ranges."""
    yaws = np.deg2rad(np.arange(-180.0, 180.0, yaw_step))
    n_pitch = max(1, int(round((pitch_range[1] - pitch_range[0]) / pitch_step)) + 1)
    pitches = np.deg2rad(np.linspace(pitch_range[0], pitch_range[1], n_pitch))
    fovs = np.deg2rad(np.geomspace(fov_range[0], fov_range[1], n_fov))
    y, p, f = np.meshgrid(yaws, pitches, fovs, indexing="ij")
    return np.stack([y.ravel(), p.ravel(), np.zeros(y.size), np.log(np.tan(f.ravel() / 2))], -1)


def _distinct_best(params: np.ndarray, scores: np.ndarray, k: int, min_angle: float, min_log_fov: float) -> list[np.ndarray]:
    """The ``k`` best candidates, each at least ``min_angle`` (axis) or ``min_log_fov`` (FoV) from better ones."""
    order = np.argsort(-scores)
    axes = np.asarray(rotation_from_ypr(params[:, 0], params[:, 1], params[:, 2]))[..., :, 2]
    keep: list[int] = []
    for i in order:
        if all(angular_distance(axes[i], axes[j]) > min_angle or abs(params[i, 3] - params[j, 3]) > min_log_fov for j in keep):
            keep.append(int(i))
            if len(keep) == k:
                break
    return [params[i] for i in keep]


# ---------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------


def _check_erp_shape(shape) -> None:
    if len(shape) not in (2, 3) or shape[1] != 2 * shape[0]:
        raise ValueError(f"erp must be a 2:1 equirectangular image (H, W[, C]) with W == 2 H, got shape {tuple(shape)}")


def _check_image(name: str, img: Any) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim not in (2, 3) or a.shape[0] < 8 or a.shape[1] < 8:
        raise ValueError(f"{name} must be an image (H, W[, C]) of at least 8x8 pixels, got shape {a.shape}")
    if a.dtype.kind not in "uif":
        raise ValueError(f"{name} must have a numeric dtype, got {a.dtype}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (it has NaN or inf)")
    return a


def _check_range(name: str, r: Any, lo: float, hi: float) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in r)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (min, max) pair of degrees, got {r!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)) or not a < b:
        raise ValueError(f"{name} must be an increasing (min, max) pair of finite degrees, got {r!r}")
    if a <= lo or b >= hi:
        raise ValueError(f"{name} must lie strictly between {lo} and {hi} degrees, got {r!r}")
    return a, b


def _check_init(init: Any) -> Camera:
    if not isinstance(init, Camera):
        raise ValueError(f"init must be a panogeo.Camera or None, got {type(init).__name__}")
    if init.batch_shape != ():
        raise ValueError(f"init must be a single camera, got batch shape {init.batch_shape}")
    vals = [float(np.asarray(a)) for a in (init.yaw, init.pitch, init.roll, init.fov_x)]
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"init must have finite angles, got yaw, pitch, roll, fov_x = {vals}")
    if not 0.0 < vals[3] < math.pi:
        raise ValueError(f"init.fov_x must lie strictly between 0 and 180 degrees, got {math.degrees(vals[3])}")
    return init


# ---------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------


def fit_camera(
    photo,
    erp,
    init: Camera | None = None,
    *,
    fov_range: tuple[float, float] = (30.0, 120.0),
    pitch_range: tuple[float, float] = (-45.0, 45.0),
    level_widths: tuple[int, ...] = LEVEL_WIDTHS,
    max_steps: int = 40,
    candidates: int = 6,
) -> CameraFit:
    """Find the camera of a photo taken from the panorama's viewpoint.

    Coarse to fine (`LEVEL_WIDTHS`), each level a Levenberg-Marquardt solve (optimistix) of
    the ZNCC loss of `photo_loss` through `panogeo.gaze`, jitted, over yaw, pitch, roll
    and ``log tan(fov_x / 2)``. With ``init`` the fit refines it (a compass reading, a guess: it
    converges from about 10 degrees off). With ``init=None`` it first scores every camera of a grid
    (yaw every 7.5 degrees, pitch every 8 degrees over ``pitch_range``, 8 FoVs log-spaced over
    ``fov_range``, roll 0) by ZNCC at 32 pixels wide in one batched call, refines the best
    ``candidates`` distinct ones at the two coarsest levels and goes on with the best.

    Pixels are taken square (``fov_y`` follows ``fov_x``) and the principal point central. The
    panorama needs no more resolution than the photo's finest level (about ``2 pi f`` pixels wide
    for a focal length ``f`` in pixels at 320 wide): a larger one is resized (area) first. Each
    level compiles once per process and photo size (its ERP is a power of two wide, fixed per
    level, and blurred to the photo's scale).

    Args:
      photo: ``(h, w)`` or ``(h, w, C)`` image (uint8, uint16 or float in [0, 1]), at least 8x8.
      erp: ``(H, W)`` or ``(H, W, C)`` panorama, ``W == 2 H``, same value range as the photo.
      init: an unbatched `Camera` to start from (its angles; its size is ignored), or None
        to search the sphere.
      fov_range: ``(min, max)`` horizontal FoV in degrees searched when ``init`` is None, strictly
        inside (0, 180).
      pitch_range: ``(min, max)`` pitch in degrees searched when ``init`` is None, inside (-90, 90).
      level_widths: photo widths of the pyramid, coarse to fine.
      max_steps: solver steps per level at most.
      candidates: search candidates refined when ``init`` is None.

    Returns:
      A `CameraFit`: the camera (of the photo's size), its loss and confidence, the solver
      steps, the searched candidates and the wall time.

    Raises:
      ValueError: a photo or panorama that is not an image, a non-2:1 panorama, NaN pixels, an
        ``init`` that is not one finite Camera or has a FoV of 180 degrees or more, an inverted or
        out-of-range ``fov_range`` or ``pitch_range``, bad ``level_widths``, ``max_steps`` or
        ``candidates``.
      ImportError: without the ``fit`` extra.
    """
    t0 = time.perf_counter()
    photo = _check_image("photo", photo)
    erp = _check_image("erp", erp)
    _check_erp_shape(erp.shape)
    fov_range = _check_range("fov_range", fov_range, 0.0, 180.0)
    pitch_range = _check_range("pitch_range", pitch_range, -90.0, 90.0)
    if init is not None:
        init = _check_init(init)
    widths = tuple(int(w) for w in level_widths)
    if not widths or any(w < 8 for w in widths) or list(widths) != sorted(widths):
        raise ValueError(f"level_widths must be increasing widths of at least 8 pixels, got {level_widths!r}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    if isinstance(candidates, bool) or not isinstance(candidates, int) or candidates < 1:
        raise ValueError(f"candidates must be a positive integer, got {candidates!r}")
    _, cv2 = _require_fit_extra()

    grey = _grey(photo, cv2)
    h, w = grey.shape
    kept = [x for x in widths if x < w]
    widths = tuple(kept + [w]) if len(kept) < len(widths) else widths  # a small photo's own size is its finest level
    # Each level is blurred by one of its pixels (the finest by half): smooth enough for the
    # linearisation to hold over a few pixels, sharp enough to keep the detail that fixes the camera.
    sigmas = [1.0] * (len(widths) - 1) + [0.5]
    erps = _ErpLevels(erp, _erp_width_for(widths[-1], erp.shape[1]), cv2)
    levels = [jnp.asarray(_zero_mean_unit(jnp.asarray(_photo_level(grey, lw, s, cv2)))) for lw, s in zip(widths, sigmas)]

    def run(theta, level: int):
        fov = 2 * math.atan(math.exp(float(theta[3])))
        erp_l = erps.at(_erp_width_for(widths[level], erp.shape[1]), widths[level], fov, sigmas[level])
        value, steps, loss = _solve(jnp.asarray(theta, jnp.float32), levels[level], erp_l, max_steps=max_steps)
        return np.asarray(value, np.float64), int(steps), float(loss)

    iterations, searched = 0, 0
    if init is None:
        grid = _search_grid(fov_range, pitch_range, 7.5, 8.0, 8)
        searched = len(grid)
        photo_s = jnp.asarray(_zero_mean_unit(jnp.asarray(_photo_level(grey, SEARCH_WIDTH, 1.0, cv2))))
        fov_mid = math.radians(math.sqrt(fov_range[0] * fov_range[1]))
        erp_s = erps.at(_erp_width_for(SEARCH_WIDTH, erp.shape[1]), SEARCH_WIDTH, fov_mid, 1.0)
        scores = np.asarray(_search_scores(jnp.asarray(grid, jnp.float32), photo_s, erp_s))
        best = None
        for theta in _distinct_best(grid, scores, candidates, math.radians(10.0), 0.15):
            for level in range(min(2, len(widths) - 1)):
                theta, steps, loss = run(theta, level)
                iterations += steps
            if best is None or loss < best[1]:
                best = (theta, loss)
        theta, first = best[0], min(2, len(widths) - 1)
    else:
        theta, first = _theta_of(init), 0
    loss = float("nan")
    for level in range(first, len(widths)):
        theta, steps, loss = run(theta, level)
        iterations += steps
    if not math.isfinite(loss):
        loss = 1.0
    fov_x = 2 * math.atan(math.exp(theta[3]))
    yaw = (theta[0] + math.pi) % (2 * math.pi) - math.pi
    camera = Camera.from_radians(yaw, theta[1], theta[2], fov_x, width=w, height=h)
    return CameraFit(camera=camera, loss=loss, confidence=float(min(1.0, max(0.0, 1.0 - loss))), iterations=iterations,
                     candidates=searched, seconds=time.perf_counter() - t0)


__all__ = ["CameraFit", "LEVEL_WIDTHS", "SEARCH_WIDTH", "fit_camera", "photo_loss"]
