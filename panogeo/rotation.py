"""Rotations between camera and world frames (conventions in :mod:`panogeo.conventions`).

``R = R_y(yaw) @ R_x(pitch) @ R_z(roll)`` maps camera to world coordinates.
All functions broadcast over leading axes and are differentiable; nothing is
singular at the poles.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from . import _math
from .spherical import vec_to_lonlat


def _stack_matrix(rows) -> Array:
    rows = [jnp.stack(jnp.broadcast_arrays(*r), axis=-1) for r in rows]
    return jnp.stack(rows, axis=-2)


def rot_y(angle) -> Array:
    """Yaw rotation ``(..., 3, 3)``: turns ``+z`` towards ``+x`` by ``angle``."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, i = jnp.zeros_like(c), jnp.ones_like(c)
    return _stack_matrix([(c, o, s), (o, i, o), (-s, o, c)])


def rot_x(angle) -> Array:
    """Pitch rotation ``(..., 3, 3)``: turns ``+z`` towards ``+y`` (up) by ``angle``."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, i = jnp.zeros_like(c), jnp.ones_like(c)
    return _stack_matrix([(i, o, o), (o, c, s), (o, -s, c)])


def rot_z(angle) -> Array:
    """Roll rotation ``(..., 3, 3)``: turns the camera's ``+x`` towards ``-y`` by ``angle``."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, i = jnp.zeros_like(c), jnp.ones_like(c)
    return _stack_matrix([(c, s, o), (-s, c, o), (o, o, i)])


def rotation_from_ypr(yaw, pitch, roll=0.0) -> Array:
    """Camera-to-world rotation ``R_y(yaw) R_x(pitch) R_z(roll)``, shape ``(..., 3, 3)``.

    Angles in radians, broadcast against each other.
    """
    yaw, pitch, roll = jnp.broadcast_arrays(*(jnp.asarray(a, dtype=jnp.result_type(float)) for a in (yaw, pitch, roll)))
    return rot_y(yaw) @ rot_x(pitch) @ rot_z(roll)


def ypr_from_direction(direction) -> tuple[Array, Array]:
    """``(yaw, pitch)`` that point the optical axis along ``direction`` (``(..., 3)``).

    At the poles the yaw is undefined and returned as 0 (finite gradients).
    """
    return vec_to_lonlat(direction)


def rotation_look_at(direction, roll=0.0) -> Array:
    """Rotation whose optical axis points along ``direction`` with roll ``roll``.

    Equivalent to ``rotation_from_ypr(*ypr_from_direction(direction), roll)``;
    exact and NaN-free when ``direction`` is a pole.
    """
    yaw, pitch = ypr_from_direction(direction)
    return rotation_from_ypr(yaw, pitch, roll)


def ypr_from_rotation(rotation) -> tuple[Array, Array, Array]:
    """Inverse of :func:`rotation_from_ypr`: ``(yaw, pitch, roll)`` of ``(..., 3, 3)``.

    At the poles (pitch = +-90 deg) yaw and roll are not separable; yaw is
    then returned as 0 and the whole turn about the optical axis goes to roll.
    """
    r = jnp.asarray(rotation)
    forward = r[..., :, 2]
    yaw, pitch = ypr_from_direction(forward)
    # Remove yaw and pitch; what is left is R_z(roll).
    rz = jnp.swapaxes(rotation_from_ypr(yaw, pitch, 0.0), -1, -2) @ r
    roll = _math.atan2(rz[..., 0, 1], rz[..., 0, 0])
    return yaw, pitch, roll
