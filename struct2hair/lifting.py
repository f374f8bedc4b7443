"""Lift the 2D hair sketch to the 3D hair shape descriptor (thesis §5.1-5.2).

Three steps turn the sketch strokes (2D, pixels, root first) into HSD strokes (3D, head
frame, metres):

1. **Attachment** (§5.1 step 2): the scalp roots are projected with the portrait's
   camera; every stroke gets the best projected root near its root end as its first
   point (:func:`choose_roots`) and is refitted as a piecewise polynomial: a quadratic
   connector from the root to the stroke, tangent to the stroke where they meet, then a
   polynomial of order 2-5 chosen by the stroke's curvature (:func:`attach_strokes`).
2. **Matching** (§5.2): every critical hair shape (CHS) centre is projected to the image;
   each attached stroke is matched to the projected centre closest under the strand
   distance of eq. 3.3 in 2D.  A :class:`CHSIndex` (KD-tree over a root / middle / tip
   descriptor of the projected centres) retrieves a few candidates, which are re-ranked
   exactly (:func:`match_strokes`).
3. **Depth transfer** (eq. 5.1-5.4): the stroke keeps its image position and takes the
   matched centre's depth profile at the same relative arc length, then is unprojected
   into the head frame (:func:`transfer_depth`); :func:`build_hsd` chains the three.

Two guards keep a bad match from poisoning the HSD (and so the diffusion, which grows
every strand from its nearest HSD strokes):

* **Poor matches are dropped** (:func:`poor_matches`): a stroke whose best centre is
  far worse than the sketch's typical match (more than ``max_match_ratio`` times the
  median distance) *and* far in absolute terms (more than ``match_floor_m`` metres at
  the head, through the camera scale), or whose in-plane length alone is more than
  ``max_stretch`` times its centre's 3D length (eq. 5.3 would stretch the centre's
  depth profile over a trace it does not describe), has no counterpart in the CHS
  database: it is typically a tracing artefact (a loop, or a trace zig-zagging across
  curls) whose depth would be a guess and whose 2D length alone can exceed a metre.
* **The lifted length stays plausible** (:func:`transfer_depth`, ``limit_length``): a
  lifted stroke is at most as foreshortened as its centre, i.e. its 3D length is at
  most its in-plane length times the centre's ratio of 3D to in-plane length; eq. 5.4
  squeezes the centre's depth range onto the stroke's arc length, which inflates that
  ratio whenever the projected centre is longer than the stroke (``L2 > L1``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.spatial import cKDTree

from .camera import AffineCamera
from .errors import CHSError, InputError
from .hsd import HSD
from .strands import Strands
from .vectors import unitize

__all__ = [
    "Match",
    "CHSIndex",
    "choose_roots",
    "attach_strokes",
    "polynomial_order",
    "match_strokes",
    "transfer_depth",
    "poor_matches",
    "build_hsd",
    "ATTACH_STEP_PX",
]

#: Arc-length spacing, in pixels, of attached strokes.
ATTACH_STEP_PX = 2.0
#: Projected roots considered per stroke when choosing its root.
_ROOT_CANDIDATES = 16
#: Roots with ``dot(normal, view_direction)`` below this face away from the camera.
_FRONT_COS = -0.2
#: RMS error, in pixels, under which a stroke's polynomial order stops increasing.
_FIT_TOLERANCE_PX = 1.0
#: Dense samples per piece before the final equal-arc-length resampling.
_DENSE = 64
#: Arc-length positions (in resampling steps from the root) of the index descriptor.
_DESCRIPTOR_STEPS = np.array([0, 4, 12, 30, 95])
#: Largest turn per pixel of connector (radians / px) accepted at the joint.
_MAX_TURN_PER_PX = 0.05
#: Relative slack of the lifted-length bound (spline interpolation of the depth).
_LENGTH_SLACK = 0.02
#: Bisection steps on the depth scale when the lifted length is bounded.
_LENGTH_BISECTIONS = 40


@dataclass(frozen=True)
class Match:
    """The critical hair shape matched to one sketch stroke.

    Attributes
    ----------
    centre : int
        Index of the centre in the CHS database.
    distance : float
        Eq. 3.3 distance between the stroke and the projected centre, in pixels.
    source : str
        Hairstyle the centre comes from.
    candidates : int
        Centres re-ranked exactly for this stroke.
    """

    centre: int
    distance: float
    source: str
    candidates: int


# ====================================================================== attachment
def choose_roots(strokes_2d: Strands, camera: AffineCamera, head) -> np.ndarray:
    """Pick the scalp root every stroke is attached to.

    Only roots facing the camera or seen edge-on (``dot(normal, view_direction) >=
    -0.2``) are candidates: hair visible in the portrait lies in front of or beside the
    head, so it grows from the visible side of the scalp, whereas a root on the back of
    the head projects onto the same pixels as the face or the front hair (the whole
    scalp is used only if no root faces the camera).  Among the
    :data:`_ROOT_CANDIDATES` candidates nearest to the stroke's root end, the one
    minimising ``d · (2 - cos φ)`` is taken, with ``d`` the image distance to the root
    end and ``φ`` the angle between the connector (root to stroke) and the stroke's
    initial direction: a root the stroke would have to turn back to reach costs up to
    three times its distance.

    Parameters
    ----------
    strokes_2d : Strands
        2D sketch strokes, root first, in pixels.
    camera : AffineCamera
        The portrait's camera.
    head : Head
        Provides ``roots`` (N, 3) and ``root_normals`` (N, 3), metres.

    Returns
    -------
    ndarray of int64, shape (S,)
        Index into ``head.roots`` for every stroke.

    References
    ----------
    Thesis §5.1 step 2(b) ("search the nearest hair root for each strand").
    """
    _check_strokes(strokes_2d)
    roots, normals = _head_roots(head)
    if len(strokes_2d) == 0:
        return np.zeros(0, np.int64)
    facing = np.flatnonzero(normals @ camera.view_direction >= _FRONT_COS)
    pool = facing if facing.size else np.arange(roots.shape[0])
    projected = camera.project(roots[pool])
    k = min(_ROOT_CANDIDATES, pool.size)
    starts = strokes_2d.roots.astype(np.float64)
    _, cand = cKDTree(projected).query(starts, k=k)
    cand = np.asarray(cand).reshape(len(strokes_2d), k)
    connector = starts[:, None, :] - projected[cand]
    dist = np.linalg.norm(connector, axis=2)
    initial = _initial_directions(strokes_2d)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_phi = np.einsum("skd,sd->sk", connector, initial) / dist
    cos_phi = np.where(dist > 1e-9, cos_phi, 1.0)
    cost = dist * (2.0 - cos_phi)
    best = cand[np.arange(len(strokes_2d)), np.argmin(cost, axis=1)]
    return pool[best].astype(np.int64)


def polynomial_order(stroke_2d) -> int:
    """Order (2-5) of the polynomial fitted to a stroke, from its total turning angle.

    Straight and gently bent strokes (less than 90° of turning) get a second-order
    polynomial, each further 90° one order more, up to the fifth order the thesis finds
    enough for extreme curls.

    Parameters
    ----------
    stroke_2d : array_like, shape (n, 2)
        Stroke points, in pixels.

    Returns
    -------
    int

    References
    ----------
    Thesis §5.1, "Attach 2D hair sketch".

    Examples
    --------
    >>> t = np.linspace(0, 2 * np.pi, 60)
    >>> polynomial_order(np.c_[t, 0 * t]), polynomial_order(np.c_[np.cos(t), np.sin(t)])
    (2, 5)
    """
    pts = np.asarray(stroke_2d, dtype=np.float64)
    return 2 + min(3, int(_turning_angle(pts) // (np.pi / 2)))


def attach_strokes(strokes_2d: Strands, camera: AffineCamera, head, *,
                   root_index=None, step: float = ATTACH_STEP_PX) -> Strands:
    """Attach every stroke to a projected scalp root by a piecewise polynomial.

    Each stroke is refitted as two polynomial pieces joined with a common tangent, so
    that no rigid line segment is left (thesis §5.1):

    * the stroke itself, fitted by least squares as a polynomial in its normalised arc
      length, of the order :func:`polynomial_order` gives (raised, at most to 5, while
      the RMS error exceeds 1 px; strokes with several curls that the fifth order
      cannot follow get a smoothing cubic spline instead);
    * a quadratic connector (a quadratic Bézier curve) from the projected root to the
      fitted stroke, arriving along its tangent; when the root lies beside the stroke's
      start but against its direction, the connector joins a little further along (in
      the first quarter of the stroke) so that it never has to make a hairpin.

    The result is resampled at equal arc length ``step``; its first point is exactly the
    projected root.

    Parameters
    ----------
    strokes_2d : Strands
        2D sketch strokes, root first, in pixels.
    camera : AffineCamera
        The portrait's camera.
    head : Head
        Provides ``roots`` and ``root_normals``.
    root_index : array_like of int, shape (S,), optional
        Root of every stroke (default :func:`choose_roots`).
    step : float, optional
        Output point spacing, in pixels.

    Returns
    -------
    Strands
        Attached 2D strokes, in pixels, root first.

    References
    ----------
    Thesis §5.1 step 2 and Fig. 5.2.
    """
    _check_strokes(strokes_2d)
    step = float(step)
    if not np.isfinite(step) or step <= 0:
        raise InputError(f"step must be a positive number of pixels, got {step}")
    roots, _ = _head_roots(head)
    if root_index is None:
        root_index = choose_roots(strokes_2d, camera, head)
    root_index = np.asarray(root_index, dtype=np.int64).reshape(-1)
    if root_index.shape[0] != len(strokes_2d):
        raise InputError(f"got {root_index.shape[0]} roots for {len(strokes_2d)} strokes")
    if root_index.size and (root_index.min() < 0 or root_index.max() >= roots.shape[0]):
        raise InputError(f"root indices must lie in 0..{roots.shape[0] - 1}")
    if len(strokes_2d) == 0:
        return Strands.empty(2)
    projected = camera.project(roots[root_index])
    dense = [_attach_one(stroke.astype(np.float64), root)
             for stroke, root in zip(strokes_2d, projected, strict=True)]
    attached = Strands.from_list(dense, dim=2).resample(step=step)
    # The resampler keeps roots; restate them in float64-exact form for the caller.
    pts = attached.points.copy()
    pts[attached.offsets[:-1]] = projected.astype(np.float32)
    return attached.with_points(pts)


def _attach_one(stroke: np.ndarray, root: np.ndarray) -> np.ndarray:
    """Dense samples of the connector then the fitted stroke, starting exactly at ``root``."""
    stroke = _drop_repeats(stroke)
    fitted = _fit_stroke(stroke)
    join = _join_index(fitted, root)
    fitted = fitted[join:]
    start = fitted[0]
    gap = float(np.linalg.norm(start - root))
    if gap < 1e-6:
        return fitted
    tangent = unitize(fitted[min(2, len(fitted) - 1)] - fitted[0])
    if not np.any(tangent):
        tangent = unitize(start - root)
    control = start - 0.5 * gap * tangent
    tau = np.linspace(0.0, 1.0, _DENSE)[:, None]
    connector = ((1 - tau) ** 2 * root + 2 * tau * (1 - tau) * control + tau ** 2 * start)
    return np.vstack([connector[:-1], fitted])


def _join_index(fitted: np.ndarray, root: np.ndarray) -> int:
    """Where on the fitted stroke the connector from ``root`` arrives.

    A quadratic arriving tangentially after a chord of length ``c`` that meets the stroke
    at an angle ``θ`` bends with a curvature of about ``2θ / c``; a root just beside the
    stroke's start but behind its direction would need a hairpin.  The join slides
    along the first quarter of the stroke until ``θ / c`` is at most
    :data:`_MAX_TURN_PER_PX` (else the gentlest join is used); the skipped start is
    replaced by the connector, which passes next to it.
    """
    if fitted.shape[0] < 3:
        return 0
    cum = _arc_length(fitted)
    last = max(1, int(np.searchsorted(cum, 0.25 * cum[-1], side="right")) - 1)
    chord = fitted[:last] - root
    length = np.linalg.norm(chord, axis=1)
    tangent = fitted[1:last + 1] - fitted[:last]
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_theta = np.einsum("nd,nd->n", chord, tangent) / length
    theta = np.arccos(np.clip(np.where(length > 1e-9, cos_theta, 1.0), -1.0, 1.0))
    ratio = np.where(length > 1e-9, theta / np.maximum(length, 1e-9), 0.0)
    ok = np.flatnonzero(ratio <= _MAX_TURN_PER_PX)
    return int(ok[0]) if ok.size else int(np.argmin(ratio))


def _fit_stroke(stroke: np.ndarray) -> np.ndarray:
    """Least-squares polynomial of the stroke in normalised arc length, densely sampled.

    The order starts at :func:`polynomial_order` and rises to at most 5 while the RMS
    error exceeds :data:`_FIT_TOLERANCE_PX`; a stroke that even the fifth order cannot
    follow (several curls) gets a smoothing cubic spline, also a piecewise polynomial,
    with the same error budget.
    """
    n = stroke.shape[0]
    if n < 3:
        return np.linspace(stroke[0], stroke[-1], _DENSE) if n == 2 else stroke.copy()
    s = _arc_length(stroke)
    s /= s[-1]
    count = max(_DENSE, 2 * n)
    t = np.linspace(0.0, 1.0, count)
    order = polynomial_order(stroke)
    while True:
        degree = min(order, n - 1)
        vander = np.vander(s, degree + 1, increasing=True)
        coef, *_ = np.linalg.lstsq(vander, stroke, rcond=None)
        rms = float(np.sqrt(np.mean(np.sum((vander @ coef - stroke) ** 2, axis=1))))
        if rms <= _FIT_TOLERANCE_PX or degree >= min(5, n - 1):
            break
        order += 1
    if rms <= _FIT_TOLERANCE_PX or n <= 6:
        return np.vander(t, degree + 1, increasing=True) @ coef
    from scipy.interpolate import splev, splprep

    tck, _ = splprep(stroke.T, u=s, k=3, s=n * _FIT_TOLERANCE_PX ** 2 * 0.5)
    return np.column_stack(splev(t, tck))


def _turning_angle(points: np.ndarray) -> float:
    """Total absolute turning angle of a polyline, in radians."""
    d = np.diff(_drop_repeats(points), axis=0)
    if d.shape[0] < 2:
        return 0.0
    a = np.arctan2(d[:, 1], d[:, 0])
    turn = np.angle(np.exp(1j * np.diff(a)))
    return float(np.abs(turn).sum())


def _drop_repeats(points: np.ndarray) -> np.ndarray:
    keep = np.ones(points.shape[0], bool)
    keep[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9
    return points[keep]


def _initial_directions(strokes: Strands) -> np.ndarray:
    """Unit direction from each stroke's root to a point ~3 points in, (S, 2)."""
    counts = strokes.counts
    far = strokes.offsets[:-1] + np.minimum(3, counts - 1)
    d = strokes.points[far].astype(np.float64) - strokes.roots
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    return np.where(norm > 0, d / np.where(norm > 0, norm, 1.0), 0.0)


