"""Face detection and the 68 iBUG facial landmarks of a portrait (thesis §5.1 step 1(a)).

Faces are found by dlib's HOG frontal face detector and their landmarks by the 68-point
shape predictor that ships with ``face_recognition_models`` (nothing is downloaded).
Both models are loaded once per process.

:func:`find_face` does not give up where the HOG detector does (rolled heads, faces
under ~40 pixels, some real photos): it falls back on mediapipe's BlazeFace detectors
(short and full range, shipped in the mediapipe wheel), run on the whole image, on the
image rotated by ±45° and on overlapping tiles (which upsample small faces to the
detector's input size).  Each face is then *normalised*: rotated upright (its roll
undone from the eye keypoints) and scaled to a face width of :data:`_NORMAL_FACE_PX`
pixels; dlib's predictor runs there and the landmarks are mapped back.  When dlib finds
no face even there, mediapipe's face mesh gives the landmarks, through the 468 → 68
correspondence :data:`MESH_TO_IBUG`.  A dlib face rolled by more than
:data:`_ROLL_REFINE_DEG` is normalised the same way (the predictor is trained on
upright faces).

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

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import ImageError, InputError, NoFaceError

__all__ = ["detect_faces", "detect_landmarks", "select_face", "load_models", "DETECTION_SIDE",
           "MIN_SCORE", "FaceFinding", "find_face", "find_faces", "MESH_TO_IBUG",
           "mesh_to_ibug", "check_landmarks_uv"]

#: Longer side, in pixels, of the image copy the face detector sees.
DETECTION_SIDE = 640
#: dlib pyramid upsampling on that copy: 1 finds faces down to ~40 pixels (1/16 of it).
_UPSAMPLE = 1
#: Minimum detector score; weaker HOG hits are mostly clothing and background texture.
MIN_SCORE = 0.2

_MODELS: dict = {}
_MODELS_LOCK = threading.Lock()


def check_landmarks_uv(landmarks_uv) -> tuple[np.ndarray, float]:
    """The 68 iBUG landmarks of a face in an image, checked, and its eye span.

    Parameters
    ----------
    landmarks_uv : array_like (68, 2)
        ``(u, v)`` pixel coordinates in iBUG order.

    Returns
    -------
    landmarks : ndarray (68, 2), float64
    ocular : float
        Distance between the outer eye corners (points 36 and 45), pixels.

    Raises
    ------
    InputError
        Not 68 finite ``(u, v)`` points, or the outer eye corners coincide.
    """
    lm = np.asarray(landmarks_uv, np.float64)
    if lm.shape != (68, 2) or not np.isfinite(lm).all():
        raise InputError(f"landmarks_uv must be 68 finite (u, v) points, got shape "
                         f"{lm.shape}" + ("" if lm.shape != (68, 2) else " with NaN or inf"))
    ocular = float(np.linalg.norm(lm[36] - lm[45]))
    if ocular <= 0:
        raise InputError("the outer eye corners (landmarks 36 and 45) coincide")
    return lm, ocular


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
        # The [0, 1] vs [0, 255] rule of image_io (a resampled [0, 1] image overshoots).
        if np.issubdtype(arr.dtype, np.floating) and arr.size and np.nanmax(arr) <= 1.5:
            arr = arr * 255.0
        arr = np.clip(np.nan_to_num(arr.astype(np.float64)), 0, 255).astype(np.uint8)
    if arr.ndim == 3:
        import cv2

        # ITU-R BT.601 luma (cv2's fixed-point version: a fraction of numpy's time on a
        # 12-megapixel photo).
        arr = cv2.cvtColor(np.ascontiguousarray(arr), cv2.COLOR_RGB2GRAY)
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
    """The 68 iBUG landmarks of one face of a portrait (:func:`find_face`'s).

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
    return find_face(image, face).landmarks


# ----------------------------------------------------------------------------- find_face

#: mediapipe face-mesh vertex for each of the 68 iBUG points (index = iBUG point).
#: Chosen as the mesh vertex nearest, on average, to dlib's point on the package sample
#: portraits (skimage's astronaut and matplotlib's grace_hopper, mirrored and rolled by
#: ±10°, distances in eye spans): mean 0.05, worst 0.13 eye spans (the jaw ends, which
#: dlib places on the visible contour and the mesh on the surface).  Groups: jaw 0-16
#: (34 ... 152 ... 264), eyebrows 17-26 (70, 63, 105, 66, 107 | 336, 296, 334, 293,
#: 300), nose bridge 27-30 (168, 197, 5, 4) and base 31-35 (59, 99, 2, 250, 305), eyes
#: 36-47 (7, 159, 158, 155, 153, 144 | 382, 385, 386, 249, 373, 380), outer lips 48-59
#: (61 ... 291 ... 91), inner lips 60-67 (62, 38, 13, 312, 408, 317, 15, 86).
MESH_TO_IBUG = (
    34, 227, 147, 58, 172, 150, 149, 148, 152, 377, 378, 379, 397, 288, 376, 352, 264,
    70, 63, 105, 66, 107, 336, 296, 334, 293, 300,
    168, 197, 5, 4, 59, 99, 2, 250, 305,
    7, 159, 158, 155, 153, 144, 382, 385, 386, 249, 373, 380,
    61, 74, 37, 11, 267, 269, 291, 405, 314, 17, 84, 91,
    62, 38, 13, 312, 408, 317, 15, 86,
)

#: Face width (pixels) of the normalised crop the predictor sees: well above the HOG
#: detector's ~80 px comfort zone, and the predictor's own training scale.
_NORMAL_FACE_PX = 160
#: Side of the normalised crop, in face widths (room for the detector's context).
_NORMAL_CROP_FACES = 3.0
#: dlib faces rolled more than this are re-predicted upright.
_ROLL_REFINE_DEG = 10.0
#: Rotations (degrees) of the whole image tried when BlazeFace finds nothing upright.
_ROTATIONS_DEG = (45.0, -45.0)
#: Tile sides, as fractions of the image's long side, for faces too small for the
#: detectors' 128 / 192 px input; tiles overlap by half.
_TILE_FRACTIONS = (0.5, 0.25)
#: Smallest tile side in pixels (below it the tile holds no more detail than the image).
_MIN_TILE_PX = 160
#: Two detections overlapping this much (intersection over union) are one face.
_SAME_FACE_IOU = 0.3
#: Shifts of the face box, in box widths (across) and box heights (down), whose
#: predictions are averaged (a 3 × 3 grid).
#: dlib's predictor is a cascade of regression trees started from the mean shape placed
#: in the box; where it ends depends on that start by a pixel or two per point (more on
#: the nose and brows, which set the head's pitch), and it returns whole pixels.  The
#: mean over the nine starts cut the error of the camera fitted to the landmarks (its
#: projected scalp roots against the true camera's) from 4.3 to 3.8 px RMS on the tune
#: set's synthetic portraits (512², master seed 1); 27 starts (box scales 0.93-1.07 too)
#: did no better.
_BOX_SHIFTS = (-0.04, 0.0, 0.04)


def mesh_to_ibug(mesh_points) -> np.ndarray:
    """The 68 iBUG landmarks of a mediapipe face mesh (:data:`MESH_TO_IBUG`).

    Parameters
    ----------
    mesh_points : array_like, shape (468, 2) or (478, 2)
        Face-mesh vertices ``(u, v)`` in pixels.

    Returns
    -------
    ndarray, shape (68, 2), float64
    """
    pts = np.asarray(mesh_points, np.float64)
    if pts.ndim != 2 or pts.shape[0] < 468 or pts.shape[1] != 2:
        raise ImageError(f"a face mesh has 468 (u, v) vertices, got shape {pts.shape}")
    return pts[list(MESH_TO_IBUG)].copy()


@dataclass
class FaceFinding:
    """One face found in a portrait, with its landmarks and how it was found.

    Attributes
    ----------
    landmarks : ndarray, shape (68, 2), float64
        iBUG landmarks ``(u, v)`` in pixels of the portrait.
    box : tuple of int
        ``(left, top, right, bottom)`` of the face as detected, pixels.
    detector : str
        Who found it: ``"dlib"``, ``"mediapipe_short"``, ``"mediapipe_full"``
        (suffixed ``"+rotated"`` / ``"+tiled"`` when found on a rotated image or a tile),
        or ``"given"`` (a box given by the caller).
    landmarks_from : str
        ``"dlib"`` (the 68-point predictor, on the normalised face when ``normalised``)
        or ``"face_mesh"`` (mediapipe's mesh through :data:`MESH_TO_IBUG`).
    roll_deg : float
        In-plane rotation of the face (degrees, positive = clockwise in the image), from
        the eye centres.
    normalised : bool
        Whether the landmarks were predicted on the upright, rescaled face.
    score : float or None
        Detector confidence.
    other_faces : list of tuple
        Boxes of the other faces found, largest first (indices for ``face_index`` are
        positions in ``[box] + other_faces`` sorted by area, see :func:`find_faces`).
    """

    landmarks: np.ndarray
    box: tuple[int, int, int, int]
    detector: str
    landmarks_from: str = "dlib"
    roll_deg: float = 0.0
    normalised: bool = False
    score: float | None = None
    other_faces: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-ready summary (no landmarks)."""
        return {"detector": self.detector, "landmarks_from": self.landmarks_from,
                "box": [int(v) for v in self.box], "roll_deg": round(float(self.roll_deg), 2),
                "normalised": bool(self.normalised),
                "score": None if self.score is None else round(float(self.score), 3),
                "other_faces": [[int(v) for v in b] for b in self.other_faces]}


@dataclass
class _Candidate:
    box: tuple[int, int, int, int]
    detector: str
    score: float
    eyes: np.ndarray | None = None  # (2, 2): subject's right eye, left eye (u, v)

    @property
    def area(self) -> float:
        return float((self.box[2] - self.box[0]) * (self.box[3] - self.box[1]))


def _as_rgb_uint8(image) -> np.ndarray:
    arr = np.asarray(image)
    gray = _as_gray_uint8(arr)  # validates
    if arr.ndim == 2:
        return np.repeat(gray[:, :, None], 3, axis=2)
    arr = arr[..., :3]
    if arr.dtype != np.uint8:
        arr = _float_rgb_to_uint8(arr)
    return np.ascontiguousarray(arr)


def _float_rgb_to_uint8(arr: np.ndarray) -> np.ndarray:
    arr = np.nan_to_num(arr.astype(np.float64))
    if arr.size and arr.max() <= 1.5:
        arr = arr * 255.0
    return np.clip(arr + 0.5, 0, 255).astype(np.uint8)


def _box_iou(a, b) -> float:
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _blazeface(rgb: np.ndarray, graph: str, inverse=None, offset=(0, 0),
               label: str = "") -> list[_Candidate]:
    """BlazeFace detections of ``rgb`` mapped to the portrait (by ``inverse``, a 2x3
    affine, or by ``offset`` for a tile)."""
    from .mp_graphs import GRAPHS

    h, w = rgb.shape[:2]
    result = GRAPHS.process(graph, rgb)
    out = []
    for det in result.detections or []:
        rel = det.location_data.relative_bounding_box
        corners = np.array([[rel.xmin * w, rel.ymin * h],
                            [(rel.xmin + rel.width) * w, rel.ymin * h],
                            [rel.xmin * w, (rel.ymin + rel.height) * h],
                            [(rel.xmin + rel.width) * w, (rel.ymin + rel.height) * h]])
        kps = det.location_data.relative_keypoints
        eyes = np.array([[kps[0].x * w, kps[0].y * h], [kps[1].x * w, kps[1].y * h]]) \
            if len(kps) >= 2 else None
        if inverse is not None:
            corners = corners @ inverse[:, :2].T + inverse[:, 2]
            if eyes is not None:
                eyes = eyes @ inverse[:, :2].T + inverse[:, 2]
        else:
            corners = corners + np.asarray(offset, np.float64)
            if eyes is not None:
                eyes = eyes + np.asarray(offset, np.float64)
        # An axis-aligned box around the (possibly rotated) detection, as wide as it.
        centre = corners.mean(axis=0)
        side = float(rel.width * w)
        box = (int(round(centre[0] - side / 2)), int(round(centre[1] - side / 2)),
               int(round(centre[0] + side / 2)), int(round(centre[1] + side / 2)))
        if side >= 8:
            out.append(_Candidate(box, graph.replace("face_detection", "mediapipe") + label,
                                  float(det.score[0]), eyes))
    return out


def _mediapipe_candidates(rgb: np.ndarray) -> list[_Candidate]:
    """BlazeFace on the image, then rotated, then on tiles, until something is found."""
    import cv2

    h, w = rgb.shape[:2]
    found = _blazeface(rgb, "face_detection_short") + _blazeface(rgb, "face_detection_full")
    if not found:
        centre = (w / 2.0, h / 2.0)
        for deg in _ROTATIONS_DEG:
            rot = cv2.getRotationMatrix2D(centre, deg, 1.0)
            turned = cv2.warpAffine(rgb, rot, (w, h), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT)
            inverse = cv2.invertAffineTransform(rot)
            for graph in ("face_detection_short", "face_detection_full"):
                found += _blazeface(turned, graph, inverse=inverse, label="+rotated")
    if not found:
        long_side = max(h, w)
        for frac in _TILE_FRACTIONS:
            side = int(round(frac * long_side))
            if side < _MIN_TILE_PX:
                break
            step = side // 2
            for top in range(0, max(h - side, 0) + 1, step):
                for left in range(0, max(w - side, 0) + 1, step):
                    tile = np.ascontiguousarray(rgb[top:top + side, left:left + side])
                    found += _blazeface(tile, "face_detection_full", offset=(left, top),
                                        label="+tiled")
            if found:
                break
    # One candidate per face: the most confident of overlapping detections.
    found.sort(key=lambda c: -c.score)
    kept: list[_Candidate] = []
    for cand in found:
        if all(_box_iou(cand.box, k.box) < _SAME_FACE_IOU for k in kept):
            kept.append(cand)
    return kept


def _roll_from_eyes(right_eye, left_eye) -> float:
    """Roll in degrees (clockwise positive, image v down) of the line between the eyes."""
    d = np.asarray(left_eye, np.float64) - np.asarray(right_eye, np.float64)
    return math.degrees(math.atan2(d[1], d[0]))


def _normalising_transform(centre, face_width: float, roll_deg: float):
    """2x3 affine taking the portrait to an upright crop with the face centred and
    :data:`_NORMAL_FACE_PX` wide, and the crop's side."""
    import cv2

    side = int(round(_NORMAL_FACE_PX * _NORMAL_CROP_FACES))
    scale = _NORMAL_FACE_PX / max(face_width, 1.0)
    # cv2's positive angle turns the picture counter-clockwise, undoing a clockwise roll.
    mat = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), roll_deg, scale)
    mat[:, 2] += np.array([side / 2.0, side / 2.0]) - np.asarray(centre, np.float64)
    return mat, side


