"""Argument checks shared by the public functions.

Checks run on concrete values only: inside ``jit`` the values are tracers and
only shapes and dtypes can be checked, so value checks are skipped there.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import numpy as np


def is_concrete(x: Any) -> bool:
    """True when ``x`` holds values (not a tracer inside jit/vmap/grad)."""
    return not isinstance(x, jax.core.Tracer)


def check_finite(name: str, x: Any) -> None:
    """Raise ValueError naming ``name`` when a concrete ``x`` has NaN/inf."""
    if is_concrete(x):
        a = np.asarray(x)
        if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite, got {a if a.size < 8 else 'an array with NaN/inf'}")


def check_fov(name: str, fov: Any) -> None:
    """FoV must be finite and strictly between 0 and pi radians."""
    check_finite(name, fov)
    if is_concrete(fov):
        a = np.asarray(fov, dtype=np.float64)
        if np.any(a <= 0) or np.any(a >= math.pi):
            raise ValueError(
                f"{name} must lie strictly between 0 and 180 degrees, got {np.rad2deg(a).round(4).tolist()} degrees"
            )


def check_positive_int(name: str, value: Any) -> int:
    """Return ``value`` as int, or raise when it is not a positive integer."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def check_hw(name: str, hw: Any) -> tuple[int, int]:
    """Validate a ``(height, width)`` pair of positive ints."""
    try:
        h, w = hw
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (height, width) pair, got {hw!r}") from None
    return check_positive_int(f"{name}[0]", h), check_positive_int(f"{name}[1]", w)


def check_erp_hw(name: str, hw: Any) -> tuple[int, int]:
    """Validate an ERP size: ``width == 2 * height``."""
    h, w = check_hw(name, hw)
    if w != 2 * h:
        raise ValueError(f"{name} must describe a 2:1 equirectangular image (width == 2 * height), got {h}x{w}")
    return h, w


def check_image(name: str, img: Any) -> tuple[int, int]:
    """Validate an image of shape ``(h, w)`` or ``(h, w, C)``; return ``(h, w)``."""
    shape = getattr(img, "shape", None)
    if shape is None:
        raise ValueError(f"{name} must be an array, got {type(img).__name__}")
    if len(shape) not in (2, 3):
        raise ValueError(f"{name} must have shape (H, W) or (H, W, C), got shape {tuple(shape)}")
    return check_hw(f"{name}.shape", shape[:2])


def check_erp_image(name: str, erp: Any) -> tuple[int, int]:
    """Validate an ERP image of shape ``(H, W)`` or ``(H, W, C)`` with ``W == 2 H``; return ``(H, W)``."""
    return check_erp_hw(f"{name}.shape", check_image(name, erp))


def check_instance(name: str, value: Any, cls: type, what: str) -> None:
    """Raise ValueError naming ``name`` when ``value`` is not a ``cls`` (``what`` names the type for the message)."""
    if not isinstance(value, cls):
        raise ValueError(f"{name} must be a {what}, got {type(value).__name__}")


def check_mode(mode: str, allowed: tuple[str, ...] = ("bilinear", "nearest")) -> str:
    """Validate an interpolation mode string."""
    if mode not in allowed:
        raise ValueError(f"mode must be one of {allowed}, got {mode!r}")
    return mode


def check_dtype_for_mode(name: str, dtype: Any, mode: str) -> None:
    """Bilinear interpolation of booleans is meaningless: ask for nearest."""
    if mode == "bilinear" and np.dtype(dtype) == np.bool_:
        raise ValueError(f"{name} is boolean: use mode='nearest' (bilinear would blend labels)")
