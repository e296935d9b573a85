"""Image decoding in every mode Pillow and OpenCV write: right values, or a clear refusal naming the file."""

import cv2
import numpy as np
import pytest
from PIL import Image

from pap_agent.imaging import PanoramaSource, load_panorama
from panogeo.io import image_info, read_image

RNG = np.random.default_rng(0)


def _u16(shape):
    return RNG.integers(0, 65536, shape, dtype=np.uint16)


def _as8(v):
    return np.rint(v.astype(np.float64) / 257).astype(np.uint8)


def test_sixteen_bit_grey_png_is_scaled_not_clipped(tmp_path):
    a = _u16((64, 128))
    Image.fromarray(a).save(tmp_path / "g16.png")
    with Image.open(tmp_path / "g16.png") as im:
        assert im.mode == "I;16"
    rgb = read_image(tmp_path / "g16.png", "RGB")
    assert rgb.dtype == np.uint8 and np.abs(rgb[..., 0].astype(int) - _as8(a)).max() <= 1 and (rgb[..., 0] == rgb[..., 2]).all()
    assert np.abs(read_image(tmp_path / "g16.png", "L").astype(int) - _as8(a)).max() <= 1
    assert 0.3 < rgb.mean() / 255 < 0.7  # not all white


@pytest.mark.parametrize("ext", ["tif", "pgm"])
def test_sixteen_bit_grey_tiff_and_pgm(tmp_path, ext):
    a = _u16((32, 64))
    cv2.imwrite(str(tmp_path / f"g.{ext}"), a)
    assert np.abs(read_image(tmp_path / f"g.{ext}", "L").astype(int) - _as8(a)).max() <= 1


@pytest.mark.parametrize("ext", ["png", "tif"])
def test_sixteen_bit_colour(tmp_path, ext):
    a = _u16((32, 64, 3))
    cv2.imwrite(str(tmp_path / f"c.{ext}"), a)  # OpenCV writes BGR
    assert np.abs(read_image(tmp_path / f"c.{ext}", "RGB").astype(int) - _as8(a[..., ::-1])).max() <= 1


def test_palette_alpha_and_bilevel(tmp_path):
    pal = Image.new("P", (64, 32))
    pal.putpalette([0, 0, 0, 200, 10, 30, 20, 200, 40] + [0] * (253 * 3))
    idx = RNG.integers(0, 3, (32, 64), dtype=np.uint8)
    pal.putdata(idx.ravel().tolist())
    pal.info["transparency"] = 0
    pal.save(tmp_path / "p.png", transparency=0)
    colours = np.array([[0, 0, 0], [200, 10, 30], [20, 200, 40]], np.uint8)
    assert (read_image(tmp_path / "p.png", "RGB") == colours[idx]).all()
    rgba = np.concatenate([RNG.integers(0, 256, (32, 64, 3), dtype=np.uint8), np.zeros((32, 64, 1), np.uint8)], -1)
    Image.fromarray(rgba, "RGBA").save(tmp_path / "a.png")
    assert (read_image(tmp_path / "a.png", "RGB") == rgba[..., :3]).all()  # alpha dropped, colour kept
    grey_alpha = np.stack([idx * 100, np.full_like(idx, 7)], -1)
    Image.fromarray(grey_alpha, "LA").save(tmp_path / "la.png")
    assert (read_image(tmp_path / "la.png", "L") == idx * 100).all()
    Image.fromarray(idx > 0).convert("1").save(tmp_path / "b.png")
    assert set(np.unique(read_image(tmp_path / "b.png", "L"))) <= {0, 255} and ((read_image(tmp_path / "b.png", "L") > 127) == (idx > 0)).all()


def test_float_images_in_unit_range_or_refused(tmp_path):
    f = RNG.random((32, 64)).astype(np.float32)
    cv2.imwrite(str(tmp_path / "f.tif"), f)
    with Image.open(tmp_path / "f.tif") as im:
        assert im.mode == "F"
    assert np.abs(read_image(tmp_path / "f.tif", "L").astype(int) - np.rint(f * 255)).max() <= 1
    cv2.imwrite(str(tmp_path / "big.tif"), f * 1000)
    with pytest.raises(ValueError, match=r"big\.tif: float values outside \[0, 1\]"):
        read_image(tmp_path / "big.tif")


def test_cmyk_and_grey_jpeg_decode_alike_on_both_paths(tmp_path):
    rgb = np.zeros((128, 256, 3), np.uint8)
    rgb[:, :128] = (200, 40, 40)
    rgb[:, 128:] = (40, 60, 210)
    Image.fromarray(rgb).convert("CMYK").save(tmp_path / "cmyk.jpg", quality=95)
    assert image_info(tmp_path / "cmyk.jpg").mode == "CMYK"
    slow = read_image(tmp_path / "cmyk.jpg", "RGB").astype(int)
    fast = PanoramaSource(tmp_path / "cmyk.jpg").full().astype(int)  # the DCT-scaled JPEG path
    assert np.abs(slow - rgb).mean() < 4 and np.abs(fast - slow).max() <= 2
    Image.fromarray(rgb[..., 0]).save(tmp_path / "grey.jpg", quality=95)
    g = PanoramaSource(tmp_path / "grey.jpg").at_width(128)
    assert g.shape == (64, 128, 3) and (g[..., 0] == g[..., 1]).all() and np.abs(g[..., 0].astype(int) - rgb[::2, ::2, 0]).mean() < 4


def test_exif_orientation_is_applied(tmp_path):
    portrait = np.zeros((256, 128, 3), np.uint8)  # stored 1:2, shown 2:1 after the 90-degree rotation
    portrait[:20] = 255
    im = Image.fromarray(portrait)
    exif = im.getexif()
    exif[0x0112] = 6  # rotate 90 degrees clockwise to display
    im.save(tmp_path / "rot.jpg", exif=exif, quality=95)
    info = image_info(tmp_path / "rot.jpg")
    assert (info.width, info.height, info.exif_rotated) == (256, 128, True)
    src = PanoramaSource(tmp_path / "rot.jpg")
    full = src.full()
    assert full.shape == (128, 256, 3) and full[:, -20:].mean() > 200 and full[:, :-30].mean() < 30


def test_truncated_and_garbage_files_are_refused_with_the_path(tmp_path):
    Image.fromarray(RNG.integers(0, 256, (64, 128, 3), dtype=np.uint8)).save(tmp_path / "a.jpg", quality=90)
    data = (tmp_path / "a.jpg").read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])
    src = PanoramaSource(tmp_path / "cut.jpg")  # the header is intact
    with pytest.raises(ValueError, match=r"cannot read image .*cut\.jpg"):
        src.check()
    with pytest.raises(ValueError, match=r"cannot read image .*cut\.jpg"):
        read_image(tmp_path / "cut.jpg")
    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(ValueError, match=r"cannot read image .*junk\.png"):
        PanoramaSource(tmp_path / "junk.png")


def test_arrays_of_other_dtypes():
    a16 = _u16((16, 32, 3))
    assert np.abs(load_panorama(a16).astype(int) - _as8(a16)).max() <= 1
    assert (load_panorama(np.full((16, 32), 0.5)) == 128).all()
    assert (load_panorama(np.ones((16, 32, 1), bool)) == 255).all()
    with pytest.raises(ValueError, match="0..255"):
        load_panorama(np.full((16, 32, 3), 300, np.int32))