def _predict(predictor, gray: np.ndarray, box) -> np.ndarray:
    """dlib's 68 points for one face box, averaged over the box shifts of
    :data:`_BOX_SHIFTS` (the cascade's start; see there), in pixels, float64.

    References
    ----------
    Kazemi & Sullivan (2014), *One millisecond face alignment with an ensemble of
    regression trees*; Dollár, Welinder & Perona (2010), *Cascaded pose regression*
    (several starts of a cascade, combined).
    """
    import dlib

    left, top, right, bottom = (float(v) for v in box)
    width, height = right - left, bottom - top
    shapes = []
    for dy in _BOX_SHIFTS:
        for dx in _BOX_SHIFTS:
            ox, oy = dx * width, dy * height
            rect = dlib.rectangle(int(round(left + ox)), int(round(top + oy)),
                                  int(round(right + ox)), int(round(bottom + oy)))
            shape = predictor(gray, rect)
            shapes.append([[p.x, p.y] for p in shape.parts()])
    return np.mean(np.asarray(shapes, dtype=np.float64), axis=0)


def _landmarks_normalised(rgb: np.ndarray, gray: np.ndarray, centre, face_width: float,
                          roll_deg: float):
    """Landmarks predicted on the upright, rescaled face; ``(points, source)`` or None."""
    import cv2

    mat, side = _normalising_transform(centre, face_width, roll_deg)
    inverse = cv2.invertAffineTransform(mat)
    crop_gray = cv2.warpAffine(gray, mat, (side, side), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE)
    detector, predictor = _models()
    rects, scores, _ = detector.run(crop_gray, 0, 0.0)
    mid = np.array([side / 2.0, side / 2.0])
    best = None
    for r, score in zip(rects, scores, strict=True):
        c = np.array([(r.left() + r.right()) / 2.0, (r.top() + r.bottom()) / 2.0])
        dist = float(np.linalg.norm(c - mid))
        if score >= MIN_SCORE and dist < 0.5 * _NORMAL_FACE_PX and \
                (best is None or dist < best[0]):
            best = (dist, r)
    if best is not None:
        r = best[1]
        pts = _predict(predictor, crop_gray, (r.left(), r.top(), r.right(), r.bottom()))
        return pts @ inverse[:, :2].T + inverse[:, 2], "dlib"
    from .mp_graphs import GRAPHS

    crop_rgb = cv2.warpAffine(rgb, mat, (side, side), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)
    result = GRAPHS.process("face_mesh", crop_rgb)
    best = None
    for face in result.multi_face_landmarks or []:
        mesh = np.array([(p.x * side, p.y * side) for p in face.landmark], np.float64)
        dist = float(np.linalg.norm(mesh.mean(axis=0) - mid))
        if dist < 0.5 * _NORMAL_FACE_PX and (best is None or dist < best[0]):
            best = (dist, mesh)
    if best is None:
        return None
    pts = mesh_to_ibug(best[1])
    return pts @ inverse[:, :2].T + inverse[:, 2], "face_mesh"


