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
    padded = sampling.pad_erp(erp)
    assert padded.shape == (H + 2, W + 2, 3) and padded.ctypes.data % 64 == 0
    np.testing.assert_array_equal(padded, np.asarray(sampling.pad_erp(jnp.asarray(erp))))  # numpy and jax agree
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
    want = np.asarray(sampling.sample_erp_uv_jit(jnp.asarray(erp), u, v, mode=mode))
    for source in (erp, jnp.asarray(erp)):  # numpy (bytes) and kept jax panoramas (uint8 colour as words)
        got = np.asarray(sampling.sample_padded_jit(sampling.padded_erp(source), u, v, mode=mode, channels=channels))
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.asarray(pg.remap(erp, u, v, mode=mode)), want)  # the public entry point


@pytest.mark.parametrize("dtype,mode", [(np.float32, "bilinear"), (np.uint8, "bilinear"), (np.int32, "nearest")])
def test_remap_of_a_map_over_several_calls_reads_the_pixels_of_one_computation(dtype, mode):
    """A concrete map of 20.5 chunks runs in three calls (the last padded) and gives the full-size sampler's pixels."""
    erp = (RNG.random((H, W, 3) if dtype != np.int32 else (H, W)) * 200).astype(dtype)
    n = int(20.5 * tiles.CHUNK)
    u, v = (c.reshape(4, -1) for c in _coords(n))  # jax maps on the CPU; 4 rows of 83968 pixels
    want = np.asarray(sampling.sample_erp_uv_jit(jnp.asarray(erp), u, v, mode=mode))
    calls = []
    kernel = sampling.sample_padded_jit
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sampling, "sample_padded_jit", lambda *a, **k: calls.append(a[1].shape) or kernel(*a, **k))
        for map_u, map_v in ((u, v), (np.asarray(u), np.asarray(v)), (np.asarray(u, np.float64), np.asarray(v, np.float64))):
            got = pg.remap(erp, map_u, map_v, mode=mode)
            assert isinstance(got, np.ndarray) and got.shape == want.shape and got.flags.writeable
            np.testing.assert_array_equal(got, want)
    assert calls[:3] == [(8, tiles.CHUNK)] * 3, "the map was not read in calls of fixed size"


@pytest.mark.parametrize("hw", [(H, W), (1, 2), (3, 6)])
def test_kept_uint8_colour_is_padded_to_words_of_four_bytes(hw):
    """A kept (jax) RGB panorama is one uint32 word per pixel, a zero fourth byte; host and jitted pads agree; RGBA keeps its alpha."""
    rgb = RNG.integers(0, 255, hw + (3,)).astype(np.uint8)
    padded = np.asarray(sampling.padded_erp(jnp.asarray(rgb)))
    assert padded.shape == (hw[0] + 2, hw[1] + 2) and padded.dtype == np.uint32
    as_bytes = padded.view(np.uint8).reshape(hw[0] + 2, hw[1] + 2, 4)
    np.testing.assert_array_equal(as_bytes[..., :3], sampling.pad_erp(rgb))
    assert not as_bytes[..., 3].any()
    np.testing.assert_array_equal(sampling.pad_words(rgb), padded)  # the host's pad (its last pixel assembled alone)
    np.testing.assert_array_equal(np.asarray(sampling._pad_words_jit(jnp.asarray(rgb))), padded)  # the accelerators' pad
    assert np.asarray(sampling.padded_erp(rgb)).shape == (hw[0] + 2, hw[1] + 2, 3)  # numpy panoramas are not kept: bytes
    rgba = RNG.integers(0, 255, hw + (4,)).astype(np.uint8)
    words = np.asarray(sampling.padded_erp(jnp.asarray(rgba)))
    np.testing.assert_array_equal(words.view(np.uint8).reshape(hw[0] + 2, hw[1] + 2, 4), sampling.pad_erp(rgba))
    assert not sampling.takes_words(rgb.astype(np.float32)) and not sampling.takes_words(rgb[..., 0])
    with pytest.raises(ValueError, match="uint8 images of 3 or 4 channels"):
        sampling.pad_words(rgb[..., :2])


