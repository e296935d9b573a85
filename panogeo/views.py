"""Perspective (gnomonic) views of an ERP panorama: the "gaze".

For every view pixel the ray ``R @ (X_c, Y_c, 1)`` is turned into ``(lon, lat)`` and then into
ERP pixel coordinates, where the panorama is sampled (inverse mapping, as in the paper's
appendix). One image serves any number of cameras: the image is shared, never copied per view.

One implementation serves every caller. `gaze` pads the panorama by one pixel
(`panogeo.sampling.pad_for_sampling`: a sample then reads one tap index, uint8 colour as one
32-bit word per pixel) and runs one jitted kernel that walks the job's pixels in runs
(`panogeo.tiles`): each run computes its pixels' map and
samples it. Eagerly the runs are `CHUNK` pixels laid end to end over all the
views (a view smaller than that starts a run of its own), the view size is data and the number of runs is rounded up to a few sizes, so the kernel
compiles a bounded number of times whatever the view sizes; under a caller's ``jit`` / ``vmap`` /
``grad`` the same kernel runs over whole rows of each view. Both return ``jax.Array``; their pixels
are the same computation (`_run_uv`), so they agree to float rounding.

Nothing is kept between calls. To reuse a map (a fixed rig, video), hold a `ViewSampler`.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from . import _validation as V
from ._math import small_int
from .camera import Camera, is_concrete
from .conventions import axis_center, focal_from_fov, lat_to_v, lon_to_u, pixel_ray_coefficients, rotation_from_ypr, xyz_to_lonlat
from .sampling import blend_padded, compute_dtype, image_channels, pad_for_sampling, padded_taps, sample_padded
from ._loops import in_steps, map_then_sample, sample_in_steps
from .tiles import RunPlan, exact_result, plan_rows, plan_runs, plan_steps


def view_ray_coefficients(yaw, pitch, roll, fov_x, fov_y, width, height, convention: str) -> Array:
    """``(..., 3, 3)`` rows ``a, b, c`` of a view's pixel rays ``x a + y b + c`` (see `pixel_ray_coefficients`).

    ``width``/``height`` may be static ints or traced values. Per view, not per pixel: the kernels
    compute it once and share it with every pixel of the view.
    """
    fx = focal_from_fov(fov_x, width, convention=convention)
    fy = focal_from_fov(fov_y, height, convention=convention)
    return pixel_ray_coefficients(rotation_from_ypr(yaw, pitch, roll), fx, fy, axis_center(width), axis_center(height))


def _ray_uv(k, xs, ys, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """The single formula of a view's sampling map: ERP ``(u, v)`` of the rays ``x a + y b + c`` at view pixels ``(xs, ys)``.

    ``k`` is the nine coefficients ``(a_x, a_y, a_z, b_x, b_y, b_z, c_x, c_y, c_z)``, each an array
    broadcasting against ``xs`` and ``ys`` (one view's scalars, or one per pixel).
    """
    x, y, z = (k[i] * xs + k[3 + i] * ys + k[6 + i] for i in range(3))
    lon, lat = xyz_to_lonlat(x, y, z)
    return lon_to_u(lon, erp_hw[1]), lat_to_v(lat, erp_hw[0])


def _run_uv(table: Array, start: Array, width, height, run: int, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """``(u, v)``, each ``(run,)``, of ``run`` consecutive pixels (row-major) of views laid end to end.

    ``start`` is ``(view, row, column)`` of the run's first pixel and ``table`` ``(T, 3, 3)`` the
    views' ray coefficients. A run reaches at most into the next view (the planners make sure of
    it: `panogeo.tiles.plan_runs`), so each pixel takes its coefficients from one of two rows
    of the table, shared by the run (selects, not a gather per pixel: 2x faster). A pixel's row comes
    from a float product, exact because the run is short: ``(k + 0.5) / width`` lies at least
    ``0.5 / width`` from an integer and its relative error is below ``2**-23``, so its floor is
    exact while ``width + run < 2**22`` (no vector integer division).
    """
    w = jnp.asarray(width).astype(jnp.int32)
    h = jnp.asarray(height).astype(jnp.int32)
    k = start[2] + jnp.arange(run, dtype=jnp.int32)
    q = small_int(jnp.floor((k.astype(jnp.float32) + 0.5) * (1.0 / w.astype(jnp.float32))))
    row = start[1] + q
    nxt = row >= h  # in the next view
    flat = table.reshape(table.shape[0], 9)
    this, after = flat[start[0]], flat[jnp.minimum(start[0] + 1, table.shape[0] - 1)]
    coeff = [jnp.where(nxt, after[j], this[j]) for j in range(9)]
    dt = table.dtype
    return _ray_uv(coeff, (k - q * w).astype(dt), jnp.where(nxt, row - h, row).astype(dt), erp_hw)


def _table(params, width, height, convention: str):
    """``(T, 3, 3)`` ray coefficients of ``T`` views from their ``(yaw, pitch, roll, fov_x, fov_y)`` rows, in the kernel (eager and traced alike)."""
    dt = params.dtype
    return view_ray_coefficients(*(params[:, i] for i in range(5)), jnp.asarray(width).astype(dt), jnp.asarray(height).astype(dt), convention)


@partial(jax.jit, static_argnames=("run", "erp_hw", "convention", "out"))
def _view_runs(source, params, starts, width, height, *, run: int, erp_hw: tuple[int, int], convention: str, out: tuple):
    """The views' kernel: ``(calls, runs_per_call, run, ...)`` per output, one loop iteration per call.

    Args:
      source: the panorama (padded here, `pad_for_sampling`), or ``None`` for maps.
      params: ``(T, 5)`` view angles (`_params`); ``width``/``height``: the views' size
        (traced or static).
      starts: ``(calls, runs_per_call, 3)`` int32 ``(view, row, column)`` of each run's first pixel.
      run: pixels per run.
      out: ``("pixels", mode, channels)``, ``("taps", mode, dtype)`` or ``("uv",)``.

    The map is materialised before the sampling reads it (`panogeo._loops.map_then_sample`). A loop
    over calls keeps the temporaries one call's size.
    """
    table = _table(params, width, height, convention)

    def uv_of(s):
        return jax.vmap(lambda st: _run_uv(table, st, width, height, run, erp_hw))(s)

    if out[0] == "uv":
        def second(uv):
            return uv
    elif out[0] == "taps":
        def second(uv):
            index, weights = padded_taps(*uv, erp_hw, out[1], out[2])
            return (index,) + tuple(weights)
    else:
        padded = pad_for_sampling(source)

        def second(uv):
            return sample_padded(padded, *uv, out[1], out[2])
    return map_then_sample(uv_of, second, starts)


def _params(camera: Camera):
    """``(N, 5)`` angles of a camera's views, flat over its batch (numpy for a concrete camera)."""
    cam = camera.broadcast()
    fields = (cam.yaw, cam.pitch, cam.roll, cam.fov_x, cam.fov_y)
    if is_concrete(camera):
        return np.stack([np.asarray(f, np.float64).reshape(-1) for f in fields], -1)
    return jnp.stack([jnp.reshape(f, (-1,)) for f in fields], -1)


