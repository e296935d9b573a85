"""Cubemaps <-> ERP, in py360convert's face order, orientation and layouts.

Faces are ordered ``F R B L U D`` (front, right, back, left, up, down). A
face is the view of a 90-degree camera (convention ``"centers"`` by default,
as py360convert: the outer pixel centres sit on the cube edges):

=====  =====  =======
face   yaw    pitch
=====  =====  =======
F      0      0
R      90     0
B      180    0
L      -90    0
U      0      90
D      0      -90
=====  =====  =======

Layouts (``cube_format``): ``"horizon"`` (``(w, 6w, C)``, faces side by
side), ``"list"`` (6 arrays), ``"dict"`` (keys ``"FRBLUD"``), ``"dice"``
(``(3w, 4w, C)``: U above F, then L F R B, D below F).
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from . import _validation as V
from .camera import Camera
from .conventions import (
    FovConvention,
    axis_center,
    focal_from_fov,
    project_xyz,
    rotation_from_ypr,
    u_to_lon,
    unproject,
    v_to_lat,
)
from ._loops import map_then_sample
from ._math import small_int
from .sampling import blend_padded, blend_taps, takes_words, to_words
from .tiles import host_view, largest_divisor, to_device_of
from .views import gaze

FACE_KEYS = "FRBLUD"
FACE_YAW_PITCH_DEG = ((0, 0), (90, 0), (180, 0), (-90, 0), (0, 90), (0, -90))
DICE_SLOTS = ((1, 1), (2, 1), (3, 1), (0, 1), (1, 0), (1, 2))  # (column, row) of each face in the dice
CUBE_FORMATS = ("horizon", "list", "dict", "dice")


def face_cameras(face_w: int, *, convention: FovConvention = "centers") -> Camera:
    """The six face cameras, batch shape ``(6,)``, in ``F R B L U D`` order."""
    yaw, pitch = np.array(FACE_YAW_PITCH_DEG, dtype=np.float64).T
    return Camera.from_degrees(yaw, pitch, 0.0, 90.0, 90.0, width=face_w, height=face_w, convention=convention)


def _check_cube_format(cube_format: str) -> None:
    if cube_format not in CUBE_FORMATS:
        raise ValueError(f"cube_format must be one of {CUBE_FORMATS}, got {cube_format!r}")


def faces_to_format(faces, *, cube_format: str = "dice"):
    """Arrange ``(6, w, w[, C])`` faces in a layout (see module docstring); numpy faces give numpy arrays, others jax arrays."""
    _check_cube_format(cube_format)
    xp = np if isinstance(faces, np.ndarray) else jnp
    faces = xp.asarray(faces)
    if faces.ndim not in (3, 4) or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2]:
        raise ValueError(f"faces must have shape (6, w, w) or (6, w, w, C), got {faces.shape}")
    if cube_format in ("list", "dict"):
        each = [faces[i] for i in range(6)] if xp is np else _split_faces(faces)
        return each if cube_format == "list" else dict(zip(FACE_KEYS, each, strict=True))
    if xp is np:
        return _layout_of_faces(faces, cube_format)
    if cube_format == "dice" and (host := host_view(faces)) is not None:
        return to_device_of(_dice_on_host(host), faces)
    return _layout_of_faces_jit(faces, cube_format)  # one copy (eagerly, the slices and concatenations were 7 dispatches)


def _layout_of_faces(faces, cube_format: str):
    """The faces ``(6, w, w[, C])`` as a horizon ``(w, 6w[, C])`` or a dice ``(3w, 4w[, C])`` (empty slots zero), numpy or jax: a transpose of the faces in their slots."""
    xp = np if isinstance(faces, np.ndarray) else jnp
    w, tail = faces.shape[1], faces.shape[3:]
    if cube_format == "horizon":
        return xp.moveaxis(faces, 0, 1).reshape((w, 6 * w) + tail)
    slot = {(sx, sy): i for i, (sx, sy) in enumerate(DICE_SLOTS)}
    grid = np.array([[slot.get((sx, sy), 6) for sx in range(4)] for sy in range(3)])  # 6: the zero face
    padded = xp.concatenate([faces, xp.zeros_like(faces[:1])])
    return xp.moveaxis(padded[grid], 2, 1).reshape((3 * w, 4 * w) + tail)


_layout_of_faces_jit = jax.jit(_layout_of_faces, static_argnames=("cube_format",))


def _dice_on_host(faces: np.ndarray) -> np.ndarray:
    """The dice of faces in host memory (`_layout_of_faces`), for concrete CPU faces (`panogeo.tiles.host_view`).

    Half a dice is empty. XLA writes its zeros, so every page of the result is touched (a float32 dice of
    512: 37.7 MB, 17-18 ms of page faults); here the buffer comes from ``np.zeros`` (pages mapped on first
    write), only the faces are written, and it is 64-byte aligned, which jax on a CPU takes without a copy:
    e2c to a float32 dice of 512 took 29.8 against 49.7 ms, uint8 15.0 against 16.7 (one interleaved run).
    """
    w = faces.shape[1]
    dice = _aligned_zeros((3 * w, 4 * w) + faces.shape[3:], faces.dtype)
    for k, (sx, sy) in enumerate(DICE_SLOTS):
        dice[sy * w : (sy + 1) * w, sx * w : (sx + 1) * w] = faces[k]
    return dice


def _aligned_zeros(shape: tuple[int, ...], dtype) -> np.ndarray:
    """``np.zeros(shape, dtype)`` starting on a 64-byte boundary: what jax's CPU client takes without copying (tested)."""
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    raw = np.zeros(nbytes + 64, np.uint8)
    start = -raw.ctypes.data % 64
    return raw[start : start + nbytes].view(dtype).reshape(shape)