def test_padded_tap_index_is_the_top_left_tap():
    u, v = _coords()
    index, (fu, fv) = sampling.padded_taps(u, v, (H, W))
    taps, _ = sampling.erp_taps(u, v, (H, W))
    padded_ids = sampling.pad_erp(np.arange(H * W, dtype=np.int64).reshape(H, W)).reshape(-1)
    for offset, tap in zip((0, 1, W + 2, W + 3), taps, strict=True):
        np.testing.assert_array_equal(padded_ids[np.asarray(index).astype(np.int64) + offset], np.asarray(tap))
    np.testing.assert_array_equal(np.asarray(fu), np.asarray(u - jnp.floor(u)))


def test_padded_panorama_is_kept_for_the_same_jax_array_only():
    erp = jnp.asarray(RNG.random((H, W, 3)).astype(np.float32))
    first = sampling.padded_erp(erp)
    assert sampling.padded_erp(erp) is first  # a second view of the same image does not pad again
    other = erp + 0
    assert sampling.padded_erp(other) is not first
    key = id(erp)
    del erp, first
    gc.collect()
    assert key not in sampling._padded  # dropped with its source array
    assert len(sampling._padded) <= sampling._PADDED_KEPT


def test_panoramas_on_an_accelerator_are_padded_by_the_jitted_kernel(monkeypatch):
    erp = jnp.asarray(RNG.integers(0, 255, (H, W, 3)).astype(np.uint8))
    on_host = np.asarray(sampling.padded_erp(erp))
    monkeypatch.setattr(sampling, "_on_cpu", lambda a: False)
    np.testing.assert_array_equal(np.asarray(sampling.padded_erp(erp + 0)), on_host)


def test_to_device_copies_into_an_aligned_buffer_with_the_same_values():
    a = RNG.random((33, 17, 3)).astype(np.float32)[:, 1:]  # not contiguous
    out = sampling.to_device(a)
    np.testing.assert_array_equal(np.asarray(out), a)
    a[...] = 0  # a copy: the source may change afterwards
    assert float(jnp.abs(out).sum()) > 0


def test_pixel_ray_coefficients_are_the_unprojected_rays():
    rot = conventions.rotation_from_ypr(*RNG.uniform(-1, 1, (3, 5)))
    fx, fy, cx, cy = RNG.uniform(100, 900, 5), RNG.uniform(100, 900, 5), RNG.uniform(0, 500, 5), RNG.uniform(0, 500, 5)
    x, y = RNG.uniform(0, 1000, (2, 5))
    k = conventions.pixel_ray_coefficients(rot, fx, fy, cx, cy)
    tx, ty = conventions.unproject(x, y, fx, fy, cx, cy)
    want = conventions.camera_to_world(rot, np.stack([tx, ty, np.ones_like(tx)], -1))
    np.testing.assert_allclose(x[:, None] * k[:, 0] + y[:, None] * k[:, 1] + k[:, 2], want, rtol=1e-12, atol=1e-12)


def test_view_map_kernel_is_one_loop():
    """No intermediate of the per-pixel map goes through memory: u and v (packed) come out of one loop.

    (XLA will not duplicate an expensive op with several users into their fusions; the map is
    written so that each division has one user. Two or more loops here mean it was cut again,
    or u and v were split into a loop each, each recomputing the ray.)
    """
    cam = pg.Camera.from_degrees(7.0, 10.0, 0.0, 90.0, width=256, height=256)
    params = pg.camera.tile_params(cam)
    plan = tiles.plan_chunks(1, (256, 256))
    hlo = views._uv_chunks.lower(params[plan.item][:4], plan.origin[:4], (H, W), tiles.CHUNK, "edges").compile().as_text()
    entry = hlo[hlo.index("ENTRY"):]
    per_pixel = [line for line in entry.splitlines() if re.search(rf"\[4,{tiles.CHUNK}\]\S* fusion\(", line)]
    assert len(per_pixel) == 1 and "c64[" in per_pixel[0], per_pixel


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
        assert isinstance(out, np.ndarray)
        np.testing.assert_array_equal(out, want)


