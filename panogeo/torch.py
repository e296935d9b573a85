"""panogeo for PyTorch: `gaze`, `backproject`, `e2c` and `c2e` on ``torch.Tensor``.

Each function takes the arguments of its panogeo namesake with tensors in
place of arrays (the image, and any angle field of a `Camera`,
see `camera_from_degrees`) and returns tensors on the device of its
inputs. Gradients flow through PyTorch's autograd to the image and to the
camera's yaw, pitch, roll and FoV: each call is a ``torch.autograd.Function``
whose forward runs the JAX kernel under `jax.vjp` and whose backward is
JAX's vector-Jacobian product. Without gradients (``torch.no_grad()`` or no
input requiring them) the panogeo function runs as it is (tiled kernels,
bounded compiles).

Tensors cross to JAX through DLPack: zero-copy where JAX has the tensor's
device (CPU tensors always; CUDA tensors with a CUDA build of jaxlib),
otherwise through host memory. Results that panogeo assembles on the host
(concrete cameras take the tiled path) are copied to the input's device.
Images are ``(H, W[, C])``, channels last, as in panogeo. float64 tensors
stay float64 only under ``jax.enable_x64``; otherwise JAX computes in
float32 and gradients come back in the inputs' dtype.

This module is the only part of panogeo that imports torch, and
``import panogeo`` does not import it: ``import panogeo.torch`` does
(``pip install "panogeo[torch]"``).
"""

from __future__ import annotations

import math
from typing import Any, Callable

try:
    import torch
except ImportError as e:  # pragma: no cover - exercised in a subprocess without torch
    raise ImportError("panogeo.torch needs PyTorch: pip install 'panogeo[torch]'") from e

import jax
import jax.numpy as jnp
import numpy as np

from . import backprojection as _bp
from . import cubemap as _cube
from . import views as _views
from .camera import Camera
from .conventions import DEFAULT_FOV_CONVENTION, FovConvention, matching_fov

# ---------------------------------------------------------------------------
# torch <-> jax
# ---------------------------------------------------------------------------


def to_jax(t: torch.Tensor) -> jax.Array:
    """A tensor as a jax array: zero-copy through DLPack when JAX has its device, else through host memory."""
    t = t.detach()
    if t.dtype == torch.bool:  # DLPack bool support varies: one byte per element either way
        return to_jax(t.to(torch.uint8)).astype(bool)
    try:
        return jnp.from_dlpack(t.contiguous())
    except Exception:  # no JAX backend for this device (e.g. CUDA tensors, CPU jaxlib)
        return jnp.asarray(t.cpu().numpy())


def to_torch(a, device: torch.device | None = None, dtype: torch.dtype | None = None) -> torch.Tensor:
    """A jax or numpy array as a tensor on ``device``: zero-copy through DLPack when the devices agree."""
    if isinstance(a, jax.Array):
        if a.dtype == jnp.bool_:
            t = to_torch(a.astype(jnp.uint8), device).bool()
        else:
            try:
                t = torch.from_dlpack(a)
            except Exception:  # a device torch cannot import from: through host memory
                t = torch.from_numpy(np.array(a))
    else:
        a = np.asarray(a)
        t = torch.from_numpy(a if a.flags.writeable else a.copy())
    if device is not None and t.device != device:
        t = t.to(device)
    return t if dtype is None or t.dtype == dtype else t.to(dtype)


def _is_float(a) -> bool:
    return jnp.issubdtype(a.dtype, jnp.inexact)


class _JaxVJP(torch.autograd.Function):
    """Forward: ``jax.vjp(fn, *inputs)``; backward: the VJP, so autograd differentiates any JAX function."""

    @staticmethod
    def forward(ctx, fn, device, *tensors):
        outs, vjp = jax.vjp(fn, *(to_jax(t) for t in tensors))
        ctx.vjp, ctx.outs = vjp, [(o.shape, o.dtype) for o in outs]
        ctx.in_dtypes, ctx.device = [t.dtype for t in tensors], device
        result = tuple(to_torch(o, device) for o in outs)
        ctx.mark_non_differentiable(*(r for r, o in zip(result, outs) if not _is_float(o)))
        return result

    @staticmethod
    def backward(ctx, *grads):
        cts = tuple(
            to_jax(g).astype(dt) if jnp.issubdtype(dt, jnp.inexact) else np.zeros(shape, jax.dtypes.float0)
            for g, (shape, dt) in zip(grads, ctx.outs)
        )
        in_grads = ctx.vjp(cts)
        return (None, None, *(to_torch(g, ctx.device, dt) for g, dt in zip(in_grads, ctx.in_dtypes)))


