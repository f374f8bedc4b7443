"""The region of hair in a portrait: trimap -> KNN matting -> alpha (thesis §4.1.1).

The thesis marks a trimap by hand (Fig. 4.2(b)) and solves the matte of eq. 4.1,
``I = αF + (1 − α)B``, with KNN matting (Chen et al., 2012).  Here the trimap may
also come from a mask (:func:`~struct2hair.image_io.mask_to_trimap`) or be derived
automatically (:func:`auto_trimap`) from the person segmentation and the face mesh
that ship inside the ``mediapipe`` wheel (nothing is downloaded), refined by a colour
model of hair against skin and clothes.

KNN matting is solved only where it matters: on the bounding box of the unknown
pixels plus a margin (the spatial features keep the full image's normalisation, so
the graph is the one a full solve would build there), at a reduced scale when that
box is large, with the alpha brought back to full resolution by a guided filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from .errors import ImageError, InputError, NoFaceError, NoHairError
from .formats.color import srgb_to_linear
from .image_io import TRIMAP_BACKGROUND, TRIMAP_HAIR, TRIMAP_UNKNOWN, mask_to_trimap
from .mp_graphs import GRAPHS, GraphCache
from .threads import worker_threads

__all__ = [
    "HairRegion",
    "knn_matting_region",
    "auto_trimap",
    "detect_face_oval",
    "hair_region",
    "person_mask",
]

# Largest box handed to the KNN solver: its long side (pixels) and its area; larger
# boxes are solved at a reduced scale and the alpha upsampled by a guided filter.
# 256 px keeps the matte equivalent to a full solve (IoU > 0.95 on the astronaut,
# tests/test_hair_region.py) at a fraction of its cost (docs/orientation.md).
DEFAULT_MAX_SOLVE_SIDE = 256
DEFAULT_MAX_SOLVE_PIXELS = 160_000

# pymatting's defaults for KNN matting (Chen et al. 2012 features r, g, b, x, y).
_KNN_NEIGHBOURS = (20, 10)
_KNN_DISTANCE_WEIGHTS = (2.0, 0.1)
# Relative residual of the conjugate gradients: the matte is thresholded at 0.5, and
# 1e-4 changes no pixel of it against 1e-6 on the test portraits, in half the iterations.
_CG_RTOL = 1e-4
# Known pixels within (_NEAR - 1) / 2 pixels of the band are queried too (symmetric links);
# 3 or 1 would shave 10-20 % of the solve's time but move the matte (IoU 0.97-0.99).
_NEAR = 7

# Working resolution of the automatic trimap (the long side, in pixels): the colour
# classification's cost goes with its area, and the matte restores the edge; 384 px
# scores the same IoU on the HairNet masks as 640 px in two thirds of the time.
_AUTO_WORK_SIDE = 384

# Landmarks of mediapipe's 468-point face mesh used by the automatic trimap.
_FACE_OVAL = (10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378,
              400, 377, 152, 148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21,
              54, 103, 67, 109)
_FOREHEAD_TOP, _CHIN = 10, 152
_CHEEKS = (50, 280, 101, 330, 205, 425, 36, 266)


@dataclass
class HairRegion:
    """The hair of a portrait.

    Attributes
    ----------
    alpha : ndarray, shape (H, W), float32
        Matte in [0, 1] (eq. 4.1).
    mask : ndarray, shape (H, W), bool
        ``alpha >= 0.5``.
    trimap : ndarray, shape (H, W), uint8
        The trimap the matte was solved from (0 / 128 / 255).
    source : str
        ``"trimap"``, ``"mask"`` or ``"auto"``.
    headwear : ndarray, shape (H, W), bool, or None
        Automatic path: what was recognised as a hat, cap or hood and left out of
        the hair (None on the other paths).
    warnings : list of str
        ``"headwear_excluded: ..."`` when headwear was left out.
    """

    alpha: np.ndarray
    mask: np.ndarray
    trimap: np.ndarray
    source: str
    headwear: np.ndarray | None = None
    warnings: list = field(default_factory=list)

    @property
    def bbox(self) -> tuple[int, int, int, int]:
        """``(row0, col0, row1, col1)`` of the hair, end-exclusive."""
        rows = np.flatnonzero(self.mask.any(axis=1))
        cols = np.flatnonzero(self.mask.any(axis=0))
        return int(rows[0]), int(cols[0]), int(rows[-1]) + 1, int(cols[-1]) + 1


# ----------------------------------------------------------------------------- validation


def _check_image(image) -> np.ndarray:
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ImageError(
            f"the portrait must be an (H, W, 3) uint8 RGB array (see image_io.load_portrait), "
            f"got shape {arr.shape} and dtype {arr.dtype}"
        )
    if min(arr.shape[:2]) < 8:
        raise ImageError(f"the portrait is too small ({arr.shape[1]}x{arr.shape[0]} pixels)")
    return arr


def _check_trimap(trimap, shape) -> np.ndarray:
    tri = np.asarray(trimap)
    if tri.shape != tuple(shape[:2]):
        got = f"{tri.shape[1]}x{tri.shape[0]}" if tri.ndim == 2 else str(tri.shape)
        raise ImageError(
            f"the trimap is {got} pixels but the portrait is {shape[1]}x{shape[0]}",
            details={"expected": list(shape[:2]), "got": list(tri.shape)},
        )
    if tri.dtype != np.uint8:
        if np.issubdtype(tri.dtype, np.floating) and tri.max() <= 1.0:
            tri = np.round(tri * 255.0)
        tri = np.clip(tri, 0, 255).astype(np.uint8)
    out = np.full(tri.shape, TRIMAP_UNKNOWN, np.uint8)
    out[tri == 0] = TRIMAP_BACKGROUND
    out[tri == 255] = TRIMAP_HAIR
    if not np.any(out == TRIMAP_HAIR):
        raise NoHairError("the trimap marks no pixel as hair (value 255)")
    return out


# ----------------------------------------------------------------------------- matting


def _unknown_rows_affinity(features, unknown: np.ndarray,
                           near: np.ndarray) -> scipy.sparse.csr_matrix:
    """KNN affinity W (binary kernel) restricted to the rows of the unknown pixels.

    The unknown pixels and the known pixels ``near`` them link to their k nearest
    pixels in each feature space (all pixels of the box are candidates) and the links
    are made symmetric, as in a full solve.  A full solve also queries the known
    pixels far from the band, whose few links into it barely matter; leaving them
    out makes the cost proportional to the band instead of the box
    (tests/test_hair_region.py compares against a whole-image solve in pymatting's formulation).
    """
    from scipy.spatial import cKDTree

    n = features[0].shape[0]
    query = np.flatnonzero(unknown | near)
    unknown_rows = np.flatnonzero(unknown)
    rows, cols = [], []
    for feats, k in zip(features, _KNN_NEIGHBOURS, strict=True):
        # scipy's tree rather than pymatting's numba one: same neighbours, no JIT start-up.
        tree = cKDTree(feats, balanced_tree=False, compact_nodes=False)
        # The worker's cores (struct2hair.threads): the neighbours are the same for any
        # thread count, and these queries were a third of the region's time on one.
        _, neighbours = tree.query(feats[query], k=min(k, n), workers=worker_threads())
        neighbours = neighbours.reshape(query.size, -1)
        rows.append(np.repeat(query, neighbours.shape[1]))
        cols.append(neighbours.ravel().astype(np.int64))
    i = np.concatenate(rows)
    j = np.concatenate(cols)
    # Keep only the links that touch an unknown pixel, in both directions.
    keep = unknown[i] | unknown[j]
    i, j = i[keep], j[keep]
    i, j = np.concatenate([i, j]), np.concatenate([j, i])
    w = scipy.sparse.csr_matrix((np.ones(i.size, np.float64), (i, j)), shape=(n, n))
    w.setdiag(0)
    w.eliminate_zeros()
    return w[unknown_rows]


def _solve_knn_alpha(image: np.ndarray, trimap: np.ndarray, origin, full_shape,
                     scale: float) -> np.ndarray:
    """Alpha of one box: (D − W)_uu α_u = W_uk α_k, the KNN matting system.

    KNN matting (Chen et al. 2012) minimises ``αᵀ L α`` with the known pixels fixed;
    pymatting's row-normalised ``L = I − D⁻¹W`` has the same unknown rows as the
    graph Laplacian ``D − W`` up to the factor D, so with hard constraints both give
    this symmetric positive-definite system, solved by conjugate gradients.
    """
    h, w = trimap.shape
    full_h, full_w = full_shape
    rows, cols = np.mgrid[0:h, 0:w]
    # Spatial features in the full image's normalisation (pymatting: linspace(0, 1)).
    x = (origin[1] + cols.ravel() / scale) / max(full_w - 1, 1)
    y = (origin[0] + rows.ravel() / scale) / max(full_h - 1, 1)
    rgb = image.reshape(-1, 3).astype(np.float32) / 255.0
    features = [np.column_stack([rgb, dw * x, dw * y]).astype(np.float32)
                for dw in _KNN_DISTANCE_WEIGHTS]
    flat = trimap.ravel()
    unknown = flat == TRIMAP_UNKNOWN
    known_alpha = (flat == TRIMAP_HAIR).astype(np.float64)
    alpha = known_alpha.copy()
    if not unknown.any():
        return alpha.reshape(h, w)
    band = cv2.dilate((trimap == TRIMAP_UNKNOWN).astype(np.uint8),
                      np.ones((_NEAR, _NEAR), np.uint8))
    near = band.ravel().astype(bool) & ~unknown
    w_rows = _unknown_rows_affinity(features, unknown, near)
    degree = np.asarray(w_rows.sum(axis=1)).ravel()
    w_uu = w_rows[:, unknown]
    a_uu = (scipy.sparse.diags(degree) - w_uu).tocsr()
    rhs = w_rows[:, ~unknown] @ known_alpha[~unknown]
    # Unknown pixels with no known pixel in their component make A singular;
    # a tiny ridge keeps it definite and gives them α = 0.
    a_uu = a_uu + scipy.sparse.diags(np.full(degree.size, 1e-6 * max(degree.mean(), 1.0)))
    jacobi = scipy.sparse.diags(1.0 / np.maximum(a_uu.diagonal(), 1e-12))
    guess = np.clip(_initial_guess(trimap, unknown, h, w), 0.0, 1.0)
    solution, info = scipy.sparse.linalg.cg(a_uu, rhs, x0=guess, M=jacobi, rtol=_CG_RTOL,
                                            maxiter=5000)
    if info < 0:
        raise InputError("KNN matting failed: the linear solver broke down")
    alpha[unknown] = solution
    return np.clip(alpha, 0.0, 1.0).reshape(h, w)


def _initial_guess(trimap, unknown, h, w) -> np.ndarray:
    """Smooth start for CG: the known values blurred into the unknown band."""
    known = (trimap != TRIMAP_UNKNOWN).astype(np.float32)
    value = (trimap == TRIMAP_HAIR).astype(np.float32)
    k = max(3, int(0.05 * max(h, w)) | 1)
    num = cv2.GaussianBlur(value, (k, k), 0)
    den = cv2.GaussianBlur(known, (k, k), 0)
    guess = np.where(den > 1e-6, num / np.maximum(den, 1e-6), 0.5)
    return guess.ravel()[unknown].astype(np.float64)


def _solve_box(image, trimap, margin):
    """Bounding box of the unknown pixels plus ``margin``, in (row0, col0, row1, col1)."""
    h, w = trimap.shape
    rows = np.flatnonzero((trimap == TRIMAP_UNKNOWN).any(axis=1))
    cols = np.flatnonzero((trimap == TRIMAP_UNKNOWN).any(axis=0))
    r0, r1 = max(0, rows[0] - margin), min(h, rows[-1] + 1 + margin)
    c0, c1 = max(0, cols[0] - margin), min(w, cols[-1] + 1 + margin)
    return r0, c0, r1, c1


def knn_matting_region(image, trimap, *, max_solve_pixels: int = DEFAULT_MAX_SOLVE_PIXELS,
                       max_solve_side: int | None = DEFAULT_MAX_SOLVE_SIDE,
                       margin: int | None = None) -> np.ndarray:
    """Solve the hair matte of eq. 4.1 from a trimap by KNN matting.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        The portrait, RGB.
    trimap : ndarray, shape (H, W), uint8
        0 = background, 255 = hair, anything else = unknown.
    max_solve_pixels : int, optional
        Largest box (in pixels) solved at full resolution; a larger box is solved
        at the scale that fits and the alpha upsampled by a guided filter on the
        portrait.
    max_solve_side : int or None, optional
        Longest side (in pixels) of the box as solved, default 256: the matte of a
        512² portrait is solved at about half scale, several times faster and
        equivalent to a full solve (IoU > 0.95).  ``None`` lifts this limit.
    margin : int, optional
        Pixels added around the bounding box of the unknown pixels, so that the
        KNN graph near the band sees the same known neighbours as a full solve;
        default 3 % of the image's long side, at least 8 pixels.

    Returns
    -------
    alpha : ndarray, shape (H, W), float32
        In [0, 1]; exactly 1 on sure hair and 0 on sure background.

    Raises
    ------
    ImageError
        If the image is not (H, W, 3) uint8, or the trimap's size differs.
    NoHairError
        If the trimap marks no hair.

    References
    ----------
    Thesis §4.1.1, eq. 4.1 and Fig. 4.2; Chen, Li and Tang (2012), KNN matting.

    Examples
    --------
    >>> import numpy as np
    >>> img = np.zeros((24, 24, 3), np.uint8); img[:, 12:] = 200
    >>> tri = np.full((24, 24), 128, np.uint8); tri[:, :4] = 0; tri[:, 20:] = 255
    >>> alpha = knn_matting_region(img, tri)
    >>> float(alpha[5, 8]), float(alpha[5, 15])
    (0.0, 1.0)
    """
    img = _check_image(image)
    tri = _check_trimap(trimap, img.shape)
    if not isinstance(max_solve_pixels, (int, np.integer)) or max_solve_pixels < 1024:
        raise InputError(f"max_solve_pixels must be an integer >= 1024, got {max_solve_pixels!r}")
    if max_solve_side is not None and (not isinstance(max_solve_side, (int, np.integer))
                                       or max_solve_side < 32):
        raise InputError(f"max_solve_side must be an integer >= 32 or None, got "
                         f"{max_solve_side!r}")
    alpha = (tri == TRIMAP_HAIR).astype(np.float32)
    if not np.any(tri == TRIMAP_UNKNOWN):
        return alpha
    h, w = tri.shape
    if margin is None:
        margin = max(8, int(round(0.03 * max(h, w))))
    r0, c0, r1, c1 = _solve_box(img, tri, int(margin))
    with _one_blas_thread():
        box_alpha = _matte_box(img, tri, (r0, c0, r1, c1), max_solve_pixels, max_solve_side)
    alpha[r0:r1, c0:c1] = box_alpha
    return alpha


def _one_blas_thread():
    """BLAS on one thread while the solver runs.

    The conjugate gradients' dot products are small; OpenBLAS's threads spin for
    them and, on a busy machine, triple the CPU time of the solve (measured in
    docs/orientation.md).
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def _matte_box(img, tri, box, max_solve_pixels, max_solve_side) -> np.ndarray:
    """Alpha of the box ``(r0, c0, r1, c1)``, solved at the scale the limits allow."""
    h, w = tri.shape
    r0, c0, r1, c1 = box
    box_img = img[r0:r1, c0:c1]
    box_tri = tri[r0:r1, c0:c1]
    area = (r1 - r0) * (c1 - c0)
    scale = min(1.0, math.sqrt(max_solve_pixels / area))
    if max_solve_side is not None:
        scale = min(scale, max_solve_side / max(r1 - r0, c1 - c0))
    if scale < 1.0:
        size = (max(2, int(round((c1 - c0) * scale))), max(2, int(round((r1 - r0) * scale))))
        small_img = cv2.resize(box_img, size, interpolation=cv2.INTER_AREA)
        # A coarse pixel is known only if every fine pixel under it agrees.
        hair_frac = cv2.resize((box_tri == TRIMAP_HAIR).astype(np.float32), size,
                               interpolation=cv2.INTER_AREA)
        bg_frac = cv2.resize((box_tri == TRIMAP_BACKGROUND).astype(np.float32), size,
                             interpolation=cv2.INTER_AREA)
        small_tri = np.full(hair_frac.shape, TRIMAP_UNKNOWN, np.uint8)
        small_tri[hair_frac > 0.999] = TRIMAP_HAIR
        small_tri[bg_frac > 0.999] = TRIMAP_BACKGROUND
        effective = (size[0] / (c1 - c0) + size[1] / (r1 - r0)) / 2
        small_alpha = _solve_knn_alpha(small_img, small_tri, (r0, c0), (h, w), effective)
        up = cv2.resize(small_alpha.astype(np.float32), (c1 - c0, r1 - r0),
                        interpolation=cv2.INTER_LINEAR)
        radius = max(2, int(round(2.0 / scale)))
        box_alpha = cv2.ximgproc.guidedFilter(box_img, up, radius, 1e-4)
    else:
        box_alpha = _solve_knn_alpha(box_img, box_tri, (r0, c0), (h, w), 1.0)
    box_alpha = np.clip(box_alpha, 0.0, 1.0).astype(np.float32)
    box_alpha[box_tri == TRIMAP_HAIR] = 1.0
    box_alpha[box_tri == TRIMAP_BACKGROUND] = 0.0
    return box_alpha


# ----------------------------------------------------------------------------- automatic trimap


@dataclass
class _Face:
    oval: np.ndarray  # (36, 2) (u, v) pixels, face-oval polygon
    top: np.ndarray  # (u, v) of the forehead's top landmark
    chin: np.ndarray  # (u, v) of the chin
    cheeks: np.ndarray  # (k, 2) skin sample points
    points: np.ndarray | None = None  # (468, 2) all mesh points

    @property
    def height(self) -> float:
        return float(np.linalg.norm(self.chin - self.top))

    @property
    def width(self) -> float:
        return float(np.ptp(self.oval[:, 0]))


# The mediapipe graphs live in one process-wide cache shared with the face finder.
_GraphCache = GraphCache
_GRAPHS = GRAPHS


def detect_face_oval(image) -> tuple[np.ndarray, dict]:
    """The face oval of the largest face, from mediapipe's face mesh.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8

    Returns
    -------
    oval : ndarray, shape (36, 2), float64
        Polygon (u, v) in pixels, forehead top first.
    info : dict
        ``faces`` (number found), ``top`` and ``chin`` (u, v), ``cheeks``.

    Raises
    ------
    NoFaceError
        If no face is found.
    """
    img = _check_image(image)
    face = _detect_face(img)
    return face.oval, {"top": face.top.tolist(), "chin": face.chin.tolist(),
                       "cheeks": face.cheeks.tolist()}


def _detect_face(img: np.ndarray) -> _Face:
    h, w = img.shape[:2]
    result = _GRAPHS.process("face_mesh", img)
    faces = result.multi_face_landmarks or []
    if not faces:
        raise NoFaceError(
            "no face was found in the portrait, so the hair region cannot be derived "
            "automatically; give a trimap or a hair mask",
            details={"faces": 0},
        )
    best = None
    for landmarks in faces:
        pts = np.array([(p.x * w, p.y * h) for p in landmarks.landmark], np.float64)
        oval = pts[list(_FACE_OVAL)]
        area = 0.5 * abs(np.dot(oval[:, 0], np.roll(oval[:, 1], 1))
                         - np.dot(oval[:, 1], np.roll(oval[:, 0], 1)))
        if best is None or area > best[0]:
            best = (area, _Face(oval, pts[_FOREHEAD_TOP], pts[_CHIN], pts[list(_CHEEKS)], pts))
    return best[1]


def person_mask(image) -> np.ndarray:
    """The probability that each pixel shows the person (hair, face, body, clothes).

    mediapipe's selfie segmentation (the general model, run at 256x256 and resized).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        The portrait, RGB.

    Returns
    -------
    ndarray, shape (H, W), float32
        Values in [0, 1]; 0.5 is the person's outline.

    Raises
    ------
    ImageError
        If ``image`` is not an (H, W, 3) uint8 array.

    References
    ----------
    Google (2021), *MediaPipe Selfie Segmentation* model card (the general model).
    """
    img = _check_image(image)
    result = _GRAPHS.process("selfie_segmentation", img)
    return np.clip(result.segmentation_mask, 0.0, 1.0).astype(np.float32)


class _ColourModel:
    """Gaussian mixture of colours: k-means clusters, each a full-covariance Gaussian.

    A one-shot fit (k-means++ then per-cluster moments) rather than EM: it is all
    the trimap needs and takes milliseconds.
    """

    def __init__(self, samples: np.ndarray, n_components: int, seed: int):
        rng = np.random.default_rng(seed)
        if samples.shape[0] > 4000:
            samples = samples[rng.choice(samples.shape[0], 4000, replace=False)]
        k = max(1, min(n_components, samples.shape[0] // 50))
        data = samples.astype(np.float32)
        if k > 1:
            cv2.setRNGSeed(int(seed))
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.1)
            _, labels, _ = cv2.kmeans(data, k, None, criteria, 2, cv2.KMEANS_PP_CENTERS)
            labels = labels.ravel()
        else:
            labels = np.zeros(data.shape[0], np.int32)
        self.means, self.precisions, self.log_norms = [], [], []
        for c in range(k):
            x = samples[labels == c].astype(np.float64)
            if x.shape[0] < 5:
                continue
            # Colour noise floor of a few CIELAB units keeps flat regions' Gaussians sane.
            cov = np.cov(x, rowvar=False) + np.eye(3) * 4.0
            sign, logdet = np.linalg.slogdet(cov)
            self.means.append(x.mean(axis=0))
            self.precisions.append(np.linalg.inv(cov))
            weight = x.shape[0] / samples.shape[0]
            self.log_norms.append(np.log(weight) - 0.5 * (logdet + 3 * np.log(2 * np.pi)))

    def score_samples(self, x: np.ndarray) -> np.ndarray:
        """Log-likelihood of each colour under the mixture."""
        x = np.asarray(x, np.float64)
        per = np.empty((len(self.means), x.shape[0]))
        for c, (mu, prec, norm) in enumerate(zip(self.means, self.precisions, self.log_norms,
                                                 strict=True)):
            d = x - mu
            per[c] = norm - 0.5 * ((d @ prec) * d).sum(axis=1)
        top = per.max(axis=0)
        return top + np.log(np.exp(per - top).sum(axis=0))


def _fit_colour_model(samples: np.ndarray, n_components: int, seed: int) -> _ColourModel:
    return _ColourModel(samples, n_components, seed)


def _lab(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_RGB2LAB).reshape(-1, 3).astype(np.float64)


def auto_trimap(image, *, seed: int = 0, band_px: int | None = None,
                refine: bool = True) -> np.ndarray:
    """Derive a hair trimap without user input.

    1. mediapipe's selfie segmentation gives the person (hair included; only its
       component(s) holding the face; where it misses the face before a plain
       backdrop, what is unlike the backdrop's colour joins it), its face mesh the
       face oval, forehead top and chin of the largest face (graphs built once per
       process and reused);
    2. candidate hair = person minus the face oval and the neck, within an ellipse
       around the face above the chin (not the hair of someone behind; with
       ``refine``, widened while the hair found fills its rim above the face: an
       afro's volume; on one side alone while it fills the rim beside the face there:
       curls past it beside a turned face) and within a head's width of it below the
       chin;
    3. a colour model (Gaussian mixtures in CIELAB) of hair — sampled on the crown
       just above the forehead and beside the temples — against skin (cheeks,
       forehead), clothes (below the chin) and background labels each candidate
       pixel; inside the oval only a fringe joined to the hairline is kept, below
       the chin only hair hanging from the hair above it (long hair over the neck
       and shoulders); hair-coloured pixels of the components touching the crown
       or temples are the hair;
    4. the result is eroded into sure hair and dilated into an unknown band
       (:func:`~struct2hair.image_io.mask_to_trimap`); with ``refine``, the middle
       lines of hair thinner than twice the band are sure hair too where the colour
       alone says hair, and when nothing else survives the erosion (a bald head's
       horseshoe) only where they are not the face's skin in shade.

    With ``refine`` (the default) the classification is refined: a crown whose
    colour differs from the hair at the temples (and has little strand texture, the
    eq. 4.15 confidence) is headwear and gets a colour model of its own (with the
    pieces of the hat's colour a hat band apart from it, such as a fedora's brim); skin joined
    to the forehead above the face oval (a receding hairline) is not hair; a fringe or
    lock over the face whose colour leans to the hair's rather than the skin's and which
    has the strands' texture (the Gabor confidence of eq. 4.15) is hair; and a
    GrabCut graph cut (Rother et al. 2004) makes the labels follow image edges,
    after which skin-coloured ears beside the face are left out.  Far from the skull
    a large area as smooth as the face's skin (an out-of-focus head behind) is not
    hair; below the jaw the labels' hair with the strands' texture is sure hair for
    the cut (light ends over dark clothes).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        The portrait, RGB.
    seed : int, optional
        Seed of the colour models' sampling.
    band_px : int, optional
        Half-width of the unknown band in pixels (default: 2 % of the image's short
        side, at least 3).
    refine : bool, optional
        Headwear, bare-forehead and graph-cut refinement (default True).

    Returns
    -------
    trimap : ndarray, shape (H, W), uint8 in {0, 128, 255}

    Raises
    ------
    NoFaceError
        If no face is found (code ``no_face``).
    NoHairError
        If no hair-coloured region is found around the face (bald head, hat...).

    References
    ----------
    Thesis §4.1.1 and Fig. 4.1 (the trimap the user draws, made automatic here).
    """
    return _auto_trimap(_check_image(image), seed, band_px, refine)[0]


def _auto_trimap(img, seed, band_px, refine) -> tuple[np.ndarray, np.ndarray, bool]:
    """The automatic trimap and the headwear mask, at the portrait's resolution, and
    whether the person was told from a plain backdrop (:func:`_unlike_plain_backdrop`)."""
    h, w = img.shape[:2]
    scale = min(1.0, _AUTO_WORK_SIDE / max(h, w))
    work = img if scale == 1.0 else cv2.resize(img, (int(round(w * scale)), int(round(h * scale))),
                                               interpolation=cv2.INTER_AREA)
    hair, headwear, confident, skin, from_backdrop = _auto_hair_mask(work, seed, refine)
    if scale != 1.0:
        hair, headwear, confident = (
            cv2.resize(m.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
            for m in (hair, headwear, confident))
    # The face's skin colour, which hair seen thin must differ from (_unlike_shaded_skin).
    skin_colour = _skin_chromaticity(work, skin) if refine else None
    if refine and not headwear.any() and hair.any():
        _reject_shaded_skin(img, hair, skin_colour, float(skin.sum()) / (scale * scale))
    if band_px is None:
        band_px = max(3, int(round(0.02 * min(h, w))))
    # Thin locks are kept where their colour alone says hair (by _SKIN_MARGIN, without
    # the prior that favours hair beside the face): not the rim of a bald head's ears.
    core = _thin_core(hair, band_px) & confident if refine else None
    try:
        trimap = mask_to_trimap(hair.astype(np.float32), band_px=band_px)
    except NoHairError as exc:
        if core is not None and core.any() and not headwear.any():
            # Hair all thinner than twice the band (the horseshoe of a bald head seen
            # from the front, a few pixels wide above the ears): nothing survives the
            # erosion, but its middle lines are sure hair as thin locks' are, where
            # they are not skin in shade.
            core &= _unlike_shaded_skin(img, core, skin_colour)
            if core.sum() >= _THIN_HAIR_MIN_PX:
                return _thin_trimap(hair, core, band_px), headwear, from_backdrop
        if not headwear.any():
            raise
        n = int(headwear.sum())
        raise NoHairError(f"{exc.message}; {n} px were excluded as headwear, so the hair is "
                          "hidden under it", details={"headwear_px": n}) from exc
    if core is not None:
        trimap[core] = TRIMAP_HAIR
    return trimap, headwear, from_backdrop


#: Least distance between the linear-RGB chromaticities (r, g, b over their sum) of
#: hair that is all thin and of the face's skin, for that hair to be taken as hair
#: (:func:`_unlike_shaded_skin`).  Shading scales the three channels alike, so skin in
#: shade keeps the face's chromaticity: the shaded rim of a bald head's side, which the
#: colour classification takes for a strip of hair beside the ear, lies 0.005 from it
#: on the synthetic bald renders (3 backgrounds, yaw 0 and 20°), brown bald_sides
#: horseshoes 0.25-0.30 (master seeds 5-7); grey hair on that skin lies about 0.14,
#: blond about 0.15.
_THIN_HAIR_CHROMA = 0.05
#: Fewest such pixels of sure hair for hair that is all thin to be hair at all.
_THIN_HAIR_MIN_PX = 20
#: Pixels darker than this (linear R + G + B; sRGB grey 10 sums to 0.009) say nothing
#: about their chromaticity: black is (0, 0, 0) and one level of sRGB noise moves a
#: channel that dark by over 10 %.  From sRGB 15 up one level moves the chromaticity by
#: under 0.03, within :data:`_THIN_HAIR_CHROMA`.  No blur: the core is a pixel or two
#: wide, and averaging it with the skin beside it pulls dark hair to the skin's
#: chromaticity (the darkest horseshoe rendered, #2a1c14, was lost with a 3x3 box).
_THIN_HAIR_MIN_LINEAR = 0.003


def _chromaticity(linear: np.ndarray) -> np.ndarray:
    """Chromaticities ``(r, g, b) / (r + g + b)`` of linear-RGB pixels (N, 3)."""
    return linear / np.maximum(linear.sum(axis=1, keepdims=True), 1e-6)


def _skin_chromaticity(img: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """Median linear-RGB chromaticity (3,) of ``img``'s pixels on the face's ``skin``
    (NaN where ``skin`` is empty: then no pixel counts as unlike it)."""
    if not skin.any():
        return np.full(3, np.nan)
    return np.median(_chromaticity(srgb_to_linear(img[skin].astype(np.float64) / 255.0)),
                     axis=0)


def _unlike_shaded_skin(img: np.ndarray, where: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """The pixels of ``where`` (bool, ``img``'s shape) whose linear-RGB chromaticity lies
    :data:`_THIN_HAIR_CHROMA` or more from the face's ``skin`` chromaticity
    (:func:`_skin_chromaticity`) and that are not darker than
    :data:`_THIN_HAIR_MIN_LINEAR`: not the face's skin in shade."""
    px = srgb_to_linear(img[where].astype(np.float64) / 255.0)
    out = np.zeros(where.shape, bool)
    out[where] = ((np.linalg.norm(_chromaticity(px) - skin, axis=1) >= _THIN_HAIR_CHROMA)
                  & (px.sum(axis=1) >= _THIN_HAIR_MIN_LINEAR))
    return out


#: A hair region smaller than this share of the face's skin band
#: (:func:`_skin_band`) whose pixels are mostly the face's skin in shade
#: (:data:`_SHADED_SKIN_SHARE`) is no hair at all (:func:`_reject_shaded_skin`).  The
#: shaded side of a bald head, taken for a strip of hair beside the ear, measured
#: 0.11-0.19 of it on the synthetic bald renders; hair 0.15-0.67 (bald_sides) and 0.46
#: and more (every other family of the synthetic region set, the HairNet and HairStep
#: photos 1.6-3.1).
_SHADED_SKIN_AREA = 0.3
#: ... and under this share of its pixels unlike the face's skin in shade
#: (:func:`_unlike_shaded_skin`): 0.00-0.09 on those bald renders, 0.20-0.27 on the
#: bald_sides horseshoes (whose region holds shaded skin too), 0.72-0.99 on every other
#: synthetic family, 0.49-0.97 on the real tuning photos.
_SHADED_SKIN_SHARE = 0.15


def _reject_shaded_skin(img: np.ndarray, hair: np.ndarray, skin: np.ndarray,
                        skin_area: float) -> None:
    """Raise ``NoHairError`` when a small ``hair`` region (under
    :data:`_SHADED_SKIN_AREA` times ``skin_area``, pixels of ``img``) is mostly the face's
    skin in shade (under :data:`_SHADED_SKIN_SHARE` of its pixels unlike it, the face's
    ``skin`` chromaticity): a bald head lit from one side, whose shaded side the colour
    classification took for hair.  A large region is never rejected, whatever its
    colour (hair of the skin's own chromaticity covers more than that)."""
    count = int(hair.sum())
    if count >= _SHADED_SKIN_AREA * skin_area:
        return
    share = float(_unlike_shaded_skin(img, hair, skin).sum()) / count
    if share < _SHADED_SKIN_SHARE:
        raise NoHairError(f"the hair region found ({count} px) is the face's skin in shade "
                          f"(only {share:.0%} of it unlike the face's colour): no hair",
                          details={"shaded_skin_px": count})


def _thin_trimap(hair: np.ndarray, core: np.ndarray, band_px: int) -> np.ndarray:
    """The trimap of a mask with no sure hair left after the erosion: its thin ``core``
    sure hair, the rest of :func:`~struct2hair.image_io.mask_to_trimap`'s."""
    trimap = mask_to_trimap(hair.astype(np.float32), band_px=band_px, allow_thin=True)
    trimap[core] = TRIMAP_HAIR
    return trimap


def _thin_core(hair: np.ndarray, band_px: int) -> np.ndarray:
    """The middle line of hair thinner than twice the unknown band.

    The trimap's sure hair is the mask eroded by the band, which leaves nothing of a
    thin lock (grey hair under a cap, a strand over the shoulder), and the matte,
    with no sure hair near it, then drops it.  The pixels of the mask at least 70 %
    as far from its edge as the deepest pixel within the band's reach (the ridge of
    the distance transform, at least 2 pixels in) are sure hair too.
    """
    dist = cv2.distanceTransform(hair.astype(np.uint8), cv2.DIST_L2, 3)
    deepest = cv2.dilate(dist, np.ones((2 * band_px + 1, 2 * band_px + 1), np.uint8))
    return hair & (dist >= 2.0) & (dist < band_px) & (dist >= 0.7 * deepest)


def _auto_hair_mask(img: np.ndarray, seed: int, refine: bool = True
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(hair, headwear, confident hair, the face's skin) masks of a portrait at its own
    resolution, and whether the person was told from a plain backdrop."""
    h, w = img.shape[:2]
    face = _detect_face(img)
    fh, fw = face.height, face.width
    if fh < 8:
        raise NoFaceError("the face found is too small to locate the hair", details={"faces": 1})

    oval = np.zeros((h, w), np.uint8)
    cv2.fillPoly(oval, [np.round(face.oval).astype(np.int32)], 1)
    oval = oval.astype(bool)
    person = _main_person(person_mask(img) > 0.5, oval)
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    # Unit vectors of the face frame: "up" from chin to forehead, "side" across.
    up = (face.top - face.chin) / fh
    side = np.array([-up[1], up[0]])
    centre = (face.top + face.chin) / 2
    rel_up = ((uu - centre[0]) * up[0] + (vv - centre[1]) * up[1]) / fh  # +0.5 at top
    rel_side = ((uu - centre[0]) * side[0] + (vv - centre[1]) * side[1]) / fw
    below_chin = rel_up < -0.5
    # The neck lies under the chin within about half the jaw's width; the body far
    # below the chin is clothes whatever its colour.  Long hair hangs beside the
    # neck and over the shoulders, within about a head's width of the face (this
    # also drops dark background the person segmentation sometimes merges in).
    neck = below_chin & (np.abs(rel_side) < 0.3)
    # Above the chin the hair stays inside an ellipse around the face, which leaves
    # out the hair of a person behind (hairstep 0d28...); voluminous hair that fills
    # the ellipse's rim widens it (_volume_scale, after the colour labels), and hair
    # that fills its rim beside the face on one side widens that side (_side_widening).
    # Above the brows and beyond _FAR_HEAD face heights from the middle of the skull
    # (0.1 face heights above the face's middle): where a head behind shows (below).
    far_head = (rel_up > _FAR_ABOVE) \
        & ((rel_side * fw / fh) ** 2 + (rel_up - 0.1) ** 2 > _FAR_HEAD ** 2)

    def too_far_at(scale, widen=(1.0, 1.0)):
        return (below_chin & (np.abs(rel_side) > 1.6)) \
            | (~below_chin & _outside_head(rel_up, rel_side, scale, widen)) \
            | (rel_up < -0.5 - 3.0)

    too_far = too_far_at(1.0)
    fringe = oval & (rel_up > 0.2)  # hair may cover the upper forehead
    # A side-swept fringe or a lock falls lower, over an eye or a cheek: the oval down
    # to the nose base, less the brows, eyes and lips (as dark as hair), may be hair
    # where the colour alone says so, joined to the hairline (below).
    features = _face_features(face, (h, w), fh) if refine else np.zeros((h, w), bool)
    low_fringe = _low_fringe_zone(face, oval, rel_up, rel_side, features) & ~fringe \
        if refine else np.zeros((h, w), bool)
    from_backdrop = False
    if np.count_nonzero(person & oval) < _PERSON_MIN_FACE * np.count_nonzero(oval):
        # The segmentation lost the person whose face it should hold (seen with a hat
        # drawn over a rendered head, and on a rendered head before a backdrop of about
        # its skin's colour): on a plain backdrop the person is what is unlike it.
        backdrop = _unlike_plain_backdrop(img)
        if backdrop is not None:
            person = _main_person(person | backdrop, oval)
            from_backdrop = True
    if np.count_nonzero(person & oval) < _PERSON_MIN_FACE * np.count_nonzero(oval):
        # Still lost: "no hair" would then read as a bald head.
        raise NoHairError("the person could not be told from the background (the person "
                          "segmentation misses the face), so the hair cannot be found; give "
                          "a hair mask or trimap", details={"person_lost": True})
    candidate = person & ((~oval & ~neck & ~too_far) | fringe | low_fringe)
    # The colour labels are computed as far as the widest ellipse hair may widen to.
    scored = person & ((~oval & ~neck & ~too_far_at(_VOLUME_MAX_SCALE)) | fringe
                       | low_fringe) if refine else candidate
    if not candidate.any():
        raise NoHairError("no part of the person lies outside the face: no hair to find")

    lab = _lab(img).reshape(h, w, 3)
    skin = _skin_band(oval, rel_up)
    skin_samples = lab[skin]
    # Hair samples: the crown above the forehead and the temples beside the eyes,
    # both within a head's width of the face (not a neighbour's hair).
    top_seed = candidate & ~oval & (rel_up > 0.5) & (rel_up < 0.95) & (np.abs(rel_side) < 0.7)
    side_seed = candidate & ~oval & (rel_up > -0.1) & (rel_up <= 0.3) \
        & (np.abs(rel_side) < 0.85)
    hair_seed = top_seed | side_seed
    clothes = person & (rel_up < -0.7) & (np.abs(rel_side) < 0.3) & ~oval
    background = ~person

    skin_model = _fit_colour_model(skin_samples, 2, seed)
    if hair_seed.sum() < 50:
        raise NoHairError("the region above and beside the face is too small to hold hair")
    # Drop forehead / scalp skin from the hair samples: whatever is as skin-like as
    # a typical pixel of the face.
    skin_scores = skin_model.score_samples(skin_samples)
    skin_typical = np.median(skin_scores)
    seed_hair = hair_seed.copy()
    seed_skin = skin_model.score_samples(lab[hair_seed])
    seed_hair[hair_seed] = seed_skin < skin_typical
    if seed_hair.sum() < max(50, 0.1 * hair_seed.sum()):
        raise NoHairError(
            "the region above and beside the face has the colour of the face's skin: no "
            "hair found (bald head?); give a trimap or a hair mask"
        )
    others = [skin_model]
    headwear_model = None
    if refine:
        # The crown is compared with the temples' seeds least like the face's skin
        # (short hair leaves ears and skin among them).
        unlike_skin = hair_seed.copy()
        unlike_skin[hair_seed] = seed_skin < np.percentile(skin_scores, _UNLIKE_SKIN_PERCENTILE)
        temples = [seed_hair & side_seed]
        if (temples[0] & unlike_skin).sum() >= 50:
            temples.append(temples[0] & unlike_skin)
        hat = _headwear_seed(img, lab, seed_hair & top_seed, temples, fh,
                             skin=np.median(skin_samples, axis=0))
        if hat is not None:
            # A "hat" with the colour of the face's skin is a bare crown (a shaved or
            # bald head lit from above): its seeds go, but it is not headwear.
            if np.median(unlike_skin[hat]) < 0.5:
                hat = None
            else:
                headwear_model = _fit_colour_model(lab[hat], 2, seed + 3)
            seed_hair &= ~top_seed
    hair_model = _fit_colour_model(lab[seed_hair], 3, seed)
    if refine and clothes.any():
        # Long hair over the chest lies where the clothes are sampled: drop from
        # those samples whatever is as hair-like as a typical hair seed (the rule
        # that keeps skin out of the hair seeds, the other way round).
        hair_typical = np.median(hair_model.score_samples(lab[seed_hair]))
        clothes = clothes.copy()
        clothes[clothes] = hair_model.score_samples(lab[clothes]) < hair_typical
    clothes_model = None
    if clothes.sum() >= 100:
        clothes_model = _fit_colour_model(lab[clothes], 2, seed + 1)
        others.append(clothes_model)
    if background.sum() >= 100:
        others.append(_fit_colour_model(lab[background], 3, seed + 2))

    cand_lab = lab[scored]
    hair_score = hair_model.score_samples(cand_lab)
    scores = [m.score_samples(cand_lab) for m in others]
    other_score = np.max(scores, axis=0)
    headwear = np.zeros((h, w), bool)
    if headwear_model is not None:
        hat_score = headwear_model.score_samples(cand_lab)
        # A cap often has the colour of the coat (a uniform): above the eyes what the
        # hat's or the clothes' model wins over hair, skin and background is headwear.
        worn = hat_score
        if clothes_model is not None:
            worn = np.maximum(worn, scores[others.index(clothes_model)])
        uncovered = np.max([sc for m, sc in zip(others, scores, strict=True)
                       if m is not clothes_model], axis=0)
        headwear[scored] = (worn > np.maximum(hair_score, uncovered)) & (rel_up[scored] > 0.2)
        headwear &= candidate
        headwear = _whole_hat(headwear, top_seed & headwear, fh)
        other_score = np.maximum(other_score, hat_score)
    # Log-odds prior: beside and above the face the person is mostly hair, inside
    # the face oval (fringe) colour alone decides, below the chin hair is the exception.
    rel = rel_up[scored]
    prior = np.where(rel > -0.5, 2.0, -0.5)
    prior = np.where(oval[scored], 0.0, prior)
    is_hair = np.zeros((h, w), bool)
    is_hair[scored] = hair_score + prior > other_score
    confident = np.zeros((h, w), bool)
    confident[scored] = hair_score > other_score + _SKIN_MARGIN
    if refine:
        scale = _volume_scale(is_hair & ~oval, rel_up, rel_side, fw * fh)
        widen = _side_widening(is_hair & ~oval, rel_up, rel_side, fw * fh, scale)
        if scale > 1.0 or widen != (1.0, 1.0):
            # The headwear stays as found within the ellipse at its own size.
            too_far = too_far_at(scale, widen)
            candidate = person & ((~oval & ~neck & ~too_far) | fringe | low_fringe)
        is_hair &= candidate
        confident &= candidate
    # Over the face below the forehead skin is the rule: only a clear hair colour (by
    # _SKIN_MARGIN, without the prior) counts, and under headwear none does: a brim
    # shades the upper face as dark as hair.
    lock_over_face = headwear_model is None
    # A fringe or lock over the face whose colour is nearer the hair's than the skin's
    # and which has the strands' texture is hair, whatever the backdrop or clothes
    # models say of its colour (a blonde fringe over a beige wall); not under headwear.
    strands_over_face = np.zeros((h, w), bool)
    if refine and lock_over_face:
        leans = np.zeros((h, w), bool)
        leans[scored] = hair_score > scores[0]  # scores[0]: the skin model's
        strands_over_face = _strands_over_face(
            img, (fringe | low_fringe) & leans & ~_eye_sockets(face, (h, w), fh), seed_hair)
    is_hair &= ~low_fringe | (confident & lock_over_face)
    is_hair |= strands_over_face
    is_hair = _fringe_from_hairline(is_hair, oval, rel_up > 0.35)
    # Below the jaw, clothes as dark as the hair (a jacket beside the jaw or the locks)
    # are told from hair by texture: hair there has the strands' coherent orientation.
    clothes_like = np.zeros((h, w), bool)
    if refine and is_hair.any():
        clothes_like = _untextured_below_jaw(img, is_hair, seed_hair,
                                             _below_jaw(face, oval, rel_up, rel_side), fh)
        is_hair &= ~clothes_like
        # Far from the skull, large areas as smooth as the face's skin are not strands:
        # an out-of-focus head behind, which the person mask merges in and which the
        # ellipse above does not reach (hairstep 0d28...: its blurred skin has the colour
        # of her light brown hair).  Not hair, and background for the graph cut too.
        behind_head = _smooth_far(lab, candidate & far_head,
                                  oval & (rel_up > -0.35) & (rel_up < 0.3), seed_hair, fh)
        is_hair &= ~behind_head
        clothes_like |= behind_head
    # Below the chin keep only the hair that hangs from the hair beside the face.
    is_hair = _hanging_hair(is_hair, below_chin, max(1, int(round(0.015 * fw))))

    is_hair = _clean_hair_mask(is_hair, seed_hair, fh)
    if refine and is_hair.any():
        # Bare scalp is judged against the hair the skin model cannot explain: a
        # receding hairline puts scalp skin among the crown's seeds, and a hair model
        # with a skin-coloured component would call that scalp hair.
        sure_hair = unlike_skin & seed_hair
        bare_model = hair_model
        if sure_hair.sum() >= max(50, _BARE_MIN_SHARE * seed_hair.sum()):
            bare_model = _fit_colour_model(lab[sure_hair], 3, seed)
        bare = _bare_forehead(lab, skin_model, bare_model, oval, rel_up, too_far | ~person,
                              fh)
        # As smooth as the face's skin: strands, even a shaved head's stubble, vary more.
        smooth = _smooth_as_skin(lab, oval & (rel_up > -0.35) & (rel_up < 0.3), fh)
        if np.isfinite(_CROWN_STEP):  # nan switches the rule off (tests compare)
            # A bald crown continues the forehead without an edge; the hair model may
            # know its colour (it is among the crown's seeds), so the test above keeps it.
            bare |= _bare_crown(lab, skin_model, skin_scores, person & ~too_far & smooth,
                                oval, rel_up)
        bare &= ~strands_over_face
        is_hair &= ~bare
        # What the colour alone calls hair by _SKIN_MARGIN beside the face, and has the
        # strand texture bare skin lacks, the cut may not remove: it took the light or
        # shaded ends of hair for the background.  Not under headwear: the hair model
        # then knows only the temples, often shaded skin (a bald head under a hat).
        sure = None
        if headwear_model is None:
            sure = confident & ~oval & ~bare & ~smooth
            if np.isfinite(_SURE_STRANDS):  # inf switches the rule off (tests compare)
                # Below the jaw, the colour labels' hair with the strands' texture (as
                # coherent as the seeds' median) is sure too: light ends over dark clothes
                # (ombre, hairstep 5914) are unlike the crown's colour, so neither
                # confident nor kept by the cut, whose background mixture holds the face.
                # Away from the jaw line and neck, whose skin edges are coherent too.
                off_face = cv2.distanceTransform((~oval).astype(np.uint8), cv2.DIST_L2, 3) \
                    > _SURE_OFF_FACE * fh
                jaw = _below_jaw(face, oval, rel_up, rel_side) & off_face
                texture = _below_jaw_texture(img, is_hair, seed_hair, jaw, fh)
                if texture is not None:
                    sure |= is_hair & jaw & (texture[0] >= _SURE_STRANDS * texture[1])
        is_hair = _graph_cut_refine(img, is_hair & ~headwear, seed_hair & ~bare, person, oval,
                                    rel_up, rel_side, too_far | bare | headwear | clothes_like,
                                    fh, sure=sure,
                                    fringe_over_face=lock_over_face)
        zone = _ear_zone(face, oval, rel_up, rel_side)
        # The hair the ears are compared with is sampled away from them: the
        # temples' seeds hold ear pixels, which a hair model would call hair.
        away = seed_hair & ~zone
        ear_model = hair_model
        if away.sum() >= 50:
            ear_model = _fit_colour_model(lab[away], 3, seed)
        ears = _ears(lab, skin_model, ear_model, zone, oval, rel_up, is_hair, fh)
        is_hair &= ~ears
    if is_hair.sum() < 0.02 * fh * fw:
        message = ("too few hair-coloured pixels around the face: no hair found; give a "
                   "trimap or a hair mask")
        hidden = int((headwear & ~is_hair).sum())
        if hidden:
            # A hat over little hair is not a bald head: say so, as the thin-hair case does.
            raise NoHairError(f"{message}; {hidden} px were excluded as headwear, so the hair "
                              "is hidden under it", details={"headwear_px": hidden})
        raise NoHairError(message)
    return is_hair, headwear & ~is_hair, confident & is_hair, skin, from_backdrop


#: GrabCut iterations of the refinement (each re-fits both colour mixtures): within the
#: band around the colour labels one scores the IoUs of 2 and 4 (HairNet photos,
#: synthetic set) in less time.
_GRABCUT_ITERATIONS = 1
#: Smallest share of the colour classification's hair the graph cut may keep.
_GRABCUT_MIN_KEPT = 0.5
#: How far (in face heights) the graph cut may move the colour labels' boundary.
_GRABCUT_BAND = 0.15
#: Largest face height (pixels) at which the graph cut is solved: at 100 px the HairNet
#: IoUs and the synthetic set's mean move by under 0.002 against the 384 px working
#: image, in about a third of the cut's time on large hair.
_GRABCUT_FACE_PX = 100.0


def _graph_cut_refine(img, hair, seed_hair, person, oval, rel_up, rel_side, too_far,
                      face_height, sure=None, fringe_over_face=True) -> np.ndarray:
    """GrabCut (Rother et al. 2004) started from the colour classification.

    The colour models above label pixels one by one; the graph cut makes the labels of
    neighbouring pixels agree unless the image has an edge between them, and re-fits
    the hair / not-hair mixtures to the region it finds.  Hard labels where the face
    tells us: the inner face (eyes, nose, mouth), the throat and the clothes below the
    chin and everything far from the head are not hair, except what the colour labels
    found there (a fringe or lock over the face; not when ``fringe_over_face`` is off,
    under a hat's brim); the core of the hair found above the face, and the colour
    labels' hair that ``sure`` vouches for, are hair.  Everything else is only
    "probably" what the colour said.
    """
    h, w = hair.shape
    k = max(3, int(round(0.06 * face_height)) | 1)
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    gc = np.full((h, w), cv2.GC_PR_BGD, np.uint8)
    gc[hair] = cv2.GC_PR_FGD
    core = cv2.erode(hair.astype(np.uint8), disk).astype(bool) & ~oval
    anchor = core & cv2.dilate(seed_hair.astype(np.uint8), disk).astype(bool)
    gc[anchor] = cv2.GC_FGD
    if sure is not None:
        gc[sure & hair] = cv2.GC_FGD
    # The inner face is not hair, except where the colour labels found a fringe over it
    # (before, a fringe below the forehead's top was removed whatever its colour).
    inner_face = cv2.erode(oval.astype(np.uint8), disk).astype(bool) & (rel_up < 0.3)
    if fringe_over_face:
        inner_face &= ~hair
    throat = (rel_up < -0.5) & (rel_up > -1.2) & (np.abs(rel_side) < 0.25)
    clothes = (rel_up < -0.8) & (np.abs(rel_side) < 0.45) & ~hair
    near_person = cv2.dilate(person.astype(np.uint8), disk, iterations=2).astype(bool)
    gc[inner_face | throat | clothes | too_far | ~near_person] = cv2.GC_BGD
    # The cut only moves the colour labels' boundary, by at most _GRABCUT_BAND face
    # heights: farther out the pixels keep their colour label as a hard one.
    # (Distances rather than a morphology with a disk of that size: the same sets, in
    # time independent of the reach.)
    reach = max(3.0, _GRABCUT_BAND * face_height)
    outside = cv2.distanceTransform((~hair).astype(np.uint8), cv2.DIST_L2, 3)
    inside = cv2.distanceTransform(hair.astype(np.uint8), cv2.DIST_L2, 3)
    gc[(gc == cv2.GC_PR_BGD) & (outside > reach)] = cv2.GC_BGD
    gc[(gc == cv2.GC_PR_FGD) & (inside > reach)] = cv2.GC_FGD
    if not np.any(gc == cv2.GC_FGD) and not np.any(gc == cv2.GC_PR_FGD):
        return hair
    # Only the box of the undecided pixels (plus a margin of sure background for the
    # background mixture) is cut: the rest is background already.
    rows = np.flatnonzero((gc != cv2.GC_BGD).any(axis=1))
    cols = np.flatnonzero((gc != cv2.GC_BGD).any(axis=0))
    r0, r1 = max(0, rows[0] - 2 * k), min(h, rows[-1] + 1 + 2 * k)
    c0, c1 = max(0, cols[0] - 2 * k), min(w, cols[-1] + 1 + 2 * k)
    box = np.ascontiguousarray(gc[r0:r1, c0:c1])
    box_img = np.ascontiguousarray(img[r0:r1, c0:c1])
    # The cut is solved with the face at most _GRABCUT_FACE_PX pixels tall: its cost goes
    # with the box's area, and the matte restores the edge at full resolution.
    scale = min(1.0, _GRABCUT_FACE_PX / max(face_height, 1.0))
    small = box
    if scale < 1.0:
        size = (max(8, int(round((c1 - c0) * scale))), max(8, int(round((r1 - r0) * scale))))
        box_img = cv2.resize(box_img, size, interpolation=cv2.INTER_AREA)
        small = cv2.resize(box, size, interpolation=cv2.INTER_NEAREST)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.setRNGSeed(0)
    try:
        cv2.grabCut(cv2.cvtColor(box_img, cv2.COLOR_RGB2BGR), small, None, bgd, fgd,
                    _GRABCUT_ITERATIONS, cv2.GC_INIT_WITH_MASK)
    except cv2.error:  # a degenerate mixture (one colour everywhere): keep the colour labels
        return hair
    if scale < 1.0:
        fg = ((small == cv2.GC_FGD) | (small == cv2.GC_PR_FGD)).astype(np.float32)
        fg = cv2.resize(fg, (c1 - c0, r1 - r0), interpolation=cv2.INTER_LINEAR) >= 0.5
        # The hard labels stay what they were at the working resolution.
        fg = np.where(box == cv2.GC_BGD, False, np.where(box == cv2.GC_FGD, True, fg))
        box = np.where(fg, cv2.GC_PR_FGD, cv2.GC_PR_BGD).astype(np.uint8)
    gc[r0:r1, c0:c1] = box
    out = _clean_hair_mask((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD), seed_hair | anchor,
                           face_height)
    # A cut that keeps under half of the colour labels has followed another object's
    # edges (two similar mixtures): the colour labels are the safer answer.
    if out.sum() < _GRABCUT_MIN_KEPT * hair.sum():
        return hair
    return out


#: Log-likelihood margin (nats) by which a pixel must be more skin than hair to count as
#: bare scalp: blond hair scores close to skin.
_SKIN_MARGIN = 2.0
#: A hair seed is "unlike skin" when the skin model scores it below this percentile of
#: the face's own skin pixels: the temples' sample for the headwear test and the hair
#: the bare-scalp test compares with (tuned on synthetic renders: receding hairline,
#: short red hair; HairNet photos unchanged).
_UNLIKE_SKIN_PERCENTILE = 10.0
#: The bare-scalp test uses the unlike-skin seeds only when they are at least this
#: share of the seeds (red and blonde hair are mostly skin-like).
_BARE_MIN_SHARE = 0.3
#: Side of the patch (face heights) over which the bare-scalp test averages the skin /
#: hair log-likelihood difference, clipped to ±_BARE_CLIP nats per pixel.
_BARE_PATCH = 0.05
_BARE_CLIP = 10.0
#: Bare skin's lightness spread over the patch is at most this many times the face's
#: (cheeks, forehead): a buzz cut's crown (skin between strands) varies more.  2 and 3
#: gave the same synthetic results (receding hairline, buzz, bob).
_BARE_SPREAD = 2.0


def _lab_units(lab8: np.ndarray) -> np.ndarray:
    """OpenCV's 8-bit CIELAB (L scaled to 0-255, a and b offset by 128) in CIE units."""
    out = np.asarray(lab8, np.float64).copy()
    out[..., 0] *= 100.0 / 255.0
    out[..., 1:] -= 128.0
    return out


#: Colour difference (CIE76 ΔE) between the crown and the temples above which the crown
#: is headwear whatever its texture, and above which it is headwear when its strand
#: texture is weak: the median eq. 4.15 confidence on the crown below
#: _HEADWEAR_COHERENCE times that beside the temples.  Natural hair differs by up to
#: ~28 between crown and temples (highlights, roots) on the portraits tuned on
#: (hairstep, HairNet, astronaut); a cap (grace_hopper) by 51.
_HEADWEAR_DE = 40.0
#: Face height (pixels) at which the strand texture is measured.
_TEXTURE_FACE_PX = 120.0
_HEADWEAR_DE_TEXTURE = 25.0
_HEADWEAR_COHERENCE = 0.55


#: Temples within this CIELAB distance (CIE76) of the line from the face's skin colour to
#: the crown's, and within :data:`_THINNED_ALONG` of the way along it, are the crown's
#: hair thinned over skin (hair combed sleek to a tie leaves the temples a few strands
#: over skin): the tune set's sleek caps of buns, ponytails and tied-backs 2.0-3.6 (at
#: -0.02 to 0.4 of the way from the skin to the crown; colour steps 32-48 ΔE, one over
#: _HEADWEAR_DE, which had made the whole crown a hat and the portrait no_hair); the
#: tests' drawn hats 12.5 and 37, grace_hopper's cap 8.5 (where the texture would decide
#: all the same).
_THINNED_OFF_LINE = 5.0
#: How far along the line from the skin's colour (0) to the crown's (1) such temples may
#: lie: a little lighter than the face's median skin (temples in the light, -0.25) up to
#: the crown's own colour.
_THINNED_ALONG = (-0.25, 1.0)


def _thinned_over_skin(temples, crown, skin) -> bool:
    """Whether the temples' colour lies on the way from the skin's to the crown's (CIE
    units): hair of the crown's colour seen thin over skin, whose pixels mix the two."""
    temples, crown, skin = (np.asarray(c, np.float64) for c in (temples, crown, skin))
    seg = crown - skin
    span = float(np.dot(seg, seg))
    if span < 1e-9:
        return False
    along = float(np.dot(temples - skin, seg)) / span
    off = float(np.linalg.norm(temples - (skin + along * seg)))
    return _THINNED_ALONG[0] <= along <= _THINNED_ALONG[1] and off <= _THINNED_OFF_LINE


def _headwear_seed(img, lab, top, side, face_height, skin=None):
    """The crown's seed pixels when they are a hat, not hair; else None.

    A hat, cap or hood sits on the crown where the hair seeds are sampled: its colour
    differs from the hair the temples show, and felt, knit or cloth has no coherent
    strand orientation (low eq. 4.15 confidence).  ``side`` may be a list of temple
    samples (all seeds, those least like skin): the crown is compared with the one
    closest in colour, since hair matches at least one way of sampling the temples.
    Where the colour leaves a doubt, a crown whose own median structure-tensor
    coherence (:func:`_coherence`) reaches :data:`_TEXTURE_FLOOR` shows strands and is
    hair; else it is a hat when its eq. 4.15 confidence is under
    :data:`_HEADWEAR_COHERENCE` times the temples'.  ``skin`` (the face's median colour,
    OpenCV 8-bit CIELAB): temples whose colour lies between it and the crown's
    (:func:`_thinned_over_skin`) are the crown's hair seen thin over skin, so however far
    their colour is from the crown's, only the texture tells a hat.
    """
    sides = [m for m in (side if isinstance(side, list) else [side]) if m.sum() >= 50]
    if top.sum() < 50 or not sides:
        return None
    crown = np.median(_lab_units(lab[top]), axis=0)
    colours = [np.median(_lab_units(lab[m]), axis=0) for m in sides]
    de, side, temples = min(((float(np.linalg.norm(crown - c)), m, c)
                             for m, c in zip(sides, colours, strict=True)),
                            key=lambda found: found[0])
    if de > _HEADWEAR_DE and not (skin is not None and _thinned_over_skin(
            temples, crown, _lab_units(np.asarray(skin)))):
        return top
    if de <= _HEADWEAR_DE_TEXTURE:
        return None  # the texture is only asked when the colour leaves a doubt
    from .orientation import orientation_map

    # Only the box of the seeds is filtered, at the texture scale (the Gabor wavelength
    # then a few hair widths).
    (r0, r1, c0, c1), small = _texture_box(img, top | side, face_height)
    box = (slice(r0, r1), slice(c0, c1))
    # A crown with the strands' texture of its own is hair, whatever the temples show:
    # hair combed sleek to a knot leaves the temples thin strands over skin, far more
    # contrasted (and coherent) than the dense crown, which the ratio below then took
    # for a cap (a bun of the seed-3 renders: crown coherence 0.44, temples 0.91).
    # Felt and cloth have none (drawn felt hats 0.11-0.12).
    coherence = cv2.resize(_coherence(small), (c1 - c0, r1 - r0),
                           interpolation=cv2.INTER_LINEAR)
    if np.median(coherence[top[box]]) >= _TEXTURE_FLOOR:
        return None
    conf = orientation_map(small, None, method="gabor", n_orientations=16,
                           refine_passes=0).confidence
    conf = cv2.resize(conf, (c1 - c0, r1 - r0), interpolation=cv2.INTER_LINEAR)
    ratio = float(np.median(conf[top[box]]) / max(np.median(conf[side[box]]), 1e-6))
    return top if ratio < _HEADWEAR_COHERENCE else None


#: Largest CIELAB step (OpenCV's 8-bit units, per channel) between 4-neighbours of the
#: lightly blurred image (Gaussian sigma _CROWN_BLUR px) along which the bare crown is
#: followed from the forehead.  A bald crown's shading changes by well under one unit a
#: pixel; a hairline, even of smooth blond or red hair, and the strands' texture are
#: steeper.  Tuned on the synthetic set (benchmarks/hair_region_synthetic.py), the
#: HairNet masks and the HairStep photos by eye, with the fill still kept outside the
#: oval: at 1 unit bald_sides 0.05-0.14 -> 0.24-0.37 IoU, HairNet and 86a0 unchanged; at 2
#: and 3 units the receding red and brown renders lost 0.01-0.03 more, and at 3 units
#: 86a0's smooth blonde crown (13,600 px) went.  Keeping the forehead's own filled skin
#: out of the hair too (the form here) then gave bald_sides 0.00-0.82 (below).
_CROWN_STEP = 1.0
#: Sigma (pixels of the working image) of the blur before the fill: the renders' and
#: photos' pixel noise alone makes steps of a unit or two.
_CROWN_BLUR = 1.0
#: The fill steps only on pixels the skin model scores at least at this percentile of
#: the face's own skin samples (the bare-skin test's :data:`_UNLIKE_SKIN_PERCENTILE`),
#: and only on pixels as smooth as the face's skin (:func:`_smooth_as_skin`, the
#: bare-scalp rule's lightness spread over a patch): a shaved head's stubble is smooth
#: after the fill's blur and nearly skin-coloured, but its strands make the unblurred
#: lightness vary.  Without the smoothness gate the fill took 600 of the 3,452 px of the
#: tests' shaved render (its 95th-percentile strand length 13.9 -> 15.3 mm, over the
#: 15 mm of a clipper cut), receding brown at 20° fell 0.885 -> 0.861 and a bald head lit
#: from above kept 562 px of "hair" at the temple (the test expects no hair); a floor at
#: the 25th percentile instead kept the stubble but neither that head nor most of
#: bald_sides' gain (brown / blonde / grey at 20°: 0.29 / 0.20 / 0.42).  With the gate
#: (same run): shaved 3,465 px, that head no hair, bald_sides at 20° 0.11 / 0.11 / 0.12
#: (rule off) -> 0.58 / 0.79 / 0.00, receding 0.883 / 0.898 / 0.915 (0.885 / 0.898 /
#: 0.915 off); a spread bound of 1.5 rather than the bare-scalp rule's 2 gave the same
#: to 0.001.  Synthetic renders only.
_CROWN_SKIN_PERCENTILE = _UNLIKE_SKIN_PERCENTILE


def _bare_crown(lab, skin_model, skin_scores, region, oval, rel_up) -> np.ndarray:
    """Bare skin above the forehead reached from it without crossing an edge.

    A bald crown (or the bare top of a horseshoe of hair at the sides) is the forehead's
    skin continued over the skull: its colour drifts slowly with the shading, and its
    pixels are among the crown's hair seeds, so a hair model learns them and
    :func:`_bare_forehead`, which compares skin with that model, keeps them as hair.
    Followed here without a hair model: a flood fill (OpenCV's floating range, 4-
    connected) from the forehead's typical skin (inside the oval, ``rel_up`` 0.15-0.4,
    scored by the skin model at least at the face's median), through pixels of
    ``region`` above ``rel_up`` 0.1 that are like skin (the skin model scores them at
    least at the :data:`_CROWN_SKIN_PERCENTILE` of the face's own pixels; the caller
    restricts ``region`` to pixels as smooth as the face's skin), taking a
    step only where the blurred CIELAB colour changes by at most :data:`_CROWN_STEP` per
    channel.  A hairline stops it, whatever the hair's colour: even smooth blond hair
    meets the skin with a steeper change, and the strands' texture is steeper still.

    Parameters
    ----------
    lab : ndarray, shape (H, W, 3)
        The working image in OpenCV's 8-bit CIELAB.
    skin_model : _ColourModel
        Colour model of the face's skin.
    skin_scores : ndarray, shape (N,)
        The skin model's log-likelihoods of the face's own skin samples.
    region : ndarray, shape (H, W), bool
        Where bare scalp may be (the person near the head, as smooth as the face's
        skin: a shaved head's stubble is not).
    oval : ndarray, shape (H, W), bool
        The face oval.
    rel_up : ndarray, shape (H, W)
        Face-frame height (face heights above the face's centre).

    Returns
    -------
    ndarray, shape (H, W), bool
        The bare crown and the forehead's skin it was reached from (inside the oval:
        the hair model, which learnt the crown's colour, called patches of the upper
        forehead hair too).

    References
    ----------
    Heckbert, P. S. (1990). A seed fill algorithm. Graphics Gems, 275-277 (flood fill).
    """
    look = region & (rel_up > 0.1)
    out = np.zeros(look.shape, bool)
    if not look.any():
        return out
    score = skin_model.score_samples(lab[look])
    allowed = out.copy()
    allowed[look] = score >= np.percentile(skin_scores, _CROWN_SKIN_PERCENTILE)
    typical = out.copy()
    typical[look] = score >= np.median(skin_scores)  # the face's typical skin
    todo = oval & (rel_up > 0.15) & (rel_up < 0.4) & typical & allowed
    h, w = look.shape
    blurred = cv2.GaussianBlur(lab.astype(np.float32), (0, 0), _CROWN_BLUR)
    fill = np.ones((h + 2, w + 2), np.uint8)  # 0 where the fill may go, 2 where it went
    fill[1:-1, 1:-1][allowed] = 0
    flags = 4 | cv2.FLOODFILL_MASK_ONLY | (2 << 8)
    step = (_CROWN_STEP,) * 3
    # At a unit's step the forehead's typical skin falls into many pieces (hundreds to
    # thousands of fills on photos, most of a pixel or two): one fill from every seed
    # pixel no earlier fill reached.
    for r, c in zip(*np.nonzero(todo), strict=True):
        if fill[r + 1, c + 1] == 0:
            cv2.floodFill(blurred, fill, (int(c), int(r)), 0, step, step, flags)
    return fill[1:-1, 1:-1] == 2


def _bare_forehead(lab, skin_model, hair_model, oval, rel_up, too_far,
                   face_height: float) -> np.ndarray:
    """Skin above the eyebrows joined to the forehead: a high or receding hairline.

    The face mesh's oval ends near a typical hairline; a receding or bald one leaves
    skin above it, which the hair seeds and the graph cut would otherwise take for
    (grey or blond) hair.  Pixels more skin-like than hair-like in the upper head,
    in components that touch the forehead inside the oval, are not hair.  A fringe
    covers the forehead, so its pixels are hair-like and nothing is removed.  The
    likelihoods are averaged over a patch and the patch must be as smooth as the
    face's skin (:func:`_skin_patches`), so that a buzz cut (skin between short
    strands, whose patch is partly hair and whose lightness varies) is not taken for
    bare scalp.
    """
    region = (rel_up > 0.1) & ~too_far
    skin_like = _skin_patches(lab, skin_model, hair_model, region, face_height,
                              smooth_ref=oval & (rel_up > -0.35) & (rel_up < 0.3))
    forehead = oval & (rel_up > 0.15) & (rel_up < 0.4)
    n, labels = cv2.connectedComponents(skin_like.astype(np.uint8), connectivity=4)
    if n <= 1:
        return skin_like & False
    touching = np.unique(labels[forehead & skin_like])
    touching = touching[touching > 0]
    return np.isin(labels, touching) & ~oval


#: Below the jaw, hair-coloured pixels whose strand texture (structure-tensor coherence,
#: at a face height of _TEXTURE_FACE_PX, averaged over the hair of a patch of _HANG_PATCH
#: face heights) is under _HANG_TEXTURE times the hair seeds' median are clothes, not
#: hair (set on synthetic long dark hair over a dark jacket; the synthetic set, the
#: HairNet masks and the HairStep photos are unchanged by it).
_HANG_TEXTURE = 0.5
#: Hair seeds whose median coherence is under this show no strands: neither the clothes
#: rule nor the sure-strands rule compares against them, and a crown at or above it is
#: hair, not headwear (:func:`_headwear_seed`).  The seeds' median is 0.34-0.70 on the
#: synthetic tuning renders and 0.72-0.84 on the HairStep and HairNet photos; the
#: crowns 0.73-0.82 on those photos, 0.44-0.51 on sleek buns (seeds 3, 4), 0.11-0.12 on
#: drawn felt hats and on bare skin.
_TEXTURE_FLOOR = 0.2
_HANG_PATCH = 0.05
#: ... in components of at least _HANG_AREA face heights squared: cloth is a large
#: area, the low-coherence spots inside hair (crossing strands, ends) are small.
_HANG_AREA = 0.05


def _below_jaw(face, oval, rel_up, rel_side) -> np.ndarray:
    """Outside the face oval and below the ears: below the lower of the nose base and
    jaw points 3 / 13 (iBUG, through the face mesh), or below the chin without the mesh
    points."""
    bottom = -0.5
    if face.points is not None:
        up, _ = _ibug_frame(face, rel_up, rel_side)
        bottom = float(min(up[_IBUG_NOSE_BASE], up[3], up[13]))
    return (rel_up < bottom) & ~oval


def _coherence(img: np.ndarray) -> np.ndarray:
    """Structure-tensor coherence ``(λ1 − λ2) / (λ1 + λ2)`` of the grey image, in [0, 1).

    The eigenvalues of the Gaussian-weighted (σ 1.5 px) tensor of the Sobel gradients
    (in grey levels per pixel): about 1 where one direction dominates (strands), about
    0 where none does (cloth, noise).  Free of the contrast (shaded hair has weak
    gradients, but along one direction); a floor of two grey levels squared in the
    denominator keeps flat areas low.

    References
    ----------
    Bigün and Granlund (1987), optimal orientation detection of linear symmetry.
    """
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32)
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    jxx = cv2.GaussianBlur(gx * gx, (0, 0), 1.5)
    jyy = cv2.GaussianBlur(gy * gy, (0, 0), 1.5)
    jxy = cv2.GaussianBlur(gx * gy, (0, 0), 1.5)
    diff = np.sqrt((jxx - jyy) ** 2 + 4.0 * jxy * jxy)
    return diff / (jxx + jyy + 4.0)


def _untextured_below_jaw(img, hair, seed_hair, zone, face_height) -> np.ndarray:
    """The pixels of ``hair`` in ``zone`` without the strand texture of hair.

    A dark jacket or coat beside the jaw has the colour of dark hair, so the colour
    model calls it hair and the hanging-hair growth carries it down to the frame's
    bottom.  Cloth has no coherent strand orientation: the structure-tensor coherence
    (:func:`_coherence`, at a face height of ``_TEXTURE_FACE_PX`` as the headwear test),
    averaged over the hair pixels of a patch of ``_HANG_PATCH`` face heights, is
    compared with the median over the hair seeds above and beside the face.  The
    coherence rather than the Gabor confidence of eq. 4.15: that one scales with the
    contrast, and long dark hair in the shade below the jaw has little of it (a
    synthetic long dark cut lost 0.03-0.25 IoU with it).  Only components of at least
    ``_HANG_AREA`` face heights squared count: crossing strands and ends make small
    low-coherence spots inside hair.  Long hair over the shoulders keeps its strands'
    texture and stays; what is left of the jacket no longer hangs from the hair above
    and :func:`_hanging_hair` drops it.

    Parameters
    ----------
    img : ndarray, shape (H, W, 3), uint8
        The working image, RGB.
    hair : ndarray, shape (H, W), bool
        The colour classification's hair.
    seed_hair : ndarray, shape (H, W), bool
        The hair seeds (crown and temples): the texture of this portrait's hair.
    zone : ndarray, shape (H, W), bool
        Where clothes may be taken for hair (:func:`_below_jaw`).
    face_height : float
        Pixels from forehead top to chin.

    Returns
    -------
    ndarray, shape (H, W), bool
        The pixels of ``hair & zone`` whose texture is under ``_HANG_TEXTURE`` times
        the seeds' (empty when there are too few of either).
    """
    low = hair & zone
    out = np.zeros(hair.shape, bool)
    texture = _below_jaw_texture(img, hair, seed_hair, zone, face_height)
    if texture is None:
        return out
    local, reference = texture
    out = low & (local < _HANG_TEXTURE * reference)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(out.astype(np.uint8),
                                                           connectivity=8)
    big = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= _HANG_AREA * face_height ** 2)
    return np.isin(labels, big[big > 0])


def _texture_box(img: np.ndarray, where: np.ndarray, face_height: float):
    """The bounding box ``(r0, r1, c0, c1)`` of ``where`` and that part of ``img`` resized
    to the texture scale.

    Strand texture is judged at one scale whatever the photo's: the face resized to
    ``_TEXTURE_FACE_PX`` pixels tall (each side at least 16 px).
    """
    rows = np.flatnonzero(where.any(axis=1))
    cols = np.flatnonzero(where.any(axis=0))
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    box = np.ascontiguousarray(img[r0:r1, c0:c1])
    scale = _TEXTURE_FACE_PX / max(face_height, 1.0)
    size = (max(16, int(round((c1 - c0) * scale))), max(16, int(round((r1 - r0) * scale))))
    small = cv2.resize(box, size, interpolation=cv2.INTER_AREA if scale < 1 else
                       cv2.INTER_LINEAR)
    return (r0, r1, c0, c1), small


def _below_jaw_texture(img, hair, seed_hair, zone, face_height):
    """(local coherence of ``hair`` around each pixel, the seeds' median), or None.

    The structure-tensor coherence (:func:`_coherence`) at a face height of
    ``_TEXTURE_FACE_PX``, averaged over the pixels of ``hair`` in a patch of
    ``_HANG_PATCH`` face heights, zero outside the box of ``hair & zone`` and the seeds;
    None when either has under 50 pixels or the seeds' median is under
    ``_TEXTURE_FLOOR`` (no strand texture to compare with).
    """
    low = hair & zone
    if low.sum() < 50 or seed_hair.sum() < 50:
        return None
    (r0, r1, c0, c1), small = _texture_box(img, low | seed_hair, face_height)
    bh, bw = r1 - r0, c1 - c0
    size = small.shape[1::-1]
    conf = _coherence(small)
    hair_small = cv2.resize(hair[r0:r1, c0:c1].astype(np.float32), size,
                            interpolation=cv2.INTER_AREA)
    k = max(3, int(round(_HANG_PATCH * _TEXTURE_FACE_PX)) | 1)
    local = cv2.blur(conf * hair_small, (k, k)) / np.maximum(cv2.blur(hair_small, (k, k)),
                                                             1e-6)
    local = cv2.resize(local, (bw, bh), interpolation=cv2.INTER_LINEAR)
    conf = cv2.resize(conf, (bw, bh), interpolation=cv2.INTER_LINEAR)
    reference = float(np.median(conf[seed_hair[r0:r1, c0:c1]]))
    if reference < _TEXTURE_FLOOR:
        # Seeds without strand texture (crushed blacks, blur, flat light) give no
        # reference: relative to it every cloth would pass for strands.
        return None
    full = np.zeros(hair.shape, np.float32)
    full[r0:r1, c0:c1] = local
    return full, reference


#: Ear zones: beside the face oval, from the brows down to the lower of the nose base
#: and jaw points 3 / 13 (iBUG numbering, through ``landmarks.MESH_TO_IBUG``), out to
#: this many face widths beyond the widest of jaw points 1-3 / 13-15.
_EAR_REACH = 0.3
_IBUG_BROWS = tuple(range(17, 27))
_IBUG_EAR_JAW = (1, 2, 3, 13, 14, 15)
_IBUG_NOSE_BASE = 33
#: An ear is a component of such pixels within this many face heights of the oval.
_EAR_TOUCH = 0.03
#: The face's skin and the hair must lie this far apart in chromaticity (a*, b*, in
#: OpenCV 8-bit Lab units) for :func:`_nearer_skin_at_any_lightness` to compare their
#: chromaticities; nearer, full CIELAB decides alone (set by hand: a few times the
#: spread of one skin's chromaticity).
_EAR_MIN_CHROMA_GAP = 6.0
#: Where their chromaticities are that near, the skin and the hair must lie this far
#: apart in lightness (OpenCV 8-bit L, 2.55 per L*) for the lightness alone to tell an
#: ear from hair (set on principle: about the lightness range of one hair's highlights
#: and shadows, so that light brown curls in a highlight do not pass for skin).
_EAR_MIN_LIGHTNESS_GAP = 40.0


def _ear_zone(face, oval, rel_up, rel_side) -> np.ndarray:
    """Where ears sit: outside the face oval, from the brows' height down to the lower
    of the nose base and jaw points 3 / 13, no farther across than ``_EAR_REACH`` face
    widths beyond the widest of jaw points 1-3 / 13-15 (iBUG points of the face mesh,
    :data:`~struct2hair.landmarks.MESH_TO_IBUG`).  Empty without the mesh points."""
    if face.points is None:
        return np.zeros(oval.shape, bool)
    up, across = _ibug_frame(face, rel_up, rel_side)
    top = float(np.max(up[list(_IBUG_BROWS)]))
    bottom = float(min(up[_IBUG_NOSE_BASE], up[3], up[13]))
    jaw = np.abs(across[list(_IBUG_EAR_JAW)])
    height = (rel_up >= bottom) & (rel_up <= top)
    beside = np.abs(rel_side) <= float(jaw.max()) + _EAR_REACH
    return height & beside & ~oval


#: A fringe or lock over the face is looked for down to the nose base (iBUG 33), outside
#: the brows, eyes and lips grown by this many face heights.
_FRINGE_FEATURE_MARGIN = 0.03
_IBUG_EYES = (tuple(range(36, 42)), tuple(range(42, 48)))
_IBUG_BROW_LINES = (tuple(range(17, 22)), tuple(range(22, 27)))
_IBUG_LIPS = tuple(range(48, 60))


def _face_features(face, shape, face_height) -> np.ndarray:
    """The brows, eyes and lips of the face mesh (iBUG points through
    :data:`~struct2hair.landmarks.MESH_TO_IBUG`), grown by ``_FRINGE_FEATURE_MARGIN``
    face heights: inside the oval, what is as dark as hair without being hair.  Empty
    without the mesh points."""
    features = np.zeros(shape, np.uint8)
    if face.points is None:
        return features.astype(bool)
    from .landmarks import MESH_TO_IBUG

    pts = face.points[list(MESH_TO_IBUG)]
    thick = max(1, int(round(2 * _FRINGE_FEATURE_MARGIN * face_height)))
    for idx in _IBUG_EYES + (_IBUG_LIPS,):
        cv2.fillPoly(features, [np.round(pts[list(idx)]).astype(np.int32)], 1)
    for idx in _IBUG_BROW_LINES:
        cv2.polylines(features, [np.round(pts[list(idx)]).astype(np.int32)], False, 1, thick)
    k = 2 * max(1, int(round(_FRINGE_FEATURE_MARGIN * face_height))) + 1
    return cv2.dilate(features, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))) > 0


def _eye_sockets(face, shape, face_height) -> np.ndarray:
    """Each brow with its eye, the hull of their iBUG points grown by
    ``_FRINGE_FEATURE_MARGIN`` face heights: lashes, lids and make-up have a strand-like
    texture of their own.  Empty without the mesh points."""
    sockets = np.zeros(shape, np.uint8)
    if face.points is None:
        return sockets.astype(bool)
    from .landmarks import MESH_TO_IBUG

    pts = face.points[list(MESH_TO_IBUG)]
    for brow, eye in zip(_IBUG_BROW_LINES, _IBUG_EYES, strict=True):
        hull = cv2.convexHull(np.round(pts[list(brow + eye)]).astype(np.int32))
        cv2.fillConvexPoly(sockets, hull, 1)
    k = 2 * max(1, int(round(_FRINGE_FEATURE_MARGIN * face_height))) + 1
    return cv2.dilate(sockets, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))) > 0


def _low_fringe_zone(face, oval, rel_up, rel_side, features) -> np.ndarray:
    """Where hair may fall over the face below the forehead: the oval from its upper
    fringe band (``rel_up`` 0.2) down to the nose base (iBUG 33), less ``features``
    (:func:`_face_features`).  Empty without the mesh points."""
    if face.points is None:
        return np.zeros(oval.shape, bool)
    up, _ = _ibug_frame(face, rel_up, rel_side)
    return oval & (rel_up <= 0.2) & (rel_up >= float(up[_IBUG_NOSE_BASE])) & ~features


def _ibug_frame(face, rel_up, rel_side):
    """Face-frame coordinates (``rel_up``, ``rel_side``) of the 68 iBUG points."""
    from .landmarks import MESH_TO_IBUG

    h, w = rel_up.shape
    pts = face.points[list(MESH_TO_IBUG)]
    cols = np.clip(np.round(pts[:, 0]).astype(int), 0, w - 1)
    rows = np.clip(np.round(pts[:, 1]).astype(int), 0, h - 1)
    return rel_up[rows, cols], rel_side[rows, cols]


def _skin_patches(lab, skin_model, hair_model, region, face_height,
                  smooth_ref=None) -> np.ndarray:
    """Pixels of ``region`` whose skin − hair log-likelihood, averaged over a patch of
    ``_BARE_PATCH`` face heights (clipped to ±``_BARE_CLIP`` nats), exceeds
    ``_SKIN_MARGIN``."""
    out = np.zeros(region.shape, bool)
    if not region.any():
        return out
    x = lab[region]
    margin = skin_model.score_samples(x) - hair_model.score_samples(x)
    diff = np.zeros(region.shape, np.float32)
    diff[region] = np.clip(margin, -_BARE_CLIP, _BARE_CLIP)
    out[region] = _patch_mean(diff, region, face_height)[region] > _SKIN_MARGIN
    if smooth_ref is not None:
        out &= _smooth_as_skin(lab, smooth_ref, face_height)
    return out


def _smooth_far(lab, region, smooth_ref, hair_ref, face_height) -> np.ndarray:
    """The pixels of ``region`` as smooth as the face's skin, in large components.

    An out-of-focus head behind the person (its hair and skin blurred) has the
    lightness spread of the face's skin or less (:func:`_smooth_as_skin`, the
    bare-scalp rule) and much less than the person's own hair, in focus, whose
    strands make it vary: the spread must also be at most ``_FAR_HAIR_SPREAD`` times
    the median over ``hair_ref`` (the hair seeds).  Only components of at least
    ``_FAR_AREA`` face heights squared count: a highlight or a sleek patch of hair is
    small.

    Parameters
    ----------
    lab : ndarray, shape (H, W, 3)
        The working image in 8-bit CIELAB.
    region : ndarray, shape (H, W), bool
        Where to look (the person, far from the skull: ``far_head``).
    smooth_ref : ndarray, shape (H, W), bool
        The face's cheeks and forehead, the smoothness reference.
    hair_ref : ndarray, shape (H, W), bool
        The hair seeds: the texture of this person's hair.
    face_height : float
        Pixels from forehead top to chin.

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    spread = _lightness_spread(lab, face_height)
    limit = _BARE_SPREAD * max(float(np.median(spread[smooth_ref])), 1.0)
    if hair_ref.any():
        limit = min(limit, _FAR_HAIR_SPREAD * float(np.median(spread[hair_ref])))
    out = region & (spread <= limit)
    if not out.any():
        return out
    _, labels, stats, _ = cv2.connectedComponentsWithStats(out.astype(np.uint8),
                                                           connectivity=8)
    big = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= _FAR_AREA * face_height ** 2)
    return np.isin(labels, big[big > 0])


def _patch_side(face_height) -> int:
    """Odd side (pixels, at least 3) of a patch of ``_BARE_PATCH`` face heights."""
    return max(3, int(round(_BARE_PATCH * face_height)) | 1)


def _patch_mean(values: np.ndarray, region: np.ndarray, face_height) -> np.ndarray:
    """Mean of ``values`` (H, W) or (H, W, C) over the ``region`` pixels of a patch of
    ``_BARE_PATCH`` face heights round each pixel (what lies outside ``region`` does not
    count); ``values`` must be zero outside it."""
    k = _patch_side(face_height)
    weight = cv2.blur(region.astype(np.float32), (k, k))
    if values.ndim == 3:
        weight = weight[..., None]
    return cv2.blur(values.astype(np.float32), (k, k)) / np.maximum(weight, 1e-6)


def _lightness_spread(lab, face_height) -> np.ndarray:
    """Standard deviation of the lightness over a patch of ``_BARE_PATCH`` face heights."""
    k = _patch_side(face_height)
    light = lab[..., 0].astype(np.float32)
    return np.sqrt(np.maximum(cv2.blur(light * light, (k, k)) - cv2.blur(light, (k, k)) ** 2,
                              0.0))


def _smooth_as_skin(lab, smooth_ref, face_height) -> np.ndarray:
    """Pixels whose lightness spread over a patch of ``_BARE_PATCH`` face heights is at
    most ``_BARE_SPREAD`` times the median over ``smooth_ref`` (the face's cheeks and
    forehead): bare skin is smooth, strands of hair make the lightness vary."""
    spread = _lightness_spread(lab, face_height)
    return spread <= _BARE_SPREAD * max(float(np.median(spread[smooth_ref])), 1.0)


def _ears(lab, skin_model, hair_model, zone, oval, rel_up, hair,
          face_height) -> np.ndarray:
    """Skin-coloured ears beside the face, to be left out of the hair.

    Short hair leaves the ears beside the face, where the temples' hair seeds are
    sampled, so the hair model learns their colour and the graph cut keeps them.  In
    the ear zones ``zone`` (:func:`_ear_zone`) the pixels of ``hair`` more skin-like than
    hair-like (by ``_SKIN_MARGIN`` nats over a patch, as the bare-scalp test) and as
    smooth as the face's skin, or nearer the face's colour than the hair's (sampled
    outside the zones) however much lightness counts
    (:func:`_nearer_skin_at_any_lightness`: an ear in shade or with folds), in
    components within ``_EAR_TOUCH`` face heights of the face oval, are ears.
    ``hair_model`` should be sampled away from the zones.  Hair over the ears is
    hair-like and stays; the light ends of hair against a bright background are
    skin-like but not joined to the face.

    Parameters
    ----------
    lab : ndarray, shape (H, W, 3)
        The working image in OpenCV's 8-bit CIELAB.
    skin_model, hair_model : _ColourModel
        Colour models of the face's skin and of the hair.
    zone : ndarray, shape (H, W), bool
        The ear zones.
    oval : ndarray, shape (H, W), bool
        The face oval.
    rel_up : ndarray, shape (H, W)
        Face-frame height (face heights above the face's centre).
    hair : ndarray, shape (H, W), bool
        The hair found so far.
    face_height : float
        Pixels from forehead top to chin.

    Returns
    -------
    ndarray, shape (H, W), bool
        The ear pixels of ``hair``.
    """
    hair_zone = zone & hair
    # As smooth as the face's skin (the bare-scalp rule): strands vary more.
    ref = oval & (rel_up > -0.35) & (rel_up < 0.3)
    skin = _skin_patches(lab, skin_model, hair_model, hair_zone, face_height, ref)
    # The likelihood test misses an ear lit or shaded unlike the cheeks (its folds and
    # its shadow), which neither colour model explains, and the smoothness test misses
    # its folds: an ear is also what lies nearer the face's colour than the hair's
    # however much its lightness counts (_nearer_skin_at_any_lightness).
    # The hair's colour is the median of the hair found outside the zones (the cut's
    # result, not only its seeds): a median needs no more, and it holds the crown.
    away = hair & ~zone
    if ref.sum() >= 50 and away.sum() >= 50:
        skin |= _nearer_skin_at_any_lightness(lab, hair_zone, np.median(lab[ref], axis=0),
                                              np.median(lab[away], axis=0), face_height)
    # An ear is joined to the side of the face; skin-like pixels away from it are the
    # light ends of hair against a bright background.
    n, labels = cv2.connectedComponents(skin.astype(np.uint8), connectivity=4)
    if n <= 1:
        return skin
    k = max(3, int(round(_EAR_TOUCH * face_height)) | 1)
    rim = cv2.dilate(oval.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    keep = np.unique(labels[rim & skin])
    return np.isin(labels, keep[keep > 0])


def _nearer_skin_at_any_lightness(lab, region, skin, hair, face_height) -> np.ndarray:
    """Pixels of ``region`` nearer the ``skin`` colour than the ``hair`` colour, both in
    chromaticity alone and with lightness counted in full.

    Colours are OpenCV's 8-bit Lab (L = 2.55 L*, a = a* + 128, b = b* + 128), averaged
    over the region's pixels of a patch of ``_BARE_PATCH`` face heights.  With lightness
    weighted by ``w``, ``d² = w² ΔL² + Δa² + Δb²``: the difference of the squared
    distances to skin and to hair is linear in ``w²``, so nearer at ``w = 0`` and at
    ``w = 1`` is nearer at every weight between (true CIELAB, ``w`` ≈ 0.39, among them).
    Chromaticity alone is blind to shading, which moves lightness, but calls near-black
    hair, whose a* and b* are noise, skin; lightness in full calls skin in shade hair.
    Where the skin and the hair lie within ``_EAR_MIN_CHROMA_GAP`` in chromaticity (hair
    of the skin's own hue, only darker or lighter, as brown hair often is), the
    chromaticity test has nothing to compare and full CIELAB decides alone, if the two
    lie at least ``_EAR_MIN_LIGHTNESS_GAP`` apart in lightness: an ear in shade is still
    nearer the face's lightness than dark hair's, while hair nearly as light as the skin
    would pass for it in every highlight.  Strictly nearer, no margin: the components
    must still touch the face oval (:func:`_ears`).

    Parameters
    ----------
    lab : ndarray, shape (H, W, 3)
        The working image in OpenCV's 8-bit Lab.
    region : ndarray, shape (H, W), bool
        The pixels to test (the ear zones' hair).
    skin, hair : array_like, shape (3,)
        The reference colours (8-bit Lab): the face's and the hair's medians.
    face_height : float
        Pixels from forehead top to chin.

    Returns
    -------
    ndarray, shape (H, W), bool
        The skin-like pixels (by full CIELAB alone where ``skin`` and ``hair`` lie
        within ``_EAR_MIN_CHROMA_GAP`` in chromaticity and ``_EAR_MIN_LIGHTNESS_GAP``
        apart in lightness; none where they lie within both).

    Examples
    --------
    >>> import numpy as np
    >>> lab = np.zeros((9, 9, 3), np.uint8)
    >>> lab[:, :4] = (120, 157, 144)  # a shaded, reddish ear
    >>> lab[:, 4:] = (5, 130, 129)  # dark hair
    >>> out = _nearer_skin_at_any_lightness(lab, np.ones((9, 9), bool),
    ...                                     np.array([146., 145., 140.]),
    ...                                     np.array([3., 130., 129.]), 20.0)
    >>> bool(out[:, 0].all()), bool(out[:, 8].any())
    (True, False)
    """
    out = np.zeros(region.shape, bool)
    skin, hair = np.asarray(skin, np.float32), np.asarray(hair, np.float32)
    if not region.any():
        return out
    inside = np.where(region[..., None], lab, 0).astype(np.float32)
    local = _patch_mean(inside, region, face_height)[region]
    to_skin, to_hair = local - skin, local - hair
    full = np.sum(to_skin ** 2, axis=1) < np.sum(to_hair ** 2, axis=1)
    if np.linalg.norm(skin[1:] - hair[1:]) < _EAR_MIN_CHROMA_GAP:
        # One hue: which of the two a pixel's a*, b* lie nearer is noise, so full
        # CIELAB (in effect the lightness) decides alone, where the lightness can.
        if abs(float(skin[0] - hair[0])) >= _EAR_MIN_LIGHTNESS_GAP:
            out[region] = full
        return out
    chroma = np.sum(to_skin[:, 1:] ** 2, axis=1) < np.sum(to_hair[:, 1:] ** 2, axis=1)
    out[region] = chroma & full
    return out


#: Share of the face oval the person mask must cover to be trusted.
_PERSON_MIN_FACE = 0.5
#: A head behind is looked for beyond _FAR_HEAD face heights from the middle of the
#: skull and above _FAR_ABOVE (rel_up, the brows): at 0.9 hairstep 0d28 lost a notch of
#: her own crown and the synthetic long wavy cuts 0.02-0.04 IoU; at 1.0 the synthetic set
#: and the HairNet masks are unchanged.  Below the brows, long hair blown to the side
#: (HairNet 2) is as smooth as skin at the working resolution.
_FAR_HEAD = 1.0
_FAR_ABOVE = 0.3
#: ... in components of at least _FAR_AREA face heights squared (a blurred head is
#: large; a highlight or a sleek patch of the person's own hair is small).  The same
#: value as the clothes rule's _HANG_AREA, chosen apart from it.
_FAR_AREA = 0.05
#: ... and at most this share of the hair seeds' median lightness spread: with it, at
#: 0.9 face heights the synthetic long wavy brown keeps 0.834 (0.810 without).
_FAR_HAIR_SPREAD = 0.5
#: Below the jaw, the colour labels' hair at least _SURE_STRANDS times as coherent as the
#: hair seeds' median (:func:`_below_jaw_texture`) and more than _SURE_OFF_FACE face
#: heights from the face oval is sure hair for the graph cut.  On hairstep 5914 (before the
#: distance rule) 1.0 kept 478 px of its light ends, 0.7 2,699; at 0.15 face heights from
#: the oval the skin edges of 86a0's and 9746's necks became hair (1,509 / 1,100 px), at
#: 0.25 28 / 0.
_SURE_STRANDS = 0.7
_SURE_OFF_FACE = 0.25


#: The image's border ring (a share of its shorter side, at least 2 px) a plain backdrop
#: is read from, and how much its colour may spread (CIELAB distance of the ring's 95th
#: percentile pixel from the ring's median, 8-bit Lab units) for it to count as plain:
#: the synthetic renders' backdrops are flat (0), a studio wall's gradient and noise a
#: few units, a room or a street tens.
_BACKDROP_RING = 0.01
_PLAIN_BACKDROP_SPREAD = 6.0
#: A pixel this many times the ring's spread (and at least _BACKDROP_MIN_DISTANCE Lab
#: units) from the backdrop's colour is not backdrop: on the seed-3 render whose backdrop
#: the person segmentation took the face for, the face's skin lay 13.8 units from it.
_BACKDROP_SPREADS = 3.0
_BACKDROP_MIN_DISTANCE = 8.0


def _unlike_plain_backdrop(img: np.ndarray) -> np.ndarray | None:
    """The pixels unlike a plain backdrop's colour, holes filled, or None when the
    border ring of the image is not one plain colour (:data:`_PLAIN_BACKDROP_SPREAD`).

    The person segmentation's fallback: where it loses the face before a plain backdrop
    of about the skin's colour, the person is still everything whose colour the
    backdrop does not have."""
    h, w = img.shape[:2]
    ring_px = max(2, int(round(_BACKDROP_RING * min(h, w))))
    lab = _lab(img).reshape(h, w, 3)
    ring = np.ones((h, w), bool)
    ring[ring_px:h - ring_px, ring_px:w - ring_px] = False
    colour = np.median(lab[ring], axis=0)
    spread = float(np.percentile(np.linalg.norm(lab[ring] - colour, axis=1), 95))
    if spread > _PLAIN_BACKDROP_SPREAD:
        return None
    unlike = np.linalg.norm(lab - colour, axis=2) > max(_BACKDROP_SPREADS * spread,
                                                        _BACKDROP_MIN_DISTANCE)
    # The backdrop reaches the border; what of its colour does not is the person's own
    # (a highlight, a shirt of the backdrop's colour): holes, filled.
    _, labels = cv2.connectedComponents((~unlike).astype(np.uint8), connectivity=4)
    backdrop = np.unique(labels[ring & ~unlike])
    return ~np.isin(labels, backdrop[backdrop > 0])


def _main_person(person: np.ndarray, oval: np.ndarray) -> np.ndarray:
    """The component(s) of the person mask that hold the main face (not a passer-by)."""
    n, labels = cv2.connectedComponents(person.astype(np.uint8), connectivity=8)
    if n <= 2:
        return person
    ring = cv2.dilate(oval.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    keep = np.unique(labels[ring & person])
    keep = keep[keep > 0]
    return np.isin(labels, keep) if keep.size else person


#: Over the face, a pixel has the strands' texture when its Gabor confidence (eq. 4.15,
#: smoothed over _FACE_TEXTURE_SIGMA pixels of the working image) is at least
#: _SURE_STRANDS times the hair seeds' median: the rule below the jaw, with the Gabor
#: confidence rather than the structure-tensor coherence, which is as high on the face's
#: edges (brows, wrinkles, the nose) as on strands.  Forehead skin scores 0.2-0.4 of the
#: seeds' median (median over the zone), a fringe 0.9-1.5.
_FACE_TEXTURE_SIGMA = 3.0
#: Gabor orientations of that texture test: the confidence, not the direction, is wanted.
_FACE_TEXTURE_ORIENTATIONS = 8


def _strands_over_face(img: np.ndarray, zone: np.ndarray, seed_hair: np.ndarray) -> np.ndarray:
    """The pixels of ``zone`` with the strands' texture (bool, the working image's shape).

    ``zone`` is where a fringe or lock may cover the face and the colour leans to hair;
    the texture is the Gabor confidence (eq. 4.15) over the box of ``zone`` and the hair
    seeds, smoothed, against the seeds' median (:data:`_FACE_TEXTURE_SIGMA`).  Empty
    when either has under 50 pixels or the seeds have no strand texture
    (:data:`_TEXTURE_FLOOR` of their coherence is not reached).

    References
    ----------
    Thesis eq. 4.15 (the confidence of the orientation estimate).
    """
    from .orientation import gabor_orientation

    out = np.zeros(zone.shape, bool)
    if zone.sum() < 50 or seed_hair.sum() < 50:
        return out
    rows = np.flatnonzero((zone | seed_hair).any(axis=1))
    cols = np.flatnonzero((zone | seed_hair).any(axis=0))
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    box = np.ascontiguousarray(img[r0:r1, c0:c1])
    if min(box.shape[:2]) < 16:
        return out
    conf = gabor_orientation(box, n_orientations=_FACE_TEXTURE_ORIENTATIONS).confidence
    conf = cv2.GaussianBlur(conf.astype(np.float32), (0, 0), _FACE_TEXTURE_SIGMA)
    reference = float(np.median(conf[seed_hair[r0:r1, c0:c1]]))
    if reference <= 0 or float(np.median(_coherence(box)[seed_hair[r0:r1, c0:c1]])) \
            < _TEXTURE_FLOOR:
        return out
    out[r0:r1, c0:c1] = zone[r0:r1, c0:c1] & (conf >= _SURE_STRANDS * reference)
    return out


def _fringe_from_hairline(hair: np.ndarray, oval: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Keep the hair inside the face oval only where it falls from the hairline.

    A fringe is joined to the hair above the forehead; eyebrows (as dark as the hair
    on many portraits) are not, or only at the temples, below ``upper``.
    """
    inside = (hair & oval).astype(np.uint8)
    n, labels = cv2.connectedComponents(inside, connectivity=8)
    if n <= 1:
        return hair
    hairline = cv2.dilate((hair & ~oval & upper).astype(np.uint8), np.ones((3, 3), np.uint8))
    keep = np.unique(labels[(hairline > 0) & (inside > 0)])
    return (hair & ~oval) | np.isin(labels, keep[keep > 0])


def _hanging_hair(hair: np.ndarray, below: np.ndarray, drift: int) -> np.ndarray:
    """Hair below the chin reachable straight down from the hair above it.

    Grows the hair row by row downwards through the hair-coloured pixels of
    ``below``, moving at most ``drift`` pixels sideways per row, so that long hair
    over the neck and shoulders is kept and dark clothes that only touch it at a
    corner are not.
    """
    rows = np.flatnonzero(below.any(axis=1))
    if rows.size == 0:
        return hair
    out = hair & ~below
    kernel = np.ones(2 * drift + 1, np.uint8)
    previous = out[max(rows[0] - 1, 0)].astype(np.uint8)
    for r in range(rows[0], hair.shape[0]):
        grown = cv2.dilate(previous.reshape(1, -1), kernel.reshape(1, -1)).ravel() > 0
        reach = hair[r] & (grown | ~below[r])
        out[r] = reach
        previous = reach.astype(np.uint8)
        if not reach.any():
            break
    return out


def _skin_band(oval, rel_up) -> np.ndarray:
    """The face's skin pixels (bool): the oval's middle band (cheeks, nose, forehead),
    away from its edge; the whole oval when that band has under 50 pixels."""
    core = cv2.erode(oval.astype(np.uint8), np.ones((5, 5), np.uint8), iterations=2).astype(bool)
    band = core & (rel_up > -0.35) & (rel_up < 0.3)
    return band if band.sum() >= 50 else oval.astype(bool)


#: Widest gap (in face heights) across which a piece of the hat's colour still belongs to
#: the crown's hat: a hat band as dark as hair parts a fedora's brim from its crown
#: (celeb1k_28438: about 0.07 face heights), and the brim left among the hair was grown
#: into it by the graph cut.
_HAT_BAND = 0.1


def _whole_hat(worn: np.ndarray, crown: np.ndarray, face_height: float) -> np.ndarray:
    """The hat: the pieces of ``worn`` (pixels the hat's colour wins) that touch the
    ``crown`` anchor or lie within :data:`_HAT_BAND` face heights of those that do, and
    the gaps between two such pieces (a hat band) closed.  A hat of one piece is that
    piece, notches and all."""
    hat = _clean_hair_mask(worn, crown, face_height)
    if not hat.any():
        return hat
    k = 2 * max(1, int(round(_HAT_BAND * face_height))) + 1  # reaches the band's width
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    reach = cv2.dilate(hat.astype(np.uint8), kernel) > 0
    pieces = _clean_hair_mask(worn, reach & worn, face_height)
    n, labels = cv2.connectedComponents(pieces.astype(np.uint8), connectivity=8)
    if n <= 2:
        return pieces
    # A gap is bridged where it lies within reach of two pieces, not in every notch.
    near = np.zeros(pieces.shape, np.int32)
    for i in range(1, n):
        near += cv2.dilate((labels == i).astype(np.uint8), kernel) > 0
    closed = cv2.morphologyEx(pieces.astype(np.uint8), cv2.MORPH_CLOSE, kernel) > 0
    return pieces | (closed & (near >= 2))


#: Semi-axes of the ellipse around the face (in face widths across, face heights up,
#: from the face's middle) within which hair is looked for above the chin.
_HEAD_ELLIPSE = (1.35, 1.5)
#: Share of the ellipse's rim above the face's middle (the outer tenth of its radius)
#: that the colour labels' hair must fill for the hair to reach past it: an afro's
#: volume (the tune set's afros lost 22 % of their hair to the ellipse); the same share
#: of one side's rim beside the face widens that side (:func:`_side_widening`).
_VOLUME_RIM_SHARE = 0.5
#: Step by which such hair widens the ellipse, and the widest it may become.
_VOLUME_STEP = 1.15
_VOLUME_MAX_SCALE = 2.0


def _outside_head(rel_up, rel_side, scale=1.0, widen=(1.0, 1.0)) -> np.ndarray:
    """Pixels outside the ellipse around the face (:data:`_HEAD_ELLIPSE` times
    ``scale``), its across semi-axis ``widen`` times longer on the side of negative and
    of positive ``rel_side``."""
    a, b = _HEAD_ELLIPSE
    if widen != (1.0, 1.0):
        a = a * np.where(rel_side < 0, widen[0], widen[1])
    return (rel_side / (a * scale)) ** 2 + (rel_up / (b * scale)) ** 2 > 1.0


def _volume_scale(hair, rel_up, rel_side, face_area_px: float) -> float:
    """How far (a scale of :data:`_HEAD_ELLIPSE`) the hair is looked for: widened by
    :data:`_VOLUME_STEP` while ``hair`` fills :data:`_VOLUME_RIM_SHARE` of the ellipse's
    rim above the face's middle, up to :data:`_VOLUME_MAX_SCALE`.  Hair of ordinary
    volume ends well inside the ellipse; a head behind fills a part of its rim only.
    The share is of the whole rim's area (``face_area_px``: a face width times a face
    height, pixels), so the part of the rim beyond the picture counts as no hair."""
    a, b = _HEAD_ELLIPSE

    def rim_at(scale):
        rim = (rel_up > 0) & _outside_head(rel_up, rel_side, 0.9 * scale) \
            & ~_outside_head(rel_up, rel_side, scale)
        # Half an elliptic annulus between 0.9 and 1 of the semi-axes.
        return rim, 0.5 * np.pi * a * b * scale ** 2 * (1.0 - 0.9 ** 2) * float(face_area_px)

    return _widen_while_rim_filled(hair, rim_at)


def _widen_while_rim_filled(hair, rim_at, base: float = 1.0) -> float:
    """The factor, from 1 in steps of :data:`_VOLUME_STEP` while ``base`` times it stays
    within :data:`_VOLUME_MAX_SCALE`, up to which ``hair`` fills :data:`_VOLUME_RIM_SHARE`
    of the rim ``rim_at(factor)`` gives (its mask and its whole area, pixels)."""
    factor = 1.0
    while base * factor * _VOLUME_STEP <= _VOLUME_MAX_SCALE + 1e-9:
        rim, area = rim_at(factor)
        if np.count_nonzero(hair & rim) < _VOLUME_RIM_SHARE * area:
            break
        factor *= _VOLUME_STEP
    return factor


def _side_widening(hair, rel_up, rel_side, face_area_px: float, scale: float
                   ) -> tuple[float, float]:
    """How much farther across (a factor of the ellipse's across semi-axis, on the side
    of negative and of positive ``rel_side``) the hair is looked for beside the face.

    :func:`_volume_scale` widens the ellipse where hair fills its rim above the face; a
    mop of curls seen with the face turned (a face narrow in the picture) reaches past
    the ellipse on one side only, while the top of its rim lies beyond the picture.  On
    each side the ellipse is widened by :data:`_VOLUME_STEP` while ``hair`` fills
    :data:`_VOLUME_RIM_SHARE` of its rim beside the face (the outer tenth of its radius,
    from the chin's height to half a face height above the face's middle), the share of
    the rim's whole area as there (:func:`_side_rim_area`: the rim beyond the picture is
    no hair), up to :data:`_VOLUME_MAX_SCALE` in all.  The whole half of the ellipse on
    that side widens, its corner above the face too (only :func:`_smooth_far` guards
    there).  The price: a head behind that fills that whole band beside the face, as
    tall as the face, is taken in too.
    """
    def side(sign):
        def rim_at(widen):
            pair = (widen, 1.0) if sign < 0 else (1.0, widen)
            rim = (np.abs(rel_up) < 0.5) & (sign * rel_side > 0) \
                & _outside_head(rel_up, rel_side, 0.9 * scale, pair) \
                & ~_outside_head(rel_up, rel_side, scale, pair)
            return rim, _side_rim_area(scale * widen, scale) * float(face_area_px)

        return _widen_while_rim_filled(hair, rim_at, base=scale)

    return side(-1.0), side(1.0)


def _side_rim_area(across: float, up: float) -> float:
    """Area (face width times face height units) of one side's rim beside the face
    (:func:`_side_widening`): between 0.9 and 1 of the ellipse of semi-axes
    ``across`` and ``up`` times :data:`_HEAD_ELLIPSE`, for ``|rel_up| < 0.5``."""
    a, b = _HEAD_ELLIPSE[0] * across, _HEAD_ELLIPSE[1] * up
    u = np.linspace(-0.5, 0.5, 201)

    def half_width(semi_a, semi_b):
        return semi_a * np.sqrt(np.clip(1.0 - (u / semi_b) ** 2, 0.0, None))

    return float(np.trapezoid(half_width(a, b) - half_width(0.9 * a, 0.9 * b), u))


def _clean_hair_mask(mask: np.ndarray, anchor: np.ndarray, face_height: float) -> np.ndarray:
    """Close small gaps, keep the components touching the crown / temples, fill holes."""
    k = max(3, int(round(0.03 * face_height)) | 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    m = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, kernel)
    m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, kernel)
    n, labels = cv2.connectedComponents(m, connectivity=8)
    if n <= 1:
        return np.zeros(mask.shape, bool)
    touching = np.unique(labels[anchor & (m > 0)])
    touching = touching[touching > 0]
    keep = np.isin(labels, touching)
    # Fill holes (specular highlights inside the hair) not connected to the border.
    inv = (~keep).astype(np.uint8)
    n2, holes = cv2.connectedComponents(inv, connectivity=4)
    border = np.unique(np.concatenate([holes[0], holes[-1], holes[:, 0], holes[:, -1]]))
    small = ~np.isin(holes, border) & (holes > 0)
    return keep | small


# ----------------------------------------------------------------------------- entry point


def hair_region(image, trimap=None, mask=None, *, seed: int = 0,
                max_solve_pixels: int = DEFAULT_MAX_SOLVE_PIXELS,
                max_solve_side: int | None = DEFAULT_MAX_SOLVE_SIDE,
                refine: bool = True) -> HairRegion:
    """The hair region of a portrait, from a trimap, a mask, or automatically.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        The portrait (see :func:`~struct2hair.image_io.load_portrait`).
    trimap : ndarray, shape (H, W), uint8, optional
        User trimap (0 background, 255 hair, else unknown): solved by KNN matting.
    mask : ndarray, shape (H, W), optional
        Hair mask (bool, uint8 or float coverage): turned into a trimap with an
        unknown band, then matted.  Ignored when ``trimap`` is given.
    seed : int, optional
        Seed of the automatic trimap's colour models.
    max_solve_pixels, max_solve_side : int, optional
        See :func:`knn_matting_region`.
    refine : bool, optional
        Automatic path: refine the colour classification (headwear left out, bare
        forehead, GrabCut); ``False`` gives the colour classification alone.

    Returns
    -------
    HairRegion

    Raises
    ------
    ImageError
        Bad image, or a trimap / mask of another size.
    NoFaceError
        Automatic path only: no face in the portrait.
    NoHairError
        The trimap / mask / portrait has no hair.

    References
    ----------
    Thesis §4.1.1, eq. 4.1, Fig. 4.1–4.2.

    Examples
    --------
    >>> import numpy as np
    >>> img = np.zeros((32, 32, 3), np.uint8); img[:16] = 40
    >>> m = np.zeros((32, 32), bool); m[:16] = True
    >>> region = hair_region(img, mask=m)
    >>> region.source, int(region.mask.sum())
    ('mask', 512)
    """
    img = _check_image(image)
    if trimap is not None:
        tri = _check_trimap(trimap, img.shape)
        source = "trimap"
    elif mask is not None:
        m = np.asarray(mask)
        if m.shape != img.shape[:2]:
            raise ImageError(
                f"the mask is {m.shape[1] if m.ndim == 2 else m.shape}x{m.shape[0]} pixels but "
                f"the portrait is {img.shape[1]}x{img.shape[0]}"
            )
        tri = mask_to_trimap(m)
        source = "mask"
    else:
        tri, headwear, from_backdrop = _auto_trimap(img, seed, None, refine)
        source = "auto"
    alpha = knn_matting_region(img, tri, max_solve_pixels=max_solve_pixels,
                               max_solve_side=max_solve_side)
    hard = alpha >= 0.5
    if not hard.any():
        raise NoHairError("the matte has no pixel of hair coverage 0.5 or more")
    notes = []
    if source == "auto" and from_backdrop:
        notes.append("person_from_backdrop: the person segmentation missed the face, so the "
                     "person was told from the plain backdrop by its colour")
    if source == "auto" and headwear.any():
        headwear &= ~hard
        notes.append(f"headwear_excluded: a hat, cap or hood of {int(headwear.sum())} pixels "
                     "(colour unlike the hair beside the face, little strand texture) was "
                     "left out of the hair")
    return HairRegion(alpha=alpha, mask=hard, trimap=tri, source=source,
                      headwear=headwear if source == "auto" else None, warnings=notes)
