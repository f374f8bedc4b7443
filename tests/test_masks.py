"""One mask convention: bool, 0/1 uint8, 0/255 uint8 and float alpha are the same mask."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from struct2hair.errors import ImageError
from struct2hair.eval_set import hair_region_mask, trimap_from_mask
from struct2hair.evaluation import hair_sale, mask_iou
from struct2hair.image_io import load_mask, load_portrait, mask_to_trimap
from struct2hair.masks import as_mask, mask_coverage


def _hair_mask(shape=(64, 64)) -> np.ndarray:
    m = np.zeros(shape, bool)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    m[((yy - 24) / 18.0) ** 2 + ((xx - 32) / 24.0) ** 2 < 1] = True
    return m


def _forms(m: np.ndarray) -> dict[str, np.ndarray]:
    """The same mask as bool, 0/1 uint8, 0/255 uint8 and float alpha (with a 0.01 haze
    outside and a bicubic-like overshoot inside)."""
    alpha = np.where(m, 1.04, 0.01).astype(np.float32)
    return {"bool": m, "uint8_01": m.astype(np.uint8), "uint8_0255": m.astype(np.uint8) * 255,
            "float": alpha}


def _striped_portrait(shape=(64, 64)) -> np.ndarray:
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    stripes = 128 + 90 * np.sin(2 * np.pi * (xx + 0.3 * yy) / 6.0)
    return np.repeat(stripes[:, :, None], 3, axis=2).astype(np.uint8)


@pytest.mark.parametrize("name", ["bool", "uint8_01", "uint8_0255", "float"])
def test_as_mask_reads_every_form_alike(name):
    m = _hair_mask()
    np.testing.assert_array_equal(as_mask(_forms(m)[name]), m)


def test_mask_coverage_rejects_what_is_not_a_mask():
    with pytest.raises(ImageError, match="0..255"):
        mask_coverage(np.array([[0, 300]], np.int32))
    with pytest.raises(ImageError, match="coverage"):
        mask_coverage(np.array([[0.0, 255.0]]))  # a 0-255 float image, not an alpha
    with pytest.raises(ImageError, match="NaN"):
        mask_coverage(np.array([[0.0, np.nan]]))
    with pytest.raises(ImageError, match="same size"):
        as_mask(np.zeros((4, 4), bool), (4, 5))


def _png(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def test_every_loader_and_stage_gets_the_same_mask():
    """Each consumer of a mask gives one answer for the four forms (before, a 0/1 uint8 mask
    was empty for the orientation and relief stages and 'empty' for mask_to_trimap, and the
    0.01 haze counted as hair in mask_iou / trimap_from_mask / hair_region_mask; the
    retrieval region and the tracing mask had rules of their own)."""
    from struct2hair import orientation, relief
    from struct2hair.hair_region import hair_region
    from struct2hair.pipeline import _region_mask
    from struct2hair.retrieval import _check_region
    from struct2hair.sketch import _region_mask as sketch_region_mask
    from struct2hair.tracing import trace_strands

    m = _hair_mask()
    img = _striped_portrait()
    field = orientation.orientation_map(img, m, method="sobel", refine_passes=0)
    results: dict[str, list] = {}
    for name, form in _forms(m).items():
        out = [
            load_mask(form) >= 0.5,
            mask_to_trimap(form, band_px=3),
            hair_region(img, mask=form).mask,
            orientation.orientation_map(img, form, method="sobel", refine_passes=0).confidence,
            relief.filtered_image(img, form, filter="sobel"),
            sketch_region_mask(form, m.shape),
            _region_mask(form, m.shape),
            mask_iou(form, m),
            trimap_from_mask(form, band=3),
            hair_region_mask(form, radius=2),
            _check_region(form, None),
            trace_strands(field, mask=form, seed_spacing=8).points,
        ]
        if form.dtype == np.uint8:
            out.append(load_mask(_png(form)) >= 0.5)  # the same mask saved as a PNG file
        results[name] = out
    reference = results["bool"]
    assert reference[7] == 1.0
    np.testing.assert_array_equal(reference[0], m)
    for name, out in results.items():
        for i, (got, want) in enumerate(zip(out, reference, strict=False)):
            np.testing.assert_array_equal(got, want, err_msg=f"{name}: consumer {i}")
        if len(out) > len(reference):
            np.testing.assert_array_equal(out[-1], m, err_msg=f"{name}: PNG")
    assert hair_sale(np.zeros(m.shape), np.zeros(m.shape), _forms(m)["float"], m) == 0.0


def test_overshooting_float_portrait_is_not_read_as_0_255():
    rng = np.random.default_rng(0)
    unit = rng.uniform(0.2, 0.9, (16, 16, 3))
    unit[0, 0] = 1.1  # bicubic overshoot
    unit[0, 1] = -0.05
    out = load_portrait(unit)
    expected = np.clip(unit * 255 + 0.5, 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(out, expected)
    assert out.mean() > 100  # before: read as 0-255, nearly black
    # A genuine 0-255 float image still is one.
    np.testing.assert_array_equal(load_portrait(unit[1:, 1:] * 255.0), expected[1:, 1:])


def test_a_soft_matte_is_a_coverage_and_its_hard_region_is_alpha_at_least_half():
    """A 0-255 matte with every level in between: coverage value / 255, hair where
    coverage >= 0.5 (values 128 and up), the same from the array, its float alpha and
    its PNG; a matte that reaches 1 only is read as 0/1 (the documented limit)."""
    matte = np.tile(np.arange(256, dtype=np.uint8), (16, 1))
    coverage = matte.astype(np.float32) / 255.0
    np.testing.assert_array_equal(mask_coverage(matte), coverage)
    np.testing.assert_array_equal(load_mask(matte), coverage)
    np.testing.assert_array_equal(load_mask(_png(matte)), coverage)
    hard = matte >= 128
    assert hard.sum() == 16 * 128
    for form in (matte, coverage, load_mask(_png(matte))):
        np.testing.assert_array_equal(as_mask(form), hard)
    # Its trimap: the partly covered pixels are unknown, sure hair and background only
    # where the matte is (nearly) 1 and 0.
    trimap = mask_to_trimap(matte, band_px=1)
    partial = (coverage > 0.05) & (coverage < 0.95)
    assert (trimap[partial] == 128).all()
    assert (coverage[trimap == 255] >= 0.95).all() and (trimap == 255).any()
    assert (coverage[trimap == 0] <= 0.05).all() and (trimap == 0).any()


def test_a_mask_of_another_size_is_refused_by_every_loader_and_stage():
    m = _hair_mask((64, 64))
    img = _striped_portrait((64, 80))
    from struct2hair import orientation, relief
    from struct2hair.hair_region import hair_region

    for call in (lambda: load_mask(m, img.shape), lambda: load_mask(_png(m.astype(np.uint8)),
                                                                     img.shape),
                 lambda: as_mask(m, img.shape), lambda: hair_region(img, mask=m),
                 lambda: orientation.orientation_map(img, m, method="sobel"),
                 lambda: relief.filtered_image(img, m, filter="sobel")):
        with pytest.raises(ImageError, match=r"64x64|\(64, 64\)|size|shape"):
            call()
