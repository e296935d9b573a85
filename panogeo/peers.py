"""Peer libraries' camera conventions, as panogeo cameras (and back).

Each peer names the same pinhole view of an ERP panorama with its own
arguments. The functions here turn those arguments into the
`Camera` whose view is the peer's, through the formulas of
`panogeo.conventions`, and back (also reachable as
``Camera.from_py360convert`` ... and ``camera.to_py360convert()`` ...).

py360convert 1.0.4, ``e2p(e_img, fov_deg, u_deg, v_deg, out_hw, in_rot_deg)``
    panogeo's own frame and ERP pixel grid; ``+u_deg`` looks right, ``+v_deg``
    up, ``in_rot_deg`` is panogeo's roll; the FoV spans the first to the last
    pixel *centre* (convention ``"centers"``) and a scalar ``fov_deg`` is used
    for both axes whatever the aspect ratio. Same sampling map; with OpenCV
    installed it remaps through ``cv2.convertMaps`` (positions rounded to
    1/32 px), so a bilinear view differs by at most one grey level.
pytorch360convert 0.2.3, ``e2p(e_img, fov_deg, h_deg, v_deg, out_hw, in_rot_deg)``
    py360convert's geometry (``h_deg`` is ``u_deg``), so the same camera. Its
    ``grid_sample`` clamps instead of wrapping: samples between the last
    column and the seam, and above the first / below the last row, read the
    border pixel (`PYTORCH360CONVERT_DEFECTS`).
equilib (pyequilib 0.6.0), ``equi2pers(equi, rots, height, width, fov_x, z_down)``
    ``rots`` is ``{"roll", "pitch", "yaw"}`` in radians (or a list of them);
    with ``z_down=False`` (the default) ``+yaw`` looks *left* and ``+pitch``
    *down*, so panogeo's yaw and pitch are their negatives; with
    ``z_down=True`` they are equal; ``roll`` is panogeo's roll. ``fov_x`` is
    in degrees over pixel *edges* (convention ``"edges"``), pixels are
    square. No camera reproduces equilib exactly: it puts the principal
    point at ``(w / 2, h / 2)`` instead of the image centre
    (`EQUILIB_VIEW_OFFSET`) and samples the ERP one pixel right of and
    below the pixel centres (`EQUILIB_ERP_OFFSET`).
"""

from __future__ import annotations

from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from .conventions import fov_from_focal, rotation_from_ypr

class CameraLike(Protocol):
    """What the ``to_*`` converters read of a `panogeo.Camera` (this module never imports `panogeo.camera`, which calls into it)."""

    yaw: Any
    pitch: Any
    roll: Any
    fov_x: Any
    fov_y: Any
    width: int
    height: int
    convention: str

    @property
    def fx(self) -> Any: ...

    @property
    def fy(self) -> Any: ...

    def broadcast(self) -> "CameraLike": ...

EQUILIB_VIEW_OFFSET = 0.5
"""equilib's view pixel ``(x, y)`` is panogeo's pixel coordinate ``(x - 0.5, y - 0.5)`` (principal point at ``w / 2``)."""

EQUILIB_ERP_OFFSET = 1.0
"""equilib samples the ERP at panogeo's ``(u + 1, v + 1)`` (one pixel right and down; rows clipped to ``[0, H - 1]``)."""

PYTORCH360CONVERT_DEFECTS = "samples with u in (W - 1, W - 0.5] or [-0.5, 0), v < 0 or v > H - 1 read the clamped border"
"""Where pytorch360convert's view differs from py360convert's (ERP coordinates ``(u, v)`` of the sample)."""


def _fov_pair(fov_deg) -> tuple[Any, Any]:
    if isinstance(fov_deg, (tuple, list)):
        if len(fov_deg) != 2:
            raise ValueError(f"fov_deg must be a number or a (h_fov, v_fov) pair, got {fov_deg!r}")
        return fov_deg[0], fov_deg[1]
    return fov_deg, fov_deg


def _hw(name: str, out_hw) -> tuple[int, int]:
    from ._validation import check_hw

    return check_hw(name, out_hw)


def _value(a):
    """A float for a single value, else the numpy array."""
    a = np.asarray(a, np.float64)
    return float(a) if a.ndim == 0 else a


