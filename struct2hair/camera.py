"""Affine camera of a portrait: estimation from 2D-3D landmark pairs (thesis §5.1).

The thesis aligns the standard head with the portrait by an affine camera ``C`` fitted
to the detected 2D facial landmarks and their hand-labelled 3D counterparts on the head
(Gold Standard algorithm, Hartley & Zisserman Alg. 7.2), keeping only rotation,
translation and scale ("without shape deformation").  This module provides

* :class:`AffineCamera`, the 2×4 matrix ``P`` with ``[u, v] = P @ [x, y, z, 1]``
  (head metres to image pixels), its projection, view direction, unprojection at a
  given depth, decomposition and JSON form;
* :func:`estimate_affine_camera`, the Gold Standard least-squares fit of the eight
  affine parameters with point normalisation;
* :func:`nearest_scaled_orthographic`, which projects a general affine camera onto the
  closest scaled orthographic one (``s`` times the first two rows of a rotation), the
  camera model the thesis's ``C`` actually describes;
* :func:`camera_from_landmarks`, the two steps above on the 68 iBUG landmarks minus the
  jaw contour 0-16, plus the chin part of that contour as point-to-line constraints
  (only across the contour, where the chin's outline does not slide with the pose).

Frames (docs/ARCHITECTURE.md): the head frame is right-handed, +Y up, +Z out of the face;
the image frame has u to the right and v down.  ``view_direction`` points from the head
toward the camera; the depth of a point is ``dot(x, view_direction)``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .errors import CameraError

__all__ = [
    "AffineCamera",
    "estimate_affine_camera",
    "nearest_scaled_orthographic",
    "reprojection_rms",
    "camera_from_landmarks",
    "JAW_CONTOUR",
    "CAMERA_LANDMARKS",
    "CHIN_CONTOUR",
    "CHIN_WEIGHT",
]

#: iBUG indices of the jaw contour (silhouette points, dropped by the thesis).
JAW_CONTOUR = np.arange(0, 17)
#: iBUG indices used to fit the camera: eyebrows, nose, eyes and mouth (17-67).
CAMERA_LANDMARKS = np.arange(17, 68)
#: iBUG indices of the chin part of the jaw contour, used across the contour only.
CHIN_CONTOUR = np.arange(5, 12)
#: Weight of one chin point's across-contour residual (pixels²) relative to one inner
#: landmark's squared distance.  Low because the standard head's chin is a template: a
#: real lower face is longer or shorter.  Chosen on the tune set's synthetic portraits
#: (master seed 1; 0.2-0.3 all cut the roots' error there, see ``camera_from_landmarks``).
CHIN_WEIGHT = 0.25

# Below this ratio of smallest to largest singular value a point cloud counts as flat.
_DEGENERATE_RATIO = 1e-6


class AffineCamera:
    """An affine camera ``[u, v] = P @ [x, y, z, 1]`` from head metres to image pixels.

    Parameters
    ----------
    P : array_like, shape (2, 4)
        The camera matrix; its left 2×3 block must have rank 2.
    image_size : (int, int), optional
        ``(width, height)`` of the portrait in pixels, kept for bookkeeping and JSON.

    Raises
    ------
    CameraError
        If ``P`` is not a finite rank-2 2×4 matrix or ``image_size`` is not two positive
        integers.

    Examples
    --------
    >>> cam = AffineCamera([[1000, 0, 0, 256], [0, -1000, 0, 256]], image_size=(512, 512))
    >>> cam.project([[0.0, 0.1, 0.0]]).tolist()
    [[256.0, 156.0]]
    >>> cam.view_direction.round(6).tolist()
    [0.0, 0.0, 1.0]
    """

    __slots__ = ("P", "image_size")

    def __init__(self, P, image_size: Sequence[int] | None = None):
        try:
            mat = np.array(P, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise CameraError(f"camera matrix P must be a 2x4 array of numbers ({exc})") from None
        if mat.shape != (2, 4):
            raise CameraError(f"camera matrix P must have shape (2, 4), got {mat.shape}")
        if not np.isfinite(mat).all():
            raise CameraError("camera matrix P contains NaN or infinite entries")
        sv = np.linalg.svd(mat[:, :3], compute_uv=False)
        if sv[0] <= 0 or sv[1] / sv[0] < _DEGENERATE_RATIO:
            raise CameraError(
                "camera matrix P is degenerate: its left 2x3 block must have rank 2 "
                f"(singular values {sv.tolist()})"
            )
        self.P = mat
        self.image_size = _validate_image_size(image_size)

    # ------------------------------------------------------------------ construction
    @classmethod
    def scaled_orthographic(cls, rotation, scale: float, translation,
                            image_size: Sequence[int] | None = None) -> AffineCamera:
        """Build ``P = [s · R[:2], t]`` from a rotation, a scale and an image translation.

        Parameters
        ----------
        rotation : array_like, shape (3, 3)
            Head-to-camera rotation; its rows are the image u axis, the image v axis and
            the viewing axis (away from the camera), as returned by :meth:`decompose`.
        scale : float
            Pixels per metre, > 0.
        translation : array_like, shape (2,)
            Image position of the head-frame origin, in pixels.
        image_size : (int, int), optional
            ``(width, height)`` in pixels.

        Returns
        -------
        AffineCamera
        """
        rot = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation, dtype=np.float64).reshape(-1)
        if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
            raise CameraError("rotation must be an orthonormal 3x3 matrix")
        if not (np.isfinite(scale) and scale > 0):
            raise CameraError(f"scale must be a positive number of pixels per metre, got {scale}")
        if t.shape != (2,):
            raise CameraError(f"translation must have 2 entries (pixels), got {t.shape}")
        return cls(np.hstack([scale * rot[:2], t[:, None]]), image_size)

    # ------------------------------------------------------------------ geometry
    @property
    def view_direction(self) -> np.ndarray:
        """Unit vector (head frame) from the head toward the camera, shape (3,)."""
        d = np.cross(self.P[1, :3], self.P[0, :3])
        return d / np.linalg.norm(d) + 0.0  # + 0.0 turns -0.0 into 0.0

    def project(self, points) -> np.ndarray:
        """Project head-frame points (metres) to the image, in pixels.

        Parameters
        ----------
        points : array_like, shape (N, 3)

        Returns
        -------
        ndarray, shape (N, 2), float64
            ``(u, v)`` pixel coordinates.
        """
        pts = _as_points(points, 3, "points")
        return pts @ self.P[:, :3].T + self.P[:, 3]

    def depth(self, points) -> np.ndarray:
        """Depth ``dot(x, view_direction)`` of head-frame points (metres), shape (N,)."""
        return _as_points(points, 3, "points") @ self.view_direction

    def unproject(self, uv, depth) -> np.ndarray:
        """The head-frame points with image position ``uv`` and depth ``depth``.

        Solves ``[P[:, :3]; view_direction] x = [uv - P[:, 3]; depth]`` for every point
        at once (one 3×3 system, many right-hand sides).

        Parameters
        ----------
        uv : array_like, shape (N, 2)
            Image positions, in pixels.
        depth : array_like, shape (N,)
            Depth along :attr:`view_direction`, in metres.

        Returns
        -------
        ndarray, shape (N, 3), float64
            Points in the head frame, in metres; ``project`` maps them back to ``uv``.
        """
        uv = _as_points(uv, 2, "uv")
        z = np.asarray(depth, dtype=np.float64).reshape(-1)
        if z.shape[0] != uv.shape[0]:
            raise CameraError(f"got {uv.shape[0]} image points but {z.shape[0]} depths")
        if not np.isfinite(z).all():
            raise CameraError("depths contain NaN or infinite values")
        system = np.vstack([self.P[:, :3], self.view_direction])
        rhs = np.column_stack([uv - self.P[:, 3], z])
        return np.linalg.solve(system, rhs.T).T

    def decompose(self) -> tuple[np.ndarray, float, np.ndarray]:
        """Rotation, scale and translation of the nearest scaled orthographic camera.

        Exact (``P == [s · R[:2], t]``) when the camera is scaled orthographic, e.g. one
        returned by :func:`nearest_scaled_orthographic`; for a general affine camera the
        2×3 block is replaced by its closest ``s · R[:2]`` in the Frobenius norm.

        Returns
        -------
        R : ndarray, shape (3, 3)
            Proper rotation (det +1) from the head frame to the camera frame: rows are the
            image u axis, the image v axis and ``-view_direction`` (x right, y down,
            z away from the camera, as in OpenCV).
        scale : float
            Pixels per metre.
        t : ndarray, shape (2,)
            Image position of the head-frame origin, in pixels.
        """
        rows, scale = _nearest_scaled_rows(self.P[:, :3])
        rot = np.vstack([rows, np.cross(rows[0], rows[1])])
        return rot, scale, self.P[:, 3].copy()

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        out: dict = {"P": self.P.tolist()}
        if self.image_size is not None:
            out["image_size"] = list(self.image_size)
        return out

    def to_json(self) -> str:
        """``{"P": [[4 numbers], [4 numbers]], "image_size": [w, h]}``."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, data) -> AffineCamera:
        if not isinstance(data, dict):
            raise CameraError("camera JSON must be an object with a 'P' entry")
        if "P" not in data:
            raise CameraError("camera JSON has no 'P' entry (a 2x4 matrix)")
        unknown = set(data) - {"P", "image_size"}
        if unknown:
            raise CameraError(f"camera JSON has unknown entries {sorted(unknown)}")
        rows = data["P"]
        if (not isinstance(rows, list) or len(rows) != 2
                or not all(isinstance(r, list) and len(r) == 4 for r in rows)
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                           for r in rows for x in r)):
            raise CameraError("camera JSON 'P' must be two rows of four numbers")
        return cls(rows, data.get("image_size"))

    @classmethod
    def from_json(cls, text: str | bytes) -> AffineCamera:
        try:
            data = json.loads(text)
        except (ValueError, UnicodeDecodeError) as exc:
            raise CameraError(f"camera file is not valid JSON ({exc})") from None
        return cls.from_dict(data)

    def save(self, path) -> None:
        Path(path).write_text(self.to_json())

    @classmethod
    def load(cls, path) -> AffineCamera:
        """Read a camera JSON file (see :meth:`to_json`)."""
        path = Path(path)
        if not path.is_file():
            raise CameraError(f"camera file {path} does not exist")
        return cls.from_json(path.read_bytes())

    def __eq__(self, other) -> bool:
        return (isinstance(other, AffineCamera) and np.array_equal(self.P, other.P)
                and self.image_size == other.image_size)

    __hash__ = None

    def __repr__(self) -> str:
        return f"AffineCamera(P={self.P.tolist()}, image_size={self.image_size})"


