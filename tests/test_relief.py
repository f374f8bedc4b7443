"""Bas-relief (thesis §6.3): Poisson solve, gradient compression, relief and mesh."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from struct2hair.errors import ImageError, InputError, NoHairError
from struct2hair.relief import (
    _forward_gradient,
    bas_relief,
    compress_gradient,
    divergence,
    relief_mesh,
    shade_relief,
    solve_poisson,
)


def disk(size: int, radius: float) -> np.ndarray:
    v, u = np.mgrid[0:size, 0:size]
    c = (size - 1) / 2
    return np.hypot(u - c, v - c) <= radius


def laplacian_5pt(h: np.ndarray) -> np.ndarray:
    p = np.pad(h, 1)
    return p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:] - 4 * h


def test_poisson_recovers_a_gaussian_bump():
    size, radius, sigma = 64, 28.0, 8.0
    v, u = np.mgrid[0:size, 0:size]
    r2 = (u - 31.5) ** 2 + (v - 31.5) ** 2
    mask = disk(size, radius)
    bump = np.exp(-r2 / (2 * sigma**2)) - np.exp(-(radius + 1) ** 2 / (2 * sigma**2))
    bump = np.where(mask, np.maximum(bump, 0), 0.0)  # zero on and outside the border
    h = solve_poisson(laplacian_5pt(bump), mask)
    assert np.abs(h - bump).max() < 1e-9
    assert np.all(h[~mask] == 0)


def test_divergence_of_forward_gradient_is_the_laplacian(rng):
    h = rng.random((20, 24))
    full = np.ones(h.shape, bool)
    gx, gy = _forward_gradient(h, full)
    lap = divergence(gx, gy)
    # Neumann-like at the image border, exact 5-point Laplacian inside.
    np.testing.assert_allclose(lap[1:-1, 1:-1], laplacian_5pt(h)[1:-1, 1:-1], atol=1e-12)


def test_attenuation_compresses_the_dynamic_range(rng):
    gx = np.concatenate([rng.normal(0, 0.01, 500), rng.normal(0, 1.0, 500)])
    gy = np.zeros_like(gx)
    cx, _ = compress_gradient(gx, gy, "attenuation", beta=0.8)
    lx, _ = compress_gradient(gx, gy, "log")
    before = np.abs(gx[500:]).mean() / np.abs(gx[:500]).mean()
    for out in (cx, lx):
        after = np.abs(out[500:]).mean() / np.abs(out[:500]).mean()
        assert after < before / 2
        assert np.all(np.sign(out) == np.sign(gx))  # direction is kept
    nx, _ = compress_gradient(gx, gy, "none")
    np.testing.assert_allclose(nx, gx, rtol=1e-6)
    with pytest.raises(InputError):
        compress_gradient(gx, gy, "gamma")


@pytest.mark.parametrize("filter_name", ["gabor", "steerable", "dog", "sobel"])
def test_relief_carves_the_strands(filter_name):
    size, period = 96, 8.0
    u = np.arange(size)
    img = np.tile(0.5 + 0.4 * np.cos(2 * np.pi * u / period), (size, 1))  # vertical strands
    mask = np.zeros((size, size), bool)
    mask[16:80, 16:80] = True
    h = bas_relief(img, mask, filter_name, depth=3.0, dome=0.0)
    assert h.dtype == np.float32 and h.shape == img.shape
    assert np.all(h[~mask] == 0) and h[mask].min() >= 0 and abs(h.max() - 3.0) < 1e-5
    # The relief varies across the strands and not along them ...
    inner = h[28:68, 28:68]
    assert inner.std(axis=1).mean() > 3 * inner.std(axis=0).mean()
    # ... with the strands' spacing: every filter's magnitude responds twice per period
    # (|even Gabor| on bright and dark strands, the gradients on both flanks).
    profile = inner.mean(axis=0) - inner.mean()
    spectrum = np.abs(np.fft.rfft(profile * np.hanning(profile.size)))
    freqs = np.fft.rfftfreq(profile.size)
    peak = freqs[np.argmax(spectrum[1:]) + 1]
    assert abs(peak - 2 / period) < 0.02


def test_relief_mesh_is_a_closed_solid_covering_the_mask():
    mask = disk(40, 15.0)
    mask[18:22, 0:10] = True  # a strand sticking out
    mask[2, 20] = mask[3, 21] = mask[4, 22] = True  # diagonal pixels: corner-only contacts
    mask[30:32, 33:35] = True
    mask[32:34, 35:37] = True  # two blocks touching at one corner
    height = np.where(mask, 1.0 + 0.5 * np.sin(np.arange(40))[None], 0.0)
    mesh = relief_mesh(height, mask, pixel_size=0.5, base=2.0)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0
    n_top = mesh.vertices.shape[0] // 2
    top = mesh.vertices[:n_top]
    # Top vertices sit on the mask pixels, at base + height.
    rows = np.round(-top[:, 1] / 0.5).astype(int)
    cols = np.round(top[:, 0] / 0.5).astype(int)
    assert np.all(mask[rows, cols])
    np.testing.assert_allclose(top[:, 2], 2.0 + height[rows, cols])
    assert len(top) / mask.sum() > 0.93  # nearly every mask pixel is covered
    # Top faces face the viewer (+z); the back faces away.
    normals = mesh.face_normals
    n_quads_tris = (mesh.faces < n_top).all(axis=1)
    assert np.all(normals[n_quads_tris][:, 2] > 0)
    # Volume = plate + relief over the covered area (mid-point rule is exact for a
    # piecewise-linear top within a pixel's area).
    area = mesh.area_faces[n_quads_tris]
    assert mesh.volume > 2.0 * area.sum() * 0.99


@pytest.mark.parametrize("ext", ["stl", "obj", "glb"])
def test_mesh_exports(tmp_path, ext):
    mask = disk(24, 9.0)
    mesh = relief_mesh(np.where(mask, 1.0, 0.0), mask, pixel_size=1.0, base=1.0)
    path = tmp_path / f"relief.{ext}"
    mesh.export(path)
    back = trimesh.load(path, force="mesh")
    assert len(back.faces) == len(mesh.faces)
    assert abs(back.volume - mesh.volume) < 1e-3 * mesh.volume


def test_shading_and_bad_inputs(astronaut):
    mask = np.zeros((64, 64), bool)
    mask[10:50, 10:50] = True
    h = bas_relief(astronaut[:64, :64], mask, depth=2.0)
    shaded = shade_relief(h, mask)
    assert shaded.dtype == np.uint8 and shaded[~mask].max() == 0 and shaded[mask].std() > 1
    with pytest.raises(ImageError):
        bas_relief(astronaut[:64, :64], np.ones((32, 64), bool))
    with pytest.raises(NoHairError):
        bas_relief(astronaut[:64, :64], np.zeros((64, 64), bool))
    with pytest.raises(InputError):
        bas_relief(astronaut[:64, :64], mask, "canny")
    with pytest.raises(NoHairError):
        relief_mesh(np.zeros((8, 8)), np.eye(8, dtype=bool) | np.eye(8, k=2, dtype=bool))


def test_relief_cli_writes_a_watertight_mesh_and_preview(tmp_path, astronaut):
    import cv2
    from PIL import Image

    from struct2hair.cli import main

    small = cv2.resize(astronaut, (160, 160), interpolation=cv2.INTER_AREA)
    portrait = tmp_path / "portrait.png"
    Image.fromarray(small).save(portrait)
    hair = np.zeros((160, 160), np.uint8)
    hair[10:45, 50:105] = 255
    mask_path = tmp_path / "mask.png"
    Image.fromarray(hair).save(mask_path)
    out = tmp_path / "relief.stl"
    rc = main(["relief", str(portrait), "--mask", str(mask_path), "--filter", "steerable",
               "--out", str(out), "--width", "55", "--depth", "3"])
    assert rc == 0
    mesh = trimesh.load(out, force="mesh")
    assert mesh.is_watertight
    assert abs(mesh.extents[0] - 55) < 2 and mesh.extents[2] <= 2.0 + 3.0 + 1e-6
    preview = np.asarray(Image.open(out.with_suffix(".png")))
    assert preview.ndim == 2 and preview.max() > 0
    assert main(["relief", str(portrait), "--out", str(tmp_path / "x.ply")]) == 2
    assert main(["relief", str(tmp_path / "missing.png"), "--out", str(out)]) == 2