def _eye_roll(landmarks: np.ndarray) -> float:
    return _roll_from_eyes(landmarks[36:42].mean(axis=0), landmarks[42:48].mean(axis=0))


def _face_width(landmarks: np.ndarray) -> float:
    return float(np.linalg.norm(landmarks[0] - landmarks[16]))


def find_faces(image) -> list[tuple[tuple[int, int, int, int], str, float, np.ndarray | None]]:
    """Every face of a portrait: dlib's, or, when it finds none, mediapipe's.

    Parameters
    ----------
    image : array_like, shape (H, W, 3) or (H, W)
        The portrait, ``uint8`` (floats in [0, 1] accepted).

    Returns
    -------
    list of (box, detector, score, eyes)
        Largest first; ``box`` = ``(left, top, right, bottom)`` pixels, ``eyes`` the
        (2, 2) eye keypoints of a mediapipe detection (None for dlib).

    Raises
    ------
    ImageError
        If ``image`` is not an image.
    """
    gray = _as_gray_uint8(image)
    boxes = detect_faces(gray)
    if boxes:
        return [(tuple(b), "dlib", 1.0, None) for b in boxes]
    cands = _mediapipe_candidates(_as_rgb_uint8(image))
    cands.sort(key=lambda c: (-c.area, c.box[0], c.box[1]))
    return [(c.box, c.detector, c.score, c.eyes) for c in cands]