@pytest.mark.parametrize("cube_format", ["horizon", "dice", "list"])
@pytest.mark.parametrize("mode", ["bilinear", "nearest"])
def test_c2e_reading_the_layout_in_place_equals_the_traced_kernel(cube_format, mode):
    faces = RNG.random((6, 12, 12, 3)).astype(np.float32)
    layout = cubemap.faces_to_format(faces, cube_format=cube_format)
    got = pg.c2e(layout, (H, W), mode=mode, cube_format=cube_format)
    assert isinstance(got, np.ndarray)
    np.testing.assert_array_equal(got, np.asarray(cubemap._c2e(jnp.asarray(faces), (H, W), mode, "centers")))
    np.testing.assert_array_equal(pg.c2e(layout, (H, W), mode=mode, cube_format=cube_format), got)  # from the kept map


@pytest.mark.parametrize("bad", [np.zeros((10, 40, 3)), np.zeros((9, 10, 3)), np.zeros(5)])
def test_c2e_rejects_a_cubemap_of_the_wrong_shape(bad):
    fmt = "horizon" if bad.shape[:2] == (10, 40) else "dice"
    with pytest.raises(ValueError, match="cubemap must have shape"):
        pg.c2e(bad, (H, W), cube_format=fmt)


def test_e2c_rejects_an_unknown_layout_before_sampling():
    with pytest.raises(ValueError, match="cube_format must be one of"):
        pg.e2c(np.zeros((H, W, 3), np.uint8), 8, cube_format="cross")


def test_gaze_is_identical_for_numpy_and_jax_panoramas():
    erp = RNG.random((H, W, 3)).astype(np.float32)
    cams = pg.Camera.from_degrees(RNG.uniform(-180, 180, 3), RNG.uniform(-89, 89, 3), 0.0, 100.0, width=70, height=50)
    np.testing.assert_array_equal(pg.gaze(erp, cams), pg.gaze(jax.device_put(erp), cams))


@pytest.mark.parametrize("dtype,channels,mode", [(np.uint8, 3, "bilinear"), (np.float32, 3, "bilinear"), (np.int32, None, "nearest")])
def test_kept_view_samplers_give_the_pixels_of_a_fresh_and_of_a_traced_gaze(dtype, channels, mode, monkeypatch):
    """The first call samples fresh, the second keeps the taps, the third only blends: identical pixels, and the traced path's."""
    monkeypatch.setattr(views, "_kept_taps", views.KeptLRU(views.KEPT_VIEW_PIXELS))
    monkeypatch.setattr(views, "_seen_once", views.KeptLRU(64))
    shape = (H, W) if channels is None else (H, W, channels)
    erp = (RNG.random(shape) * 200).astype(dtype)
    cam = pg.Camera.from_degrees([170.0, -60.0], [85.0, -20.0], [5.0, 0.0], 100.0, width=37, height=23)  # the seam and a pole
    want = np.asarray(jax.jit(lambda e, c: pg.gaze(e, c, mode=mode))(jnp.asarray(erp), cam))
    calls, outs = [], []
    for k in range(3):
        monkeypatch.setattr(views, "blend_padded_jit", lambda *a, k=k, **kw: calls.append(k) or sampling.blend_padded_jit(*a, **kw))
        outs.append(pg.gaze(erp, cam, mode=mode))
    assert calls.count(0) == 0 and calls.count(1) == calls.count(2) > 0  # fresh kernels, then the kept taps blended
    np.testing.assert_array_equal(outs[1], outs[0])
    np.testing.assert_array_equal(outs[2], outs[0])
    np.testing.assert_array_equal(pg.gaze(jnp.asarray(erp), cam, mode=mode), outs[0])  # kept taps on a kept jax panorama (words for uint8 RGB)
    # The traced path is another XLA program: its float rounding may differ in the last bit (see test_tiling).
    np.testing.assert_allclose(outs[0].astype(float), want.astype(float), rtol=1e-3, atol=1.0 if dtype == np.uint8 else 1e-3)
    assert len(views._kept_taps) == 1
    np.testing.assert_array_equal(pg.gaze(erp, pg.Camera.from_degrees(170.0, 85.0, 5.0, 100.0, width=37, height=23), mode=mode), outs[0][0])


