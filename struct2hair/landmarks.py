"""Face detection and the 68 iBUG facial landmarks of a portrait (thesis §5.1 step 1(a)).

Faces are found by dlib's HOG frontal face detector and their landmarks by the 68-point
shape predictor that ships with ``face_recognition_models`` (nothing is downloaded).
Both models are loaded once per process.

The detector runs on a copy of the image scaled so that its longer side is about
:data:`DETECTION_SIDE` pixels (large photos are shrunk for speed, small ones enlarged
because the HOG detector misses faces under ~40 pixels even with one pyramid
upsampling); detections scoring under :data:`MIN_SCORE` are dropped; boxes are mapped back to the
original image and the landmarks are predicted there, at full resolution.

Boxes are ``(left, top, right, bottom)`` in pixels of the input image; landmarks are
``(u, v)`` pixel coordinates in iBUG order (jaw 0-16, eyebrows 17-26, nose 27-35,
eyes 36-47, mouth 48-67).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np

from .errors import ImageError, NoFaceError

__all__ = ["detect_faces", "detect_landmarks", "select_face", "load_models", "DETECTION_SIDE",
           "MIN_SCORE"]

#: Longer side, in pixels, of the image copy the face detector sees.
DETECTION_SIDE = 640
#: dlib pyramid upsampling on that copy: 1 finds faces down to ~40 pixels (1/16 of it).
_UPSAMPLE = 1
#: Minimum detector score; weaker HOG hits are mostly clothing and background texture.
MIN_SCORE = 0.2

_MODELS: dict = {}
_MODELS_LOCK = threading.Lock()


def _models():
    """The dlib detector and shape predictor, loaded on first use."""
    with _MODELS_LOCK:
        if not _MODELS:
            import dlib
            import face_recognition_models

            _MODELS["detector"] = dlib.get_frontal_face_detector()
            _MODELS["predictor"] = dlib.shape_predictor(
                face_recognition_models.pose_predictor_model_location())
        return _MODELS["detector"], _MODELS["predictor"]


def load_models() -> None:
    """Load the detector and the 68-point predictor now (about a second, once per process).

    Called by :class:`~struct2hair.pipeline.Pipeline` so that the first job does not pay
    for it; otherwise the first detection loads them.
    """
    _models()


def _as_gray_uint8(image) -> np.ndarray:
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 4:
        arr = arr[..., :3]
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise ImageError(f"expected an (H, W) or (H, W, 3) image, got shape {arr.shape}")
    if arr.shape[0] < 16 or arr.shape[1] < 16:
        raise ImageError(f"image of {arr.shape[1]}x{arr.shape[0]} pixels is too small to hold "
                         "a face")
    if arr.dtype != np.uint8:
        if np.issubdtype(arr.dtype, np.floating) and arr.size and np.nanmax(arr) <= 1.0:
            arr = arr * 255.0
        arr = np.clip(np.nan_to_num(arr.astype(np.float64)), 0, 255).astype(np.uint8)
    if arr.ndim == 3:
        # ITU-R BT.601 luma, as cv2 / PIL compute it.
        arr = (arr[..., 0] * 0.299 + arr[..., 1] * 0.587 + arr[..., 2] * 0.114 + 0.5)
        arr = arr.astype(np.uint8)
    return np.ascontiguousarray(arr)


def _detection_scale(shape: tuple[int, int]) -> float:
    """Factor applied to the image before detection (< 1 shrinks, > 1 enlarges)."""
    return min(DETECTION_SIDE / max(shape), 4.0)


def detect_faces(image) -> list[tuple[int, int, int, int]]:
    """Boxes of the frontal faces in a portrait, largest first.

    Parameters
    ----------
    image : array_like, shape (H, W, 3) or (H, W)
        RGB or grey portrait, ``uint8`` (floats in [0, 1] are accepted).

    Returns
    -------
    list of (left, top, right, bottom)
        Face boxes in pixels of ``image``, sorted by decreasing area (ties: left to
        right); empty when no face is found.

    Raises
    ------
    ImageError
        If ``image`` is not an image.

    Examples
    --------
    >>> from skimage import data
    >>> boxes = detect_faces(data.astronaut())
    >>> len(boxes), 150 < boxes[0][0] < 200
    (1, True)
    """
    gray = _as_gray_uint8(image)
    import cv2

    scale = _detection_scale(gray.shape)
    small = gray
    if abs(scale - 1.0) > 1e-3:
        size = (max(1, round(gray.shape[1] * scale)), max(1, round(gray.shape[0] * scale)))
        interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        small = cv2.resize(gray, size, interpolation=interp)
    detector, _ = _models()
    rects, scores, _ = detector.run(small, _UPSAMPLE, 0.0)
    h, w = gray.shape
    boxes = []
    for r, score in zip(rects, scores, strict=True):
        if score < MIN_SCORE:
            continue
        left = int(np.clip(round(r.left() / scale), 0, w - 1))
        top = int(np.clip(round(r.top() / scale), 0, h - 1))
        right = int(np.clip(round(r.right() / scale), left + 1, w))
        bottom = int(np.clip(round(r.bottom() / scale), top + 1, h))
        boxes.append((left, top, right, bottom))
    boxes.sort(key=lambda b: (-(b[2] - b[0]) * (b[3] - b[1]), b[0], b[1]))
    return boxes


def select_face(boxes: Sequence, face=None) -> tuple[int, int, int, int]:
    """Pick one face box: the largest, the ``face``-th largest, or a given box.

    Parameters
    ----------
    boxes : sequence of (left, top, right, bottom)
        Detected boxes, largest first (as :func:`detect_faces` returns them).
    face : int or (left, top, right, bottom), optional
        ``None`` for the largest face, an index into ``boxes``, or an explicit box in
        pixels (used as is, even when no face was detected).

    Returns
    -------
    (left, top, right, bottom)

    Raises
    ------
    NoFaceError
        When ``boxes`` is empty (and no box was given) or the index does not exist;
        ``details["faces"]`` lists the boxes found.
    """
    found = [list(map(int, b)) for b in boxes]
    if face is not None and not isinstance(face, (int, np.integer)):
        box = _validate_box(face)
        return box
    if not found:
        raise NoFaceError("no face was found in the portrait (a frontal, upright face of at "
                          "least ~40 pixels is needed)", details={"faces": []})
    index = 0 if face is None else int(face)
    if not 0 <= index < len(found):
        raise NoFaceError(f"face {index} was requested but the portrait has {len(found)} "
                          f"face(s) (indices 0..{len(found) - 1}, largest first)",
                          details={"faces": found})
    return tuple(found[index])


def _validate_box(box) -> tuple[int, int, int, int]:
    try:
        values = [float(v) for v in box]
    except (TypeError, ValueError):
        raise NoFaceError(f"a face box must be (left, top, right, bottom), got {box!r}",
                          details={"faces": []}) from None
    if len(values) != 4 or not np.isfinite(values).all():
        raise NoFaceError(f"a face box must be four finite numbers, got {box!r}",
                          details={"faces": []})
    left, top, right, bottom = (int(round(v)) for v in values)
    if right - left < 8 or bottom - top < 8:
        raise NoFaceError(f"face box {box!r} is empty or smaller than 8 pixels",
                          details={"faces": []})
    return left, top, right, bottom


def detect_landmarks(image, face=None) -> np.ndarray:
    """The 68 iBUG landmarks of one face of a portrait.

    Parameters
    ----------
    image : array_like, shape (H, W, 3) or (H, W)
        RGB or grey portrait, ``uint8``.
    face : int or (left, top, right, bottom), optional
        Which face: ``None`` for the largest, an index into the faces sorted by
        decreasing area, or an explicit box in pixels (skips detection).

    Returns
    -------
    ndarray, shape (68, 2), float64
        ``(u, v)`` landmark positions in pixels of ``image``, iBUG order.

    Raises
    ------
    NoFaceError
        When no face is found or the requested one does not exist
        (``details["faces"]`` = the boxes found).
    ImageError
        If ``image`` is not an image.

    References
    ----------
    Thesis §5.1 step 1(a); Kazemi & Sullivan (2014) ensemble of regression trees
    (dlib's shape predictor); iBUG 300-W 68-point markup.

    Examples
    --------
    >>> from skimage import data
    >>> lm = detect_landmarks(data.astronaut())
    >>> lm.shape, bool(lm[36, 0] < lm[45, 0])   # right eye corner left of left eye corner
    ((68, 2), True)
    """
    gray = _as_gray_uint8(image)
    if face is None or isinstance(face, (int, np.integer)):
        box = select_face(detect_faces(gray), face)
    else:
        box = _validate_box(face)
    import dlib

    _, predictor = _models()
    shape = predictor(gray, dlib.rectangle(*box))
    pts = np.array([[p.x, p.y] for p in shape.parts()], dtype=np.float64)
    return pts
