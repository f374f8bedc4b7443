"""Affine camera: Gold Standard estimation, scaled orthographic projection, JSON."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from struct2hair.camera import (
    CAMERA_LANDMARKS,
    CHIN_CONTOUR,
    AffineCamera,
    camera_from_landmarks,
    estimate_affine_camera,
    nearest_scaled_orthographic,
    reprojection_rms,
)
from struct2hair.errors import CameraError, Struct2HairError
from struct2hair.eval_set import eval_camera
from struct2hair.head import standard_head


def _face_points(rng, n=68):
    """A head-sized, clearly non-planar 3D point cloud (metres)."""
    pts = rng.normal(size=(n, 3)) * [0.04, 0.05, 0.02]
    pts[:, 2] += 0.09
    return pts


def _random_affine(rng):
    rot = Rotation.from_euler("xyz", rng.uniform(-0.4, 0.4, 3)).as_matrix()
    block = np.diag([1.0, -1.0, 1.0]) @ rot
    block = block[:2] * 2000.0 + rng.normal(scale=150.0, size=(2, 3))  # skew + stretch
    return np.hstack([block, rng.uniform(100, 400, (2, 1))])


def test_exact_projections_recover_the_affine_camera(rng):
    P = _random_affine(rng)
    X = _face_points(rng, 20)
    x = X @ P[:, :3].T + P[:, 3]
    cam, rms = estimate_affine_camera(x, X)
    assert np.allclose(cam.P, P, rtol=1e-10, atol=1e-8)
    assert rms < 1e-9


def test_pixel_noise_gives_bounded_error(rng):
    P = _random_affine(rng)
    X = _face_points(rng, 51)
    sigma = 0.5
    clean = X @ P[:, :3].T + P[:, 3]
    cam, rms = estimate_affine_camera(clean + rng.normal(scale=sigma, size=clean.shape), X)
    # Least squares over 8 parameters: residual ~ sigma*sqrt(2*(1 - 4/N)).
    expected = sigma * np.sqrt(2 * (1 - 4 / 51))
    assert 0.6 * expected < rms < 1.4 * expected
    # The fitted projections deviate from the truth by ~ sigma*sqrt(8/N) RMS.
    deviation = reprojection_rms(cam, clean, X)
    assert deviation < 3 * sigma * np.sqrt(8 / 51)


@pytest.mark.parametrize("n", [0, 1, 3])
def test_too_few_points_are_rejected(rng, n):
    X = _face_points(rng, n)
    with pytest.raises(CameraError, match="at least 4"):
        estimate_affine_camera(np.zeros((n, 2)), X)


def test_coplanar_and_collinear_input_are_rejected(rng):
    X = _face_points(rng, 10)
    flat = X.copy()
    flat[:, 2] = 0.1
    P = _random_affine(rng)
    with pytest.raises(CameraError, match="coplanar"):
        estimate_affine_camera(flat @ P[:, :3].T + P[:, 3], flat)
    line = np.column_stack([np.arange(10.0), 2 * np.arange(10.0) + 1])
    with pytest.raises(CameraError, match="collinear"):
        estimate_affine_camera(line, X)
    with pytest.raises(CameraError, match="image points but"):
        estimate_affine_camera(np.zeros((9, 2)), X)
    bad = X.copy()
    bad[0, 0] = np.nan
    with pytest.raises(CameraError, match="NaN"):
        estimate_affine_camera(np.zeros((10, 2)), bad)


def test_frontal_camera_view_direction_and_unproject(rng):
    cam = AffineCamera([[1000, 0, 0, 256], [0, -1000, 0, 256]], image_size=(512, 512))
    assert np.allclose(cam.view_direction, [0, 0, 1])
    X = _face_points(rng, 30)
    back = cam.unproject(cam.project(X), cam.depth(X))
    assert np.allclose(back, X, atol=1e-12)


def test_unproject_inverts_any_camera(rng):
    cam = AffineCamera(_random_affine(rng))
    X = _face_points(rng, 40)
    assert np.allclose(cam.unproject(cam.project(X), cam.depth(X)), X, atol=1e-10)
    d = cam.view_direction
    assert np.isclose(np.linalg.norm(d), 1.0)
    # The view direction is the projection's kernel: moving along it keeps (u, v).
    assert np.allclose(cam.project(X + 0.05 * d), cam.project(X), atol=1e-9)


def test_decompose_round_trip(rng):
    R = Rotation.from_euler("yxz", [0.3, -0.2, 0.1]).as_matrix()
    R = np.diag([1.0, -1.0, -1.0]) @ R  # rows: u right, v down, z away from camera
    cam = AffineCamera.scaled_orthographic(R, 1800.0, [250.0, 240.0], image_size=(512, 480))
    R2, s2, t2 = cam.decompose()
    assert np.allclose(R2, R, atol=1e-12)
    assert np.isclose(s2, 1800.0) and np.allclose(t2, [250, 240])
    assert np.isclose(np.linalg.det(R2), 1.0)
    assert np.allclose(R2[2], -cam.view_direction)


def test_nearest_scaled_orthographic_is_a_scaled_rotation(rng):
    P = _random_affine(rng)
    X = _face_points(rng, 51)
    x = X @ P[:, :3].T + P[:, 3]
    affine, rms_affine = estimate_affine_camera(x, X)
    ortho = nearest_scaled_orthographic(affine, x, X)
    block = ortho.P[:, :3]
    gram = block @ block.T
    assert np.isclose(gram[0, 1], 0, atol=1e-6 * gram[0, 0])
    assert np.isclose(gram[0, 0], gram[1, 1])
    # Refitting s, t can only improve on the bare projection of the affine block.
    bare = nearest_scaled_orthographic(affine)
    assert reprojection_rms(ortho, x, X) <= reprojection_rms(bare, x, X) + 1e-9
    assert rms_affine < 1e-9


def test_scaled_orthographic_truth_is_recovered_under_noise(rng):
    R = Rotation.from_euler("yx", [0.25, 0.1]).as_matrix()
    R = np.diag([1.0, -1.0, -1.0]) @ R
    truth = AffineCamera.scaled_orthographic(R, 2000.0, [256.0, 256.0])
    X = _face_points(rng, 51)
    x = truth.project(X) + rng.normal(scale=0.5, size=(51, 2))
    affine, _ = estimate_affine_camera(x, X)
    ortho = nearest_scaled_orthographic(affine, x, X)
    angle = np.degrees(np.arccos(np.clip(ortho.view_direction @ truth.view_direction, -1, 1)))
    assert angle < 3.0
    assert abs(ortho.decompose()[1] - 2000.0) < 40.0


def test_camera_from_landmarks_ignores_the_jaw(rng):
    lm3 = _face_points(rng, 68)
    R = np.diag([1.0, -1.0, -1.0]) @ Rotation.from_euler("y", 0.3).as_matrix()
    truth = AffineCamera.scaled_orthographic(R, 1500.0, [200.0, 210.0])
    lm2 = truth.project(lm3)
    lm2[:17] += rng.normal(scale=40.0, size=(17, 2))  # silhouette points slide on the face
    head = SimpleNamespace(landmarks=lm3)
    # chin_weight=0: the thesis's fit, on the 51 inner landmarks alone.
    cam, rms = camera_from_landmarks(lm2, head, image_size=(400, 420), chin_weight=0)
    assert np.allclose(cam.P, truth.P, atol=1e-6)
    assert rms < 1e-6
    assert cam.image_size == (400, 420)
    assert CAMERA_LANDMARKS.tolist() == list(range(17, 68))
    with pytest.raises(CameraError, match="68"):
        camera_from_landmarks(lm2[:60], head)
    for bad in (-0.1, float("nan"), "heavy"):
        with pytest.raises(CameraError, match="chin_weight"):
            camera_from_landmarks(lm2, head, chin_weight=bad)


def _root_error(camera, truth, roots) -> float:
    """RMS image distance (pixels) between the roots projected by two cameras."""
    d = camera.project(roots) - truth.project(roots)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def _jaw_frame(lm2):
    """Unit tangents and normals of the 17-point jaw contour in the image."""
    tangent = np.gradient(lm2[:17], axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    return tangent, np.column_stack([tangent[:, 1], -tangent[:, 0]])


def test_chin_constrains_across_the_contour_only():
    head = standard_head(n_roots=1000)
    roots = head.roots.astype(np.float64)
    truth = eval_camera(512, yaw_deg=30.0, pitch_deg=5.0)
    lm2 = truth.project(head.landmarks)
    cam, rms = camera_from_landmarks(lm2, head)
    assert _root_error(cam, truth, roots) < 1e-6 and rms < 1e-6
    tangent, normal = _jaw_frame(lm2)
    # A detector placing the chin points 3 px further along the outline: the fit barely
    # moves (the constraint is across the contour) ...
    slid = lm2.copy()
    slid[CHIN_CONTOUR] += 3.0 * tangent[CHIN_CONTOUR]
    assert _root_error(camera_from_landmarks(slid, head)[0], truth, roots) < 0.3
    # ... while an outline 3 px lower and wider is followed (the chin is used), and the
    # thesis fit (chin_weight=0) ignores both.
    across = lm2.copy()
    across[CHIN_CONTOUR] += 3.0 * normal[CHIN_CONTOUR]
    assert _root_error(camera_from_landmarks(across, head)[0], truth, roots) > 1.0
    assert _root_error(camera_from_landmarks(across, head, chin_weight=0)[0], truth,
                       roots) < 1e-6


def test_chin_points_without_a_tangent_are_left_out_not_fatal():
    """A detector that puts two jaw points on one pixel leaves the chin point between
    them without an outline direction: that point is left out of the fit (the camera
    stays exact on otherwise exact landmarks) instead of failing the portrait; with no
    chin point left the fit is the thesis fit."""
    head = standard_head(n_roots=1000)
    roots = head.roots.astype(np.float64)
    truth = eval_camera(512, yaw_deg=20.0)
    lm2 = truth.project(head.landmarks)
    one = lm2.copy()
    one[6] = one[4]  # point 5's neighbours coincide
    cam, _ = camera_from_landmarks(one, head)
    assert np.isfinite(cam.P).all()
    # Point 6, moved onto point 4, still pulls the fit a little (0.63 px measured); the
    # left-out point 5 does not break it.
    assert _root_error(cam, truth, roots) < 1.5
    flat = lm2.copy()
    flat[4:13] = flat[8]  # the whole chin on one pixel: no direction anywhere
    cam, _ = camera_from_landmarks(flat, head)
    assert np.allclose(cam.P, camera_from_landmarks(flat, head, chin_weight=0)[0].P)


def test_chin_reduces_the_pose_error_of_noisy_landmarks():
    """Known answer: landmarks of the standard head through a camera turned 30° (yaw) and
    5° (pitch), with 1.5 px of detector noise on the inner points and jaw points sliding
    ~4 px along the outline; the scalp roots land closer to where the true camera puts
    them with the chin's across-contour constraints than with the inner points alone."""
    head = standard_head(n_roots=1000)
    roots = head.roots.astype(np.float64)
    truth = eval_camera(512, yaw_deg=30.0, pitch_deg=5.0)
    rng = np.random.default_rng(7)
    old, new = [], []
    for _ in range(60):
        lm2 = truth.project(head.landmarks)
        lm2[17:] += rng.normal(scale=1.5, size=(51, 2))
        tangent, _ = _jaw_frame(lm2)
        lm2[:17] += tangent * rng.normal(scale=4.0, size=(17, 1))
        lm2[:17] += rng.normal(scale=0.5, size=(17, 2))
        old.append(_root_error(camera_from_landmarks(lm2, head, chin_weight=0)[0], truth,
                               roots))
        new.append(_root_error(camera_from_landmarks(lm2, head)[0], truth, roots))
    # Measured: 3.55 px mean without the chin, 3.29 px with it (seed 7).
    assert np.mean(new) < 3.4 < np.mean(old)
    assert np.mean(new) < 0.95 * np.mean(old)