def test_kept_view_samplers_are_bounded_and_can_be_turned_off(monkeypatch):
    monkeypatch.setattr(views, "_kept_taps", views.KeptLRU(views.KEPT_VIEW_PIXELS))
    monkeypatch.setattr(views, "_seen_once", views.KeptLRU(64))
    monkeypatch.setattr(views, "KEPT_VIEW_PIXELS", 3 * 64 * 64)
    erp = RNG.integers(0, 255, (H, W, 3)).astype(np.uint8)
    cams = [pg.Camera.from_degrees(10.0 * k, 0.0, 0.0, 90.0, width=64, height=64) for k in range(5)]
    for cam in cams:
        pg.gaze(erp, cam), pg.gaze(erp, cam)
    assert len(views._kept_taps) == 3 and views._kept_taps._used == 3 * 64 * 64

    def reads_kept_taps(cam):
        """The call blends taps it did not compute."""
        calls = []
        monkeypatch.setattr(views, "blend_padded_jit", lambda *a, **kw: calls.append("blend") or sampling.blend_padded_jit(*a, **kw))
        monkeypatch.setattr(views, "packed_taps_jit", lambda *a, **kw: calls.append("taps") or sampling.packed_taps_jit(*a, **kw))
        pg.gaze(erp, cam)
        monkeypatch.setattr(views, "blend_padded_jit", sampling.blend_padded_jit)
        monkeypatch.setattr(views, "packed_taps_jit", sampling.packed_taps_jit)
        return "blend" in calls and "taps" not in calls

    assert reads_kept_taps(cams[4]) and reads_kept_taps(cams[2])
    assert not reads_kept_taps(cams[0])  # the least recently used were dropped (this call keeps it again)
    big = pg.Camera.from_degrees(0.0, 0.0, 0.0, 90.0, width=200, height=200)  # above the whole budget: never kept
    pg.gaze(erp, big), pg.gaze(erp, big)
    assert len(views._kept_taps) == 3 and not reads_kept_taps(big)
    monkeypatch.setattr(views, "KEPT_VIEW_PIXELS", 0)
    assert not reads_kept_taps(cams[4]) and len(views._kept_taps) == 0


def test_kept_lru_drops_the_least_recently_used():
    from panogeo._kept import KeptLRU

    lru = KeptLRU(10)
    lru.put("a", 1, 4), lru.put("b", 2, 4)
    assert lru.get("a") == 1  # "a" is now the most recent
    lru.put("c", 3, 4)
    assert lru.get("b") is None and lru.get("a") == 1 and lru.get("c") == 3
    lru.put("d", 4, 11)  # larger than the budget: not kept, nothing dropped
    assert lru.get("d") is None and len(lru) == 2
    lru.set_budget(4)
    assert len(lru) == 1 and lru.get("c") == 3


def test_word_blend_rounds_like_cast_back_at_ties_and_the_extremes():
    """The words' rounding (a float add, then the low byte) is jnp.round's: half to even, 255 stays 255."""
    cols = np.arange(W) % 4  # columns 0 1 2 3 0 1 ...: midpoints 0.5, 1.5, 2.5 and 1.5 (between 3 and 0)
    erp = np.stack([np.broadcast_to(cols, (H, W)), np.full((H, W), 255), np.zeros((H, W))], -1).astype(np.uint8)
    u = jnp.asarray(np.arange(W - 1) + 0.5, jnp.float32)
    v = jnp.full_like(u, H / 2)
    got = np.asarray(pg.remap(jnp.asarray(erp), u, v))  # a jax panorama: kept as words
    want = np.asarray(sampling.sample_erp_uv_jit(jnp.asarray(erp), u, v))
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got[:4, 0], [0, 2, 2, 2])  # 0.5 -> 0, 1.5 -> 2, 2.5 -> 2, 1.5 -> 2
    assert (got[:, 1] == 255).all() and (got[:, 2] == 0).all()