def estimate_affine_camera(points_2d, points_3d) -> tuple[AffineCamera, float]:
    """Fit an affine camera to 2D-3D correspondences by the Gold Standard algorithm.

    Both point sets are normalised by a similarity (centroid to the origin, mean distance
    to it √2 in the image and √3 in space), the eight affine parameters are solved by
    linear least squares (two equations per correspondence), and the result is
    denormalised, ``P = T⁻¹ P̃ U``.  This minimises the geometric image error, so the
    returned residual is the least possible RMS reprojection error of an affine camera.

    Parameters
    ----------
    points_2d : array_like, shape (N, 2)
        Image points, in pixels.
    points_3d : array_like, shape (N, 3)
        Corresponding head-frame points, in metres; N >= 4 and not coplanar.

    Returns
    -------
    camera : AffineCamera
    residual_px : float
        Root-mean-square reprojection error over the points, in pixels.

    Raises
    ------
    CameraError
        Fewer than 4 pairs, mismatched counts, non-finite values, coplanar 3D points or
        collinear image points.

    References
    ----------
    Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., Alg. 7.2 (Gold Standard
    algorithm for an affine camera); thesis §5.1 step 1(b).

    Examples
    --------
    >>> X = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1.]])
    >>> P = np.array([[100., 0, 10, 5], [0, -100, 20, 7]])
    >>> cam, rms = estimate_affine_camera(X @ P[:, :3].T + P[:, 3], X)
    >>> bool(np.allclose(cam.P, P)), rms < 1e-9
    (True, True)
    """
    x2, x3 = _validate_pairs(points_2d, points_3d)
    norm_2d, x2n = _similarity_normalisation(x2, np.sqrt(2.0))
    norm_3d, x3n = _similarity_normalisation(x3, np.sqrt(3.0))
    p_norm = _affine_least_squares(x2n, x3n)
    # Denormalise: P = T^-1 [P~; 0 0 0 1] U, keeping the two affine rows.
    full = np.vstack([p_norm, [0.0, 0.0, 0.0, 1.0]])
    P = (np.linalg.inv(norm_2d) @ full @ norm_3d)[:2]
    camera = AffineCamera(P)
    return camera, reprojection_rms(camera, x2, x3)