# ====================================================================== matching
class CHSIndex:
    """Projected CHS centres with a KD-tree for candidate retrieval (thesis §5.2).

    Every centre is projected to the image with the camera and resampled at the common
    arc-length step of the 2D strand distance.  Its descriptor is the image position of
    five of its points, 0, 4, 12, 30 and 95 steps from the root (clamped to the tip;
    10 numbers, pixels): strands close under eq. 3.3 (a Hausdorff distance divided by
    the agreement of directions paired at equal arc length) are close at those points,
    so the K nearest descriptors hold the best match in practice, at a cost
    logarithmic in the database size.  On real sketches against the default
    2,400-centre database, 128 candidates find the exhaustive optimum for 98-100% of
    the strokes (the rest within 0.5% of its distance).

    Parameters
    ----------
    db : CHSDatabase
        The critical hair shape database (head frame, metres).
    camera : AffineCamera
        The portrait's camera.
    step : float, optional
        Arc-length step, in pixels, at which projected centres and strokes are compared
        (default: the chs module's 2D step).

    Attributes
    ----------
    projected : Strands
        The projected, resampled centres (2D, pixels).
    root_depth : ndarray, shape (C,)
        Depth of every centre's root along the view direction, in metres.
    tree : scipy.spatial.cKDTree
        Over the (C, 10) descriptors.

    Raises
    ------
    CHSError
        If the database is empty.
    """

    def __init__(self, db, camera: AffineCamera, *, step: float | None = None):
        from .chs import default_step, resample_for_distance

        if not isinstance(camera, AffineCamera):
            raise InputError(f"camera must be an AffineCamera, got {type(camera).__name__}")
        points = np.asarray(getattr(db, "points", None), dtype=np.float64)
        if points.ndim != 3 or points.shape[0] == 0 or points.shape[2] != 3:
            raise CHSError("the CHS database is empty: there is nothing to match the sketch to",
                           code="empty_chs")
        self.db = db
        self.camera = camera
        c, length, _ = points.shape
        flat = camera.project(points.reshape(-1, 3)).reshape(c, length, 2)
        self.step = float(default_step(2) if step is None else step)
        self.projected, self.step = resample_for_distance(Strands.from_array(flat), self.step)
        self.root_depth = camera.depth(points[:, 0])
        self.sources = np.asarray(db.source, dtype=str)
        self.tree = cKDTree(_descriptors(self.projected))

    def __len__(self) -> int:
        return len(self.projected)

    def candidates(self, strokes_2d: Strands, k: int) -> np.ndarray:
        """Indices (S, k) of the ``k`` centres with the nearest descriptors to each stroke."""
        k = int(min(max(1, k), len(self)))
        _, idx = self.tree.query(_descriptors(strokes_2d), k=k)
        return np.asarray(idx, dtype=np.int64).reshape(len(strokes_2d), k)


