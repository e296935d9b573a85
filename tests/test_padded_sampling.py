"""The padded-panorama sampler and the view map kernel: the same pixels as the unpadded sampler, cheaper kernels."""

import gc
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import panogeo as pg
from panogeo import conventions, cubemap, sampling, tiles, views

RNG = np.random.default_rng(11)
SAMPLE_ERP_UV = jax.jit(sampling.sample_erp_uv, static_argnames=("mode",))
"""The unpadded sampler, jitted as every kernel is (op by op, XLA rounds some blends differently)."""
H, W = 40, 80


def _coords(n=4000):
    """ERP coordinates over the whole range, the seam, the poles and the exact edges included."""
    u = RNG.uniform(-0.5, W - 0.5, n)
    v = RNG.uniform(-0.5, H - 0.5, n)
    edges = np.array([-0.5, -0.25, 0.0, W - 1.0, W - 0.75, W - 0.5])
    u[: len(edges)], v[: len(edges)] = edges, np.array([-0.5, -0.3, 0.0, H - 1.0, H - 0.7, H - 0.5])
    u[len(edges) : 2 * len(edges)], v[len(edges) : 2 * len(edges)] = edges, -0.5
    return jnp.asarray(u, jnp.float32), jnp.asarray(v, jnp.float32)


def test_pad_erp_holds_the_seam_and_the_pixels_past_the_poles():
    erp = RNG.integers(0, 255, (H, W, 3)).astype(np.uint8)
    padded = np.asarray(sampling.pad_erp(erp))
    assert padded.shape == (H + 2, W + 2, 3)
    flat = erp.reshape(-1, 3)
    for r in range(-1, H + 1):
        for c in (-1, 0, 1, W // 2, W - 1, W):
            want = flat[int(sampling._erp_flat_index(jnp.int32(r), jnp.int32(c), H, W))]
            np.testing.assert_array_equal(padded[r + 1, c + 1], want, err_msg=f"padded pixel ({r}, {c})")


@pytest.mark.parametrize(
    "dtype,channels,mode",
    [(np.float32, 3, "bilinear"), (np.float32, None, "bilinear"), (np.uint8, 3, "bilinear"), (np.uint8, None, "bilinear"),
     (np.int32, None, "nearest"), (np.uint8, 3, "nearest"), (np.float32, 4, "nearest"), (np.uint8, 4, "bilinear"),
     (np.uint8, 4, "nearest"), (np.uint8, 2, "bilinear")],
)
def test_sample_padded_reads_exactly_the_pixels_of_the_unpadded_sampler(dtype, channels, mode):
    shape = (H, W) if channels is None else (H, W, channels)
    erp = (RNG.random(shape) * 200).astype(dtype)
    u, v = _coords()
    want = np.asarray(SAMPLE_ERP_UV(jnp.asarray(erp), u, v, mode=mode))
    got = np.asarray(jax.jit(sampling.sample_padded, static_argnames=("mode", "channels"))(sampling.pad_for_sampling(jnp.asarray(erp)), u, v, mode=mode, channels=channels))
    np.testing.assert_array_equal(got, want)  # uint8 colour as words, the rest as bytes
    np.testing.assert_array_equal(np.asarray(pg.remap(erp, u, v, mode=mode)), want)  # the public entry point


@pytest.mark.parametrize("hw", [(H, W), (1, 2), (3, 6)])
def test_kept_uint8_colour_is_padded_to_words_of_four_bytes(hw):
    """A uint8 RGB panorama is padded as one uint32 word per pixel, a zero fourth byte; RGBA keeps its alpha."""
    rgb = RNG.integers(0, 255, hw + (3,)).astype(np.uint8)
    padded = np.asarray(sampling.pad_for_sampling(jnp.asarray(rgb)))
    assert padded.shape == (hw[0] + 2, hw[1] + 2) and padded.dtype == np.uint32
    as_bytes = padded.view(np.uint8).reshape(hw[0] + 2, hw[1] + 2, 4)
    np.testing.assert_array_equal(as_bytes[..., :3], np.asarray(sampling.pad_erp(rgb)))
    assert not as_bytes[..., 3].any()
    rgba = RNG.integers(0, 255, hw + (4,)).astype(np.uint8)
    words = np.asarray(sampling.pad_for_sampling(jnp.asarray(rgba)))
    np.testing.assert_array_equal(words.view(np.uint8).reshape(hw[0] + 2, hw[1] + 2, 4), np.asarray(sampling.pad_erp(rgba)))
    assert not sampling.takes_words(rgb.astype(np.float32)) and not sampling.takes_words(rgb[..., 0])
    with pytest.raises(ValueError, match="uint8 images of 3 or 4 channels"):
        sampling.pad_words(rgb[..., :2])


def test_padded_tap_index_is_the_top_left_tap():
    u, v = _coords()
    index, (fu, fv) = sampling.padded_taps(u, v, (H, W))
    taps, _ = sampling.erp_taps(u, v, (H, W))
    padded_ids = np.asarray(sampling.pad_erp(np.arange(H * W, dtype=np.int32).reshape(H, W))).reshape(-1)
    for offset, tap in zip((0, 1, W + 2, W + 3), taps, strict=True):
        np.testing.assert_array_equal(padded_ids[np.asarray(index).astype(np.int64) + offset], np.asarray(tap))
    np.testing.assert_array_equal(np.asarray(fu), np.asarray(u - jnp.floor(u)))


def test_pixel_ray_coefficients_are_the_unprojected_rays():
    rot = conventions.rotation_from_ypr(*RNG.uniform(-1, 1, (3, 5)))
    fx, fy, cx, cy = RNG.uniform(100, 900, 5), RNG.uniform(100, 900, 5), RNG.uniform(0, 500, 5), RNG.uniform(0, 500, 5)
    x, y = RNG.uniform(0, 1000, (2, 5))
    k = conventions.pixel_ray_coefficients(rot, fx, fy, cx, cy)
    tx, ty = conventions.unproject(x, y, fx, fy, cx, cy)
    want = conventions.camera_to_world(rot, np.stack([tx, ty, np.ones_like(tx)], -1))
    np.testing.assert_allclose(x[:, None] * k[:, 0] + y[:, None] * k[:, 1] + k[:, 2], want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("size", [256, 1024], ids=["one-call", "several-calls"])
def test_view_kernel_materialises_the_map_once_per_call(size):
    """Each loop step computes its map in fusions of its own and samples it inside a conditional (`panogeo._loops.map_then_sample`).

    The map reaches the sampling as the conditional's operand, materialised: not fused into (and
    recomputed by) every tap's gather, nor the sampling into the loop's in-place update of the result.
    """
    cam = pg.Camera.from_degrees(7.0, 10.0, 0.0, 90.0, width=size, height=size)
    plan = tiles.plan_runs(1, (size, size))
    params = views._params(cam).astype(np.float32)
    params = np.concatenate([params, np.repeat(params, plan.views - 1, 0)])
    erp = jnp.zeros((H, W, 3), jnp.uint8)
    hlo = views._view_runs.lower(erp, params, plan.starts, jnp.int32(size), jnp.int32(size), run=plan.run, erp_hw=(H, W), convention="edges",
                                 out=("pixels", "bilinear", 3)).compile().as_text()
    assert "while" in hlo  # one loop over the calls, whatever their number
    operands = {m.group(1): m.group(2) for m in re.finditer(r"%(\S+) = (\([^)]*\)) tuple\(", hlo)}
    conds = re.findall(r"conditional\(%\S+, %([^,]+),", hlo)
    assert conds, "the sampling runs inside a conditional"
    map_shape = rf"(f32|c64)\[{tiles.RUNS_PER_CALL},{tiles.CHUNK}\]"
    assert all(re.search(map_shape, operands.get(c, "")) for c in conds), (conds, operands)  # the map is the operand


@pytest.mark.parametrize("cube_format", ["horizon", "dice", "list", "dict"])
def test_e2c_layouts_hold_the_face_views(cube_format):
    erp = RNG.integers(0, 255, (H, W, 3)).astype(np.uint8)
    faces = pg.gaze(erp, pg.face_cameras(16, convention="centers"))
    out = pg.e2c(erp, 16, cube_format=cube_format)
    want = cubemap.faces_to_format(faces, cube_format=cube_format)
    if cube_format in ("list", "dict"):
        for a, b in zip(out.values() if cube_format == "dict" else out, want.values() if cube_format == "dict" else want, strict=True):
            np.testing.assert_array_equal(a, b)
    else:
        assert isinstance(out, jax.Array)
        np.testing.assert_array_equal(out, want)


@pytest.mark.parametrize("cube_format", ["horizon", "dice", "list"])
@pytest.mark.parametrize("mode", ["bilinear", "nearest"])
def test_cubemap_sampler_reading_the_layout_in_place_equals_c2e(cube_format, mode):
    faces = RNG.random((6, 12, 12, 3)).astype(np.float32)
    layout = cubemap.faces_to_format(faces, cube_format=cube_format)
    got = pg.c2e(layout, (H, W), mode=mode, cube_format=cube_format)
    assert isinstance(got, jax.Array)
    np.testing.assert_array_equal(got, np.asarray(jax.jit(pg.c2e, static_argnames=("erp_hw", "mode", "cube_format"))(
        layout, erp_hw=(H, W), mode=mode, cube_format=cube_format)))
    sampler = pg.CubemapSampler(12, (H, W), mode=mode, cube_format=cube_format)
    # The kept map: the same taps and weights; the blend is compiled apart from c2e's, so floats agree to rounding.
    np.testing.assert_allclose(sampler(layout), got, rtol=0, atol=1e-5 if mode == "bilinear" else 0)
    assert sampler.nbytes > 0


@pytest.mark.parametrize("bad", [np.zeros((10, 40, 3)), np.zeros((9, 10, 3)), np.zeros(5)])
def test_c2e_rejects_a_cubemap_of_the_wrong_shape(bad):
    fmt = "horizon" if bad.shape[:2] == (10, 40) else "dice"
    with pytest.raises(ValueError, match="cubemap must have shape"):
        pg.c2e(bad, (H, W), cube_format=fmt)
    with pytest.raises(ValueError, match="cubemap must have shape"):
        pg.CubemapSampler(8, (H, W), cube_format=fmt)(bad)


def test_e2c_rejects_an_unknown_layout_before_sampling():
    with pytest.raises(ValueError, match="cube_format must be one of"):
        pg.e2c(np.zeros((H, W, 3), np.uint8), 8, cube_format="cross")


def test_gaze_is_identical_for_numpy_and_jax_panoramas():
    erp = RNG.random((H, W, 3)).astype(np.float32)
    cams = pg.Camera.from_degrees(RNG.uniform(-180, 180, 3), RNG.uniform(-89, 89, 3), 0.0, 100.0, width=70, height=50)
    np.testing.assert_array_equal(pg.gaze(erp, cams), pg.gaze(jax.device_put(erp), cams))



@pytest.mark.parametrize("dtype,channels,mode", [(np.float32, 3, "bilinear"), (np.uint8, 3, "bilinear"), (np.uint8, 4, "nearest"),
                                                 (np.float32, None, "bilinear"), (np.int32, None, "nearest")])
def test_view_sampler_gives_the_pixels_of_gaze(dtype, channels, mode):
    shape = (H, W) if channels is None else (H, W, channels)
    erp = (RNG.random(shape) * 200).astype(dtype)
    for w, h in ((70, 50), (150, 120)):  # under a run of pixels (whole rows) and over it (runs over the job)
        cams = pg.Camera.from_degrees(RNG.uniform(-180, 180, 3), RNG.uniform(-89, 89, 3), 0.0, 100.0, width=w, height=h)
        sampler = pg.ViewSampler(cams, (H, W), mode=mode)
        got = sampler(erp)
        assert isinstance(got, jax.Array) and got.shape == (3, h, w) + shape[2:]
        if dtype == np.float32 and mode == "bilinear":  # the same taps; XLA may round a blend of taps read from memory by an ulp
            np.testing.assert_allclose(got, pg.gaze(erp, cams, mode=mode), rtol=1e-6, atol=1e-5)
        else:
            np.testing.assert_array_equal(got, pg.gaze(erp, cams, mode=mode))
        np.testing.assert_array_equal(sampler(erp), got)


def test_view_sampler_rejects_what_it_was_not_made_for():
    cam = pg.Camera.from_degrees(0.0, 0.0, 0.0, 90.0, width=20, height=20)
    sampler = pg.ViewSampler(cam, (H, W))
    with pytest.raises(ValueError, match="made for"):
        sampler(np.zeros((2 * H, 2 * W), np.float32))
    with pytest.raises(ValueError, match="concrete camera"):
        jax.jit(lambda y: pg.ViewSampler(pg.Camera.from_radians(y, 0.0, 0.0, 1.0, width=8, height=8), (H, W)).nbytes)(0.1)


def test_word_blend_rounds_like_cast_back_at_ties_and_the_extremes():
    """The words' rounding (a float add, then the low byte) is jnp.round's: half to even, 255 stays 255."""
    cols = np.arange(W) % 4  # columns 0 1 2 3 0 1 ...: midpoints 0.5, 1.5, 2.5 and 1.5 (between 3 and 0)
    erp = np.stack([np.broadcast_to(cols, (H, W)), np.full((H, W), 255), np.zeros((H, W))], -1).astype(np.uint8)
    u = jnp.asarray(np.arange(W - 1) + 0.5, jnp.float32)
    v = jnp.full_like(u, H / 2)
    got = np.asarray(pg.remap(jnp.asarray(erp), u, v))  # uint8 RGB: read as words
    want = np.asarray(SAMPLE_ERP_UV(jnp.asarray(erp), u, v))
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got[:4, 0], [0, 2, 2, 2])  # 0.5 -> 0, 1.5 -> 2, 2.5 -> 2, 1.5 -> 2
    assert (got[:, 1] == 255).all() and (got[:, 2] == 0).all()


@pytest.mark.parametrize("shape", [(2, 600, 1000), (1031, 1031)], ids=["whole-steps", "padded-steps"])
def test_remap_of_a_map_larger_than_a_step_reads_every_pixel_as_the_unpadded_sampler(shape):
    """`remap` walks maps of more than 2**20 pixels in loop steps: exact steps (2 x 600000) or padded ones (1031 is prime)."""
    erp = RNG.integers(0, 255, (H, W, 3)).astype(np.uint8)
    u = RNG.uniform(-0.5, W - 0.5, shape).astype(np.float32)
    v = RNG.uniform(-0.5, H - 0.5, shape).astype(np.float32)
    got = pg.remap(erp, u, v)
    assert got.shape == shape + (3,)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(SAMPLE_ERP_UV(jnp.asarray(erp), jnp.asarray(u), jnp.asarray(v))))


@pytest.mark.parametrize("cube_format", ["dice", "list"])
def test_cubemap_sampler_refuses_a_cubemap_of_another_face_size(cube_format):
    sampler = pg.CubemapSampler(8, (H, W), cube_format=cube_format)
    other = cubemap.faces_to_format(np.zeros((6, 12, 12, 3), np.float32), cube_format=cube_format)
    with pytest.raises(ValueError, match="cubemap has faces of 12 px, this sampler reads 8"):
        sampler(other)