def _run_job(source, camera: Camera, erp_hw: tuple[int, int], out: tuple) -> tuple[tuple[Array, ...], RunPlan]:
    """Run `_view_runs` over every pixel of ``camera``'s views: its raw outputs ``(calls, runs, run, ...)`` and the plan."""
    params = _params(camera)
    n = params.shape[0]
    h, w = camera.height, camera.width
    if is_concrete(camera) and (source is None or V.is_concrete(source)):
        # Eagerly: the view size is data and the job's runs a rounded number, so compiles stay few.
        plan = plan_runs(n, (h, w))
        params = np.concatenate([params, np.repeat(params[:1], plan.views - n, 0)]).astype(jnp.result_type(float))
        res = _view_runs(source, params, plan.starts, jnp.int32(w), jnp.int32(h), run=plan.run, erp_hw=erp_hw,
                         convention=camera.convention, out=out)
    else:
        # Traced: static sizes, whole rows of each view.
        plan = plan_rows(n, (h, w))
        if is_concrete(camera):
            params = params.astype(jnp.result_type(float))
        res = _view_runs(source, params, plan.starts, w, h, run=plan.run, erp_hw=erp_hw, convention=camera.convention, out=out)
    return (res if isinstance(res, tuple) else (res,)), plan


def _views_of(res: tuple, plan: RunPlan, camera: Camera):
    """Each raw output as ``(*B, h, w, ...)`` (`exact_result`); one array or a tuple."""
    outs = tuple(exact_result(r, plan, camera.batch_shape + (camera.height, camera.width)) for r in res)
    return outs if len(outs) > 1 else outs[0]


