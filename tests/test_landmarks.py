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
