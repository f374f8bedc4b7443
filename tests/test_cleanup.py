"""Strand clean-up: planted strays are removed or trimmed, clean strands kept as they are."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair.camera import AffineCamera
from struct2hair.cleanup import CLEANUP_REASONS, clean_strands
from struct2hair.diffusion import FaceKeepout
from struct2hair.errors import InputError
from struct2hair.strands import Strands

N_POINTS = 20
SPIKE = 0.04


@pytest.fixture(scope="module")
def head(diffusion_head):
    return diffusion_head


@pytest.fixture(scope="module")
def clean(head):
    """One straight 4 cm spike per root, along the root normal: a clean 'hairstyle'."""
    r, n = head.roots.astype(float), head.root_normals.astype(float)
    t = np.linspace(0, SPIKE, N_POINTS)[None, :, None]
    return r[:, None] + t * n[:, None]


@pytest.fixture(scope="module")
def camera():
    return AffineCamera([[1000, 0, 0, 128], [0, -1000, 0, 160]], image_size=(256, 256))


def _with(clean: np.ndarray, replace: dict[int, np.ndarray]) -> Strands:
    strands = [clean[i] for i in range(len(clean))]
    for i, s in replace.items():
        strands[i] = s
    return Strands.from_list(strands)


def _silhouette(strands: Strands, camera, shape=(256, 256), radius=3) -> np.ndarray:
    from scipy import ndimage

    mask = np.zeros(shape, bool)
    uv = np.rint(camera.project(strands.points)).astype(int)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < shape[0])
    mask[uv[ok, 1], uv[ok, 0]] = True
    return ndimage.binary_dilation(mask, iterations=radius)


def _zero(report):
    return all(report[k] == 0 for k in CLEANUP_REASONS) and report["removed"] == 0


def test_clean_strands_are_untouched(head, clean, camera):
    s = Strands.from_array(clean)
    out, report = clean_strands(s, head)
    assert out == s and _zero(report)
    out, report = clean_strands(s, head, camera=camera, region_mask=_silhouette(s, camera))
    assert out == s and _zero(report)
    assert report["input"] == report["output"] == len(s)


def test_jump_is_cut(head, clean):
    bad = clean[5].copy()
    bad[10:] += [0.03, 0.0, 0.0]           # the second half teleports 3 cm sideways
    out, report = clean_strands(_with(clean, {5: bad}), head)
    assert report["jump"] == 1
    assert out.counts[5] == 10 and np.allclose(out[5], clean[5][:10])
    assert np.delete(out.counts, 5).tolist() == [N_POINTS] * (len(clean) - 1)


def test_reversal_is_cut(head, clean):
    bad = clean[7].copy()
    normal = head.root_normals[7].astype(float)
    bad[10:] = bad[9] - np.outer(np.arange(1, 11) * SPIKE / (N_POINTS - 1), normal) * 0.9 \
        + [0.002, 0, 0]                   # folds back toward the scalp
    out, report = clean_strands(_with(clean, {7: bad}), head)
    assert report["reversal"] == 1
    assert out.counts[7] == 10


def test_head_penetration_is_pushed_out(head, clean):
    bad = clean[9].copy()
    bad[4] = head.roots[9] - 0.01 * head.root_normals[9]   # 1 cm inside the head
    out, report = clean_strands(_with(clean, {9: bad}), head, max_turn_deg=180,
                                jump_ratio=1e6)
    assert report["head"] == 1
    assert head.signed_distance(out[9][1:]).min() > 0
    assert len(out) == len(clean)


def test_length_outlier_is_removed(head, clean):
    short = clean[11][:2].copy()
    short[1] = short[0] + 0.002 * head.root_normals[11]    # a 2 mm stub among 4 cm spikes
    out, report = clean_strands(_with(clean, {11: short}), head)
    assert report["length"] == 1 and report["removed"] == 1
    assert len(out) == len(clean) - 1
    assert not np.any(np.all(np.isclose(out.roots, clean[11][0]), axis=1))


def test_isolated_stray_is_trimmed(head, clean):
    normal = head.root_normals[13].astype(float)
    stray = clean[13][0] + np.linspace(0, 0.2, 60)[:, None] * normal   # 20 cm straight out
    out, report = clean_strands(_with(clean, {13: stray}), head)
    assert report["isolated"] == 1
    assert out.lengths()[13] < SPIKE + 0.03                # cut where it leaves the others
    assert np.allclose(out[13], stray[:out.counts[13]])


def test_background_point_is_trimmed_unless_hidden(head, clean, camera):
    s = Strands.from_array(clean)
    mask = _silhouette(s, camera)
    # a visible strand at the front whose tip region the photo shows as background
    front = int(np.argmax(clean[:, -1, 2] - 0.5 * np.abs(clean[:, -1, 0])))
    uv = camera.project(clean[front, -1:])[0]
    r, c = int(round(uv[1])), int(round(uv[0]))
    mask[r - 3:r + 4, c - 3:c + 4] = False
    out, report = clean_strands(s, head, camera=camera, region_mask=mask, band_px=0)
    assert report["background"] >= 1
    assert out.counts[front] < N_POINTS
    tip = np.rint(camera.project(out[front][-1:])[0]).astype(int)
    assert mask[tip[1], tip[0]]
    # strands at the back, hidden by the head, are not background even off the mask
    back = np.flatnonzero((clean[:, 0, 2] < -0.08) & (np.abs(clean[:, 0, 0]) < 0.04))
    assert back.size > 10
    out2, report2 = clean_strands(s, head, camera=camera, region_mask=np.zeros_like(mask))
    gap = np.linalg.norm(clean[back, 0][:, None] - out2.roots[None].astype(float), axis=2)
    assert np.all(gap.min(axis=1) < 1e-6)


def test_face_keepout_except_a_fringe_the_photo_shows(head, clean, camera):
    keepout = FaceKeepout.from_landmarks(head.landmarks)
    front = int(np.argmax(head.roots[:, 2] - 2 * np.abs(head.roots[:, 0])))
    root = clean[front][0]
    nose = head.landmarks[30] + [0.0, 0.0, 0.015]
    curtain = np.linspace(root + [0, 0, 0.02], nose, 30)   # hangs down in front of the face
    curtain = np.vstack([root, curtain])
    assert keepout.contains(curtain).any()
    strands = _with(clean, {front: curtain})
    out, report = clean_strands(strands, head)
    assert report["face"] == 1
    assert not keepout.contains(out[front]).any()
    # the photo shows hair there (a fringe): it stays
    mask = _silhouette(strands, camera)
    out2, report2 = clean_strands(strands, head, camera=camera, region_mask=mask,
                                  isolation_m=0, length_ratio=0)
    assert report2["face"] == 0 and out2.counts[front] == curtain.shape[0]


def test_cleanup_validates_input(head, clean, camera):
    s = Strands.from_array(clean)
    with pytest.raises(InputError, match="both camera and region_mask"):
        clean_strands(s, head, camera=camera)
    with pytest.raises(InputError, match="length_ratio"):
        clean_strands(s, head, length_ratio=0.5)
    with pytest.raises(InputError, match="3D"):
        clean_strands(Strands.from_list([[[0, 0], [1, 1]]]), head)
    out, report = clean_strands(Strands.empty(3), head)
    assert len(out) == 0 and report["output"] == 0