def apply(fn: Callable[..., Any], *args: Any) -> Any:
    """Call a JAX function ``fn(*args)`` whose arguments hold tensors (any pytree: cameras, lists, dicts).

    Tensors become jax arrays; the result's arrays become tensors on the
    first tensor's device. Floating tensors that require grad are the
    differentiable inputs: with any of them (and grad mode on) the call is
    recorded by autograd, and its backward is ``jax.vjp(fn)``.
    """
    leaves, treedef = jax.tree.flatten(args)
    tensors = [i for i, x in enumerate(leaves) if isinstance(x, torch.Tensor)]
    device = leaves[tensors[0]].device if tensors else torch.device("cpu")
    diff = [i for i in tensors if leaves[i].requires_grad and leaves[i].is_floating_point()] if torch.is_grad_enabled() else []
    fixed = [to_jax(x) if isinstance(x, torch.Tensor) else x for x in leaves]
    if not diff:
        out = fn(*jax.tree.unflatten(treedef, fixed))
        return jax.tree.map(lambda a: to_torch(a, device), out)
    out_tree = []

    def flat_fn(*diff_arrays):
        full = list(fixed)
        for i, a in zip(diff, diff_arrays):
            full[i] = a
        out_leaves, tree = jax.tree.flatten(fn(*jax.tree.unflatten(treedef, full)))
        out_tree.append(tree)
        return tuple(jnp.asarray(o) for o in out_leaves)

    outs = _JaxVJP.apply(flat_fn, device, *(leaves[i] for i in diff))
    return jax.tree.unflatten(out_tree[-1], list(outs))


# ---------------------------------------------------------------------------
# cameras with tensor fields
# ---------------------------------------------------------------------------


def camera_from_radians(yaw, pitch, roll=0.0, fov_x=math.pi / 2, fov_y=None, *, width: int = 1024, height: int | None = None,
                        convention: FovConvention = DEFAULT_FOV_CONVENTION) -> Camera:
    """A `Camera` whose angle fields are tensors (gradients reach them through this module).

    Arguments as `panogeo.Camera.from_radians` (validated by it);
    numbers become tensors of the default dtype. ``fov_y`` defaults to the
    square-pixel FoV of ``fov_x``, computed by panogeo (differentiable).
    """
    fields = [a if isinstance(a, torch.Tensor) else torch.as_tensor(a, dtype=torch.get_default_dtype())
              for a in (yaw, pitch, roll, fov_x)]
    host = lambda t: None if t is None else np.asarray(t.detach().cpu().numpy() if isinstance(t, torch.Tensor) else t, np.float64)  # noqa: E731
    checked = Camera.from_radians(*(host(t) for t in fields), host(fov_y), width=width, height=height, convention=convention)
    if fov_y is None:
        fov_y = apply(lambda f: matching_fov(f, checked.width, checked.height, convention=convention), fields[3])
    elif not isinstance(fov_y, torch.Tensor):
        fov_y = torch.as_tensor(fov_y, dtype=fields[3].dtype)
    yaw, pitch, roll, fov_x, fov_y = torch.broadcast_tensors(*fields, fov_y.to(fields[3].device))
    return Camera(yaw=yaw, pitch=pitch, roll=roll, fov_x=fov_x, fov_y=fov_y, width=checked.width, height=checked.height,
                  convention=convention)


def camera_from_degrees(yaw, pitch, roll=0.0, fov_x=90.0, fov_y=None, *, width: int = 1024, height: int | None = None,
                        convention: FovConvention = DEFAULT_FOV_CONVENTION) -> Camera:
    """`camera_from_radians` with angles in degrees (the conversion is differentiable)."""
    rad = lambda a: None if a is None else torch.deg2rad(a if isinstance(a, torch.Tensor) else torch.as_tensor(a, dtype=torch.get_default_dtype()))  # noqa: E731
    return camera_from_radians(rad(yaw), rad(pitch), rad(roll), rad(fov_x), rad(fov_y), width=width, height=height, convention=convention)


# ---------------------------------------------------------------------------
# kernels
# ---------------------------------------------------------------------------


def gaze(erp: torch.Tensor, camera: Camera, *, mode: str = "bilinear") -> torch.Tensor:
    """`panogeo.gaze` on tensors: ``(*B, height, width[, C])`` views of an ``(H, W[, C])`` panorama.

    Differentiable w.r.t. a floating ``erp`` and the camera's tensor fields
    (bilinear mode).
    """
    return apply(lambda e, c: _views.gaze(e, c, mode=mode), erp, camera)


def backproject(view: torch.Tensor, camera: Camera, erp_hw: tuple[int, int], *, mode: str = "nearest", merge: str | None = None,
                window: str = "auto", pad: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    """`panogeo.backproject` on tensors: ``(values, valid)`` on the panorama grid.

    Differentiable w.r.t. a floating ``view`` and the camera (bilinear
    mode); ``valid`` is a bool tensor.
    """
    return tuple(apply(lambda v, c: _bp.backproject(v, c, erp_hw, mode=mode, merge=merge, window=window, pad=pad), view, camera))


def e2c(erp: torch.Tensor, face_w: int = 256, *, mode: str = "bilinear", cube_format: str = "dice",
        convention: FovConvention = "centers"):
    """`panogeo.e2c` on tensors; ``"list"`` and ``"dict"`` formats give lists / dicts of tensors."""
    return apply(lambda e: _cube.e2c(e, face_w, mode=mode, cube_format=cube_format, convention=convention), erp)


def c2e(cubemap, erp_hw: tuple[int, int], *, mode: str = "bilinear", cube_format: str = "dice",
        convention: FovConvention = "centers") -> torch.Tensor:
    """`panogeo.c2e` on tensors (a tensor, or a list / dict of face tensors)."""
    return apply(lambda c: _cube.c2e(c, erp_hw, mode=mode, cube_format=cube_format, convention=convention), cubemap)


__all__ = ["apply", "backproject", "c2e", "camera_from_degrees", "camera_from_radians", "e2c", "gaze", "to_jax", "to_torch"]