@partial(jax.jit, static_argnames=("cube_format",))
def _faces_of_layout(cubemap: Array, cube_format: str) -> Array:
    """The faces ``(6, w, w[, C])`` of a horizon or dice cubemap (its shape checked by `_layout_face_w`)."""
    w = _layout_face_w(cubemap, cube_format)
    if cube_format == "horizon":
        return jnp.moveaxis(cubemap.reshape((w, 6, w) + cubemap.shape[2:]), 1, 0)
    return jnp.stack([cubemap[sy * w : (sy + 1) * w, sx * w : (sx + 1) * w] for sx, sy in DICE_SLOTS])


def _split_faces(faces: Array) -> list[Array]:
    """The six faces of jax ``(6, w, w[, C])`` as six ``jax.Array``: on a CPU, views of its own memory (`panogeo.tiles.host_view`, as `panogeo.tiles.exact_result`); traced or elsewhere, one jitted split.

    Six eager slices were six dispatches and copies: 8 ms for float32 faces of 512 (the split 2.0 ms, the views 0.8 ms).
    """
    host = host_view(faces)
    if host is not None:
        return [to_device_of(host[i], faces) for i in range(6)]
    return list(_split_faces_jit(faces))


@jax.jit
def _split_faces_jit(faces: Array) -> tuple[Array, ...]:
    return tuple(faces[i] for i in range(6))


def faces_from_format(cubemap, *, cube_format: str = "dice") -> Array:
    """Inverse of `faces_to_format`: returns ``(6, w, w[, C])``."""
    if cube_format == "list":
        if not isinstance(cubemap, (list, tuple)) or len(cubemap) != 6:
            raise ValueError("cubemap must be a list of 6 faces for cube_format='list'")
        faces = [jnp.asarray(f) for f in cubemap]
    elif cube_format == "dict":
        if not isinstance(cubemap, dict) or set(cubemap) != set(FACE_KEYS):
            raise ValueError(f"cubemap must be a dict with keys {list(FACE_KEYS)} for cube_format='dict'")
        faces = [jnp.asarray(cubemap[k]) for k in FACE_KEYS]
    elif cube_format in ("horizon", "dice"):
        _layout_face_w(cubemap, cube_format)
        return _faces_of_layout(jnp.asarray(cubemap), cube_format)  # one dispatch (six slices and a stack were seven)
    else:
        _check_cube_format(cube_format)
    shapes = {f.shape for f in faces}
    if len(shapes) != 1:
        raise ValueError(f"all faces must have the same shape, got {sorted(shapes)}")
    faces = jnp.stack(faces)
    if faces.shape[1] != faces.shape[2]:
        raise ValueError(f"cube faces must be square, got {faces.shape[1:3]}")
    return faces