def nearest_scaled_orthographic(camera: AffineCamera, points_2d=None,
                                points_3d=None) -> AffineCamera:
    """Closest scaled orthographic camera ``[s · R[:2], t]`` to an affine camera.

    The 2×3 block ``M = U Σ Vᵀ`` is replaced by ``s · U Vᵀ`` with ``s`` the mean singular
    value (the nearest matrix with orthogonal rows of equal norm, in the Frobenius norm).
    When the correspondences are given, ``s`` and ``t`` are then refitted to them by
    linear least squares with the rotation fixed, so the camera stays optimal for the
    landmarks within the model.

    The thesis's camera ``C`` holds only a rotation, a translation and a scale (§5.1);
    a general affine camera may also skew or stretch the head, which distorts the scalp
    roots and the CHS centres projected with it, so the pipeline uses this projection.

    Parameters
    ----------
    camera : AffineCamera
    points_2d : array_like, shape (N, 2), optional
        Image points, in pixels.
    points_3d : array_like, shape (N, 3), optional
        Head-frame points, in metres.

    Returns
    -------
    AffineCamera
        Scaled orthographic camera (same ``image_size``).

    References
    ----------
    Thesis §5.1 ("only rotation, transition and scale have been considered").

    Examples
    --------
    >>> cam = AffineCamera([[100, 5, 0, 0], [0, -90, 0, 0]])
    >>> R, s, t = nearest_scaled_orthographic(cam).decompose()
    >>> bool(np.allclose(R @ R.T, np.eye(3))), round(s, 1)
    (True, 95.0)
    """
    if not isinstance(camera, AffineCamera):
        raise CameraError(f"expected an AffineCamera, got {type(camera).__name__}")
    rows, scale = _nearest_scaled_rows(camera.P[:, :3])
    translation = camera.P[:, 3]
    if points_2d is not None or points_3d is not None:
        if points_2d is None or points_3d is None:
            raise CameraError("give both points_2d and points_3d, or neither")
        x2, x3 = _validate_pairs(points_2d, points_3d)
        scale, translation = _refit_scale_translation(rows, x2, x3)
        if scale <= 0:
            raise CameraError("the landmarks do not fit a scaled orthographic camera "
                              "(the refitted scale is not positive)")
    return AffineCamera(np.hstack([scale * rows, translation[:, None]]), camera.image_size)


