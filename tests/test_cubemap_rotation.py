import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import panogeo as pg
from tests.conftest import fixture_file

Image = pytest.importorskip("PIL.Image")


def _load(path, mode="RGB"):
    return np.asarray(Image.open(path).convert(mode))


def test_e2c_matches_py360convert_goldens(fixtures_dir):
    erp = _load(fixture_file(fixtures_dir, "py360convert_demo_equirec.png"))
    dice = _load(fixture_file(fixtures_dir, "py360convert_demo_cube.png"))
    horizon = _load(fixture_file(fixtures_dir, "py360convert_demo_horizon.png"))
    ours_dice = np.asarray(pg.e2c(erp, 256, cube_format="dice"))
    ours_h = np.asarray(pg.e2c(erp, 256, cube_format="horizon"))
    assert ours_dice.dtype == np.uint8
    assert np.abs(ours_dice.astype(float) - dice).mean() < 1.2
    assert np.abs(ours_h.astype(float) - horizon).mean() < 1.2


def test_c2e_matches_py360convert_golden(fixtures_dir):
    erp = _load(fixture_file(fixtures_dir, "py360convert_demo_equirec.png"))
    dice = _load(fixture_file(fixtures_dir, "py360convert_demo_cube.png"))
    ours = np.asarray(pg.c2e(dice, erp.shape[:2], cube_format="dice"))
    assert np.abs(ours.astype(float) - erp).mean() < 1.2


def test_c2e_rgba_dice_and_pytorch360convert_fixture(fixtures_dir):
    rgba = _load(fixture_file(fixtures_dir, "py360convert_cube_dice.png"), "RGBA")
    out = np.asarray(pg.c2e(rgba, (256, 512)))
    assert out.shape == (256, 512, 4) and out.dtype == np.uint8
    erp = _load(fixture_file(fixtures_dir, "pytorch360convert_basic_equirectangular.png"))
    faces = pg.e2c(erp, 512, cube_format="list")
    back = np.asarray(pg.c2e(faces, erp.shape[:2], cube_format="list"))
    assert np.abs(back.astype(float) - erp).mean() < 3.0


@pytest.mark.parametrize("fmt", ["dice", "horizon", "list", "dict"])
def test_cube_formats_round_trip(fmt):
    faces = np.random.default_rng(0).integers(0, 255, (6, 8, 8, 3)).astype(np.uint8)
    cube = pg.faces_to_format(faces, cube_format=fmt)
    np.testing.assert_array_equal(pg.faces_from_format(cube, cube_format=fmt), faces)
    if fmt in ("dice", "horizon"):  # jax faces, eager (a dice built on the host) and traced (one jitted copy), give numpy's layout; the dice's empty slots are zero
        np.testing.assert_array_equal(np.asarray(pg.faces_to_format(jnp.asarray(faces), cube_format=fmt)), cube)
        np.testing.assert_array_equal(np.asarray(jax.jit(lambda f: pg.faces_to_format(f, cube_format=fmt))(jnp.asarray(faces))), cube)
        for k, (sx, sy) in enumerate(pg.cubemap.DICE_SLOTS if fmt == "dice" else ()):
            np.testing.assert_array_equal(cube[sy * 8:(sy + 1) * 8, sx * 8:(sx + 1) * 8], faces[k])
        if fmt == "dice":
            assert cube.sum() == faces.astype(np.int64).sum()
    for each in (faces, faces[..., 0]):  # jax faces both ways (one jitted split or gather), with and without channels
        laid = pg.faces_to_format(jnp.asarray(each), cube_format=fmt)
        for face in laid.values() if fmt == "dict" else laid if fmt == "list" else [laid]:
            assert isinstance(face, jax.Array)
        back = pg.faces_from_format(laid, cube_format=fmt)
        assert isinstance(back, jax.Array)
        np.testing.assert_array_equal(back, each)
    if fmt in ("list", "dict") and jax.default_backend() == "cpu":  # the faces of a jax array are views of its memory, not copies
        stacked = jnp.asarray(faces)
        laid = pg.faces_to_format(stacked, cube_format=fmt)
        parts = list(laid.values()) if fmt == "dict" else laid
        assert [p.unsafe_buffer_pointer() - stacked.unsafe_buffer_pointer() for p in parts] == [k * faces[0].nbytes for k in range(6)]


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="jax's CPU client")
def test_a_dice_built_on_the_host_reaches_jax_without_a_copy():
    """What `cubemap._dice_on_host` relies on: jax takes a 64-byte-aligned host buffer as it is (no page of it copied)."""
    host = pg.cubemap._aligned_zeros((96, 128, 3), np.float32)
    assert host.ctypes.data % 64 == 0 and not host.any()
    assert jax.device_put(host).unsafe_buffer_pointer() == host.ctypes.data


@pytest.mark.parametrize("convention", ["centers", "edges"])
def test_e2c_c2e_round_trip_smooth(convention):
    lon, lat = pg.erp_grid_lonlat((128, 256))
    d = np.asarray(pg.lonlat_to_vec(lon, lat))
    erp = (0.5 + 0.3 * d[..., 0] - 0.2 * d[..., 1] + 0.1 * d[..., 2]).astype(np.float32)
    back = np.asarray(pg.c2e(pg.e2c(erp, 64, cube_format="horizon", convention=convention), (128, 256), cube_format="horizon", convention=convention))
    assert np.abs(back - erp).max() < 0.01