def _descriptors(strands: Strands) -> np.ndarray:
    """Points 0, 4, 12, 30 and 95 steps from the root (clamped to the tip), (S, 10).

    Eq. 3.4 pairs the points of two strands at equal arc length from the root, so
    points at fixed arc lengths (denser near the root, where the attachment makes
    strokes and centres meet) describe both where a strand lies and where it heads.
    """
    counts = strands.counts[:, None]
    index = strands.offsets[:-1, None] + np.minimum(_DESCRIPTOR_STEPS[None], counts - 1)
    return strands.points[index].reshape(len(strands), -1).astype(np.float64)


def match_strokes(strokes_2d: Strands, index: CHSIndex, k_candidates: int = 128, *,
                  root_depths=None, depth_tolerance: float = 0.03) -> list[Match]:
    """The CHS centre closest to every attached stroke under the eq. 3.3 distance in 2D.

    The index proposes ``k_candidates`` centres per stroke (KD-tree on the arc-length
    descriptor); they are re-ranked exactly with
    :func:`struct2hair.chs.pairwise_strand_distance` on strands resampled at the index's
    step.  ``k_candidates >= len(index)`` is the exhaustive scan.

    Parameters
    ----------
    strokes_2d : Strands
        Attached strokes (2D, pixels, root first).
    index : CHSIndex
    k_candidates : int, optional
        Candidates per stroke (>= 1).
    root_depths : array_like, shape (S,), optional
        Depth (metres, along the view direction) of each stroke's 3D root.  When given,
        candidates whose root depth differs by more than ``depth_tolerance`` are dropped
        (unless that leaves none): a centre growing behind the head projects onto the same
        pixels as one in front.
    depth_tolerance : float, optional
        In metres.

    Returns
    -------
    list of Match
        One per stroke, in order.

    References
    ----------
    Thesis §5.2 (matching) and eq. 3.3-3.4 (strand distance).
    """
    from .chs import pairwise_strand_distance

    _check_strokes(strokes_2d)
    if not isinstance(index, CHSIndex):
        raise InputError(f"index must be a CHSIndex, got {type(index).__name__}")
    if int(k_candidates) < 1:
        raise InputError(f"k_candidates must be at least 1, got {k_candidates}")
    if len(strokes_2d) == 0:
        return []
    sampled = strokes_2d.resample(step=index.step)
    cand = index.candidates(sampled, int(k_candidates))
    if root_depths is not None:
        depths = np.asarray(root_depths, dtype=np.float64).reshape(-1)
        if depths.shape[0] != len(strokes_2d):
            raise InputError(f"got {depths.shape[0]} root depths for {len(strokes_2d)} strokes")
    unique, inverse = np.unique(cand, return_inverse=True)
    inverse = inverse.reshape(cand.shape)
    dist = pairwise_strand_distance(sampled, index.projected.subset(unique))
    cand_dist = np.take_along_axis(dist, inverse, axis=1)
    if root_depths is not None:
        far = np.abs(index.root_depth[cand] - depths[:, None]) > depth_tolerance
        far &= ~far.all(axis=1, keepdims=True)
        cand_dist = np.where(far, np.inf, cand_dist)
    best = np.argmin(cand_dist, axis=1)
    rows = np.arange(len(strokes_2d))
    chosen = cand[rows, best]
    return [Match(int(c), float(cand_dist[i, best[i]]), str(index.sources[c]), cand.shape[1])
            for i, c in zip(rows, chosen, strict=True)]