def test_json_round_trip(tmp_path, rng):
    cam = AffineCamera(_random_affine(rng), image_size=(640, 480))
    data = json.loads(cam.to_json())
    assert set(data) == {"P", "image_size"} and len(data["P"]) == 2
    assert all(len(r) == 4 for r in data["P"]) and data["image_size"] == [640, 480]
    assert AffineCamera.from_json(cam.to_json()) == cam
    cam.save(tmp_path / "camera.json")
    assert AffineCamera.load(tmp_path / "camera.json") == cam


@pytest.mark.parametrize("text, message", [
    ("not json", "not valid JSON"),
    ("[1, 2]", "object"),
    ('{"image_size": [1, 2]}', "no 'P'"),
    ('{"P": [[1, 0, 0, 0], [0, 1, 0]]}', "two rows of four"),
    ('{"P": [[1, 0, 0, 0], [0, 1, 0, "a"]]}', "two rows of four"),
    ('{"P": [[1, 0, 0, 0], [0, 1, 0, true]]}', "two rows of four"),
    ('{"P": [[1, 0, 0, 0], [0, 1, 0, NaN]]}', "NaN"),
    ('{"P": [[1, 0, 0, 0], [2, 0, 0, 0]]}', "degenerate"),
    ('{"P": [[1, 0, 0, 0], [0, 1, 0, 0]], "image_size": [-5, 3]}', "positive"),
    ('{"P": [[1, 0, 0, 0], [0, 1, 0, 0]], "image_size": [5.5, 3]}', "positive"),
    ('{"P": [[1, 0, 0, 0], [0, 1, 0, 0]], "extra": 1}', "unknown"),
])
def test_bad_camera_json_is_rejected(text, message):
    with pytest.raises(CameraError, match=message) as info:
        AffineCamera.from_json(text)
    assert isinstance(info.value, Struct2HairError) and info.value.code == "invalid_camera"


def test_missing_camera_file(tmp_path):
    with pytest.raises(CameraError, match="does not exist"):
        AffineCamera.load(tmp_path / "nope.json")
