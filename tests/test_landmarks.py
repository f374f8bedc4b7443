"""Face detection and 68-point landmarks on real portraits shipped by installed packages."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from struct2hair.errors import ImageError, NoFaceError
from struct2hair.landmarks import detect_faces, detect_landmarks


def _check_face_layout(lm, box):
    """iBUG geometry: brows above eyes above nose tip above mouth; inside the face box."""
    left, top, right, bottom = box
    width = right - left
    assert lm.shape == (68, 2)
    brows, eyes = lm[17:27, 1].mean(), lm[36:48, 1].mean()
    nose_tip, mouth = lm[30, 1], lm[48:68, 1].mean()
    assert brows < eyes < nose_tip < mouth
    # Subject's right eye (36-41) is on the image left.
    assert lm[36:42, 0].mean() < lm[42:48, 0].mean()
    assert np.all(lm[:, 0] > left - 0.3 * width) and np.all(lm[:, 0] < right + 0.3 * width)
    assert np.all(lm[:, 1] > top - 0.3 * width) and np.all(lm[:, 1] < bottom + 0.3 * width)
    # Eye distance is a sensible fraction of the face box.
    ocular = np.linalg.norm(lm[36:42].mean(0) - lm[42:48].mean(0))
    assert 0.25 * width < ocular < 0.7 * width


def test_astronaut_landmarks(astronaut):
    boxes = detect_faces(astronaut)
    assert len(boxes) == 1
    lm = detect_landmarks(astronaut)
    _check_face_layout(lm, boxes[0])


def test_grace_hopper_landmarks(grace_hopper_path):
    image = np.asarray(Image.open(grace_hopper_path).convert("RGB"))
    boxes = detect_faces(image)
    assert len(boxes) >= 1
    _check_face_layout(detect_landmarks(image), boxes[0])


def test_scale_invariance_large_and_small(astronaut):
    """Large images are detected on a shrunk copy, small ones on an enlarged copy."""
    base = detect_landmarks(astronaut)
    big = np.asarray(Image.fromarray(astronaut).resize((1536, 1536), Image.BILINEAR))
    small = np.asarray(Image.fromarray(astronaut).resize((200, 200), Image.BILINEAR))
    lm_big = detect_landmarks(big) / 3.0
    lm_small = detect_landmarks(small) * (512 / 200)
    scale = np.linalg.norm(base[36] - base[45])
    assert np.mean(np.linalg.norm(lm_big - base, axis=1)) < 0.05 * scale
    assert np.mean(np.linalg.norm(lm_small - base, axis=1)) < 0.12 * scale


def test_explicit_box_and_grey_input(astronaut):
    box = detect_faces(astronaut)[0]
    grey = (astronaut @ [0.299, 0.587, 0.114]).astype(np.uint8)
    by_box = detect_landmarks(grey, face=box)
    auto = detect_landmarks(astronaut)
    assert np.abs(by_box - auto).max() < 3.0


def test_two_faces_sorted_by_area_and_selectable(astronaut):
    """A canvas with the portrait at full and at half size: two faces, largest first."""
    half = np.asarray(Image.fromarray(astronaut).resize((256, 256), Image.BILINEAR))
    canvas = np.full((512, 800, 3), 128, np.uint8)
    canvas[:, :512] = astronaut
    canvas[128:384, 530:786] = half
    boxes = detect_faces(canvas)
    assert len(boxes) == 2
    areas = [(b[2] - b[0]) * (b[3] - b[1]) for b in boxes]
    assert areas[0] > areas[1]
    assert boxes[0][2] <= 512 and boxes[1][0] >= 512
    second = detect_landmarks(canvas, face=1)
    assert second[:, 0].min() > 512
    with pytest.raises(NoFaceError) as info:
        detect_landmarks(canvas, face=2)
    assert info.value.code == "no_face"
    assert info.value.details["faces"] == [list(b) for b in boxes]


def test_no_face():
    from skimage import data

    with pytest.raises(NoFaceError, match="no face") as info:
        detect_landmarks(data.coffee())
    assert info.value.details["faces"] == []


@pytest.mark.parametrize("image", [np.zeros(100), np.zeros((4, 4, 3)), np.zeros((50, 50, 2))])
def test_bad_images(image):
    with pytest.raises(ImageError):
        detect_faces(image)


def test_bad_box(astronaut):
    with pytest.raises(NoFaceError, match="box"):
        detect_landmarks(astronaut, face=(10, 10, 12))


# --------------------------------------------------------------------------- find_face
def _eye_span(lm: np.ndarray) -> float:
    return float(np.linalg.norm(lm[36:42].mean(axis=0) - lm[42:48].mean(axis=0)))


def _rolled(image: np.ndarray, degrees: float):
    import cv2

    h, w = image.shape[:2]
    mat = cv2.getRotationMatrix2D((w / 2, h / 2), degrees, 1.0)
    return cv2.warpAffine(image, mat, (w, h), borderMode=cv2.BORDER_CONSTANT), mat


@pytest.mark.parametrize("degrees", [30.0, -30.0, 45.0])
def test_rolled_face_is_found_with_upright_accuracy(astronaut, degrees):
    """A head rolled by ±30° (and 45°, past dlib's HOG detector) gets the landmarks the
    upright face has, rotated: mean error under 5 % of the eye span."""
    from struct2hair.landmarks import find_face

    upright = detect_landmarks(astronaut)
    image, mat = _rolled(astronaut, degrees)
    found = find_face(image)
    expected = upright @ mat[:, :2].T + mat[:, 2]
    err = np.linalg.norm(found.landmarks - expected, axis=1)
    assert err.mean() < 0.05 * _eye_span(upright)
    assert found.normalised and found.landmarks_from == "dlib"
    # cv2 turns the picture counter-clockwise for a positive angle: roll = -angle.
    assert abs(found.roll_deg + degrees) < 8.0
    if abs(degrees) > 40:
        assert found.detector.startswith("mediapipe")


@pytest.mark.parametrize("face_px", [50, 36])
def test_small_face_in_a_large_picture(astronaut, face_px):
    """A 50 px face (and a 36 px one, which dlib's detector misses and mediapipe's finds on
    a tile) in a 1024 px picture: landmarks within 5 % of the eye span of the scaled ones."""
    import cv2

    from struct2hair.landmarks import find_face

    upright = detect_landmarks(astronaut)
    box = detect_faces(astronaut)[0]
    scale = face_px / (box[2] - box[0])
    small = cv2.resize(astronaut, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    canvas = np.full((1024, 1024, 3), 110, np.uint8)
    top, left = 520, 380
    canvas[top:top + small.shape[0], left:left + small.shape[1]] = small
    found = find_face(canvas)
    expected = upright * scale + np.array([left, top])
    err = np.linalg.norm(found.landmarks - expected, axis=1)
    assert err.mean() < 0.05 * _eye_span(expected)
    if face_px < 40:
        assert not detect_faces(canvas)
        assert found.detector == "mediapipe_full+tiled"


def test_mesh_to_ibug_matches_dlib_on_a_sample(astronaut):
    """The documented 468 → 68 table puts the mesh points near dlib's (mean < 8 % of the
    eye span) and mirrors left and right (jaw, eyebrows, eyes swap under a flip)."""
    from struct2hair.landmarks import MESH_TO_IBUG, mesh_to_ibug
    from struct2hair.mp_graphs import GRAPHS

    h, w = astronaut.shape[:2]
    mesh = GRAPHS.process("face_mesh", astronaut).multi_face_landmarks[0]
    pts = np.array([(p.x * w, p.y * h) for p in mesh.landmark])
    mapped = mesh_to_ibug(pts)
    ref = detect_landmarks(astronaut)
    assert len(MESH_TO_IBUG) == 68 and len(set(MESH_TO_IBUG)) == 68
    assert np.linalg.norm(mapped - ref, axis=1).mean() < 0.08 * _eye_span(ref)
    assert mapped[0, 0] < mapped[8, 0] < mapped[16, 0]
    with pytest.raises(ImageError):
        mesh_to_ibug(np.zeros((10, 2)))


def test_no_face_is_reported_quickly_with_what_was_tried():
    from skimage import data

    from struct2hair.landmarks import find_face

    with pytest.raises(NoFaceError) as info:
        find_face(np.full((600, 800, 3), 90, np.uint8))
    assert info.value.code == "no_face"
    with pytest.raises(NoFaceError):
        find_face(data.coffee())


def test_find_face_records_the_other_faces(astronaut):
    from struct2hair.landmarks import find_face

    pair = np.concatenate([astronaut, astronaut[::2, ::2].repeat(2, 0).repeat(2, 1)], axis=1)
    found = find_face(pair)
    assert found.detector == "dlib" and len(found.other_faces) == 1
    second = find_face(pair, 1)
    assert second.box == found.other_faces[0] and second.other_faces == [found.box]
    assert found.to_dict()["other_faces"] == [list(found.other_faces[0])]


def test_landmarks_follow_a_slightly_resized_or_shifted_photo(astronaut, grace_hopper_path):
    """The same face rescaled by 0.9-1.1 and shifted by a few pixels: the inner landmarks,
    mapped back, stay put within a small fraction of the eye span.  One start of dlib's
    cascade spreads 0.0072 (astronaut) and 0.0151 (grace_hopper) eye spans RMS here; the
    mean over the nine box shifts 0.0040 and 0.0061."""
    import cv2

    photos = [astronaut, np.asarray(Image.open(grace_hopper_path).convert("RGB"))]
    changes = [(1.0, 0, 0), (0.9, 0, 0), (0.95, 3, 1), (1.05, -2, 3), (1.1, 1, -2), (1.0, 4, 4)]
    spreads = []
    for photo in photos:
        h, w = photo.shape[:2]
        points = []
        for scale, dx, dy in changes:
            warp = np.array([[scale, 0, dx], [0, scale, dy]], float)
            moved = cv2.warpAffine(photo, warp, (int(w * scale) + 8, int(h * scale) + 8),
                                   flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            points.append((detect_landmarks(moved)[17:] - [dx, dy]) / scale)
        points = np.asarray(points)
        eye_span = np.linalg.norm(points[0, 19] - points[0, 28])  # iBUG 36 and 45
        spread = np.sqrt(np.mean(np.sum((points - points.mean(axis=0)) ** 2, axis=-1)))
        spreads.append(spread / eye_span)
    assert max(spreads) < 0.0075 and np.mean(spreads) < 0.006, spreads