# ====================================================================== depth transfer
def transfer_depth(stroke_2d, centre_3d, camera: AffineCamera, *, root_3d=None,
                   limit_length: bool = True) -> np.ndarray:
    """Lift a 2D stroke to 3D with the depth profile of its matched centre (eq. 5.1-5.4).

    The stroke ``(x1, y1)(s1)``, ``s1 ∈ [0, L1]``, keeps its image position; its depth is
    the centre's depth ``z2`` at the same relative arc length, ``z2(L2 s1 / L1)``
    (eq. 5.3-5.4), with ``z2`` a cubic spline of the centre's depth along
    ``view_direction`` over its arc length.  Both arc lengths are measured in the
    portrait plane (the centre's after projection), so a stroke identical to the
    projected centre gets exactly the centre's depth at every point; the 3D arc length
    would shift the depth along the strand wherever the centre turns toward the camera.
    Each ``(u, v, depth)`` is then unprojected by the camera (one 3×3 solve for all
    points).

    With ``limit_length`` the lifted stroke may be at most as foreshortened as the
    centre: its 3D length is bounded by ``ℓ1 · ρ2``, with ``ℓ1`` the stroke's in-plane
    length (metres, the stroke unprojected at constant depth) and ``ρ2`` the centre's
    3D length over its own in-plane length (2 % slack for the spline).  Eq. 5.4 keeps
    the centre's whole depth range but spreads it over ``L1`` instead of ``L2`` pixels,
    so when ``L2 > L1`` (a long centre matched to a short stroke, or one seen nearly
    end-on) the depth slope, and with it the 3D length, is multiplied by ``L2 / L1``.
    Above the bound, the depth offsets from the root are scaled by the largest factor
    in [0, 1] that meets it (bisection on the convex length), so the shape in depth is
    kept and only its amplitude shrinks.

    Parameters
    ----------
    stroke_2d : array_like, shape (n, 2)
        Stroke points, root first, in pixels.
    centre_3d : array_like, shape (m, 3)
        Matched centre, root first, head frame, metres.
    camera : AffineCamera
    root_3d : array_like, shape (3,), optional
        The stroke's exact 3D root.  When given, the depth profile is shifted by a
        constant so that it starts at the root's depth (the centre's shape in depth is
        kept) and the first output point is ``root_3d`` itself.
    limit_length : bool, optional
        Bound the lifted 3D length by the centre's foreshortening (see above).

    Returns
    -------
    ndarray, shape (n, 3), float64
        The HSD stroke in the head frame, in metres.

    References
    ----------
    Thesis §5.2, eq. 5.1-5.4.

    Examples
    --------
    >>> cam = AffineCamera([[1000, 0, 0, 256], [0, -1000, 0, 256]])
    >>> centre = np.c_[np.zeros(5), np.linspace(0.1, 0.0, 5), np.linspace(0, 0.08, 5)]
    >>> lifted = transfer_depth(cam.project(centre), centre, cam)
    >>> bool(np.allclose(lifted, centre, atol=1e-9))
    True
    """
    if not isinstance(camera, AffineCamera):
        raise InputError(f"camera must be an AffineCamera, got {type(camera).__name__}")
    stroke = _as_array(stroke_2d, 2, "stroke_2d")
    centre = _as_array(centre_3d, 3, "centre_3d")
    s1 = _arc_length(stroke)
    centre_uv = camera.project(centre)
    s2 = _arc_length(centre_uv)
    depth = _depth_profile(s2, camera.depth(centre))
    l1, l2 = s1[-1], s2[-1]
    z = depth(_mapped_abscissa(s1, l1, l2))
    if root_3d is not None:
        root = _as_array(root_3d, 3, "root_3d")[0]
        z = z + (float(camera.depth(root)[0]) - z[0])
    lifted = camera.unproject(stroke, z)
    if limit_length and stroke.shape[0] > 1:
        allowed = _foreshortening(centre, centre_uv, camera) * (1.0 + _LENGTH_SLACK)
        flat = camera.unproject(stroke, np.full_like(z, z[0]))
        lifted = _bound_length(flat, lifted, allowed * _arc_length(flat)[-1])
    if root_3d is not None:
        lifted[0] = root
    return lifted