# ---------------------------------------------------------------------------
# py360convert / pytorch360convert
# ---------------------------------------------------------------------------


def from_py360convert(fov_deg, u_deg, v_deg, out_hw: tuple[int, int], in_rot_deg=0.0) -> dict:
    """``Camera.from_degrees`` arguments for ``py360convert.e2p(e_img, fov_deg, u_deg, v_deg, out_hw, in_rot_deg)``.

    `panogeo.Camera.from_py360convert` builds the camera from them (this
    module never imports `panogeo.camera`, which calls into it).

    Args:
      fov_deg: a FoV in degrees for both axes, or ``(h_fov_deg, v_fov_deg)``.
      u_deg: horizontal viewing angle in degrees (+ right).
      v_deg: vertical viewing angle in degrees (+ up).
      out_hw: ``(height, width)`` of the view.
      in_rot_deg: in-plane rotation in degrees.

    Returns:
      ``dict(yaw, pitch, roll, fov_x, fov_y, width, height, convention="centers")``
      (degrees); arrays for the angles give a batch (py360convert itself takes
      one view per call).
    """
    h, w = _hw("out_hw", out_hw)
    h_fov, v_fov = _fov_pair(fov_deg)
    return dict(yaw=u_deg, pitch=v_deg, roll=in_rot_deg, fov_x=h_fov, fov_y=v_fov, width=w, height=h, convention="centers")


def _centers_fov(camera: CameraLike) -> tuple[Any, Any]:
    """The camera's FoV over pixel centres (what py360convert calls FoV), in degrees."""
    fx = fov_from_focal(np.asarray(camera.fx, np.float64), camera.width, convention="centers")
    fy = fov_from_focal(np.asarray(camera.fy, np.float64), camera.height, convention="centers")
    return _value(np.rad2deg(fx)), _value(np.rad2deg(fy))


def to_py360convert(camera: CameraLike) -> dict:
    """``py360convert.e2p`` keyword arguments giving ``camera``'s view (any FoV convention).

    Returns:
      ``dict(fov_deg=(h, v), u_deg, v_deg, out_hw, in_rot_deg)``: floats for a
      single camera, numpy arrays for a batch (call ``e2p`` once per view).
    """
    c = camera.broadcast()
    deg = lambda a: _value(np.rad2deg(np.asarray(a, np.float64)))  # noqa: E731
    return dict(fov_deg=_centers_fov(c), u_deg=deg(c.yaw), v_deg=deg(c.pitch), out_hw=(c.height, c.width), in_rot_deg=deg(c.roll))


def from_pytorch360convert(fov_deg, h_deg=0.0, v_deg=0.0, out_hw: tuple[int, int] = (512, 512), in_rot_deg=0.0) -> dict:
    """``Camera.from_degrees`` arguments for ``pytorch360convert.e2p(e_img, fov_deg, h_deg, v_deg, out_hw, in_rot_deg)`` (its defaults too).

    pytorch360convert shares py360convert's geometry (``h_deg`` is ``u_deg``);
    see `from_py360convert`.
    """
    return from_py360convert(fov_deg, h_deg, v_deg, out_hw, in_rot_deg)


def to_pytorch360convert(camera: CameraLike) -> dict:
    """``pytorch360convert.e2p`` keyword arguments: ``dict(fov_deg, h_deg, v_deg, out_hw, in_rot_deg)``."""
    k = to_py360convert(camera)
    return dict(fov_deg=k["fov_deg"], h_deg=k["u_deg"], v_deg=k["v_deg"], out_hw=k["out_hw"], in_rot_deg=k["in_rot_deg"])


# ---------------------------------------------------------------------------
# equilib
# ---------------------------------------------------------------------------

_EQUILIB_KEYS = ("roll", "pitch", "yaw")


def _equilib_sign(z_down: bool) -> float:
    # equilib negates pitch and yaw unless z_down (equilib/numpy_utils/rotation.py).
    return 1.0 if z_down else -1.0