def gaze_coordinates(camera: Camera, erp_hw: tuple[int, int]) -> tuple[Array, Array]:
    """The sampling map of a view: ERP pixel coordinates of every view pixel.

    Args:
      camera: a `Camera` with batch shape ``B``.
      erp_hw: ``(H, W)`` of the panorama, ``W == 2 H``.

    Returns:
      ``(u, v)``, each float ``jax.Array`` ``(*B, height, width)``: ERP column in
      ``[-0.5, W - 0.5]`` and row in ``[-0.5, H - 0.5]`` (pixel centres on integers).
      ``panogeo.remap(erp, u, v)`` equals ``gaze(erp, camera)``; for ``cv2.remap``, wrap and
      convert with ``np.asarray``.
    """
    V.check_instance("camera", camera, Camera, "panogeo.Camera")
    hw = V.check_erp_hw("erp_hw", erp_hw)
    return _views_of(*_run_job(None, camera, hw, ("uv",)), camera)


def gaze(erp, camera: Camera, *, mode: str = "bilinear") -> Array:
    """Render perspective views of an ERP panorama.

    Args:
      erp: ``(H, W)`` or ``(H, W, C)`` panorama with ``W == 2 H``, any dtype (uint8 photos, float
        images, integer label maps with ``"nearest"``); numpy or jax.
      camera: a `Camera` with batch shape ``B`` (e.g. ``(N,)`` for N views of the same
        image; the image is not copied per view).
      mode: ``"bilinear"`` (default) or ``"nearest"``.

    Returns:
      ``jax.Array`` ``(*B, height, width)`` or ``(*B, height, width, C)`` of ``erp.dtype``, the
      same eagerly and under ``jit``/``vmap``/``grad``. Differentiable w.r.t. ``erp`` and every
      camera angle and FoV (bilinear mode). Eagerly on a CPU the result is the kernel's output
      itself (no copy; views under 128x128 pixels are copied out of their runs); a job's pixels
      are rounded up to a few run counts, so the last run's padding (under a quarter of the job)
      lives as long as the result.

    Raises:
      ValueError: a non-2:1 image, a bad mode, bilinear on a boolean mask, or a non-Camera
        ``camera``.
    """
    V.check_erp_image("erp", erp)
    V.check_mode(mode)
    V.check_dtype_for_mode("erp", erp.dtype, mode)
    V.check_instance("camera", camera, Camera, "panogeo.Camera")
    erp = jnp.asarray(erp)
    hw = tuple(erp.shape[:2])
    return _views_of(*_run_job(erp, camera, hw, ("pixels", mode, image_channels(erp))), camera)


def _blend_kept(erp, taps, out, *, channels, shape):
    """A `ViewSampler`'s kernel: pad ``erp`` and blend kept taps ``(steps, chunk)``, one loop iteration per step, as ``(*shape[, C])``.

    ``out`` is not read: donated (`_blend_kept_into`), its buffer takes the result.
    """
    del out
    padded = pad_for_sampling(erp)
    return sample_in_steps(lambda t: blend_padded(padded, t[0], tuple(t[1:]), channels=channels), taps, shape)


_blend_kept_new = jax.jit(_blend_kept, static_argnames=("channels", "shape"))
_blend_kept_into = jax.jit(_blend_kept, static_argnames=("channels", "shape"), donate_argnums=2, keep_unused=True)

