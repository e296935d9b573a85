"""The virtual pinhole camera (conventions in :mod:`panogeo.conventions`)."""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from . import _validation as V
from .conventions import DEFAULT_FOV_CONVENTION, FOV_CONVENTIONS, FovConvention, focal_from_fov, matching_fov
from .rotation import rotation_from_ypr


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Camera:
    """A pinhole camera at the sphere centre; a pytree, batched by broadcasting.

    Attributes:
      yaw, pitch, roll: orientation in radians (``R = R_y(yaw) R_x(pitch) R_z(roll)``).
      fov_x, fov_y: full horizontal / vertical field of view in radians.
      width, height: view size in pixels (static: not traced by jit).
      convention: ``"edges"`` or ``"centers"``, how the FoV meets the pixels (static).

    The five angle fields broadcast against each other to :attr:`batch_shape`;
    every batch element shares ``width``, ``height`` and ``convention``.
    Build with :meth:`from_degrees` or :meth:`from_radians`.
    """

    yaw: Array
    pitch: Array
    roll: Array
    fov_x: Array
    fov_y: Array
    width: int = dataclasses.field(metadata=dict(static=True), default=1024)
    height: int = dataclasses.field(metadata=dict(static=True), default=1024)
    convention: str = dataclasses.field(metadata=dict(static=True), default=DEFAULT_FOV_CONVENTION)

    # ------------------------------------------------------------------ build
    @classmethod
    def from_radians(
        cls,
        yaw,
        pitch,
        roll=0.0,
        fov_x=math.pi / 2,
        fov_y=None,
        *,
        width: int = 1024,
        height: int | None = None,
        convention: FovConvention = DEFAULT_FOV_CONVENTION,
    ) -> "Camera":
        """Camera from angles in radians.

        ``height`` defaults to ``width``; ``fov_y`` defaults to the FoV that
        gives square pixels for ``fov_x`` and the view's aspect ratio.
        Raises ValueError for non-finite angles or a FoV outside (0, pi).
        """
        width = V.check_positive_int("width", width)
        height = width if height is None else V.check_positive_int("height", height)
        if convention not in FOV_CONVENTIONS:
            raise ValueError(f"convention must be one of {FOV_CONVENTIONS}, got {convention!r}")
        if convention == "centers" and (width < 2 or height < 2):
            raise ValueError("the 'centers' convention needs width and height >= 2")
        for name, val in (("yaw", yaw), ("pitch", pitch), ("roll", roll)):
            V.check_finite(name, val)
        V.check_fov("fov_x", fov_x)
        dtype = jnp.result_type(float)
        fov_x = jnp.asarray(fov_x, dtype)
        fov_y = matching_fov(fov_x, width, height, convention) if fov_y is None else jnp.asarray(fov_y, dtype)
        V.check_fov("fov_y", fov_y)
        return cls(
            yaw=jnp.asarray(yaw, dtype),
            pitch=jnp.asarray(pitch, dtype),
            roll=jnp.asarray(roll, dtype),
            fov_x=fov_x,
            fov_y=fov_y,
            width=width,
            height=height,
            convention=convention,
        )

    @classmethod
    def from_degrees(
        cls,
        yaw,
        pitch,
        roll=0.0,
        fov_x=90.0,
        fov_y=None,
        *,
        width: int = 1024,
        height: int | None = None,
        convention: FovConvention = DEFAULT_FOV_CONVENTION,
    ) -> "Camera":
        """Camera from angles in degrees; see :meth:`from_radians`."""
        rad = lambda a: None if a is None else np.deg2rad(np.asarray(a, dtype=np.float64))  # noqa: E731
        return cls.from_radians(
            rad(yaw), rad(pitch), rad(roll), rad(fov_x), rad(fov_y), width=width, height=height, convention=convention
        )

    @staticmethod
    def stack(cameras: Sequence["Camera"]) -> "Camera":
        """Stack same-size cameras into one camera with a leading batch axis."""
        if not cameras:
            raise ValueError("cameras must not be empty")
        first = cameras[0]
        for c in cameras[1:]:
            if (c.width, c.height, c.convention) != (first.width, first.height, first.convention):
                raise ValueError("cameras to stack must share width, height and convention")
        return jax.tree.map(lambda *xs: jnp.stack([jnp.broadcast_to(x, first.batch_shape) for x in xs]), *cameras)

    # -------------------------------------------------------------- queries
    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Broadcast shape of the angle fields."""
        return jnp.broadcast_shapes(*(jnp.shape(a) for a in (self.yaw, self.pitch, self.roll, self.fov_x, self.fov_y)))

    def broadcast(self) -> "Camera":
        """The same camera with every angle field broadcast to :attr:`batch_shape`."""
        shape = self.batch_shape
        return jax.tree.map(lambda a: jnp.broadcast_to(a, shape), self)

    def __getitem__(self, index) -> "Camera":
        """Index the batch axes, e.g. ``cams[2]`` or ``cams[1:3]``."""
        return jax.tree.map(lambda a: a[index], self.broadcast())

    def __len__(self) -> int:
        shape = self.batch_shape
        if not shape:
            raise TypeError("a single camera has no len()")
        return shape[0]

    @property
    def fx(self) -> Array:
        """Horizontal focal length in pixels."""
        return focal_from_fov(self.fov_x, self.width, self.convention)

    @property
    def fy(self) -> Array:
        """Vertical focal length in pixels."""
        return focal_from_fov(self.fov_y, self.height, self.convention)

    @property
    def cx(self) -> float:
        """Principal point column, ``(width - 1) / 2``."""
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        """Principal point row, ``(height - 1) / 2``."""
        return (self.height - 1) / 2.0

    def rotation(self) -> Array:
        """Camera-to-world rotation matrices, ``(*batch_shape, 3, 3)``."""
        return rotation_from_ypr(self.yaw, self.pitch, self.roll)

    def intrinsics(self) -> Array:
        """The intrinsic matrices ``(*batch_shape, 3, 3)`` for image coordinates with rows growing down.

        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` maps camera coordinates with
        ``y`` *down*; flip ``Y_c`` to use it with panogeo's ``y``-up frame.
        """
        fx = jnp.broadcast_to(self.fx, self.batch_shape)
        fy = jnp.broadcast_to(self.fy, self.batch_shape)
        o, i = jnp.zeros_like(fx), jnp.ones_like(fx)
        cx, cy = o + self.cx, o + self.cy
        return jnp.stack([jnp.stack([fx, o, cx], -1), jnp.stack([o, fy, cy], -1), jnp.stack([o, o, i], -1)], -2)

    def pixel_rays(self, normalize: bool = True) -> Array:
        """World-frame ray of every view pixel centre, ``(*batch_shape, height, width, 3)``.

        With ``normalize=False`` the rays have ``Z_c = 1`` in the camera frame.
        """
        xs, ys = self._plane_coords()
        r = self.rotation()[..., None, None, :, :]
        d = r[..., :, 0] * xs[..., None, :, None] + r[..., :, 1] * ys[..., :, None, None] + r[..., :, 2]
        if normalize:
            d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
        return d

    def _plane_coords(self) -> tuple[Array, Array]:
        """Tangent-plane coordinates ``X_c`` (``(..., w)``) and ``Y_c`` (``(..., h)``) of pixel centres."""
        fx = jnp.asarray(self.fx)[..., None]
        fy = jnp.asarray(self.fy)[..., None]
        xs = (jnp.arange(self.width, dtype=fx.dtype) - self.cx) / fx
        ys = -(jnp.arange(self.height, dtype=fy.dtype) - self.cy) / fy
        return xs, ys

    def project(self, directions) -> tuple[Array, Array, Array]:
        """Project world directions into the view.

        Args:
          directions: ``(..., 3)`` world vectors, broadcast against the
            camera's batch shape (add axes to the camera fields or to the
            directions as needed).

        Returns:
          ``(xy, in_front, in_view)``: pixel coordinates ``(..., 2)`` as
          (column, row) with integer pixel centres; ``in_front`` is True where
          the direction is ahead of the camera (``Z_c > 0``); ``in_view`` is
          True where it is in front and inside the pixel area
          ``[-0.5, w - 0.5) x [-0.5, h - 0.5)``.
        """
        d = jnp.asarray(directions)
        r = self.rotation()
        cam = jnp.einsum("...ji,...j->...i", r, d)  # R^T d
        z = cam[..., 2]
        in_front = z > 0
        safe_z = jnp.where(in_front, z, 1.0)
        x = self.cx + self.fx * cam[..., 0] / safe_z
        y = self.cy - self.fy * cam[..., 1] / safe_z
        in_view = in_front & (x >= -0.5) & (x < self.width - 0.5) & (y >= -0.5) & (y < self.height - 0.5)
        return jnp.stack([x, y], axis=-1), in_front, in_view

    def to_dict(self) -> dict:
        """JSON-friendly description in degrees (single or batched camera)."""
        deg = lambda a: np.rad2deg(np.asarray(a, dtype=np.float64)).tolist()  # noqa: E731
        return dict(
            yaw_deg=deg(self.yaw),
            pitch_deg=deg(self.pitch),
            roll_deg=deg(self.roll),
            fov_x_deg=deg(self.fov_x),
            fov_y_deg=deg(self.fov_y),
            width=self.width,
            height=self.height,
            convention=self.convention,
        )
