"""Orientation filters (thesis §4.1.2–4.2): angles, confidence, refinement, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair import orientation as ori
from struct2hair.errors import ImageError, InputError
from struct2hair.orientation import (
    METHODS,
    angular_difference,
    confidence_map,
    gabor_bank,
    gabor_kernel,
    gabor_orientation,
    gabor_sigma_ratio,
    orientation_map,
    orientation_to_rgb,
    refine_orientation,
    synthetic_circles,
)


def stripes(theta: float, size: int = 64, period: float = 8.0) -> np.ndarray:
    """Straight strands along ``theta`` (hair direction, image frame)."""
    v, u = np.mgrid[0:size, 0:size].astype(np.float64)
    across = -np.sin(theta) * u + np.cos(theta) * v
    return (0.5 + 0.4 * np.cos(2 * np.pi * across / period)).astype(np.float32)


def error_deg(theta, truth, where) -> np.ndarray:
    return np.degrees(angular_difference(theta, truth))[where]


@pytest.fixture(scope="module")
def circles():
    return synthetic_circles(160, period=8.0, noise=0.1, seed=1)


def test_sigma_ratio_from_bandwidth_equation():
    ratio = gabor_sigma_ratio(1.0)
    assert abs(ratio - 0.56) < 0.005
    # plugging σ/λ back into eq. 4.13 gives the bandwidth
    k = np.sqrt(np.log(2) / 2)
    for b in (0.5, 1.0, 2.0):
        r = gabor_sigma_ratio(b) * np.pi
        assert abs(np.log2((r + k) / (r - k)) - b) < 1e-9


def test_gabor_kernel_shape_symmetry_and_tuning():
    k = gabor_kernel(6.0, 0.3)
    assert k.shape[0] == k.shape[1] and k.shape[0] % 2 == 1
    assert abs(float(k.sum())) < 1e-5
    np.testing.assert_allclose(k, k[::-1, ::-1], atol=1e-7)  # even (φ = 0)
    kernels, thetas = gabor_bank(6.0, 16)
    assert kernels.shape[0] == 16 and np.all((thetas >= 0) & (thetas < np.pi))
    # The kernel tuned to the strand direction responds most to strands along it.
    img = stripes(np.radians(45), size=kernels.shape[1], period=6.0)
    centred = img - img.mean()
    scores = np.abs((kernels * centred[None]).sum(axis=(1, 2)))
    assert abs(np.degrees(thetas[np.argmax(scores)]) - 45) < 1e-6


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("deg", [10.0, 37.0, 90.0, 128.0, 163.0])
def test_each_filter_recovers_stripe_angle(method, deg):
    inner = np.s_[20:-20, 20:-20]  # away from the border by the Gabor kernel's radius
    field = orientation_map(stripes(np.radians(deg), size=80), method=method)
    err = error_deg(field.theta, np.radians(deg), inner)
    assert err.max() < 2.0
    assert err.mean() < 1.0
    raw = orientation_map(stripes(np.radians(deg), size=80), method=method, refine_passes=0)
    assert np.median(error_deg(raw.theta, np.radians(deg), inner)) < 1.0


def test_theta_range_nan_outside_mask_and_dtypes(rng):
    img = rng.random((48, 56)).astype(np.float32)
    mask = np.zeros((48, 56), bool)
    mask[10:40, 5:50] = True
    for method in METHODS:
        f = orientation_map(img, mask, method=method, refine_passes=1)
        assert f.theta.dtype == np.float32 and f.confidence.dtype == np.float32
        inside = f.theta[mask]
        assert np.all(np.isfinite(inside)) and inside.min() >= 0 and inside.max() < np.pi
        assert np.all(np.isnan(f.theta[~mask]))
        assert np.all(f.confidence[~mask] == 0) and np.all(f.confidence[mask] >= 0)
        assert abs(float(f.confidence[mask].mean()) - 1.0) < 1e-3  # documented normalisation
        assert f.method == method and f.params["refine_passes"] == 1


def test_gabor_mean_error_on_noisy_circles(circles):
    img, truth, valid = circles
    raw = gabor_orientation(img)
    assert error_deg(raw.theta, truth, valid).mean() < 4.0  # measured 2.7° (docs/orientation.md)
    refined = orientation_map(img)
    assert error_deg(refined.theta, truth, valid).mean() < 1.0  # measured 0.3°


@pytest.mark.parametrize("method", METHODS)
def test_refinement_does_not_increase_error(circles, method):
    img, truth, valid = circles
    raw = orientation_map(img, method=method, refine_passes=0)
    errors = [error_deg(raw.theta, truth, valid).mean()]
    for _ in range(2):
        raw = refine_orientation(raw, 1)
        errors.append(error_deg(raw.theta, truth, valid).mean())
    assert errors[1] <= errors[0] + 1e-6 and errors[2] <= errors[1] + 0.05


def test_sobel_is_noisier_than_gabor(circles):
    img, truth, valid = circles
    sobel = orientation_map(img, method="sobel", refine_passes=0)
    gabor = orientation_map(img, method="gabor", refine_passes=0)
    assert error_deg(sobel.theta, truth, valid).mean() > 2 * error_deg(
        gabor.theta, truth, valid).mean()


# Sobel is left out on purpose: its 3x3 gradient is as strong on pixel noise as on
# strands of the same contrast, so its confidence cannot tell them apart (§4.1.3).
@pytest.mark.parametrize("method", ["gabor", "steerable", "dog"])
def test_confidence_higher_on_stripes_than_on_noise(method, rng):
    img = stripes(np.radians(60), size=96)
    img[:, 48:] = rng.random((96, 48))
    f = orientation_map(img, method=method, refine_passes=0)
    strands = f.confidence[16:-16, 8:36]
    noise = f.confidence[16:-16, 60:88]
    assert np.median(strands) > 1.5 * np.median(noise)


def test_quadrature_and_backends_agree():
    img = stripes(np.radians(25), size=72)
    inner = np.s_[14:-14, 14:-14]
    a = gabor_orientation(img, backend="fft")
    b = gabor_orientation(img, backend="filter2d")
    assert error_deg(a.theta, b.theta, inner).max() < 0.05
    np.testing.assert_allclose(a.response[inner], b.response[inner], atol=1e-4)
    q = gabor_orientation(img, quadrature=True)
    assert error_deg(q.theta, np.radians(25), inner).max() < 1.0


def test_confidence_equation_and_streaming(monkeypatch, rng):
    stack = np.zeros((4, 1, 2), np.float32)
    stack[:, 0, 0] = [1.0, 0.0, 0.0, 0.0]
    stack[:, 0, 1] = [0.5, 0.5, 0.5, 0.5]  # flat response: no preferred orientation
    conf = confidence_map(stack)
    expected = np.sqrt((np.pi / 4 + np.pi / 2 + np.pi / 4) * 1.0)
    assert abs(conf[0, 0] - expected) < 1e-5 and conf[0, 1] == 0
    img = rng.random((40, 40)).astype(np.float32)
    in_memory = gabor_orientation(img, n_orientations=12)
    monkeypatch.setattr(ori, "_STACK_BUDGET", 1000)  # force the two-pass chunked reduction
    streamed = gabor_orientation(img, n_orientations=12)
    np.testing.assert_allclose(streamed.theta, in_memory.theta, atol=1e-6)
    np.testing.assert_allclose(streamed.confidence, in_memory.confidence, rtol=1e-5)


def test_colour_image_input_and_rgb_coding(astronaut):
    crop = astronaut[:64, :64]
    f = orientation_map(crop, refine_passes=0)
    assert f.theta.shape == (64, 64)
    rgb = orientation_to_rgb(np.array([[0.0, np.pi / 3, 2 * np.pi / 3, np.nan]]))
    assert rgb.dtype == np.uint8 and rgb.shape == (1, 4, 3)
    assert rgb[0, 0].tolist() == [255, 0, 0] and rgb[0, 3].tolist() == [0, 0, 0]
    assert np.argmax(rgb[0, 1]) == 1 and np.argmax(rgb[0, 2]) == 2  # green, blue thirds
    dim = orientation_to_rgb(np.zeros((1, 2)), np.array([[2.0, 0.5]]))
    assert dim[0, 0].max() == 255 and dim[0, 1].max() < 70


def test_bad_inputs():
    img = np.zeros((16, 16), np.float32)
    with pytest.raises(InputError, match="unknown orientation method"):
        orientation_map(img, method="canny")
    for n in (0, 1, 181, 2.5):
        with pytest.raises(InputError, match="n_orientations"):
            orientation_map(img, n_orientations=n)
    with pytest.raises(InputError, match="wavelength"):
        orientation_map(img, wavelength=0.5)
    with pytest.raises(ImageError, match="mask"):
        orientation_map(img, np.ones((10, 16), bool))
    with pytest.raises(ImageError):
        orientation_map(np.zeros(16))
    with pytest.raises(ImageError, match="NaN"):
        orientation_map(np.full((8, 8), np.nan))
    with pytest.raises(InputError, match="passes"):
        orientation_map(img, refine_passes=9)


@pytest.mark.parametrize("method", ["gabor", "steerable"])
def test_mask_box_crop_gives_the_full_image_field(monkeypatch, circles, method):
    img, _, _ = circles
    mask = np.zeros(img.shape, bool)
    mask[30:70, 40:90] = True  # a small hair region: orientation_map filters its box only
    cropped = orientation_map(img, mask, method=method, refine_passes=1)
    monkeypatch.setattr(ori, "_mask_box", lambda m, margin: None)
    full = orientation_map(img, mask, method=method, refine_passes=1)
    assert np.all(np.isnan(cropped.theta[~mask])) and np.all(cropped.confidence[~mask] == 0)
    assert np.max(angular_difference(cropped.theta[mask], full.theta[mask])) < 1e-3
    np.testing.assert_allclose(cropped.confidence, full.confidence, atol=1e-4)
    np.testing.assert_allclose(cropped.response, full.response, atol=1e-4)
    # refine_orientation on its own (as sketch_pipeline calls it) crops as well.
    monkeypatch.undo()
    raw = orientation_map(img, mask, method=method, refine_passes=0)
    again = refine_orientation(raw, 1)
    assert np.max(angular_difference(again.theta[mask], full.theta[mask])) < 1e-3