@dataclasses.dataclass(frozen=True, eq=False)
class ViewSampler:
    """The sampler of fixed cameras on panoramas of one size, kept by its owner: each call only reads and blends.

    Like py360convert's kept samplers, without a hidden cache: the object holds its taps (the
    top-left tap index and the bilinear weights of every view pixel, 12 bytes a pixel in float32)
    and frees them when dropped. ``ViewSampler(camera, erp_hw)(erp)`` equals ``gaze(erp, camera)``:
    the same map and the same blend (integer images to the last bit; float ones to an ulp, where XLA
    rounds a blend of taps read from memory differently). Called with ``out=`` (a result the caller
    gives up, typically the previous one), it writes into that buffer instead of a new one: on this
    project's 2-core CPU, 16 views of 1024x1024 took 50-61 instead of 64-82 ms in uint8 and 82-96
    instead of 173-201 ms in float32 (two runs), the page faults of a fresh result saved
    (`benchmarks/one_path.py`).

    Attributes:
      camera: the concrete cameras (batch shape ``B``).
      erp_hw: ``(H, W)`` of the panoramas it samples.
      mode: ``"bilinear"`` or ``"nearest"``.
      dtype: the float dtype of the weights: ``float32`` (images of every dtype but float64).
    """

    camera: Camera
    erp_hw: tuple[int, int]
    mode: str = "bilinear"
    dtype: str = "float32"
    _taps: tuple = dataclasses.field(default=(), repr=False)

    def __post_init__(self):
        V.check_instance("camera", self.camera, Camera, "panogeo.Camera")
        if not is_concrete(self.camera):
            raise ValueError("ViewSampler needs a concrete camera (under jit, call gaze)")
        hw = V.check_erp_hw("erp_hw", self.erp_hw)
        V.check_mode(self.mode)
        dtype = compute_dtype(self.dtype)
        taps, plan = _run_job(None, self.camera, hw, ("taps", self.mode, dtype))
        # Kept laid out in steps of their own (not the job's runs): a whole number of steps where the job's
        # size allows, so the blend's loop writes the result itself, or into a donated `out`.
        steps, chunk = plan_steps(plan.pixels)
        flat = [exact_result(t, plan, (plan.pixels,)) for t in taps]
        kept = tuple(in_steps(t, steps, chunk) for t in flat)
        object.__setattr__(self, "erp_hw", hw)
        object.__setattr__(self, "dtype", dtype.name)
        object.__setattr__(self, "_taps", kept)

    @property
    def nbytes(self) -> int:
        """Bytes of the kept taps."""
        return sum(int(t.nbytes) for t in self._taps)

    def __call__(self, erp, *, out: Array | None = None) -> Array:
        """The views of ``erp`` ``(H, W[, C])``: ``jax.Array`` ``(*B, height, width[, C])`` of ``erp.dtype``.

        Args:
          erp: the panorama.
          out: opt-in reuse of memory: a ``jax.Array`` of the result's shape and dtype that the caller
            gives up (typically this sampler's previous result). Its buffer is donated and the result
            written into it, so a call allocates no new result (a fresh 201 MB result costs its page
            faults, about 70 ms here, every call); afterwards ``out`` is deleted. The pixels are the same.

        Raises:
          ValueError: a panorama of another size or dtype class, or an ``out`` of another shape or dtype.
        """
        hw = V.check_erp_image("erp", erp)
        if hw != self.erp_hw:
            raise ValueError(f"erp has size {hw} but this sampler was made for {self.erp_hw}")
        V.check_dtype_for_mode("erp", erp.dtype, self.mode)
        if compute_dtype(erp.dtype).name != self.dtype:
            raise ValueError(f"erp of dtype {erp.dtype} interpolates in {compute_dtype(erp.dtype).name}; make the sampler with dtype=that")
        erp = jnp.asarray(erp)
        channels = image_channels(erp)
        shape = self.camera.batch_shape + (self.camera.height, self.camera.width)
        if out is None:
            return _blend_kept_new(erp, self._taps, None, channels=channels, shape=shape)
        want = shape + ((channels,) if channels else ())
        if not isinstance(out, jax.Array) or out.shape != want or out.dtype != erp.dtype:
            raise ValueError(f"out must be a jax.Array of shape {want} and dtype {erp.dtype} (this sampler's result), got "
                             f"{type(out).__name__} {getattr(out, 'shape', None)} {getattr(out, 'dtype', None)}")
        if out.is_deleted():
            raise ValueError("out was already donated (a result is given up once: pass the newest one)")
        return _blend_kept_into(erp, self._taps, out, channels=channels, shape=shape)


__all__ = ["ViewSampler", "gaze", "gaze_coordinates"]