def reprojection_rms(camera: AffineCamera, points_2d, points_3d) -> float:
    """Root-mean-square distance between ``points_2d`` and projected ``points_3d``, in pixels."""
    x2, x3 = _validate_pairs(points_2d, points_3d, min_points=1)
    err = camera.project(x3) - x2
    return float(np.sqrt(np.mean(np.sum(err * err, axis=1))))


def camera_from_landmarks(landmarks_2d, head, *, scaled_orthographic: bool = True,
                          image_size: Sequence[int] | None = None,
                          chin_weight: float = CHIN_WEIGHT,
                          ) -> tuple[AffineCamera, float]:
    """Fit the portrait's camera to its 68 iBUG landmarks and the head's 3D landmarks.

    The jaw contour (iBUG 0-16) is left out as point pairs: those are silhouette points
    whose 3D position on the head depends on the view (thesis §5.1).  The remaining 51
    pairs go to the Gold Standard fit (:func:`estimate_affine_camera`).  The chin part of
    the contour (:data:`CHIN_CONTOUR`, 5-11) adds one constraint per point, *across* the
    contour only: the distance along the detected contour's outward normal between the
    detected point and the projected 3D chin landmark.  Where along the chin outline a
    detector puts its points slides with the pose, but how far down and out the outline
    lies does not, much; and that outline lies 4-8 cm below the eyes, so it pins the
    pitch, the scale and the vertical position of the head, which the 51 inner points
    (within ±2 cm of the face plane in depth) leave loose.  By default the result is
    projected onto the nearest scaled orthographic camera
    (:func:`nearest_scaled_orthographic`, its scale and translation refitted to the same
    constraints).

    On the tune set's 38 synthetic portraits (dlib's landmarks on painted faces, true
    camera known) the chin constraints cut the RMS image error of the projected scalp
    roots from 4.8 to 4.3 px at 512² (worst case 12.3 to 10.0 px); with the averaged
    landmarks of :func:`~struct2hair.landmarks.find_face` it is 3.8 px.  The RESULTS
    "Constants" section re-checks the camera on renders no tuning used.

    Parameters
    ----------
    landmarks_2d : array_like, shape (68, 2)
        Detected landmarks, in pixels (iBUG order).
    head : Head or array_like (68, 3)
        A head with ``landmarks`` (68×3, metres, iBUG order), or that array itself.
    scaled_orthographic : bool, optional
        Project onto rotation + scale + translation (default) or keep the general
        affine fit.
    image_size : (int, int), optional
        ``(width, height)`` stored in the camera.
    chin_weight : float, optional
        Weight of each chin point's across-contour residual relative to one inner
        landmark (default :data:`CHIN_WEIGHT`); 0 is the thesis's fit on the 51 inner
        landmarks alone.

    Returns
    -------
    camera : AffineCamera
    residual_px : float
        RMS reprojection error of the 51 inner landmarks under the returned camera, in
        pixels.

    Raises
    ------
    CameraError
        Not 68 landmarks in 2D and 3D, a negative or non-finite ``chin_weight``, or
        landmarks that determine no camera.

    References
    ----------
    Thesis §5.1 step 1 (pose estimation and head fitting).  Across-contour (point to
    line) constraints for silhouette landmarks as in Zhu et al. (2016), *Face alignment
    across large poses: a 3D solution*, whose landmark marching moves contour
    correspondences with the pose; here only the chin, whose across-contour position
    the pose barely moves, is used, with a fixed correspondence.
    """
    lm2 = _as_points(landmarks_2d, 2, "landmarks_2d")
    lm3 = getattr(head, "landmarks", head)
    lm3 = _as_points(lm3, 3, "head landmarks")
    if lm2.shape[0] != 68 or lm3.shape[0] != 68:
        raise CameraError(f"need 68 iBUG landmarks in 2D and 3D, got {lm2.shape[0]} and "
                          f"{lm3.shape[0]}")
    try:
        chin_weight = float(chin_weight)
    except (TypeError, ValueError):
        raise CameraError(f"chin_weight must be a number, got {chin_weight!r}") from None
    if not (np.isfinite(chin_weight) and chin_weight >= 0):
        raise CameraError(f"chin_weight must be a finite number >= 0, got {chin_weight}")
    x2, x3 = lm2[CAMERA_LANDMARKS], lm3[CAMERA_LANDMARKS]
    normals = _contour_normals(lm2) if chin_weight > 0 else None
    # A chin point whose neighbours coincide has no outline direction to constrain
    # across: it is left out, and with none left the fit is the thesis fit.
    chin = (np.zeros(0, int) if normals is None
            else np.flatnonzero(np.isfinite(normals).all(axis=1)))
    if not chin.size:
        camera, _ = estimate_affine_camera(x2, x3)
        if scaled_orthographic:
            camera = nearest_scaled_orthographic(camera, x2, x3)
    else:
        x2, x3 = _validate_pairs(x2, x3)
        ids = np.asarray(CHIN_CONTOUR)[chin]
        lines = _LineConstraints(lm2[ids], lm3[ids], normals[chin], chin_weight)
        camera = _affine_with_lines(x2, x3, lines)
        if scaled_orthographic:
            rows, _ = _nearest_scaled_rows(camera.P[:, :3])
            scale, translation = _refit_scale_translation(rows, x2, x3, lines)
            if scale <= 0:
                raise CameraError("the landmarks do not fit a scaled orthographic camera "
                                  "(the refitted scale is not positive)")
            camera = AffineCamera(np.hstack([scale * rows, translation[:, None]]))
    residual = reprojection_rms(camera, x2, x3)
    if image_size is not None:
        camera = AffineCamera(camera.P, image_size)
    return camera, residual