@pytest.mark.parametrize("cube_format", ["dice", "horizon"])
def test_c2e_reads_a_dice_or_horizon_in_place_as_its_faces(cube_format):
    """The kernel gathers a dice or horizon cubemap where it lies (no stacked copy of its faces): the pixels of c2e of
    the faces as a list, to the last bit, for uint8 colour (read as words), float colour and one channel."""
    rng = np.random.default_rng(4)
    for faces in (rng.integers(0, 256, (6, 24, 24, 3)).astype(np.uint8), rng.random((6, 24, 24, 3)).astype(np.float32),
                  rng.random((6, 24, 24)).astype(np.float32)):
        for mode in ("bilinear", "nearest"):
            want = np.asarray(pg.c2e(list(faces), (64, 128), mode=mode, cube_format="list"))
            got = pg.c2e(pg.faces_to_format(faces, cube_format=cube_format), (64, 128), mode=mode, cube_format=cube_format)
            np.testing.assert_array_equal(np.asarray(got), want)
    with pytest.raises(ValueError, match=f"a {cube_format} cubemap must have shape"):
        pg.c2e(np.zeros((10, 10, 3), np.float32), (64, 128), cube_format=cube_format)


def test_cube_bad_arguments():
    with pytest.raises(ValueError, match="dice"):
        pg.faces_from_format(np.zeros((10, 10, 3)), cube_format="dice")
    with pytest.raises(ValueError, match="cube_format"):
        pg.faces_to_format(np.zeros((6, 4, 4)), cube_format="sphere")


def test_rotate_erp_round_trip_and_yaw_is_a_roll():
    rng = np.random.default_rng(2)
    erp = rng.random((64, 128, 3)).astype(np.float32)
    # A yaw of exactly 90 degrees shifts columns by a quarter turn.
    out = np.asarray(pg.rotate_erp(erp, yaw=math.pi / 2, mode="nearest"))
    np.testing.assert_allclose(out, np.roll(erp, -32, axis=1), atol=1e-6)
    lon, lat = pg.erp_grid_lonlat((64, 128))
    smooth = np.asarray(np.cos(lat) * np.sin(lon) + np.sin(lat), np.float32)
    r = pg.rotation_from_ypr(0.4, 0.7, -0.2)
    back = pg.rotate_erp(pg.rotate_erp(smooth, rotation=r), rotation=r.T)
    assert np.abs(np.asarray(back) - smooth).max() < 0.03
    with pytest.raises(ValueError, match="rotation"):
        pg.rotate_erp(smooth, rotation=np.eye(2))


@pytest.mark.parametrize("convention", ["centers", "edges"])
@pytest.mark.parametrize("cube_format", ["dice", "horizon", "list"])
def test_c2e_one_index_sampler_equals_the_four_tap_blend(cube_format, convention):
    """CubemapSampler reads one tap index per pixel and re-blends the face-edge pixels from their own four taps: the
    pixels of a blend of the four taps everywhere (``blend_taps``), to the last bit; c2e (one kernel) to float rounding."""
    import jax

    from panogeo import cubemap, sampling

    rng = np.random.default_rng(3)
    fw, hw = 48, (128, 256)
    layout = "faces" if cube_format == "list" else cube_format
    _, _, odd = cubemap._layout_c2e_map(fw, hw, "bilinear", convention, layout)
    assert (odd[0].shape[0] > 0) == (convention == "edges")  # "edges" faces have taps off their edge: odd pixels to re-blend
    four = jax.jit(lambda flat, taps, weights: sampling.blend_taps(flat, taps, weights))
    for faces in (rng.random((6, fw, fw, 3)).astype(np.float32), rng.integers(0, 256, (6, fw, fw, 3)).astype(np.uint8),
                  rng.random((6, fw, fw)).astype(np.float32)):
        cube = pg.faces_to_format(faces, cube_format=cube_format)
        src = faces if layout == "faces" else cube
        for mode in ("bilinear", "nearest"):
            indices, weights = cubemap._c2e_map(fw, hw, mode, convention)
            taps = tuple(jnp.asarray(cubemap._layout_index(np.asarray(i).astype(np.int64), fw, layout).astype(np.uint32)) for i in indices)
            want = np.asarray(four(jnp.asarray(src).reshape((-1,) + faces.shape[3:]), taps, weights))
            sampler = pg.CubemapSampler(fw, hw, mode=mode, cube_format=cube_format, convention=convention)
            np.testing.assert_array_equal(sampler(cube), want)
            traced = np.asarray(pg.c2e(cube, hw, mode=mode, cube_format=cube_format, convention=convention))
            # The map fused into the blend may round a texel coordinate an ulp apart (4e-6 px at 48 px), times
            # the contrast of a noise image between neighbouring texels.
            diff = np.abs(want.astype(np.float64) - traced)
            if faces.dtype == np.uint8:  # ... and a blend on a rounding boundary one grey level apart
                assert diff.max() <= 1 and (diff > 0).mean() <= 1e-3
            else:
                assert diff.max() <= 2e-5