def find_face(image, face=None) -> FaceFinding:
    """Find one face of a portrait and its 68 iBUG landmarks, trying hard.

    dlib's HOG detector first; if it finds no face, mediapipe's BlazeFace (short and
    full range) on the image, on the image rotated by ±45° and on overlapping tiles
    (small faces).  The landmarks are dlib's predictor on the face made upright and
    :data:`_NORMAL_FACE_PX` wide (faces from mediapipe, and dlib faces rolled more than
    :data:`_ROLL_REFINE_DEG`), or mediapipe's face mesh through :data:`MESH_TO_IBUG`
    when dlib sees no face even there.

    Parameters
    ----------
    image : array_like, shape (H, W, 3) or (H, W)
        The portrait, ``uint8``.
    face : int or (left, top, right, bottom), optional
        ``None`` for the largest face, an index into the faces sorted by decreasing
        area, or an explicit box (skips detection).

    Returns
    -------
    FaceFinding

    Raises
    ------
    NoFaceError
        No face found by any detector (``code = "no_face"``, ``details["faces"]`` = the
        boxes found), or the requested index does not exist.
    ImageError
        If ``image`` is not an image.

    References
    ----------
    Thesis §5.1 step 1(a); Bazarevsky et al. (2019), BlazeFace; Kartynnik et al.
    (2019), the mediapipe face mesh; Kazemi & Sullivan (2014), dlib's predictor.

    Examples
    --------
    >>> from skimage import data
    >>> found = find_face(data.astronaut())
    >>> found.detector, found.landmarks.shape
    ('dlib', (68, 2))
    """
    gray = _as_gray_uint8(image)
    if face is not None and not isinstance(face, (int, np.integer)):
        box = _validate_box(face)
        faces = [(box, "given", None, None)]
        chosen = 0
    else:
        faces = find_faces(image)
        box = select_face([f[0] for f in faces], face)
        chosen = 0 if face is None else int(face)
    box, detector, score, eyes = faces[chosen]
    others = [tuple(int(v) for v in f[0]) for i, f in enumerate(faces) if i != chosen]
    if detector in ("dlib", "given"):
        _, predictor = _models()
        pts = _predict(predictor, gray, box)
        roll = _eye_roll(pts)
        if abs(roll) <= _ROLL_REFINE_DEG:
            return FaceFinding(pts, tuple(box), detector, "dlib", roll, False, score, others)
        refined = _landmarks_normalised(_as_rgb_uint8(image), gray, pts[17:].mean(axis=0),
                                        _face_width(pts), roll)
        if refined is None or refined[1] != "dlib":
            return FaceFinding(pts, tuple(box), detector, "dlib", roll, False, score, others)
        return FaceFinding(refined[0], tuple(box), detector, "dlib", _eye_roll(refined[0]),
                           True, score, others)
    rgb = _as_rgb_uint8(image)
    # The largest face whose landmarks can be placed (a detection that gives none is a
    # false alarm, e.g. texture on a rotated copy); an explicit index must work as is.
    order = [chosen] if face is not None else list(range(len(faces)))
    for i in order:
        box, detector, score, eyes = faces[i]
        refined = _landmarks_from_detection(rgb, gray, box, eyes)
        if refined is not None:
            others = [tuple(int(v) for v in f[0]) for j, f in enumerate(faces)
                      if j != i and j not in order[:order.index(i)]]
            pts, source = refined
            return FaceFinding(pts, tuple(int(v) for v in box), detector, source,
                               _eye_roll(pts), True, score, others)
    raise NoFaceError(
        "no face was found in the portrait: the detections "
        f"({', '.join(f'{f[1]} at {list(f[0])}' for f in faces)}) hold no face whose "
        "landmarks could be placed",
        details={"faces": [], "rejected_detections": [list(f[0]) for f in faces]})


def _landmarks_from_detection(rgb, gray, box, eyes):
    """Landmarks of a mediapipe detection: normalised from its box and eye keypoints,
    then once more from the landmarks found (a small or rotated face's keypoints are
    rough, and dlib's detector may only see the face once it is upright)."""
    centre = np.array([(box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0])
    # The eye keypoints are the subject's right eye (left in the image) first.
    roll = _roll_from_eyes(eyes[0], eyes[1]) if eyes is not None else 0.0
    refined = _landmarks_normalised(rgb, gray, centre, float(box[2] - box[0]), roll)
    if refined is None or refined[1] == "dlib":
        return refined
    pts = refined[0]
    again = _landmarks_normalised(rgb, gray, pts[17:].mean(axis=0), _face_width(pts),
                                  _eye_roll(pts))
    return again if again is not None and again[1] == "dlib" else refined