def e2c(erp, face_w: int = 256, *, mode: str = "bilinear", cube_format: str = "dice", convention: FovConvention = "centers"):
    """ERP panorama to cubemap (py360convert's ``e2c``): `panogeo.gaze` of `face_cameras`.

    Args:
      erp: ``(H, W)`` or ``(H, W, C)``, ``W == 2 H``.
      face_w: face size in pixels.
      mode: ``"bilinear"`` or ``"nearest"``.
      cube_format: ``"dice"``, ``"horizon"``, ``"list"`` or ``"dict"``.
      convention: FoV convention of the 90-degree faces.

    Returns:
      The cubemap in ``cube_format`` (``jax.Array``, or a list / dict of them) of ``erp.dtype``,
      the same eagerly and under jit/vmap/grad. To convert many panoramas of one size, keep the
      faces' sampler: ``faces_to_format(ViewSampler(face_cameras(face_w), erp.shape[:2])(erp))``.
    """
    V.check_positive_int("face_w", face_w)
    V.check_erp_image("erp", erp)
    V.check_mode(mode)
    V.check_dtype_for_mode("erp", erp.dtype, mode)
    _check_cube_format(cube_format)
    return faces_to_format(gaze(erp, face_cameras(face_w, convention=convention), mode=mode), cube_format=cube_format)


def _face_geometry(face_w: int, convention: str, dtype):
    """The six face rotations ``(6, 3, 3)``, the face focal length and the face centre coordinate."""
    rots = rotation_from_ypr(*np.deg2rad(np.array(FACE_YAW_PITCH_DEG, np.float64)).T, 0.0).astype(dtype)
    return rots, float(focal_from_fov(np.pi / 2, face_w, convention=convention)), axis_center(face_w)


def _by_face(face: Array, values) -> Array:
    """``values[face]`` per pixel for six per-face arrays or constants: selects, so the lookup stays one elementwise loop."""
    out = values[5]
    for k in range(4, -1, -1):
        out = jnp.where(face == k, values[k], out)
    return out


def _face_axes() -> list[list[tuple[int, int]]]:
    """``(i, s)`` for every face ``k`` and camera axis ``j``: the face's ``R^T d`` has ``s d[i]`` as its coordinate ``j``.

    The faces are quarter turns, so their rotations (`_face_geometry`) are signed permutations up to
    the rounding of ``cos(90 deg)`` (6e-17), which this drops: a camera coordinate is a world one.
    """
    rots = np.rint(rotation_from_ypr(*np.deg2rad(np.array(FACE_YAW_PITCH_DEG, np.float64)).T, 0.0)).astype(int)
    return [[(int(np.flatnonzero(rots[k, :, j])[0]), int(rots[k, :, j].sum())) for j in range(3)] for k in range(6)]


def _face_lookup(d, face_w: int, convention: str):
    """Face index and continuous pixel coordinates ``(x, y)`` of directions ``d`` (three arrays ``x, y, z``).

    Elementwise (no ``(..., 6, 3)`` array): XLA computes every ERP pixel's lookup in one loop.
    """
    _, f, center = _face_geometry(face_w, convention, np.float64)
    # Camera-frame coordinates in every face (``R^T d``, `world_to_camera`: signed world coordinates,
    # `_face_axes`); the face is where the optical axis is closest (the first of equals, as argmax).
    cam = [[d[i] if sign > 0 else -d[i] for i, sign in axes] for axes in _face_axes()]
    face, best = jnp.zeros(jnp.shape(cam[0][2]), jnp.int32), cam[0][2]
    for k in range(1, 6):
        better = cam[k][2] > best
        face, best = jnp.where(better, k, face), jnp.where(better, cam[k][2], best)
    c = [_by_face(face, [cam[k][j] for k in range(6)]) for j in range(3)]
    x, y, _ = project_xyz(*c, f, f, center, center)
    return face, x, y


