"""The virtual pinhole camera (conventions in `panogeo.conventions`)."""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from . import _validation as V
from . import peers
from ._math import namespace
from .conventions import (
    DEFAULT_FOV_CONVENTION,
    FOV_CONVENTIONS,
    FovConvention,
    axis_center,
    focal_from_fov,
    in_pixel_area,
    matching_fov,
    plane_rays,
    project,
    rotation_from_ypr,
    unproject,
    world_to_camera,
)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Camera:
    """A pinhole camera at the sphere centre; a pytree, batched by broadcasting.

    Attributes:
      yaw: heading in radians, positive to the right (``R = R_y(yaw) R_x(pitch) R_z(roll)``).
      pitch: elevation in radians, positive up.
      roll: rotation about the optical axis in radians, positive turns the camera clockwise.
      fov_x: full horizontal field of view in radians.
      fov_y: full vertical field of view in radians.
      width: view width in pixels (static: not traced by jit).
      height: view height in pixels (static: not traced by jit).
      convention: ``"edges"`` or ``"centers"``, how the FoV meets the pixels (static).

    The five angle fields broadcast against each other to `batch_shape`;
    every batch element shares ``width``, ``height`` and ``convention``.
    Build with `from_degrees` or `from_radians`: they return the
    fields broadcast to one shape (so ``jax.vmap`` maps every field), as
    numpy float64 arrays for host inputs (planning stays on the host) or as
    jax arrays for jax inputs, and they trace under ``jit``, ``vmap`` and
    ``grad`` (values are validated only when concrete).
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
        xp = namespace(yaw, pitch, roll, fov_x, fov_y)
        dtype = np.float64 if xp is np else jnp.result_type(float)
        fov_x = xp.asarray(fov_x, dtype)
        fov_y = matching_fov(fov_x, width, height, convention=convention) if fov_y is None else xp.asarray(fov_y, dtype)
        V.check_fov("fov_y", fov_y)
        fields = [xp.asarray(a, dtype) for a in (yaw, pitch, roll, fov_x, fov_y)]
        shape = np.broadcast_shapes(*(f.shape for f in fields))
        yaw, pitch, roll, fov_x, fov_y = (xp.array(xp.broadcast_to(f, shape)) for f in fields)
        return cls(yaw=yaw, pitch=pitch, roll=roll, fov_x=fov_x, fov_y=fov_y, width=width, height=height, convention=convention)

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
        """Camera from angles in degrees; see `from_radians`."""
        xp = namespace(yaw, pitch, roll, fov_x, fov_y)
        rad = lambda a: None if a is None else xp.deg2rad(xp.asarray(a, np.float64 if xp is np else jnp.result_type(float)))  # noqa: E731
        return cls.from_radians(
            rad(yaw), rad(pitch), rad(roll), rad(fov_x), rad(fov_y), width=width, height=height, convention=convention
        )

    # Peer libraries' arguments (conventions in `panogeo.peers`).
    @classmethod
    def from_py360convert(cls, fov_deg, u_deg, v_deg, out_hw: tuple[int, int], in_rot_deg=0.0) -> "Camera":
        """The camera of ``py360convert.e2p(e_img, fov_deg, u_deg, v_deg, out_hw, in_rot_deg)``; arguments from `panogeo.peers.from_py360convert`."""
        return cls.from_degrees(**peers.from_py360convert(fov_deg, u_deg, v_deg, out_hw, in_rot_deg))

    @classmethod
    def from_pytorch360convert(cls, fov_deg, h_deg=0.0, v_deg=0.0, out_hw: tuple[int, int] = (512, 512), in_rot_deg=0.0) -> "Camera":
        """The camera of ``pytorch360convert.e2p(e_img, fov_deg, h_deg, v_deg, out_hw, in_rot_deg)``; arguments from `panogeo.peers.from_pytorch360convert`."""
        return cls.from_degrees(**peers.from_pytorch360convert(fov_deg, h_deg, v_deg, out_hw, in_rot_deg))

    @classmethod
    def from_equilib(cls, rots, *, fov_x: float, height: int, width: int, z_down: bool = False) -> "Camera":
        """The camera of ``equilib.equi2pers(equi, rots, height, width, fov_x, z_down)``; arguments from `panogeo.peers.from_equilib`."""
        return cls.from_degrees(**peers.from_equilib(rots, fov_x=fov_x, height=height, width=width, z_down=z_down))

    def to_py360convert(self) -> dict:
        """``py360convert.e2p`` keyword arguments for this camera; see `panogeo.peers.to_py360convert`."""
        return peers.to_py360convert(self)

    def to_pytorch360convert(self) -> dict:
        """``pytorch360convert.e2p`` keyword arguments for this camera; see `panogeo.peers.to_pytorch360convert`."""
        return peers.to_pytorch360convert(self)

    def to_equilib(self, *, z_down: bool = False) -> dict:
        """``equilib.equi2pers`` keyword arguments for this camera; see `panogeo.peers.to_equilib`."""
        return peers.to_equilib(self, z_down=z_down)

    @staticmethod
    def stack(cameras: Sequence["Camera"]) -> "Camera":
        """Stack same-size cameras into one camera with a leading batch axis."""
        if not cameras:
            raise ValueError("cameras must not be empty")
        first = cameras[0]
        for c in cameras[1:]:
            if (c.width, c.height, c.convention) != (first.width, first.height, first.convention):
                raise ValueError("cameras to stack must share width, height and convention")
        xp = namespace(*jax.tree.leaves(cameras))
        return jax.tree.map(lambda *xs: xp.stack([xp.broadcast_to(x, first.batch_shape) for x in xs]), *cameras)

    # -------------------------------------------------------------- queries
    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Broadcast shape of the angle fields."""
        return np.broadcast_shapes(*(np.shape(a) for a in (self.yaw, self.pitch, self.roll, self.fov_x, self.fov_y)))

    def broadcast(self) -> "Camera":
        """The same camera with every angle field broadcast to `batch_shape` (constructors already do this)."""
        shape = self.batch_shape
        return jax.tree.map(lambda a: namespace(a).broadcast_to(a, shape), self)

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
        return focal_from_fov(self.fov_x, self.width, convention=self.convention)

    @property
    def fy(self) -> Array:
        """Vertical focal length in pixels."""
        return focal_from_fov(self.fov_y, self.height, convention=self.convention)

    @property
    def cx(self) -> float:
        """Principal point column, ``(width - 1) / 2``."""
        return axis_center(self.width)

    @property
    def cy(self) -> float:
        """Principal point row, ``(height - 1) / 2``."""
        return axis_center(self.height)

    def rotation(self) -> Array:
        """Camera-to-world rotation matrices, ``(*batch_shape, 3, 3)``."""
        return rotation_from_ypr(self.yaw, self.pitch, self.roll)

    def intrinsics(self) -> Array:
        """The intrinsic matrices ``(*batch_shape, 3, 3)`` for image coordinates with rows growing down.

        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` maps camera coordinates with
        ``y`` *down*; flip ``Y_c`` to use it with panogeo's ``y``-up frame.
        """
        xp = namespace(self.fov_x, self.fov_y)
        fx = xp.broadcast_to(self.fx, self.batch_shape)
        fy = xp.broadcast_to(self.fy, self.batch_shape)
        o, i = xp.zeros_like(fx), xp.ones_like(fx)
        cx, cy = o + self.cx, o + self.cy
        return xp.stack([xp.stack([fx, o, cx], -1), xp.stack([o, fy, cy], -1), xp.stack([o, o, i], -1)], -2)

    def pixel_rays(self, *, normalize: bool = True) -> Array:
        """World-frame ray of every view pixel centre, ``(*batch_shape, height, width, 3)``.

        With ``normalize=False`` the rays have ``Z_c = 1`` in the camera frame.
        """
        xp = namespace(self.yaw, self.pitch, self.roll, self.fov_x, self.fov_y)
        d = plane_rays(self.rotation(), *self._plane_coords())
        if normalize:
            d = d / xp.linalg.norm(d, axis=-1, keepdims=True)
        return d

    def _plane_coords(self) -> tuple[Array, Array]:
        """Tangent-plane coordinates ``X_c`` (``(..., w)``) and ``Y_c`` (``(..., h)``) of pixel centres."""
        xp = namespace(self.fov_x, self.fov_y)
        fx = xp.asarray(self.fx)[..., None]
        fy = xp.asarray(self.fy)[..., None]
        # X_c depends on the column only and Y_c on the row only: unproject the two axes separately.
        return unproject(xp.arange(self.width, dtype=fx.dtype), xp.arange(self.height, dtype=fy.dtype), fx, fy, self.cx, self.cy)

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
        xp = namespace(directions, self.yaw, self.pitch, self.roll, self.fov_x, self.fov_y)
        cam = world_to_camera(self.rotation(), xp.asarray(directions))
        x, y, in_front = project(cam, self.fx, self.fy, self.cx, self.cy)
        in_view = in_front & in_pixel_area(x, self.width) & in_pixel_area(y, self.height)
        return xp.stack([x, y], axis=-1), in_front, in_view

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


def tile_params(camera: Camera) -> np.ndarray:
    """Per-view kernel parameters ``(N, 7)`` of a concrete camera (batch flattened, host float64).

    Columns: yaw, pitch, roll, fov_x, fov_y, width, height. Kernels that
    take cameras as data (not as static shapes) rebuild the geometry from
    these with the same primitives as `Camera`.
    """
    c = camera.broadcast()
    fields = [np.asarray(a, np.float64).reshape(-1) for a in (c.yaw, c.pitch, c.roll, c.fov_x, c.fov_y)]
    n = fields[0].shape[0]
    return np.stack(fields + [np.full(n, camera.width, np.float64), np.full(n, camera.height, np.float64)], -1)


def is_concrete(camera: Camera) -> bool:
    """True when no field of ``camera`` is a tracer (outside jit/vmap/grad)."""
    return all(V.is_concrete(a) for a in jax.tree.leaves(camera))
