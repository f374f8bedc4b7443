"""Portrait / trimap / mask loading: formats, EXIF, sizes and every bad-input path."""

from __future__ import annotations

import io
import resource
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from struct2hair.errors import ImageError, ImageTooLargeError, NoHairError, Struct2HairError
from struct2hair.image_io import load_mask, load_portrait, load_trimap, mask_to_trimap


def _encode(arr: np.ndarray, fmt: str, **kw) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format=fmt, **kw)
    return buf.getvalue()


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _bomb_png(width: int, height: int) -> bytes:
    """A PNG of a few dozen bytes whose header claims ``width`` x ``height`` RGB pixels."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    idat = zlib.compress(b"\x00" * 64)
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr) + _png_chunk(b"IDAT", idat)
            + _png_chunk(b"IEND", b""))


@pytest.fixture(scope="module")
def colour_image() -> np.ndarray:
    img = np.zeros((30, 40, 3), np.uint8)
    img[:, :, 0] = np.arange(40)[None] * 6
    img[:, :, 1] = np.arange(30)[:, None] * 8
    img[:, :, 2] = np.where(np.arange(40)[None] < 20, 40, 220) * np.ones((30, 1), np.uint8)
    return img


@pytest.mark.parametrize("fmt", ["PNG", "WEBP"])
def test_lossless_round_trip_from_bytes_path_and_file(colour_image, fmt, tmp_path):
    data = _encode(colour_image, fmt, **({"lossless": True} if fmt == "WEBP" else {}))
    path = tmp_path / f"p.{fmt.lower()}"
    path.write_bytes(data)
    for source in (data, path, str(path), io.BytesIO(data)):
        out = load_portrait(source)
        assert out.dtype == np.uint8 and out.shape == (30, 40, 3)
        np.testing.assert_array_equal(out, colour_image)


def test_jpeg_grey_and_alpha_become_rgb(colour_image):
    jpeg = load_portrait(_encode(colour_image, "JPEG", quality=95))
    assert jpeg.shape == (30, 40, 3)
    assert np.abs(jpeg.astype(int) - colour_image).mean() < 8

    grey = load_portrait(_encode(colour_image[:, :, 1], "PNG"))
    assert grey.shape == (30, 40, 3)
    np.testing.assert_array_equal(grey[:, :, 0], colour_image[:, :, 1])
    np.testing.assert_array_equal(grey[:, :, 2], colour_image[:, :, 1])

    rgba = np.dstack([colour_image, np.full((30, 40), 7, np.uint8)])
    np.testing.assert_array_equal(load_portrait(_encode(rgba, "PNG")), colour_image)
    np.testing.assert_array_equal(load_portrait(rgba), colour_image)


def test_float_and_grey_arrays():
    out = load_portrait(np.full((5, 6), 0.5))
    assert out.shape == (5, 6, 3) and int(out[0, 0, 0]) == 128
    with pytest.raises(ImageError):
        load_portrait(np.full((5, 6), np.nan))
    with pytest.raises(ImageError):
        load_portrait(np.zeros((5, 6, 2), np.uint8))


def test_exif_orientation_is_honoured(colour_image):
    img = Image.fromarray(colour_image)
    exif = img.getexif()
    exif[0x0112] = 6  # "rotate 90 degrees clockwise to display"
    buf = io.BytesIO()
    img.save(buf, format="JPEG", exif=exif.tobytes(), quality=95)
    out = load_portrait(buf.getvalue())
    assert out.shape == (40, 30, 3)
    expected = np.rot90(colour_image, k=-1)
    assert np.abs(out.astype(int) - expected).mean() < 8


def test_real_portrait(grace_hopper_path):
    img = load_portrait(grace_hopper_path)
    assert img.shape == (600, 512, 3) and img.dtype == np.uint8
    assert 50 < img.mean() < 200


def test_bad_inputs_raise_image_error(tmp_path, colour_image):
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    text = tmp_path / "notes.png"
    text.write_text("this is not an image at all\n" * 10)
    full = _encode(colour_image, "PNG")
    truncated = full[: len(full) // 2]
    for source, words in [(empty, "empty"), (text, "not a readable image"),
                          (truncated, "truncated"), (b"", "empty"),
                          (tmp_path / "missing.jpg", "no such")]:
        with pytest.raises(ImageError) as info:
            load_portrait(source)
        assert words in info.value.message
        assert isinstance(info.value, Struct2HairError)
    with pytest.raises(ImageError, match="cannot read"):
        load_portrait(12345)


def test_decompression_bomb_fails_fast_from_header():
    bomb = _bomb_png(50_000, 50_000)
    assert len(bomb) < 200
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(ImageTooLargeError) as info:
        load_portrait(bomb)
    # Rejected from the header: the peak resident size did not grow by the 7.5 GB a
    # decode would need (ru_maxrss is in KiB on Linux).
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before < 256 * 1024
    assert info.value.code == "image_too_large"
    # Below PIL's own guard, our limit still applies from the header alone.
    with pytest.raises(ImageTooLargeError, match="exceeds the limit"):
        load_portrait(_bomb_png(5_000, 5_000), max_pixels=1_000_000)


def test_load_trimap_values_and_size(colour_image):
    tri = np.zeros((30, 40), np.uint8)
    tri[5:20, 5:30] = 128
    tri[8:15, 10:25] = 250  # JPEG-ish near-white is still sure hair
    out = load_trimap(_encode(tri, "PNG"), colour_image.shape)
    assert set(np.unique(out).tolist()) == {0, 128, 255}
    assert (out == 255).sum() == 7 * 15
    with pytest.raises(ImageError) as info:
        load_trimap(_encode(tri, "PNG"), (31, 40))
    assert "40x30" in info.value.message and "40x31" in info.value.message


def test_trimap_without_hair_raises_no_hair():
    tri = np.full((10, 10), 128, np.uint8)
    tri[:3] = 0
    with pytest.raises(NoHairError) as info:
        load_trimap(_encode(tri, "PNG"), (10, 10))
    assert info.value.code == "no_hair"


def test_load_mask_grey_alpha_and_size():
    grey = np.array([[0, 128, 255]], np.uint8)
    np.testing.assert_allclose(load_mask(_encode(grey, "PNG")), [[0, 128 / 255, 1]], atol=1e-6)
    rgba = np.zeros((1, 3, 4), np.uint8)
    rgba[..., 3] = [0, 51, 255]
    rgba[..., :3] = 200  # colour is ignored when the alpha carries the coverage
    np.testing.assert_allclose(load_mask(_encode(rgba, "PNG")), [[0, 0.2, 1]], atol=1e-6)
    with pytest.raises(ImageError):
        load_mask(grey, (2, 3))


def test_mask_to_trimap_band():
    mask = np.zeros((60, 60), np.float32)
    mask[15:45, 15:45] = 1.0
    tri = mask_to_trimap(mask, band_px=4)
    assert tri[30, 30] == 255 and tri[0, 0] == 0
    unknown = tri == 128
    assert unknown[15, 30] and unknown[12, 30] and not unknown[30, 30]
    # sure hair lies inside the mask, background outside it
    assert np.all(mask[tri == 255] == 1) and np.all(mask[tri == 0] == 0)
    with pytest.raises(NoHairError):
        mask_to_trimap(np.zeros((20, 20)))
