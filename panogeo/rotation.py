"""Rotations between camera and world frames (conventions in `panogeo.conventions`).

``R = R_y(yaw) @ R_x(pitch) @ R_z(roll)`` maps camera to world coordinates.
All functions broadcast over leading axes, compute in numpy for host inputs
and in ``jax.numpy`` (differentiable) for jax inputs; nothing is singular at
the poles.
"""

from __future__ import annotations

from . import _math
from ._math import namespace
from .conventions import rot_x, rot_y, rot_z, rotation_from_ypr, vec_to_lonlat


def ypr_from_direction(direction):
    """``(yaw, pitch)`` that point the optical axis along ``direction`` (``(..., 3)``).

    At the poles the yaw is undefined and returned as 0 (finite gradients).
    """
    return vec_to_lonlat(direction)


def rotation_look_at(direction, *, roll=0.0):
    """Rotation whose optical axis points along ``direction`` with roll ``roll``.

    Equivalent to ``rotation_from_ypr(*ypr_from_direction(direction), roll)``;
    exact and NaN-free when ``direction`` is a pole.
    """
    yaw, pitch = ypr_from_direction(direction)
    return rotation_from_ypr(yaw, pitch, roll)


def ypr_from_rotation(rotation):
    """Inverse of `rotation_from_ypr`: ``(yaw, pitch, roll)`` of ``(..., 3, 3)``.

    At the poles (pitch = +-90 deg) yaw and roll are not separable; yaw is
    then returned as 0 and the whole turn about the optical axis goes to roll.
    """
    xp = namespace(rotation)
    r = xp.asarray(rotation)
    yaw, pitch = ypr_from_direction(r[..., :, 2])
    # Remove yaw and pitch; what is left is R_z(roll).
    rz = xp.swapaxes(rotation_from_ypr(yaw, pitch, 0.0), -1, -2) @ r
    roll = _math.atan2(rz[..., 0, 1], rz[..., 0, 0])
    return yaw, pitch, roll


__all__ = ["rot_x", "rot_y", "rot_z", "rotation_from_ypr", "rotation_look_at", "ypr_from_direction", "ypr_from_rotation"]