# ---------------------------------------------------------------------- helpers
def _validate_image_size(image_size) -> tuple[int, int] | None:
    if image_size is None:
        return None
    try:
        size = [int(v) for v in image_size]
        exact = all(float(v) == int(v) for v in image_size)
    except (TypeError, ValueError):
        raise CameraError(f"image_size must be [width, height], got {image_size!r}") from None
    if len(size) != 2 or not exact or min(size) < 1:
        raise CameraError(f"image_size must be two positive integers, got {image_size!r}")
    return size[0], size[1]


def _as_points(points, dim: int, name: str) -> np.ndarray:
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise CameraError(f"{name} must be an array of numbers") from None
    if arr.ndim == 1 and arr.size == dim:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise CameraError(f"{name} must have shape (N, {dim}), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise CameraError(f"{name} contain NaN or infinite values")
    return arr


def _validate_pairs(points_2d, points_3d, min_points: int = 4):
    x2 = _as_points(points_2d, 2, "points_2d")
    x3 = _as_points(points_3d, 3, "points_3d")
    if x2.shape[0] != x3.shape[0]:
        raise CameraError(f"got {x2.shape[0]} image points but {x3.shape[0]} 3D points")
    if x2.shape[0] < min_points:
        raise CameraError(f"an affine camera needs at least {min_points} point pairs, "
                          f"got {x2.shape[0]}")
    if min_points >= 4:
        if _flatness(x3, 3) < _DEGENERATE_RATIO:
            raise CameraError("the 3D points are coplanar or collinear: an affine camera "
                              "needs at least 4 non-coplanar points")
        if _flatness(x2, 2) < _DEGENERATE_RATIO:
            raise CameraError("the image points are collinear (or coincide): the camera is "
                              "not determined")
    return x2, x3


def _flatness(points: np.ndarray, dim: int) -> float:
    """Smallest over largest singular value of the centred points (0 when flat)."""
    centred = points - points.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv.size < dim or sv[0] == 0:
        return 0.0
    return float(sv[dim - 1] / sv[0])


def _similarity_normalisation(points: np.ndarray, target: float):
    """Similarity ``T`` (homogeneous) moving the centroid to 0 and the mean norm to ``target``.

    H&Z Alg. 7.2 step (i) (the same normalisation as Alg. 4.2 for homographies).
    """
    centroid = points.mean(axis=0)
    centred = points - centroid
    mean_norm = float(np.mean(np.linalg.norm(centred, axis=1)))
    scale = target / mean_norm
    dim = points.shape[1]
    transform = np.eye(dim + 1)
    transform[:dim, :dim] *= scale
    transform[:dim, dim] = -scale * centroid
    return transform, centred * scale


def _affine_least_squares(x2: np.ndarray, x3: np.ndarray) -> np.ndarray:
    """The 2×4 ``P̃`` minimising ``Σ ||x2 - P̃ [x3; 1]||²`` (H&Z Alg. 7.2 step (ii)).

    The 2N×8 system ``[[X̃ᵀ, 0], [0, X̃ᵀ]] p = x`` decouples into one 4-column least
    squares per image row, solved together with one pseudo-inverse.
    """
    design = np.column_stack([x3, np.ones(x3.shape[0])])
    solution, *_ = np.linalg.lstsq(design, x2, rcond=None)
    return solution.T


def _nearest_scaled_rows(block: np.ndarray) -> tuple[np.ndarray, float]:
    """Orthonormal 2×3 rows and scale ``s`` with ``s · rows`` closest to ``block``."""
    u, sv, vt = np.linalg.svd(block, full_matrices=False)
    return u @ vt, float(sv.mean())


class _LineConstraints:
    """Point-to-line constraints ``n · (P [X; 1]) ≈ n · x`` with a common weight.

    ``x`` (K, 2) image points in pixels, ``X`` (K, 3) head points in metres, ``n`` (K, 2)
    unit normals of the lines through ``x``, ``weight`` relative to one point pair.
    """

    __slots__ = ("x", "X", "n", "weight")

    def __init__(self, x, X, n, weight: float):
        self.x, self.X, self.n, self.weight = x, X, n, weight


def _contour_normals(lm2: np.ndarray) -> np.ndarray:
    """Outward unit normals (K, 2) of the detected jaw contour at :data:`CHIN_CONTOUR`.

    The tangent at each point is the central difference of its neighbours along the
    17-point contour; the normal points away from the nose (landmarks 27-35), i.e. out of
    the face.  A point whose neighbours coincide (no tangent) gets a NaN row.
    """
    jaw = lm2[:17]
    tangent = np.gradient(jaw, axis=0)[CHIN_CONTOUR]
    normal = np.column_stack([tangent[:, 1], -tangent[:, 0]])
    norm = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where(norm > 0, normal / np.where(norm > 0, norm, 1.0), np.nan)
    away = jaw[CHIN_CONTOUR] - lm2[27:36].mean(axis=0)
    return normal * np.where(np.sum(normal * away, axis=1) < 0, -1.0, 1.0)[:, None]


def _affine_with_lines(x2: np.ndarray, x3: np.ndarray, lines: _LineConstraints
                       ) -> AffineCamera:
    """Least-squares affine camera from point pairs plus weighted point-to-line rows.

    The normalisation of :func:`estimate_affine_camera` (a similarity in each space, from
    the point pairs) is applied to the line constraints too: a 2D similarity keeps their
    normals and scales their residuals like the points', so the weighting is unchanged.
    With ``lines.weight = 0`` this is :func:`estimate_affine_camera`.
    """
    norm_2d, x2n = _similarity_normalisation(x2, np.sqrt(2.0))
    norm_3d, x3n = _similarity_normalisation(x3, np.sqrt(3.0))
    ln2 = lines.x * norm_2d[0, 0] + norm_2d[:2, 2]
    ln3 = lines.X * norm_3d[0, 0] + norm_3d[:3, 3]
    ones = np.ones((x3n.shape[0], 1))
    design = np.column_stack([x3n, ones])
    zeros = np.zeros_like(design)
    # Unknowns p = [row u (4), row v (4)]: two rows per pair, one per line constraint.
    lhs = [np.hstack([design, zeros]), np.hstack([zeros, design])]
    rhs = [x2n[:, 0], x2n[:, 1]]
    w = np.sqrt(lines.weight)
    homog = np.column_stack([ln3, np.ones(ln3.shape[0])])
    lhs.append(w * np.hstack([lines.n[:, :1] * homog, lines.n[:, 1:] * homog]))
    rhs.append(w * np.sum(lines.n * ln2, axis=1))
    solution, *_ = np.linalg.lstsq(np.vstack(lhs), np.concatenate(rhs), rcond=None)
    full = np.vstack([solution.reshape(2, 4), [0.0, 0.0, 0.0, 1.0]])
    return AffineCamera((np.linalg.inv(norm_2d) @ full @ norm_3d)[:2])


def _refit_scale_translation(rows: np.ndarray, x2: np.ndarray, x3: np.ndarray,
                             lines: _LineConstraints | None = None):
    """Least-squares ``s, t`` of ``x2 ≈ s · rows @ x3 + t`` with the rotation rows fixed
    (plus the weighted point-to-line rows of ``lines``, when given)."""
    if lines is not None:
        projected = x3 @ rows.T
        n = x3.shape[0]
        lhs = np.zeros((2 * n + lines.x.shape[0], 3))
        lhs[:n, 0], lhs[:n, 1] = projected[:, 0], 1.0
        lhs[n:2 * n, 0], lhs[n:2 * n, 2] = projected[:, 1], 1.0
        w = np.sqrt(lines.weight)
        line_proj = lines.X @ rows.T
        lhs[2 * n:, 0] = w * np.sum(lines.n * line_proj, axis=1)
        lhs[2 * n:, 1:] = w * lines.n
        rhs = np.concatenate([x2[:, 0], x2[:, 1], w * np.sum(lines.n * lines.x, axis=1)])
        (scale, tu, tv), *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
        return float(scale), np.array([tu, tv])
    projected = x3 @ rows.T
    pc = projected - projected.mean(axis=0)
    xc = x2 - x2.mean(axis=0)
    scale = float(np.sum(pc * xc) / np.sum(pc * pc))
    translation = x2.mean(axis=0) - scale * projected.mean(axis=0)
    return scale, translation