def _foreshortening(centre: np.ndarray, centre_uv: np.ndarray,
                    camera: AffineCamera) -> float:
    """``ρ2``: the centre's 3D length over its in-plane length (>= 1 for a scaled
    orthographic camera; 1 for a centre of a single point or seen end-on as a point)."""
    flat = _arc_length(camera.unproject(centre_uv, np.zeros(centre.shape[0])))[-1]
    full = _arc_length(centre)[-1]
    return float(full / flat) if flat > 1e-12 else 1.0


def _bound_length(flat: np.ndarray, lifted: np.ndarray, bound: float) -> np.ndarray:
    """``flat + α (lifted - flat)`` with the largest ``α ∈ [0, 1]`` of length <= ``bound``.

    Both polylines share their image positions and first point's depth, so the
    segments are ``a + α b``: the length is convex in ``α``, and bisection finds the
    largest admissible ``α`` (``α = 0`` when even the flat stroke is longer).
    """
    base = np.diff(flat, axis=0)
    delta = np.diff(lifted, axis=0) - base

    def length(alpha: float) -> float:
        return float(np.linalg.norm(base + alpha * delta, axis=1).sum())

    if length(1.0) <= bound:
        return lifted
    lo, hi = 0.0, 1.0
    if length(lo) > bound:
        hi = lo
    for _ in range(_LENGTH_BISECTIONS if hi > lo else 0):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if length(mid) <= bound else (lo, mid)
    return flat + lo * (lifted - flat)