def _texel(face_i, col, row, fw: int, convention: str):
    """Flat index ``(face * w + row) * w + col`` of the stacked faces' texel that tap ``(col, row)`` of face ``face_i`` reads.

    A tap off the face's edge is re-aimed through the cube at its neighbour face (its nearest texel).
    """
    rots, f, center = _face_geometry(fw, convention, np.float64)
    off = (col < 0) | (col > fw - 1) | (row < 0) | (row > fw - 1)
    tx, ty = unproject(col, row, f, f, center, center)
    dt = tx.dtype
    # ``R_face @ (tx, ty, 1)``, the products of `camera_to_world`, with the face's rotation by selects.
    r = [[_by_face(face_i, [rots[k, i, j].astype(dt) for k in range(6)]) for j in range(3)] for i in range(3)]
    ray = tuple(r[i][0] * tx + r[i][1] * ty + r[i][2] for i in range(3))
    f2, x2, y2 = _face_lookup(ray, fw, convention)
    face_i = jnp.where(off, f2, face_i)
    col = jnp.where(off, jnp.clip(jnp.round(x2), 0, fw - 1), col)
    row = jnp.where(off, jnp.clip(jnp.round(y2), 0, fw - 1), row)
    return (face_i * fw + row.astype(jnp.int32)) * fw + col.astype(jnp.int32)


def _c2e_taps(face_w: int, erp_hw, mode: str, convention: str):
    """Where `c2e` reads the stacked faces (flat ``(6 * w * w, ...)``): ``(indices, weights)`` per ERP pixel, as `erp_taps`."""
    face, x, y = _face_coords_of_rows(0, erp_hw[0], face_w, erp_hw, convention)
    if mode == "nearest":
        return (_texel(face, jnp.round(x), jnp.round(y), face_w, convention),), ()
    x0, y0 = jnp.floor(x), jnp.floor(y)
    return tuple(_texel(face, x0 + dc, y0 + dr, face_w, convention) for dr, dc in ((0, 0), (0, 1), (1, 0), (1, 1))), (x - x0, y - y0)


def _padded_faces(flat: Array, fw: int, convention: str, layout: str = "faces") -> Array:
    """The stacked faces with a border of one texel, ``(6 (w + 2), w + 2[, C])``: each border texel is what `_texel` reads there.

    ``flat`` is the cubemap's pixels, flat ``(L[, C])``, laid out as ``layout`` (`_layout_index`:
    the stacked faces ``(6 w w[, C])``, or a dice or horizon read in place: one gather, no stacking copy). The border's ``24 (w + 1)`` texels are re-aimed through the
    cube (`_texel`, the same arithmetic as for a tap off the edge); the rest is the faces themselves.
    Bilinear taps then read a 2x2 block of one padded face, one index per pixel (`blend_padded`).
    """
    n = fw + 2
    rr, cc = np.meshgrid(np.arange(-1, fw + 1), np.arange(-1, fw + 1), indexing="ij")
    border = ((rr < 0) | (rr > fw - 1) | (cc < 0) | (cc > fw - 1)).reshape(-1)
    inside = (np.arange(6)[:, None, None] * fw + np.clip(rr, 0, fw - 1)) * fw + np.clip(cc, 0, fw - 1)
    where = np.flatnonzero(np.tile(border, 6))
    dt = jnp.result_type(float)
    faces_of = jnp.asarray(np.repeat(np.arange(6), border.sum()), jnp.int32)
    edge = _texel(faces_of, jnp.asarray(np.tile(cc.reshape(-1)[border], 6), dt), jnp.asarray(np.tile(rr.reshape(-1)[border], 6), dt), fw, convention)
    index = jnp.asarray(_layout_index(inside.reshape(-1), fw, layout).astype(np.int32)).at[where].set(_layout_index(edge, fw, layout), unique_indices=True)
    return flat[index.astype(jnp.uint32)].reshape((6 * n, n) + flat.shape[1:])


C2E_BLOCK_PIXELS = 1 << 17
"""ERP pixels per loop step of `c2e` at most (whole rows): the temporaries of one step."""