def from_equilib(rots: Mapping[str, float] | Sequence[Mapping[str, float]], *, fov_x: float, height: int, width: int,
                 z_down: bool = False) -> dict:
    """``Camera.from_degrees`` arguments for ``equilib.equi2pers(equi, rots, height=, width=, fov_x=, z_down=)``.

    Args:
      rots: ``{"roll": r, "pitch": p, "yaw": y}`` in radians, or a list of
        them (a batch ``(N,)``, as equilib batches).
      fov_x: horizontal FoV in degrees (over pixel edges; square pixels).
      height: view height in pixels.
      width: view width in pixels.
      z_down: equilib's ``z_down``.

    Returns:
      ``dict(yaw, pitch, roll, fov_x, width, height, convention="edges")``
      (degrees), for `panogeo.Camera.from_equilib`. Its view differs from equilib's
      by equilib's half-pixel principal point and one-pixel ERP offsets
      (`EQUILIB_VIEW_OFFSET`, `EQUILIB_ERP_OFFSET`).
    """
    many = not isinstance(rots, Mapping)
    items = list(rots) if many else [rots]
    for r in items:
        if not isinstance(r, Mapping) or set(r) != set(_EQUILIB_KEYS):
            raise ValueError(f"rots must be a dict with keys {_EQUILIB_KEYS} (radians) or a list of them, got {r!r}")
    roll, pitch, yaw = (np.array([float(r[k]) for r in items]) for k in _EQUILIB_KEYS)
    if not many:
        roll, pitch, yaw = roll[0], pitch[0], yaw[0]
    s = _equilib_sign(z_down)
    return dict(yaw=np.rad2deg(s * yaw), pitch=np.rad2deg(s * pitch), roll=np.rad2deg(roll), fov_x=fov_x,
                width=width, height=height, convention="edges")


def to_equilib(camera: CameraLike, *, z_down: bool = False) -> dict:
    """``equilib.equi2pers`` keyword arguments for ``camera``: ``dict(rots, fov_x, height, width, z_down)``.

    ``rots`` is a dict for a single camera, a list for a batch ``(N,)``.
    Raises ValueError for non-square pixels (equilib has one focal length).
    """
    c = camera.broadcast()
    fx, fy = np.asarray(c.fx, np.float64), np.asarray(c.fy, np.float64)
    if not np.allclose(fx, fy, rtol=1e-9):
        raise ValueError("equilib needs square pixels (fx == fy); this camera's fov_y does not match its fov_x")
    if len(c.batch_shape) > 1:
        raise ValueError(f"equilib takes a single camera or a list: batch shape {c.batch_shape} has more than one axis")
    fov_x = np.rad2deg(fov_from_focal(fx, c.width, convention="edges"))
    if np.ptp(np.atleast_1d(fov_x)) > 1e-9:
        raise ValueError("equilib takes one fov_x for the whole batch; these cameras' FoVs differ")
    s = _equilib_sign(z_down)
    yaw, pitch, roll = (np.atleast_1d(np.asarray(a, np.float64)) for a in (c.yaw, c.pitch, c.roll))
    rots = [dict(roll=float(r), pitch=float(s * p), yaw=float(s * y)) for r, p, y in zip(roll, pitch, yaw)]
    return dict(rots=rots if c.batch_shape else rots[0], fov_x=float(np.atleast_1d(fov_x)[0]), height=c.height,
                width=c.width, z_down=z_down)


def equilib_rotation(rots: Mapping[str, float], *, z_down: bool = False) -> np.ndarray:
    """equilib's rotation of ``rots`` written in panogeo's frame: ``(3, 3)`` camera-to-world.

    equilib's world frame is (forward, right, down); conjugated into
    panogeo's (right, up, forward) its ``R_z(yaw) R_y(pitch) R_x(roll)``
    becomes ``rotation_from_ypr(s yaw, s pitch, roll)`` with ``s = +1`` for
    ``z_down`` else ``-1``.
    """
    s = _equilib_sign(z_down)
    return rotation_from_ypr(s * float(rots["yaw"]), s * float(rots["pitch"]), float(rots["roll"]))


__all__ = [
    "EQUILIB_ERP_OFFSET", "EQUILIB_VIEW_OFFSET", "PYTORCH360CONVERT_DEFECTS", "equilib_rotation", "from_equilib",
    "from_py360convert", "from_pytorch360convert", "to_equilib", "to_py360convert", "to_pytorch360convert",
]