def _mapped_abscissa(s1: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """``s2 = L2 s1 / L1`` (eq. 5.3); a zero-length stroke maps to the centre's root."""
    if l1 <= 0:
        return np.zeros_like(s1)
    return np.clip(l2 * s1 / l1, 0.0, l2)


def _depth_profile(s2: np.ndarray, depth: np.ndarray):
    """Cubic spline ``z2(s2)`` of eq. 5.2 (lower order for centres of under 4 points)."""
    keep = np.concatenate([[True], np.diff(s2) > 1e-9])
    s2, depth = s2[keep], depth[keep]
    if s2.size == 1:
        value = float(depth[0])
        return lambda s: np.full(np.shape(s), value)
    spline = make_interp_spline(s2, depth, k=min(3, s2.size - 1))
    return lambda s: spline(s)


def _arc_length(points: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


# ====================================================================== HSD
def poor_matches(distances, scale: float, *, max_match_ratio: float = 4.0,
                 match_floor_m: float = 0.05, stretch=None, max_stretch: float = 2.0,
                 min_kept: float = 0.75) -> np.ndarray:
    """Which strokes matched no critical hair shape well enough to be lifted.

    A stroke is poor when its eq. 3.3 match distance exceeds both ``max_match_ratio``
    times the median distance of the sketch (robust to the few outliers it looks for:
    a relative test adapts to how well the database covers this hairstyle as a whole)
    and ``match_floor_m`` metres at the head (``match_floor_m · scale`` pixels: a
    match within a few centimetres is kept however good the others are), or when
    its ``stretch`` (in-plane length of the stroke over the 3D length of its centre)
    exceeds ``max_stretch``: however close in shape, a centre several times shorter
    than the trace cannot give it a depth, and no depth can make the lifted stroke
    shorter than the trace.  Each stroke's badness is the larger of ``distance /
    limit`` and ``stretch / max_stretch``; those above 1 are flagged, but at most
    ``1 - min_kept`` of the strokes, the worst first, so that the HSD keeps most of
    the sketch even when the database fits the hairstyle badly.

    Parameters
    ----------
    distances : array_like, shape (S,)
        Match distances (eq. 3.3), in pixels.
    scale : float
        Camera scale, in pixels per metre (``AffineCamera.decompose()[1]``).
    max_match_ratio : float, optional
        Relative threshold, in multiples of the median distance (> 1).
    match_floor_m : float, optional
        Absolute floor of the threshold, in metres at the head (>= 0).
    stretch : array_like, shape (S,), optional
        In-plane length of each stroke (metres) over its centre's 3D length (metres).
    max_stretch : float, optional
        Largest admissible stretch (> 1).
    min_kept : float, optional
        Smallest fraction of strokes kept, in (0, 1] (a quarter may go).

    Returns
    -------
    ndarray of bool, shape (S,)
        True for the strokes to drop.

    References
    ----------
    Thesis §5.2 (every stroke takes the depth of its closest CHS; the closest may
    still be far when the database lacks the shape).

    Examples
    --------
    >>> poor_matches([10, 12, 9, 11, 300], scale=1000.0).tolist()
    [False, False, False, False, True]
    """
    d = np.asarray(distances, dtype=np.float64).reshape(-1)
    if not np.isfinite(d).all() or (d < 0).any():
        raise InputError("match distances must be finite and non-negative")
    if not np.isfinite(scale) or scale <= 0:
        raise InputError(f"scale must be a positive number of pixels per metre, got {scale}")
    if not max_match_ratio > 1 or not match_floor_m >= 0 or not 0 < min_kept <= 1:
        raise InputError(f"need max_match_ratio > 1, match_floor_m >= 0 and 0 < min_kept <= 1, "
                         f"got {max_match_ratio}, {match_floor_m}, {min_kept}")
    if not max_stretch > 1:
        raise InputError(f"max_stretch must exceed 1, got {max_stretch}")
    if d.size == 0:
        return np.zeros(0, bool)
    limit = max(max_match_ratio * float(np.median(d)), match_floor_m * float(scale))
    badness = d / limit if limit > 0 else np.where(d > 0, np.inf, 0.0)
    if stretch is not None:
        stretch = np.asarray(stretch, dtype=np.float64).reshape(-1)
        if stretch.shape != d.shape or np.isnan(stretch).any():
            raise InputError(f"stretch must have one value per distance ({d.size})")
        badness = np.maximum(badness, stretch / max_stretch)
    poor = badness > 1
    most = d.size - int(np.ceil(min_kept * d.size))
    if poor.sum() > most:
        worst = np.argsort(-badness, kind="stable")[:most]
        poor = np.zeros(d.size, bool)
        poor[worst] = True
    return poor


def build_hsd(sketch_strokes_2d: Strands, db, camera: AffineCamera, head, *,
              index: CHSIndex | None = None, k_candidates: int = 128,
              step: float = ATTACH_STEP_PX, push_outside: bool = True,
              max_match_ratio: float | None = 4.0, match_floor_m: float = 0.05,
              max_stretch: float = 2.0, limit_length: bool = True) -> HSD:
    """Build the hair shape descriptor of a portrait from its 2D sketch (§5.1-5.2).

    Chains :func:`choose_roots`, :func:`attach_strokes`, :func:`match_strokes` and
    :func:`transfer_depth`; each HSD stroke starts at its exact 3D scalp root.  Points
    that the depth transfer put inside the head are pushed out (``head.push_outside``).
    Strokes without a good match (:func:`poor_matches`) are left out of the HSD and
    listed in ``meta["dropped_strokes"]``.

    Parameters
    ----------
    sketch_strokes_2d : Strands
        Sketch strokes (2D, pixels, root first).
    db : CHSDatabase
    camera : AffineCamera
    head : Head
    index : CHSIndex, optional
        A prebuilt index for ``db`` and ``camera`` (built when omitted).
    k_candidates : int, optional
        Candidates re-ranked per stroke.
    step : float, optional
        Spacing of the attached strokes, in pixels.
    push_outside : bool, optional
        Push points inside the head onto its surface.
    max_match_ratio : float or None, optional
        Drop strokes matched more than this many times the median distance away (and
        farther than ``match_floor_m``); None keeps every stroke.
    match_floor_m : float, optional
        Matches within this distance, in metres at the head, are always kept.
    max_stretch : float, optional
        Drop strokes whose in-plane length exceeds this many times their centre's 3D
        length (with ``max_match_ratio``; see :func:`poor_matches`).
    limit_length : bool, optional
        Bound each lifted length by its centre's foreshortening (:func:`transfer_depth`).

    Returns
    -------
    HSD
        3D strokes with provenance ``{"source", "centre", "distance" (px), "root",
        "order", "stroke"}`` per stroke (``stroke``: index in the sketch) and ``meta``
        (camera, CHS version, head, step, ``dropped_strokes``: ``{"stroke",
        "distance", "limit_px", "stretch"}`` per stroke left out).

    Raises
    ------
    InputError
        If the sketch has no stroke or is not 2D.
    CHSError
        If the database is empty.

    References
    ----------
    Thesis §5.1 (attachment), §5.2 (HSD generation, eq. 5.1-5.4).
    """
    _check_strokes(sketch_strokes_2d)
    if len(sketch_strokes_2d) == 0:
        raise InputError("the hair sketch has no stroke: nothing to build an HSD from")
    if index is None:
        index = CHSIndex(db, camera)
    elif index.camera is not camera and not np.array_equal(index.camera.P, camera.P):
        raise InputError("the CHS index was built for another camera")
    roots, _ = _head_roots(head)
    root_index = choose_roots(sketch_strokes_2d, camera, head)
    attached = attach_strokes(sketch_strokes_2d, camera, head, root_index=root_index,
                              step=step)
    root_3d = roots[root_index]
    matches = match_strokes(attached, index, k_candidates,
                            root_depths=camera.depth(root_3d))
    distances = np.array([m.distance for m in matches])
    scale = float(camera.decompose()[1])
    centres = np.asarray(db.points, dtype=np.float64)
    centre_length = np.array([_arc_length(centres[m.centre])[-1] for m in matches])
    stretch = attached.lengths() / scale / np.maximum(centre_length, 1e-9)
    if max_match_ratio is None:
        drop = np.zeros(len(matches), bool)
    else:
        drop = poor_matches(distances, scale, max_match_ratio=max_match_ratio,
                            match_floor_m=match_floor_m, stretch=stretch,
                            max_stretch=max_stretch)
    limit_px = (max(float(max_match_ratio) * float(np.median(distances)),
                    match_floor_m * scale) if max_match_ratio is not None else None)
    dropped = [{"stroke": int(i), "distance": round(float(distances[i]), 4),
                "limit_px": round(limit_px, 4), "stretch": round(float(stretch[i]), 3)}
               for i in np.flatnonzero(drop)]
    kept = np.flatnonzero(~drop)
    root_3d = root_3d[kept]
    lifted = [transfer_depth(attached[int(i)], centres[matches[i].centre], camera,
                             root_3d=root, limit_length=limit_length)
              for i, root in zip(kept, root_3d, strict=True)]
    strokes = Strands.from_list(lifted, dim=3)
    if push_outside and hasattr(head, "push_outside"):
        pts = np.asarray(head.push_outside(strokes.points), dtype=np.float32)
        pts[strokes.offsets[:-1]] = root_3d.astype(np.float32)
        strokes = strokes.with_points(pts)
    orders = [polynomial_order(s) for s in sketch_strokes_2d]
    provenance = [{"source": matches[i].source, "centre": matches[i].centre,
                   "distance": round(matches[i].distance, 4), "root": int(root_index[i]),
                   "order": int(orders[i]), "stroke": int(i)} for i in kept]
    meta = {"kind": "portrait", "camera": camera.to_dict(),
            "chs_version": getattr(db, "version", None),
            "head": getattr(head, "name", None), "attach_step_px": float(step),
            "match_step_px": index.step, "k_candidates": int(k_candidates),
            "max_match_ratio": max_match_ratio, "match_floor_m": float(match_floor_m),
            "max_stretch": float(max_stretch),
            "limit_length": bool(limit_length), "dropped_strokes": dropped}
    return HSD(strokes, provenance, meta)


# ====================================================================== helpers
def _check_strokes(strokes) -> None:
    if not isinstance(strokes, Strands):
        raise InputError(f"strokes must be Strands, got {type(strokes).__name__}")
    if strokes.dim != 2:
        raise InputError(f"sketch strokes must be 2D (pixels), got dimension {strokes.dim}")


def _head_roots(head) -> tuple[np.ndarray, np.ndarray]:
    roots = np.asarray(getattr(head, "roots", None), dtype=np.float64)
    if roots.ndim != 2 or roots.shape[1] != 3 or roots.shape[0] == 0:
        raise InputError("the head has no scalp roots (expected head.roots of shape (N, 3))")
    normals = getattr(head, "root_normals", None)
    if normals is None:
        normals = roots - roots.mean(axis=0)
    normals = np.asarray(normals, dtype=np.float64)
    if normals.shape != roots.shape:
        raise InputError(f"head.root_normals has shape {normals.shape}, expected {roots.shape}")
    return roots, normals


def _as_array(points, dim: int, name: str) -> np.ndarray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim == 1 and arr.size == dim:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != dim or arr.shape[0] == 0:
        raise InputError(f"{name} must have shape (n, {dim}) with n >= 1, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"{name} contains NaN or infinite values")
    return arr