def _face_coords_of_rows(first_row, rows: int, face_w: int, erp_hw, convention: str):
    """Face index and continuous face pixel coordinates ``(x, y)`` of the pixel centres of ``rows`` ERP rows from ``first_row``, each ``(rows, W)`` (the grid of `erp_grid_lonlat`)."""
    h, w = erp_hw
    lon = u_to_lon(jnp.arange(w, dtype=jnp.float32), w)[None, :]
    lat = v_to_lat((first_row + jnp.arange(rows, dtype=jnp.int32)).astype(jnp.float32), h)[:, None]
    # `lonlat_to_vec` with its sines and cosines per row and per column, not per pixel
    c = jnp.cos(lat)
    d = jnp.broadcast_arrays(c * jnp.sin(lon), jnp.sin(lat), c * jnp.cos(lon))
    return _face_lookup(d, face_w, convention)


@partial(jax.jit, static_argnames=("erp_hw", "mode", "convention", "layout"))
def _c2e(cubemap: Array, erp_hw, mode: str, convention: str, layout: str = "faces") -> Array:
    """Every ERP pixel in one kernel, eager and under jit/vmap/grad alike.

    ``cubemap`` is the stacked faces ``(6, w, w[, C])`` (``layout="faces"``), or a dice or horizon
    cubemap, read in place. The faces are padded by a texel re-aimed through the cube (`_padded_faces`; uint8 colour as one
    32-bit word per texel, `panogeo.sampling.to_words`), so each pixel looks its face up once and
    reads one 2x2 block: the taps of `_c2e_taps`, without re-aiming every tap. Blocks of whole rows
    go through `panogeo._loops.map_then_sample`: each block's face coordinates are materialised, not
    fused into (and recomputed by) the gathers that read them.
    """
    lead = _pixel_axes(layout)
    fw = cubemap.shape[1] if layout == "faces" else _layout_face_w(cubemap, layout)
    n = fw + 2
    h, w = erp_hw
    channels = cubemap.shape[lead] if cubemap.ndim == lead + 1 else None
    flat = cubemap.reshape((-1,) + cubemap.shape[lead:])
    if takes_words(cubemap[0] if layout == "faces" else cubemap):  # uint8 colour faces
        flat = to_words(flat)
    padded = _padded_faces(flat, fw, convention, layout)
    rows = largest_divisor(h, C2E_BLOCK_PIXELS // w)  # whole rows per step

    def first(row):
        return _face_coords_of_rows(row, rows, fw, erp_hw, convention)

    def second(coords):
        face, x, y = coords
        if mode == "nearest":
            x0, y0, weights = jnp.round(x), jnp.round(y), ()
        else:
            x0, y0 = jnp.floor(x), jnp.floor(y)
            weights = (x - x0, y - y0)
        index = (face * n + small_int(y0) + 1) * n + small_int(x0) + 1
        return blend_padded(padded, index.astype(jnp.uint32), weights, channels=channels)

    starts = jnp.arange(0, h, rows, dtype=jnp.int32)
    out = map_then_sample(first, second, starts)
    return out.reshape((h, w) + out.shape[3:])


_c2e_map = jax.jit(_c2e_taps, static_argnums=(0, 1, 2, 3))


def _blend_layout_of(src: Array, index: Array, weights, odd, lead: int) -> Array:
    """The kernel of `CubemapSampler`: the ERP pixels of a cubemap in its layout, from a sampler of `_layout_c2e_map`.

    The cubemap is read as rows of its layout, ``(rows, row length[, C])`` (the ``lead`` pixel axes
    flattened inside the kernel: free there, a copy outside), by
    `blend_padded` at each pixel's top-left tap ``index``; then the ``odd``
    pixels, whose taps are not a 2x2 block of the layout (a face's edge), are blended from their own
    four taps and written over. The same arithmetic as `blend_taps` of the
    four taps everywhere, reading one index per pixel instead of four.
    """
    rows = src.reshape((-1, src.shape[lead - 1]) + src.shape[lead:])
    out = blend_padded(rows, index, weights)
    if not weights:
        return out
    pixels, taps, odd_weights = odd
    flat = out.reshape((-1,) + out.shape[2:])
    fixed = blend_taps(rows.reshape((-1,) + rows.shape[2:]), taps, odd_weights)
    return flat.at[pixels].set(fixed, mode="promise_in_bounds", unique_indices=True).reshape(out.shape)


_blend_layout = jax.jit(_blend_layout_of, static_argnames=("lead",))


def c2e(cubemap, erp_hw: tuple[int, int], *, mode: str = "bilinear", cube_format: str = "dice", convention: FovConvention = "centers") -> Array:
    """Cubemap to ERP panorama (py360convert's ``c2e``).

    Bilinear taps that fall off a face read the neighbouring face through
    the cube geometry, so face edges are seamless in either convention.

    Args:
      cubemap: in ``cube_format`` (see module docstring).
      erp_hw: output ``(H, W)``, ``W == 2 H``.
      mode: ``"bilinear"`` or ``"nearest"``.
      cube_format: layout of ``cubemap``.
      convention: FoV convention of the 90-degree faces.

    Returns:
      ``jax.Array`` ``(H, W[, C])`` of the cubemap's dtype, one jitted kernel that computes the
      map and blends, the same eagerly and under jit/vmap/grad. To convert many cubemaps of one
      size, keep the map: `CubemapSampler` gives the same pixels (integer cubemaps to the last bit, float
      ones to rounding: its blend is compiled apart).
    """
    hw = V.check_erp_hw("erp_hw", erp_hw)
    V.check_mode(mode)
    src, layout, _ = _kernel_source(cubemap, cube_format)
    V.check_dtype_for_mode("cubemap", src.dtype, mode)
    return _c2e(src, hw, mode, convention, layout)


@dataclasses.dataclass(frozen=True, eq=False)
class CubemapSampler:
    """`c2e` with its map kept by its owner: a call reads the cubemap in its own layout and blends (one kernel).

    The map (each ERP pixel's top-left tap in the layout, its weights, and the face-edge pixels
    whose taps are not a 2x2 block) is computed once, when the object is made, and freed with it.
    ``CubemapSampler(face_w, erp_hw)(cube)`` equals ``c2e(cube, erp_hw)``: integer cubemaps to the last bit, float
    ones to rounding (the same taps and weights, the blend compiled apart: within 1.5e-6 for values in [0, 1]).

    Attributes:
      face_w: face size of the cubemaps it reads.
      erp_hw: ``(H, W)`` of the panoramas it makes.
      mode: ``"bilinear"`` or ``"nearest"``.
      cube_format: ``"dice"``, ``"horizon"``, ``"list"`` or ``"dict"`` (list and dict are stacked first).
      convention: FoV convention of the faces.
    """

    face_w: int
    erp_hw: tuple[int, int]
    mode: str = "bilinear"
    cube_format: str = "dice"
    convention: FovConvention = "centers"
    _map: tuple = dataclasses.field(default=(), repr=False)

    def __post_init__(self):
        V.check_positive_int("face_w", self.face_w)
        hw = V.check_erp_hw("erp_hw", self.erp_hw)
        V.check_mode(self.mode)
        _check_cube_format(self.cube_format)
        layout = self.cube_format if self.cube_format in ("dice", "horizon") else "faces"
        object.__setattr__(self, "erp_hw", hw)
        object.__setattr__(self, "_map", _layout_c2e_map(int(self.face_w), hw, self.mode, self.convention, layout))

    @property
    def nbytes(self) -> int:
        """Bytes of the kept map."""
        return sum(int(a.nbytes) for a in jax.tree.leaves(self._map))

    def __call__(self, cubemap) -> Array:
        """The panorama ``(H, W[, C])`` (``jax.Array``) of ``cubemap`` in `cube_format`."""
        src, layout, face_w = _kernel_source(cubemap, self.cube_format)
        if face_w != self.face_w:
            raise ValueError(f"cubemap has faces of {face_w} px, this sampler reads {self.face_w}")
        V.check_dtype_for_mode("cubemap", src.dtype, self.mode)
        return _blend_layout(src, *self._map, lead=_pixel_axes(layout))


def _kernel_source(cubemap, cube_format: str) -> tuple[Array, str, int]:
    """What the c2e kernels read of a cubemap in ``cube_format``, its layout (`_layout_index`) and its face size.

    A dice or horizon is read in place (its shape checked; stacking its faces first was a copy), a list
    or dict is stacked (`faces_from_format`).
    """
    if cube_format in ("dice", "horizon"):
        face_w = _layout_face_w(cubemap, cube_format)
        return jnp.asarray(cubemap), cube_format, face_w
    faces = faces_from_format(cubemap, cube_format=cube_format)
    return faces, "faces", faces.shape[1]


def _pixel_axes(layout: str) -> int:
    """Axes before the channels of a cubemap laid out as ``layout``: 3 for stacked faces ``(6, w, w)``, 2 for a dice or horizon."""
    return 3 if layout == "faces" else 2


def _layout_face_w(cubemap, cube_format: str) -> int:
    """Face size of a dice ``(3w, 4w[, C])`` or horizon ``(w, 6w[, C])`` cubemap (ValueError for other shapes)."""
    shape = tuple(getattr(cubemap, "shape", ()))
    if cube_format == "dice":
        if len(shape) not in (2, 3) or shape[0] % 3 or shape[0] == 0 or shape[1] != 4 * (shape[0] // 3):
            raise ValueError(f"a dice cubemap must have shape (3w, 4w[, C]), got {shape}")
        return shape[0] // 3
    if len(shape) not in (2, 3) or shape[0] == 0 or shape[1] != 6 * shape[0]:
        raise ValueError(f"a horizon cubemap must have shape (w, 6w[, C]), got {shape}")
    return shape[0]


def _layout_index(texel, face_w: int, layout: str):
    """Flat index in a cubemap laid out as ``layout`` of the flat texel index ``(face * w + row) * w + col`` of the stacked faces (numpy or jax integers)."""
    if layout == "faces":
        return texel
    xp = np if isinstance(texel, np.ndarray) else jnp
    w = face_w
    face, rest = xp.divmod(texel, w * w)
    row, col = xp.divmod(rest, w)
    if layout == "dice":
        sx, sy = (xp.asarray(np.array(a, np.int32))[face] for a in zip(*DICE_SLOTS, strict=True))
        return (sy * w + row) * (4 * w) + sx * w + col
    if layout == "horizon":
        return row * (6 * w) + face * w + col
    raise ValueError(f"layout must be 'faces', 'dice' or 'horizon', got {layout!r}")


def _layout_c2e_map(face_w: int, erp_hw, mode: str, convention: str, layout: str):
    """`_c2e_taps` with the indices into the cubemap as laid out (``"dice"``, ``"horizon"`` or stacked ``"faces"``): the map of `CubemapSampler`.

    Returns ``(index, weights, odd)`` on the device: ``index`` ``(H, W)`` uint32, each pixel's
    top-left tap (bilinear: its taps are ``index``, ``+ 1``, ``+ L`` and ``+ L + 1`` for the
    layout's row length ``L``, except at the ``odd`` pixels); ``weights`` ``(fu, fv)`` (none for
    nearest); ``odd`` ``(pixels, taps, weights)``: the flat ERP indices of the pixels whose taps
    are not such a block, their four taps and their weights (their ``index`` is 0, any pixel).
    """
    indices, weights = _c2e_map(face_w, erp_hw, mode, convention)
    taps = [_layout_index(np.asarray(i).astype(np.int64), face_w, layout) for i in indices]
    if mode == "nearest":
        return jax.device_put(taps[0].astype(np.uint32)), (), ()
    row = {"dice": 4, "horizon": 6, "faces": 1}[layout] * face_w
    block = (taps[1] == taps[0] + 1) & (taps[2] == taps[0] + row) & (taps[3] == taps[0] + row + 1)
    pixels = np.flatnonzero(~block)
    odd = (pixels.astype(np.int32), tuple(t.ravel()[pixels].astype(np.uint32) for t in taps), tuple(np.asarray(w).ravel()[pixels] for w in weights))
    index = np.where(block, taps[0], 0).astype(np.uint32)
    return jax.device_put(index), weights, jax.device_put(odd)


