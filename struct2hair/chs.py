"""The critical hair shape (CHS) database: wisp centres of a library of hairstyles.

Each hairstyle of a library is reduced to a few (default 50) representative strands, the
*critical hair shapes*, by the two-level clustering of thesis §3.2:

1. **Scalp region segmentation** (§3.2.1): ``m`` (default 100) representative roots are
   chosen by a maximin distance design (Morris-Mitchell criterion Φ_b, eq. 3.1) and every
   root is assigned to its nearest representative (:func:`maximin_design`,
   :func:`assign_regions`).
2. **Wisp centres** (§3.2.2-3.2.3): k-means (Alg. 3.1) seeded by k-means++ (Alg. 3.2)
   from the strands of the representative roots, under the strand distance
   ``d_s = d_H / g`` (Hausdorff distance over the gradient coefficient, eq. 3.2-3.4)
   (:func:`hausdorff_gradient_distance`, :func:`pairwise_strand_distance`,
   :func:`kmeans_plusplus`, :func:`cluster_strands`).

The centres of all hairstyles form a :class:`CHSDatabase` (``.npz``), built by
:func:`build_chs_database`; :func:`default_chs_database` builds (once) and caches the
database of the procedural library the service starts from.

The distance and the clustering work for 3D strands (metres) and 2D image strands
(pixels) alike: the sketch extraction of chapter 4 clusters traced 2D strands with the
same functions.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
import zipfile
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from .errors import CHSError, InputError
from .formats.strokes import json_default
from .progress import Progress, as_progress, track_progress
from .strands import Strands

__all__ = [
    "DEFAULT_STEP_2D",
    "DEFAULT_STEP_3D",
    "GRADIENT_FLOOR",
    "CHSDatabase",
    "ClusterResult",
    "assign_regions",
    "build_chs_database",
    "chs_of_hairstyle",
    "cluster_strands",
    "default_chs_database",
    "default_step",
    "hausdorff_gradient_distance",
    "kmeans_plusplus",
    "maximin_design",
    "morris_mitchell_phi",
    "nearest_strand",
    "pairwise_strand_distance",
    "resample_for_distance",
]

log = logging.getLogger(__name__)

#: Arc-length step of the equal-spacing resampling before measuring d_s, 3D (metres).
DEFAULT_STEP_3D = 0.008
#: Same, for 2D image strands (pixels).
DEFAULT_STEP_2D = 3.0
#: Most points a strand gets when resampled for the distance; longer strands make the
#: common step coarser rather than the cost quadratic in their length.
MAX_DISTANCE_POINTS = 64
#: Floor of the gradient coefficient g in d_s = d_H / max(g, GRADIENT_FLOOR) (eq. 3.3):
#: strands with opposed or perpendicular tangents (g <= 0.05) are 20 d_H apart, far but
#: finite, and ordered by d_H among themselves.
GRADIENT_FLOOR = 0.05
#: Largest maximin design (its m x m distance matrix is 32 MB at this size).
_MAX_DESIGN = 2000
#: Guard against runaway allocations in :func:`pairwise_strand_distance`.
_MAX_PAIRS = 50_000_000
#: LLVM fast-math flags of the kernels: reassociation lets the inner loops vectorise;
#: "ninf"/"nnan" are left out because the kernels rely on comparisons with infinity.
_FASTMATH = {"nsz", "arcp", "contract", "reassoc"}
#: Version of the database layout written by :meth:`CHSDatabase.save`.
CHS_FORMAT_VERSION = 1


# ====================================================================== scalp segmentation
def _log_phi(distances: np.ndarray, b: float) -> float:
    """log Φ_b of eq. 3.1 from the pairwise distances of a design (log-sum-exp safe).

    Grouping equal distances with their multiplicities J_j leaves the sum unchanged,
    so Σ_j J_j d_j^-b = Σ_pairs d^-b, and log Φ_b = logsumexp(-b log d) / b; d^-50 on
    metre-scale distances would under/overflow if computed directly.
    """
    d = np.asarray(distances, np.float64)
    if d.size == 0:
        return -np.inf
    if np.any(d <= 0):
        return np.inf
    e = -b * np.log(d)
    top = e.max()
    return float((top + np.log(np.exp(e - top).sum())) / b)


def morris_mitchell_phi(points, b: float = 50.0) -> float:
    """The Morris-Mitchell maximin criterion Φ_b of a point set (eq. 3.1).

    Parameters
    ----------
    points : array_like, shape (m, D)
        The design (e.g. representative roots, in metres).
    b : float, optional
        Exponent; large b makes Φ_b approach 1 / (smallest pairwise distance).

    Returns
    -------
    float
        Φ_b = (Σ_j J_j d_j^-b)^(1/b) over the distinct pairwise distances d_j with
        multiplicities J_j, in inverse units of the points; ``inf`` if two points
        coincide.  Smaller is a better spread design.

    References
    ----------
    Thesis eq. 3.1; Morris and Mitchell (1995).

    Examples
    --------
    >>> round(morris_mitchell_phi([[0, 0], [1, 0]], b=50), 6)
    1.0
    """
    x = _as_points(points, "points")
    if b <= 0:
        raise InputError(f"b must be positive, got {b}")
    iu = np.triu_indices(len(x), 1)
    return float(np.exp(_log_phi(cdist(x, x)[iu], b)))


def maximin_design(points, m: int = 100, b: float = 50.0, seed: int = 0, *,
                   max_swaps: int | None = None, n_candidates: int = 2048):
    """Choose ``m`` representative points minimising Φ_b (eq. 3.1).

    Solver: farthest-point initialisation from a seeded random first point, then a
    point-exchange local search: the design point with the largest share of Σ d^-b is
    swapped for the candidate (from a seeded random subset of the other points) that
    lowers Φ_b most; the next-worst points are tried when it cannot be improved, and the
    search stops when none of the three worst can, or after ``max_swaps`` swaps.  Every
    accepted swap lowers Φ_b, so the result is never worse than the initial design.

    Parameters
    ----------
    points : array_like, shape (n, D)
        All candidate points (hair roots, in metres; or pixels in 2D).
    m : int, optional
        Size of the design, ``2 <= m <= n``.
    b : float, optional
        Morris-Mitchell exponent (the thesis uses 50).
    seed : int, optional
        Seed of the first point and of the candidate subsets.
    max_swaps : int, optional
        Largest number of accepted swaps (default ``min(2 m, 400)``).
    n_candidates : int, optional
        Candidates evaluated per swap attempt (all points if fewer).

    Returns
    -------
    indices : ndarray of int64, shape (m,)
        Rows of ``points`` forming the design.
    phi_b : float
        Φ_b of the design, in inverse units of the points.

    References
    ----------
    Thesis §3.2.1, eq. 3.1 (the thesis solves it with a genetic algorithm, Taheri and
    Ahmadian 2016; a point-exchange search reaches a comparable maximin design faster).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> roots = rng.uniform(size=(500, 2))
    >>> idx, phi = maximin_design(roots, m=20, seed=0)
    >>> idx.shape, phi < morris_mitchell_phi(roots[:20])
    ((20,), True)
    """
    x = _as_points(points, "points")
    n = len(x)
    m = int(m)
    if not 2 <= m <= n:
        raise InputError(f"maximin design size m must be between 2 and the number of "
                         f"points ({n}), got {m}")
    if m > _MAX_DESIGN:
        raise InputError(f"maximin design size m must be at most {_MAX_DESIGN} (Φ_b works on "
                         f"the m x m distance matrix), got {m}")
    if b <= 0:
        raise InputError(f"b must be positive, got {b}")
    rng = np.random.default_rng(seed)
    max_swaps = min(2 * m, 400) if max_swaps is None else int(max_swaps)

    # Farthest-point sampling: already a good maximin design.
    selected = np.empty(m, np.int64)
    selected[0] = rng.integers(n)
    nearest = np.linalg.norm(x - x[selected[0]], axis=1)
    for i in range(1, m):
        selected[i] = int(np.argmax(nearest))
        nearest = np.minimum(nearest, np.linalg.norm(x - x[selected[i]], axis=1))

    in_design = np.zeros(n, bool)
    in_design[selected] = True
    swaps = 0
    while swaps < max_swaps:
        dd = cdist(x[selected], x[selected])
        np.fill_diagonal(dd, np.inf)
        scale = dd.min()
        if scale <= 0:
            break  # duplicate points: Φ_b is infinite whatever we swap among them
        with np.errstate(over="ignore"):
            share = ((dd / scale) ** -b).sum(axis=1)  # each point's part of Σ (d/scale)^-b
        total = share.sum() / 2.0
        outside = np.flatnonzero(~in_design)
        if outside.size == 0:
            break
        if outside.size > n_candidates:
            outside = rng.choice(outside, n_candidates, replace=False)
        improved = False
        for worst in np.argsort(-share)[:3]:
            others = np.delete(selected, worst)
            with np.errstate(over="ignore", divide="ignore"):
                cand_share = ((cdist(x[outside], x[others]) / scale) ** -b).sum(axis=1)
            new_total = total - share[worst] + cand_share
            best = int(np.argmin(new_total))
            if new_total[best] < total * (1.0 - 1e-9):
                in_design[selected[worst]] = False
                selected[worst] = outside[best]
                in_design[outside[best]] = True
                improved = True
                break
        if not improved:
            break
        swaps += 1
    iu = np.triu_indices(m, 1)
    phi = float(np.exp(_log_phi(cdist(x[selected], x[selected])[iu], b)))
    return selected, phi


def assign_regions(points, rep_points) -> np.ndarray:
    """Label every point with its nearest representative (scalp region segmentation).

    Parameters
    ----------
    points : array_like, shape (n, D)
        Hair roots (metres) or any points.
    rep_points : array_like, shape (m, D)
        The representative points (e.g. ``points[maximin_design(points)[0]]``).

    Returns
    -------
    ndarray of int64, shape (n,)
        Index in ``rep_points`` of the nearest representative (KD-tree query); the
        labels partition the points into at most ``m`` non-overlapping regions.

    References
    ----------
    Thesis §3.2.1, Fig. 3.6 (kNN segmentation of the scalp).

    Examples
    --------
    >>> assign_regions([[0, 0], [0.9, 0], [2, 0]], [[0, 0], [2, 0]]).tolist()
    [0, 0, 1]
    """
    x = _as_points(points, "points", allow_empty=True)
    reps = _as_points(rep_points, "rep_points")
    if x.shape[1] != reps.shape[1]:
        raise InputError(f"points are {x.shape[1]}D but representatives are {reps.shape[1]}D")
    if len(x) == 0:
        return np.zeros(0, np.int64)
    return cKDTree(reps).query(x)[1].astype(np.int64)


# ====================================================================== strand distance
def default_step(dim: int) -> float:
    """The default resampling step: 8 mm for 3D strands, 3 px for 2D strands."""
    return DEFAULT_STEP_3D if dim == 3 else DEFAULT_STEP_2D


def resample_for_distance(strands: Strands, step: float | None = None, *,
                          max_points: int = MAX_DISTANCE_POINTS) -> tuple[Strands, float]:
    """Resample strands at one common arc-length step, ready for the strand distance.

    Eq. 3.4 pairs point ``k`` of one strand with point ``k`` of the other, which is only
    meaningful when both are sampled at the same spacing from the root (§3.2.3).

    Parameters
    ----------
    strands : Strands
        Strands of any dimension (2D pixels or 3D metres), root first.
    step : float, optional
        Spacing in the strands' unit (metres in 3D, pixels in 2D); default
        :data:`DEFAULT_STEP_3D` (8 mm) or :data:`DEFAULT_STEP_2D` (3 px).
    max_points : int, optional
        If the longest strand would get more points than this, the common step is made
        coarser (``longest / (max_points - 1)``) so the cost stays bounded.

    Returns
    -------
    resampled : Strands
        Points ``step`` apart from the root (the last at most ``step`` short of the tip).
    step : float
        The step used.

    References
    ----------
    Thesis §3.2.3, Fig. 3.8.

    Examples
    --------
    >>> s = Strands.from_list([[[0, 0, 0], [0, -0.1, 0]], [[0, 0, 0], [0, -0.05, 0]]])
    >>> out, step = resample_for_distance(s)
    >>> step, out.counts.tolist()
    (0.008, [13, 7])
    """
    if not isinstance(strands, Strands):
        raise InputError(f"expected Strands, got {type(strands).__name__}")
    step = default_step(strands.dim) if step is None else float(step)
    if not np.isfinite(step) or step <= 0:
        raise InputError(f"resampling step must be a positive number, got {step}")
    if len(strands) == 0:
        return strands, step
    longest = float(strands.lengths().max())
    step = max(step, longest / max(int(max_points) - 1, 1))
    return strands.resample(step=step), step


def _forward_tangents(strands: Strands) -> np.ndarray:
    """Unit vector from each point to the next one of its strand (zero at the tip), (P, D).

    These are grad(p_k), k = 1..l-1, of eq. 3.4: with equal-step sampling, the first
    l - 1 forward tangents exist on both strands of a pair.
    """
    p = strands.points.astype(np.float64)
    t = np.zeros_like(p)
    if len(p) > 1:
        t[:-1] = p[1:] - p[:-1]
    t[strands.offsets[1:] - 1] = 0.0
    norm = np.linalg.norm(t, axis=1, keepdims=True)
    return np.divide(t, norm, out=np.zeros_like(t), where=norm > 0)


def _gradient_coefficient(ta: np.ndarray, tb: np.ndarray) -> float:
    """g of eq. 3.4: mean dot product of the first l - 1 unit tangents (l = shorter length).

    Strands of one point (l < 2, where eq. 3.3 is undefined) get g = 1: no shape term.
    """
    l = min(len(ta), len(tb))
    if l < 2:
        return 1.0
    return float(np.einsum("ij,ij->", ta[: l - 1], tb[: l - 1]) / (l - 1))


def _shape_distance(d_hausdorff: float, g: float) -> float:
    """d_s = d_H / max(g, g_min) (eq. 3.3 with the documented floor on g)."""
    return d_hausdorff / max(g, GRADIENT_FLOOR)


def hausdorff_gradient_distance(a, b) -> float:
    """The strand distance d_s of eq. 3.3 between two equally-spaced polylines.

    ``d_s = d_H(a, b) / max(g, 0.05)`` with d_H the Hausdorff distance between the point
    sets (eq. 3.2) and g the mean dot product of the unit tangents of the first l - 1
    points, l the point count of the shorter strand (eq. 3.4).

    Both strands must be sampled at the same arc-length step from the root (see
    :func:`resample_for_distance`), so point k lies at the same arc length on both.

    The floor ``g_min = 0.05`` (:data:`GRADIENT_FLOOR`) handles what eq. 3.3 leaves
    open: g is 1 for parallel strands, 0 for perpendicular ones and negative for
    opposed ones; dividing by it would make such strands infinitely close or negatively
    distant.  With the floor they are ``20 d_H`` apart, far but finite, and among them
    the ordering by d_H is kept.  Strands of a single point get g = 1.  d_s(s, s) = 0
    and d_s is symmetric; it is not a metric (no triangle inequality).

    Parameters
    ----------
    a, b : array_like, shape (n, D) and (n', D)
        Root-first points, same dimension D (2 or 3), in the same unit (pixels or
        metres).

    Returns
    -------
    float
        d_s, in the unit of the points.

    References
    ----------
    Thesis §3.2.3, eq. 3.2-3.4.

    Examples
    --------
    >>> a = np.array([[0.0, 0], [1, 0], [2, 0]])
    >>> hausdorff_gradient_distance(a, a + [0, 1])
    1.0
    >>> hausdorff_gradient_distance(a, a[::-1] + [0, 1])  # opposed tangents: g floored
    20.0
    """
    pa = _as_points(a, "a")
    pb = _as_points(b, "b")
    if pa.shape[1] != pb.shape[1]:
        raise InputError(f"strands have different dimensions: {pa.shape[1]} and {pb.shape[1]}")
    d = cdist(pa, pb)
    d_h = max(d.min(axis=1).max(), d.min(axis=0).max())
    ta = _forward_tangents(Strands(pa, [0, len(pa)]))
    tb = _forward_tangents(Strands(pb, [0, len(pb)]))
    return _shape_distance(float(d_h), _gradient_coefficient(ta, tb))


def _kernel_arrays(strands: Strands) -> tuple[np.ndarray, np.ndarray]:
    """Points and forward tangents as (3, P) float32 rows (2D strands padded with z = 0).

    Coordinate rows let the kernels' inner loop over the other strand's points run on
    contiguous float32 lanes (SIMD); distances and dot products are unchanged by the
    zero third coordinate of 2D strands.
    """
    pts = np.zeros((3, strands.n_points), np.float32)
    tan = np.zeros((3, strands.n_points), np.float32)
    pts[: strands.dim] = strands.points.T
    tan[: strands.dim] = _forward_tangents(strands).T
    return pts, tan


@numba.njit(cache=True, fastmath=_FASTMATH, inline="always")
def _pair_distance(pa, a0, la, ta, pb, b0, lb, tb, col_min, bound, g_floor):  # pragma: no cover
    """d_s of one pair; gives up (returns inf) once d_H alone reaches ``bound``.

    d_s >= d_H because g <= 1, and the running maximum of the row minima is a lower
    bound of d_H, so a pair can be abandoned as soon as that maximum passes ``bound``.
    """
    bound2 = bound * bound
    for q in range(lb):
        col_min[q] = np.inf
    row_max = np.float32(0.0)
    bx = pb[0, b0:b0 + lb]
    by = pb[1, b0:b0 + lb]
    bz = pb[2, b0:b0 + lb]
    for p in range(la):
        x = pa[0, a0 + p]
        y = pa[1, a0 + p]
        z = pa[2, a0 + p]
        row_min = np.float32(np.inf)
        for q in range(lb):
            dx = x - bx[q]
            dy = y - by[q]
            dz = z - bz[q]
            d2 = dx * dx + dy * dy + dz * dz
            row_min = min(row_min, d2)
            col_min[q] = min(col_min[q], d2)
        row_max = max(row_max, row_min)
        if row_max >= bound2:
            return np.inf
    for q in range(lb):
        row_max = max(row_max, col_min[q])
    l = min(la, lb)
    g = 1.0
    if l >= 2:
        acc = 0.0
        for k in range(l - 1):
            acc += (ta[0, a0 + k] * tb[0, b0 + k] + ta[1, a0 + k] * tb[1, b0 + k]
                    + ta[2, a0 + k] * tb[2, b0 + k])
        g = acc / (l - 1)
    return np.sqrt(np.float64(row_max)) / max(g, g_floor)


@numba.njit(parallel=True, cache=True, fastmath=_FASTMATH)
def _pairwise_kernel(pa, offa, ta, pb, offb, tb, max_b, g_floor, out):  # pragma: no cover
    """out[i, j] = d_s(A_i, B_j): one pass over the point pairs gives both Hausdorff sides."""
    for i in numba.prange(offa.size - 1):
        col_min = np.empty(max_b, np.float32)
        a0 = offa[i]
        for j in range(offb.size - 1):
            out[i, j] = _pair_distance(pa, a0, offa[i + 1] - a0, ta, pb, offb[j],
                                       offb[j + 1] - offb[j], tb, col_min, np.inf, g_floor)


@numba.njit(parallel=True, cache=True, fastmath=_FASTMATH)
def _nearest_kernel(pa, offa, ta, pb, offb, tb, max_b, g_floor, best_j, best_d):
    """Nearest B strand of every A strand, B tried by root distance with early abandon."""
    n_b = offb.size - 1
    for i in numba.prange(offa.size - 1):  # pragma: no cover
        col_min = np.empty(max_b, np.float32)
        a0 = offa[i]
        root_d = np.empty(n_b)
        for j in range(n_b):
            root_d[j] = ((pa[0, a0] - pb[0, offb[j]]) ** 2 + (pa[1, a0] - pb[1, offb[j]]) ** 2
                         + (pa[2, a0] - pb[2, offb[j]]) ** 2)
        bj = -1
        bd = np.inf
        for j in np.argsort(root_d):
            d = _pair_distance(pa, a0, offa[i + 1] - a0, ta, pb, offb[j],
                               offb[j + 1] - offb[j], tb, col_min, bd, g_floor)
            if d < bd:
                bd = d
                bj = j
        best_j[i] = bj
        best_d[i] = bd


def pairwise_strand_distance(A: Strands, B: Strands) -> np.ndarray:
    """d_s (eq. 3.3) between every strand of ``A`` and every strand of ``B``.

    The batched form of :func:`hausdorff_gradient_distance` (same values), computed by a
    parallel numba kernel over the ragged point arrays; it is the hot loop of the
    clustering and of sketch-to-CHS matching.

    Parameters
    ----------
    A, B : Strands
        Same dimension (2 or 3), both already resampled at the same arc-length step
        (:func:`resample_for_distance`).

    Returns
    -------
    ndarray of float64, shape (len(A), len(B))
        Distances in the unit of the points.

    Raises
    ------
    InputError
        If the dimensions differ or the result would exceed 50 million entries.

    References
    ----------
    Thesis §3.2.3, eq. 3.2-3.4.

    Examples
    --------
    >>> s = Strands.from_list([[[0, 0], [1, 0]], [[0, 2], [1, 2]]])
    >>> pairwise_strand_distance(s, s).round(3).tolist()
    [[0.0, 2.0], [2.0, 0.0]]
    """
    for name, s in (("A", A), ("B", B)):
        if not isinstance(s, Strands):
            raise InputError(f"{name} must be Strands, got {type(s).__name__}")
    if A.dim != B.dim:
        raise InputError(f"strand sets have different dimensions: {A.dim} and {B.dim}")
    if len(A) * len(B) > _MAX_PAIRS:
        raise InputError(f"{len(A)} x {len(B)} strand distances exceed the limit of "
                         f"{_MAX_PAIRS}; compare in chunks")
    out = np.empty((len(A), len(B)), np.float64)
    if out.size == 0:
        return out
    pa, ta = _kernel_arrays(A)
    pb, tb = _kernel_arrays(B)
    _pairwise_kernel(pa, A.offsets, ta, pb, B.offsets, tb, int(B.counts.max()), GRADIENT_FLOOR, out)
    return out


@numba.njit(parallel=True, cache=True, fastmath=_FASTMATH)
def _medoid_kernel(pts, off, tan, pool, pool_off, current, max_len, g_floor, best):
    """For each pool (a cluster's member sample), the member of least summed d_s to the pool.

    The current centre's sum is computed first; every other member's sum is abandoned
    once its partial sum reaches the best so far (each pair gets the remaining budget as
    its bound), so most rows stop after a few pairs.
    """
    for c in numba.prange(pool_off.size - 1):  # pragma: no cover
        col_min = np.empty(max_len, np.float32)
        lo = pool_off[c]
        hi = pool_off[c + 1]
        # Rows in pool order, the current centre's row moved to the front.
        rows = np.arange(lo, hi)
        for r in range(lo, hi):
            if pool[r] == current[c]:
                rows[0] = r
                rows[r - lo] = lo
        best_sum = np.inf
        best_i = current[c]
        for n_row in range(rows.size):
            i = pool[rows[n_row]]
            a0 = off[i]
            la = off[i + 1] - a0
            acc = 0.0
            for t in range(lo, hi):
                j = pool[t]
                if j != i:
                    acc += _pair_distance(pts, a0, la, tan, pts, off[j], off[j + 1] - off[j],
                                          tan, col_min, best_sum - acc, g_floor)
                    if acc >= best_sum:
                        break
            # The current centre only gives way to a strictly better member.
            if n_row == 0 or acc < best_sum * (1.0 - 1e-12):
                best_sum = acc
                best_i = i
        best[c] = best_i


def nearest_strand(A: Strands, B: Strands) -> tuple[np.ndarray, np.ndarray]:
    """The nearest strand of ``B`` (by d_s, eq. 3.3) to every strand of ``A``.

    Same result as ``argmin`` / ``min`` over :func:`pairwise_strand_distance` (ties aside:
    the one with the nearer root wins) without the full matrix: the strands of ``B`` are
    tried in order of root distance and a pair is abandoned as soon as its Hausdorff
    distance alone exceeds the best d_s found (d_s >= d_H since g <= 1).

    Parameters
    ----------
    A, B : Strands
        Same dimension, both resampled at the same step; ``B`` not empty.

    Returns
    -------
    index : ndarray of int64, shape (len(A),)
        Index into ``B`` of the nearest strand.
    distance : ndarray of float64, shape (len(A),)
        Its d_s.

    Examples
    --------
    >>> s = Strands.from_list([[[0, 0], [1, 0]], [[0, 2], [1, 2]]])
    >>> nearest_strand(s.subset([1]), s)[0].tolist()
    [1]
    """
    for name, s in (("A", A), ("B", B)):
        if not isinstance(s, Strands):
            raise InputError(f"{name} must be Strands, got {type(s).__name__}")
    if A.dim != B.dim:
        raise InputError(f"strand sets have different dimensions: {A.dim} and {B.dim}")
    if len(B) == 0:
        raise InputError("cannot find the nearest strand in an empty set")
    index = np.empty(len(A), np.int64)
    distance = np.empty(len(A), np.float64)
    if len(A):
        pa, ta = _kernel_arrays(A)
        pb, tb = _kernel_arrays(B)
        _nearest_kernel(pa, A.offsets, ta, pb, B.offsets, tb, int(B.counts.max()),
                        GRADIENT_FLOOR, index, distance)
    return index, distance


# ====================================================================== clustering
def kmeans_plusplus(strands: Strands, k: int, *, candidates=None, seed: int = 0,
                    step: float | None = None, presampled: bool = False) -> np.ndarray:
    """k-means++ seeding of strand centres under d_s (Alg. 3.2).

    The first centre is drawn uniformly from the candidates S'; each next one is drawn
    from S' with probability d_s² / Σ d_s², d_s the distance to the nearest centre
    already chosen.  If every remaining candidate is at distance 0 from a centre
    (duplicates), the next one is drawn uniformly among those not yet chosen.

    Parameters
    ----------
    strands : Strands
        All strands S (2D or 3D).
    k : int
        Number of centres, ``1 <= k <= len(candidates)``.
    candidates : array_like of int, optional
        Indices into ``strands`` of S' (the strands of the maximin roots); default all.
    seed : int, optional
        Seed of the random draws.
    step : float, optional
        Resampling step (see :func:`resample_for_distance`).
    presampled : bool, optional
        True if ``strands`` are already resampled at a common step (skip resampling).

    Returns
    -------
    ndarray of int64, shape (k,)
        Indices into ``strands`` of the centres, distinct, all from ``candidates``.

    References
    ----------
    Thesis Alg. 3.2; Arthur and Vassilvitskii (2007).

    Examples
    --------
    >>> lines = [[[x, 0.0], [x, 10.0]] for x in (0, 0.1, 50, 50.1)]
    >>> centres = kmeans_plusplus(Strands.from_list(lines), 2, seed=0)
    >>> sorted(int(c) // 2 for c in centres)  # one centre per pair of close strands
    [0, 1]
    """
    cand = _candidate_indices(strands, candidates)
    k = int(k)
    if not 1 <= k <= cand.size:
        raise InputError(f"k must be between 1 and the number of candidate strands "
                         f"({cand.size}), got {k}")
    sampled = strands.subset(cand) if presampled else \
        resample_for_distance(strands.subset(cand), step)[0]
    return cand[_kmeanspp_local(sampled, k, np.random.default_rng(seed))]


def _kmeanspp_local(sampled: Strands, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ over ``sampled`` itself; returns positions in it."""
    n = len(sampled)
    chosen = [int(rng.integers(n))]
    nearest = pairwise_strand_distance(sampled, sampled.subset([chosen[0]]))[:, 0]
    for _ in range(1, k):
        w = nearest ** 2
        w[chosen] = 0.0
        total = w.sum()
        if total > 0 and np.isfinite(total):
            nxt = int(rng.choice(n, p=w / total))
        else:
            free = np.setdiff1d(np.arange(n), chosen)
            nxt = int(rng.choice(free))
        chosen.append(nxt)
        nearest = np.minimum(nearest,
                             pairwise_strand_distance(sampled, sampled.subset([nxt]))[:, 0])
    return np.asarray(chosen, np.int64)


@dataclass
class ClusterResult:
    """Result of :func:`cluster_strands`.

    Attributes
    ----------
    labels : ndarray of int64, shape (S,)
        Cluster of every input strand, in ``0..k-1``.
    centres : Strands
        The k centre strands, as in the input (not resampled).
    centre_index : ndarray of int64, shape (k,)
        Index into the input of each centre (centres are medoids: real strands).
    member_count : ndarray of int64, shape (k,)
        Strands per cluster.
    distance : ndarray of float64, shape (S,)
        d_s of every strand to its centre.
    n_iter : int
        k-means iterations run.
    converged : bool
        True if the assignments stopped changing before ``max_iter``.
    stop_reason : str
        ``"converged"``, ``"cycle"`` (the sampled-medoid update revisited an earlier
        set of centres: further iterations would only loop) or ``"max_iter"``.
    """

    labels: np.ndarray
    centres: Strands
    centre_index: np.ndarray
    member_count: np.ndarray
    distance: np.ndarray
    n_iter: int
    converged: bool
    stop_reason: str = "converged"


def cluster_strands(strands: Strands, k: int = 50, *, candidates=None, seed: int = 0,
                    max_iter: int = 20, step: float | None = None,
                    medoid_sample: int = 32) -> ClusterResult:
    """Cluster strands into k wisps under d_s: k-means++ seeding then k-medoids.

    Alg. 3.2 seeds the centres from the candidates S', then Alg. 3.1 alternates over
    *all* strands: (2) assign every strand to its nearest centre by d_s; (3) update
    every centre.  d_s has no centre of mass, so step 3 takes the **medoid**: the member
    minimising the sum of d_s to the members, evaluated on an evenly strided sample of at
    most ``medoid_sample`` members (candidates and evaluation set alike, plus the current
    centre); the centre only moves when that strictly lowers the sum.  Medoids keep the
    centres real strands of the hairstyle (curls are not averaged away, roots stay on
    the scalp).  Iteration stops when no assignment changes or the centres stay put
    (``"converged"``), when the centres repeat an earlier set (``"cycle"``), or after
    ``max_iter`` (then a last assignment matches the labels to the final centres); in
    every case each strand ends in the cluster of its nearest centre.

    An empty cluster (only possible with duplicate strands) is re-seeded with the
    strand farthest from its centre.

    Parameters
    ----------
    strands : Strands
        All strands of a hairstyle (3D, metres) or of a 2D trace (pixels).
    k : int, optional
        Number of clusters (thesis: 50 per hairstyle).
    candidates : array_like of int, optional
        Indices of S' for the seeding (default: all strands).
    seed : int, optional
        Seed of the k-means++ draws; same seed, same result (whatever the thread count).
    max_iter : int, optional
        Largest number of k-means iterations.
    step : float, optional
        Resampling step of the distance (see :func:`resample_for_distance`).
    medoid_sample : int, optional
        Members sampled per cluster for the medoid update.

    Returns
    -------
    ClusterResult

    References
    ----------
    Thesis Alg. 3.1, Alg. 3.2, §3.2.2-3.2.3.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> base = np.stack([np.zeros(10), np.linspace(0, 9, 10)], 1)
    >>> wisps = [base + [10 * g + rng.normal(0, 0.2), 0] for g in range(3) for _ in range(5)]
    >>> res = cluster_strands(Strands.from_list(wisps), k=3, seed=0)
    >>> sorted(res.member_count.tolist())
    [5, 5, 5]
    """
    if not isinstance(strands, Strands):
        raise InputError(f"expected Strands, got {type(strands).__name__}")
    n = len(strands)
    k = int(k)
    if not 1 <= k <= n:
        raise InputError(f"k must be between 1 and the number of strands ({n}), got {k}")
    if int(max_iter) < 1:
        raise InputError(f"max_iter must be at least 1, got {max_iter}")
    cand = _candidate_indices(strands, candidates)
    if k > cand.size:
        raise InputError(f"k = {k} exceeds the {cand.size} candidate strands")
    rng = np.random.default_rng(seed)
    sampled, _ = resample_for_distance(strands, step)
    centres = cand[_kmeanspp_local(sampled.subset(cand), k, rng)]

    labels = np.full(n, -1, np.int64)
    stop_reason = "max_iter"
    seen = {centres.tobytes()}
    n_iter = 0
    for n_iter in range(1, int(max_iter) + 1):  # noqa: B007 - n_iter is reported
        new_labels, dist = nearest_strand(sampled, sampled.subset(centres))
        # A centre always belongs to its own cluster (ties with duplicates aside).
        new_labels[centres] = np.arange(k)
        dist[centres] = 0.0
        new_labels = _reseed_empty(new_labels, dist, centres, k)
        n_changed = int(np.count_nonzero(new_labels != labels))
        log.debug("k-means iteration %d: %d strands changed cluster", n_iter, n_changed)
        labels = new_labels
        if n_changed == 0:
            stop_reason = "converged"
            break
        moved = _update_medoids(sampled, labels, centres, k, medoid_sample, rng)
        if np.array_equal(moved, centres):
            stop_reason = "converged"  # same centres: the next assignment is the same
            break
        if moved.tobytes() in seen:
            # Sampled medoids can cycle through a few near-equal centre sets; stop at
            # the current one (its assignment is exact) rather than loop to max_iter.
            stop_reason = "cycle"
            break
        seen.add(moved.tobytes())
        centres = moved
    converged = stop_reason == "converged"
    if stop_reason == "max_iter":
        # The last update moved the centres: assign once more so labels match them.
        labels, dist = nearest_strand(sampled, sampled.subset(centres))
        labels[centres] = np.arange(k)
        dist[centres] = 0.0
        labels = _reseed_empty(labels, dist, centres, k)
    centre_strands = sampled.subset(centres)
    own = _own_distance(sampled, labels, centre_strands)
    return ClusterResult(labels=labels, centres=strands.subset(centres),
                         centre_index=centres.astype(np.int64),
                         member_count=np.bincount(labels, minlength=k).astype(np.int64),
                         distance=own, n_iter=n_iter, converged=converged,
                         stop_reason=stop_reason)


def _own_distance(sampled, labels, centre_strands):
    """d_s of every strand to the centre of its cluster, cluster by cluster."""
    own = np.empty(len(sampled), np.float64)
    for c in np.unique(labels):
        members = np.flatnonzero(labels == c)
        own[members] = pairwise_strand_distance(sampled.subset(members),
                                                centre_strands.subset([c]))[:, 0]
    return own


def _reseed_empty(labels, dist, centres, k):
    """Give every empty cluster the strand farthest from its centre (in a bigger cluster).

    ``dist`` is the distance of every strand to its assigned centre.
    """
    counts = np.bincount(labels, minlength=k)
    for c in np.flatnonzero(counts == 0):
        own = dist.copy()
        own[counts[labels] <= 1] = -1.0
        far = int(np.argmax(own))
        counts[labels[far]] -= 1
        labels[far] = c
        centres[c] = far
        counts[c] = 1
    return labels


def _update_medoids(sampled, labels, centres, k, sample_size, rng):
    """Step 3 of Alg. 3.1 with medoids on a member subsample (see cluster_strands)."""
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(k + 1))
    pools = []
    for c in range(k):
        members = order[bounds[c]:bounds[c + 1]]
        if members.size > sample_size:
            # An evenly strided sample: it only changes when the membership does, so
            # the centres settle once the assignments do.
            members = members[np.linspace(0, members.size - 1, sample_size).astype(np.int64)]
        pools.append(np.union1d(members, [centres[c]]))
    pool_off = np.concatenate([[0], np.cumsum([p.size for p in pools])]).astype(np.int64)
    best = np.empty(k, np.int64)
    pts, tan = _kernel_arrays(sampled)
    _medoid_kernel(pts, sampled.offsets, tan, np.concatenate(pools).astype(np.int64),
                   pool_off, centres.astype(np.int64), int(sampled.counts.max()),
                   GRADIENT_FLOOR, best)
    return best


def _candidate_indices(strands: Strands, candidates) -> np.ndarray:
    if not isinstance(strands, Strands):
        raise InputError(f"expected Strands, got {type(strands).__name__}")
    n = len(strands)
    if candidates is None:
        return np.arange(n, dtype=np.int64)
    cand = np.unique(np.asarray(candidates, dtype=np.int64).ravel())
    if cand.size == 0:
        raise InputError("the candidate set is empty")
    if cand[0] < 0 or cand[-1] >= n:
        raise InputError(f"candidate indices must lie in 0..{n - 1}")
    return cand


# ====================================================================== database
_ARRAY_FIELDS = ("points", "roots", "lengths", "region", "member_count", "point_count",
                 "source")


@dataclass
class CHSDatabase:
    """The critical hair shape database: wisp centres of many hairstyles.

    Parameters
    ----------
    points : ndarray, shape (C, L, 3) float32
        Every centre resampled at ``L`` points by count (root to tip), metres.
    roots : ndarray, shape (C, 3) float32
        Root of every centre.
    lengths : ndarray, shape (C,) float32
        Arc length of every centre, metres.
    region : ndarray, shape (C,) int32
        Scalp region (index of the maximin representative, §3.2.1) of every centre.
    member_count : ndarray, shape (C,) int32
        Strands of its hairstyle in each centre's cluster.
    point_count : ndarray, shape (C,) int32
        Points of the original centre strand.
    source : ndarray, shape (C,) str
        Id of the hairstyle each centre comes from.
    sources : ndarray, shape (Q,) str
        Hairstyles in the database, in build order.
    source_strands, source_points : ndarray, shape (Q,) int64
        Strands and points of each source hairstyle as given (skipped one-point strands
        included), for the size report.
    meta : dict
        Build options (``k``, ``m``, ``b``, ``seed``, ``step``...), JSON-serialisable.

    References
    ----------
    Thesis §3.2 (17,150 centres from 343 hairstyles × 50) and §5.4.2.

    Examples
    --------
    >>> db = CHSDatabase.empty()
    >>> len(db), db.points.shape
    (0, (0, 32, 3))
    """

    points: np.ndarray
    roots: np.ndarray
    lengths: np.ndarray
    region: np.ndarray
    member_count: np.ndarray
    point_count: np.ndarray
    source: np.ndarray
    sources: np.ndarray
    source_strands: np.ndarray
    source_points: np.ndarray
    meta: dict = field(default_factory=dict)
    _version: str | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.points = np.ascontiguousarray(self.points, np.float32)
        if self.points.ndim != 3 or self.points.shape[2] != 3:
            raise CHSError(f"CHS points must have shape (C, L, 3), got {self.points.shape}")
        c = self.points.shape[0]
        self.roots = np.ascontiguousarray(self.roots, np.float32).reshape(-1, 3)
        self.lengths = np.ascontiguousarray(self.lengths, np.float32).ravel()
        self.region = np.ascontiguousarray(self.region, np.int32).ravel()
        self.member_count = np.ascontiguousarray(self.member_count, np.int32).ravel()
        self.point_count = np.ascontiguousarray(self.point_count, np.int32).ravel()
        self.source = np.asarray(self.source, dtype=str).ravel()
        self.sources = np.asarray(self.sources, dtype=str).ravel()
        self.source_strands = np.asarray(self.source_strands, np.int64).ravel()
        self.source_points = np.asarray(self.source_points, np.int64).ravel()
        for name in _ARRAY_FIELDS[1:]:
            if len(getattr(self, name)) != c:
                raise CHSError(f"CHS field {name!r} has {len(getattr(self, name))} entries "
                               f"for {c} centres")
        if not (len(self.source_strands) == len(self.source_points) == len(self.sources)):
            raise CHSError("CHS source listing arrays have different lengths")
        if not np.isfinite(self.points).all() or not np.isfinite(self.roots).all():
            raise CHSError("CHS centres contain NaN or infinite coordinates")
        unknown = np.setdiff1d(self.source, self.sources)
        if unknown.size:
            raise CHSError(f"CHS centres name sources missing from the listing: "
                           f"{unknown[:5].tolist()}")
        self.meta = dict(self.meta or {})

    # ------------------------------------------------------------------ basics
    @classmethod
    def empty(cls, n_points: int = 32) -> CHSDatabase:
        """A database without centres (``L = n_points``)."""
        z = np.zeros(0)
        return cls(np.zeros((0, n_points, 3), np.float32), np.zeros((0, 3)), z, z, z, z,
                   np.zeros(0, "U1"), np.zeros(0, "U1"), z, z, {})

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_points(self) -> int:
        """L, the points per stored centre."""
        return int(self.points.shape[1])

    @property
    def version(self) -> str:
        """A content hash (16 hex digits of SHA-256 over the arrays): same centres, same id."""
        if self._version is None:
            h = hashlib.sha256()
            for name in _ARRAY_FIELDS:
                arr = getattr(self, name)
                h.update(name.encode())
                h.update(np.ascontiguousarray(arr).tobytes() if arr.dtype.kind != "U"
                         else "\x00".join(arr.tolist()).encode())
            self._version = h.hexdigest()[:16]
        return self._version

    def centres(self) -> Strands:
        """All centres as 3D ``Strands`` of ``L`` points each."""
        return Strands.from_array(self.points)

    def indices_of(self, source: str) -> np.ndarray:
        """Indices of the centres of one source hairstyle."""
        return np.flatnonzero(self.source == source)

    # ------------------------------------------------------------------ editing
    def subset(self, index=None, *, sources: Iterable[str] | None = None) -> CHSDatabase:
        """A database with the selected centres (index/mask) or the selected sources."""
        if (index is None) == (sources is None):
            raise InputError("give exactly one of index and sources")
        if sources is not None:
            sources = [str(s) for s in sources]
            missing = sorted(set(sources) - set(self.sources.tolist()))
            if missing:
                raise CHSError(f"sources not in the CHS database: {missing[:5]}",
                               code="unknown_source")
            keep_src = np.isin(self.sources, sources)
            idx = np.flatnonzero(np.isin(self.source, sources))
        else:
            idx = np.arange(len(self))[index]
            idx = np.atleast_1d(idx)
            keep_src = np.isin(self.sources, np.unique(self.source[idx]))
        meta = dict(self.meta)
        if isinstance(meta.get("provenance"), dict):
            kept = set(self.sources[keep_src].tolist())
            meta["provenance"] = {k: v for k, v in meta["provenance"].items() if k in kept}
        return CHSDatabase(
            self.points[idx], self.roots[idx], self.lengths[idx], self.region[idx],
            self.member_count[idx], self.point_count[idx], self.source[idx],
            self.sources[keep_src], self.source_strands[keep_src],
            self.source_points[keep_src], meta)

    def remove_source(self, source: str) -> CHSDatabase:
        """A database without the centres of ``source``."""
        if source not in set(self.sources.tolist()):
            raise CHSError(f"hairstyle {source!r} is not in the CHS database",
                           code="unknown_source")
        return self.subset(sources=[s for s in self.sources.tolist() if s != source])

    def append(self, other: CHSDatabase) -> CHSDatabase:
        """A database with the centres of ``other`` after these (sources must not overlap)."""
        if not isinstance(other, CHSDatabase):
            raise InputError(f"can only append a CHSDatabase, got {type(other).__name__}")
        if len(self) and len(other) and other.n_points != self.n_points:
            raise CHSError(f"cannot append centres of {other.n_points} points to a database "
                           f"of {self.n_points}-point centres")
        both = sorted(set(self.sources.tolist()) & set(other.sources.tolist()))
        if both:
            raise CHSError(f"sources already in the database: {both[:5]} "
                           f"(remove_source them first)", code="duplicate_source")
        n_points = self.n_points if len(self) else other.n_points
        parts = [db for db in (self, other) if len(db)] or [CHSDatabase.empty(n_points)]
        meta = dict(self.meta)
        meta.update({k: v for k, v in other.meta.items() if k not in meta})
        if "provenance" in self.meta or "provenance" in other.meta:
            # Where each hairstyle came from must survive a merge (held-out checks).
            meta["provenance"] = {**(other.meta.get("provenance") or {}),
                                  **(self.meta.get("provenance") or {})}
        return CHSDatabase(
            np.concatenate([p.points for p in parts]).reshape(-1, n_points, 3),
            *(np.concatenate([getattr(p, f) for p in parts]) for f in _ARRAY_FIELDS[1:]),
            np.concatenate([self.sources, other.sources]),
            np.concatenate([self.source_strands, other.source_strands]),
            np.concatenate([self.source_points, other.source_points]), meta)

    # ------------------------------------------------------------------ sizes
    def size_report(self) -> dict:
        """Stored size against the raw hairstyles (thesis §5.4.2: 3.53 GB → 41.2 MB).

        Returns
        -------
        dict
            ``centres``, ``sources``, ``stored_bytes`` (the arrays in memory, which is
            also the uncompressed ``.npz`` payload), ``raw_bytes`` (the source
            hairstyles as USC ``.data`` files: 4 + Σ(4 + 12 n) bytes each) and
            ``ratio`` (raw / stored).
        """
        stored = sum(getattr(self, f).nbytes for f in _ARRAY_FIELDS)
        raw = int((4 + 4 * self.source_strands + 12 * self.source_points).sum())
        return {"centres": len(self), "sources": int(len(self.sources)),
                "stored_bytes": int(stored), "raw_bytes": raw,
                "ratio": float(raw / stored) if stored else float("nan")}

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Write the database as a compressed ``.npz`` (no pickled objects); returns the path."""
        path = Path(path)
        arrays = {name: getattr(self, name) for name in _ARRAY_FIELDS}
        arrays.update(sources=self.sources, source_strands=self.source_strands,
                      source_points=self.source_points,
                      meta=np.array(json.dumps(self.meta, default=json_default)),
                      format_version=np.array(CHS_FORMAT_VERSION),
                      content_version=np.array(self.version))
        # np.savez appends ".npz" to names without it; write through a handle instead.
        with open(path, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> CHSDatabase:
        """Read a database written by :meth:`save`.

        Raises
        ------
        FileNotFoundError
            If the file does not exist.
        CHSError
            If it is not a CHS ``.npz`` (truncated, missing arrays, pickled objects,
            inconsistent shapes, content hash mismatch).
        """
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(2, "no such file", str(path))
        try:
            with np.load(path, allow_pickle=False) as data:
                files = set(data.files)
                need = set(_ARRAY_FIELDS) | {"sources", "source_strands", "source_points",
                                             "meta", "format_version"}
                if need - files:
                    raise CHSError(f"{path} is not a CHS database: missing "
                                   f"{sorted(need - files)}")
                fmt = int(data["format_version"])
                if fmt != CHS_FORMAT_VERSION:
                    raise CHSError(f"{path}: unsupported CHS format version {fmt}")
                arrays = {name: data[name] for name in need - {"meta", "format_version"}}
                meta = json.loads(str(data["meta"]))
                stored_version = str(data["content_version"]) \
                    if "content_version" in files else None
        except CHSError:
            raise
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise CHSError(f"{path} is not a readable CHS database: {exc}") from None
        db = cls(**arrays, meta=meta)
        if stored_version is not None and stored_version != db.version:
            raise CHSError(f"{path}: content hash {db.version} does not match the stored "
                           f"version {stored_version} (file corrupted?)")
        return db


# ====================================================================== building
def chs_of_hairstyle(source: str, strands: Strands, *, k: int = 50, m: int = 100,
                     b: float = 50.0, seed: int = 0, n_points: int = 32,
                     step: float | None = None, max_iter: int = 20) -> CHSDatabase:
    """The critical hair shapes of one hairstyle (§3.2): regions, clustering, centres.

    Strands with fewer than 2 points or of zero length are skipped (USC-HairSalon marks
    bald roots with one-point strands).  ``m`` and ``k`` shrink to the strand count when
    the hairstyle has fewer strands.

    Parameters
    ----------
    source : str
        Id of the hairstyle.
    strands : Strands
        Its 3D strands, metres, root first.
    k, m, b, seed, n_points, step, max_iter
        Centres, maximin roots, Φ_b exponent, seed, stored points per centre, distance
        step (metres), k-means iterations.

    Returns
    -------
    CHSDatabase
        The ``k`` centres of this hairstyle; ``meta["phi_b"]`` holds Φ_b of its design.

    References
    ----------
    Thesis §3.2.1-3.2.3 (eq. 3.1-3.4, Alg. 3.1-3.2).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> roots = rng.normal(size=(200, 3))
    >>> roots = 0.09 * roots / np.linalg.norm(roots, axis=1, keepdims=True)
    >>> hair = Strands.from_list([r + np.outer(np.linspace(0, 0.1, 10), [0, -1, 0])
    ...                           for r in roots])
    >>> db = chs_of_hairstyle("demo", hair, k=5, m=20)
    >>> len(db), int(db.member_count.sum())
    (5, 200)
    """
    if not isinstance(strands, Strands) or strands.dim != 3:
        raise InputError(f"hairstyle {source!r}: expected 3D Strands")
    raw_strands, raw_points = len(strands), strands.n_points  # as stored in its file
    keep = (strands.counts >= 2)
    if keep.any():
        keep &= strands.lengths() > 0
    strands = strands.subset(keep)
    n = len(strands)
    if n == 0:
        raise CHSError(f"hairstyle {source!r} has no strand with 2 or more points",
                       code="empty_hairstyle")
    if k > m:
        raise InputError(f"k ({k}) cannot exceed m ({m}): the centres are seeded from the "
                         f"strands of the m representative roots")
    m_eff = min(m, n)
    k_eff = min(k, m_eff)
    roots = strands.roots
    local_seed = _source_seed(seed, source)
    if m_eff >= 2:
        rep, phi = maximin_design(roots, m_eff, b, local_seed)
    else:
        rep, phi = np.zeros(1, np.int64), float("nan")
    regions = assign_regions(roots, roots[rep])
    res = cluster_strands(strands, k_eff, candidates=rep, seed=local_seed,
                          max_iter=max_iter, step=step)
    centres = res.centres
    resampled = centres.resample(count=n_points).as_array()
    return CHSDatabase(
        points=resampled, roots=centres.roots, lengths=centres.lengths(),
        region=regions[res.centre_index], member_count=res.member_count,
        point_count=centres.counts, source=np.full(k_eff, source),
        sources=np.array([source]), source_strands=np.array([raw_strands]),
        source_points=np.array([raw_points]),
        meta={"phi_b": {source: phi}, "k": k, "m": m, "b": b, "seed": seed,
              "n_points": n_points, "step": step, "max_iter": max_iter,
              "iterations": {source: res.n_iter}, "stop": {source: res.stop_reason}})


def _source_seed(seed: int, source: str) -> int:
    """Per-hairstyle seed: independent of the build order and of the worker count."""
    return (int(seed) * 1_000_003 + zlib.crc32(source.encode())) % (2**32)


def _read_data_file(path: Path) -> Strands:
    """Read a USC-HairSalon ``.data`` file (root first; 0-vertex strands dropped)."""
    from .formats import read_data

    return read_data(path)


def _build_one(item, options: dict):
    """Worker: one hairstyle to its CHS part; returns (source, part, seconds, load seconds).

    ``item`` is ``(source, data)`` with data a ``.data`` path, a ``Strands`` or a
    zero-argument callable returning one (so that workers also generate hairstyles).
    """
    source, data = item
    t0 = time.perf_counter()
    if isinstance(data, (str, Path)):
        strands = _read_data_file(Path(data))
    elif callable(data):
        strands = data()
        if not isinstance(strands, Strands):
            raise InputError(f"the generator of hairstyle {source!r} returned "
                             f"{type(strands).__name__}, not Strands")
    else:
        strands = data
    t_load = time.perf_counter() - t0
    try:
        part = chs_of_hairstyle(source, strands, **options)
    except CHSError as exc:
        if exc.code == "empty_hairstyle":
            return source, None, time.perf_counter() - t0, t_load
        raise
    return source, part, time.perf_counter() - t0, t_load


def _normalise_inputs(inputs) -> list[tuple[str, object]]:
    if isinstance(inputs, (str, os.PathLike)):
        folder = Path(inputs)
        if not folder.is_dir():
            raise InputError(f"library folder {folder} does not exist")
        files = sorted(folder.glob("*.data"))
        if not files:
            raise CHSError(f"no .data hairstyles in {folder}", code="empty_library")
        return [(f.stem, f) for f in files]
    items = []
    for item in inputs:
        if isinstance(item, (str, os.PathLike)):
            items.append((Path(item).stem, Path(item)))
        elif (isinstance(item, Sequence) and len(item) == 2
              and (isinstance(item[1], Strands) or callable(item[1]))):
            items.append((str(item[0]), item[1]))
        else:
            raise InputError("inputs must be a folder, .data paths, or (source_id, Strands) "
                             "pairs")
    names = [s for s, _ in items]
    if len(set(names)) != len(names):
        raise InputError("hairstyle ids in the inputs must be unique")
    if not items:
        raise CHSError("no hairstyles to build a CHS database from", code="empty_library")
    return items


def build_chs_database(inputs, *, k: int = 50, m: int = 100, b: float = 50.0, seed: int = 0,
                       progress: Progress | bool | None = True, jobs: int = 1, n_points: int = 32,
                       step: float | None = None, max_iter: int = 20,
                       provenance: dict | None = None) -> CHSDatabase:
    """Build the CHS database of a hairstyle library (thesis §3.2).

    Parameters
    ----------
    inputs : path or iterable
        A folder of USC-HairSalon ``.data`` files (ids are the file stems), a list of
        ``.data`` paths, or a list of ``(source_id, Strands)`` pairs (3D, metres); the
        second item may also be a picklable zero-argument callable returning the
        ``Strands`` (evaluated in the worker).
    k : int, optional
        Centres per hairstyle (thesis: 50).
    m : int, optional
        Maximin representative roots per hairstyle (thesis: 100); ``k <= m``.
    b : float, optional
        Φ_b exponent (thesis: 50).
    seed : int, optional
        Seed; each hairstyle uses a seed derived from it and its id, so results do not
        depend on the order or on ``jobs``.
    progress : callable or bool, optional
        ``progress("CHS build", fraction)`` as each hairstyle is done
        (:mod:`struct2hair.progress`); ``True`` (default) for a tqdm bar, ``False`` for none.
    jobs : int, optional
        Worker processes (1: in this process; also inside a daemonic process, which
        cannot start workers).
    n_points : int, optional
        L, points per stored centre (resampled by count).
    step : float, optional
        Arc-length step of the distance, metres (default 8 mm).
    max_iter : int, optional
        k-means iterations per hairstyle.
    provenance : dict, optional
        Where each hairstyle came from, ``{source_id: {"family", "seed", "parameters"}}``
        for procedural ones; stored as ``meta["provenance"]`` so that an evaluation can
        verify its hairstyles are not in the database
        (:func:`struct2hair.eval_set.check_held_out`).  For a folder written by
        :func:`struct2hair.library.build_library` it is read from its ``index.json``.

    Returns
    -------
    CHSDatabase
        Centres of every hairstyle that has strands (empty hairstyles are skipped and
        listed in ``meta["skipped"]``); ``meta["build_seconds"]`` per hairstyle;
        ``meta["provenance"]`` as above (only for the hairstyles kept).

    References
    ----------
    Thesis §3.2; 343 USC-HairSalon hairstyles × 50 centres = 17,150 critical hair shapes.

    Examples
    --------
    >>> # db = build_chs_database("usc_hairsalon/", k=50, m=100, jobs=2)
    >>> # db.save("chs.npz"); db.size_report()["ratio"]
    """

    items = _normalise_inputs(inputs)
    if provenance is None and isinstance(inputs, (str, os.PathLike)):
        provenance = _library_index_provenance(Path(inputs))
    if provenance is not None and not isinstance(provenance, dict):
        raise InputError("provenance must be a dict {source_id: {family, seed, parameters}}")
    if int(k) < 1 or int(m) < 2 or int(k) > int(m):
        raise InputError(f"need 1 <= k <= m and m >= 2, got k={k}, m={m}")
    if int(jobs) < 1:
        raise InputError(f"jobs must be at least 1, got {jobs}")
    options = dict(k=int(k), m=int(m), b=float(b), seed=int(seed), n_points=int(n_points),
                   step=step, max_iter=int(max_iter))
    import multiprocessing as mp

    results = {}
    report = as_progress(progress, "CHS build")
    if int(jobs) == 1 or len(items) == 1 or mp.current_process().daemon:
        for item in track_progress(items, report, "CHS build", len(items)):
            src, *rest = _build_one(item, options)
            results[src] = rest
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # spawn: numba's threading layer is not fork-safe once it has started.
        with ProcessPoolExecutor(max_workers=min(int(jobs), len(items)),
                                 mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(_build_one, item, options) for item in items]
            for fut in track_progress(as_completed(futures), report, "CHS build",
                                      len(items)):
                src, *rest = fut.result()
                results[src] = rest
    parts = []
    phi, iters, stops, seconds, skipped = {}, {}, {}, {}, []
    load_seconds = 0.0
    for src, _ in items:
        part, secs, t_load = results[src]
        seconds[src] = round(secs, 3)
        load_seconds += t_load
        if part is None:
            skipped.append(src)
            continue
        phi.update(part.meta["phi_b"])
        iters.update(part.meta["iterations"])
        stops.update(part.meta["stop"])
        parts.append(part)
    if not parts:
        raise CHSError("no hairstyle in the inputs has strands", code="empty_library")
    db = _concat_many(parts)
    db.meta = {**options, "phi_b": phi, "iterations": iters, "stop": stops,
               "build_seconds": seconds, "load_seconds": round(load_seconds, 2),
               "skipped": skipped,
               "step": step if step is not None else DEFAULT_STEP_3D}
    if provenance:
        kept = set(db.sources.tolist())
        db.meta["provenance"] = {str(src): dict(info) for src, info in provenance.items()
                                 if str(src) in kept}
    db._version = None
    return db


def _library_index_provenance(folder: Path) -> dict | None:
    """``{id: {family, seed, parameters}}`` from a :func:`build_library` ``index.json``."""
    index_path = folder / "index.json"
    if not index_path.is_file():
        return None
    try:
        entries = json.loads(index_path.read_text())
        return {Path(e["file"]).stem: {"family": e["family"], "seed": int(e["seed"]),
                                       "parameters": dict(e["parameters"])}
                for e in entries}
    except (ValueError, KeyError, TypeError) as exc:
        log.warning("ignoring %s (not a library index: %s)", index_path, exc)
        return None


def _concat_many(parts: list[CHSDatabase]) -> CHSDatabase:
    """Join per-hairstyle parts in one copy (sources are distinct by construction)."""
    cat = {f: np.concatenate([getattr(p, f) for p in parts])
           for f in (*_ARRAY_FIELDS, "sources", "source_strands", "source_points")}
    return CHSDatabase(**cat, meta={})


# ====================================================================== default database
#: Size of the default library: hairstyles per family and strands per hairstyle.  11 x 19
#: families = 209 hairstyles (the thesis used 343), built in under 5 minutes on 2 cores:
#: clustering 1,000 strands instead of 2,000 halves the time, and the hairstyles grow
#: back from their centres as well (docs/head_library.md, benchmarks/chs_default.py).
DEFAULT_PER_FAMILY = 11
DEFAULT_STRANDS = 1000
#: Seeds of the default library are ``seed * DEFAULT_SEED_STRIDE + r`` (r < per_family).
DEFAULT_SEED_STRIDE = 10_000


def default_chs_database(cache_dir: str | Path | None = None, *,
                         per_family: int = DEFAULT_PER_FAMILY,
                         n_strands: int = DEFAULT_STRANDS, k: int = 50, m: int = 100,
                         seed: int = 0, progress: Progress | bool | None = True,
                         jobs: int | None = None,
                         rebuild: bool = False) -> CHSDatabase:
    """The CHS database the service starts from, built once from the procedural library.

    On first use every family of :data:`struct2hair.library.FAMILIES` is generated
    ``per_family`` times on the standard head with ``n_strands`` strands, clustered into
    ``k`` centres each, and the result cached as
    ``<cache_dir>/chs_default_<options hash>.npz``; later calls load the cache.  Source
    ``"<family>_<r:03d>"`` grows with seed ``seed * 10_000 + r``, always below the
    seeds of the held-out evaluation hairstyles
    (:data:`struct2hair.eval_set.EVAL_SEED_BASE`).

    Parameters
    ----------
    cache_dir : path, optional
        Cache folder (default :func:`struct2hair.paths.data_dir`).
    per_family, n_strands : int, optional
        Library size (default 11 hairstyles per family of 1,000 strands: 209 hairstyles).
    k, m, seed
        As in :func:`build_chs_database`.
    jobs : int, optional
        Worker processes generating and clustering hairstyles (default: 2, or 1 on a
        one-core machine); the result does not depend on it.
    progress : callable or bool, optional
        Progress while building, as for :func:`build_chs_database`.
    rebuild : bool, optional
        Ignore (and overwrite) an existing cache.

    Returns
    -------
    CHSDatabase
        ``meta["library"]`` records the library parameters, and
        ``meta["library"]["sources"][source]`` every source's ``family``, ``seed`` and
        ``params`` (the :func:`~struct2hair.library.sample_parameters` dict it grew
        from), so that a hairstyle can be regrown or checked against held-out ones.

    Raises
    ------
    InputError
        If the options are out of range, or the seeds would reach the evaluation seeds.

    Examples
    --------
    >>> # db = default_chs_database()      # first call: ~3 min of CPU, then cached
    >>> # len(db)                          # 19 families x 11 hairstyles x 50 centres
    """
    from .paths import cache_file

    if int(per_family) < 1 or int(n_strands) < 2:
        raise InputError(f"per_family must be >= 1 and n_strands >= 2, got {per_family}, "
                         f"{n_strands}")
    from .eval_set import EVAL_SEED_BASE

    if (int(seed) < 0 or int(per_family) > DEFAULT_SEED_STRIDE
            or int(seed) * DEFAULT_SEED_STRIDE + int(per_family) > EVAL_SEED_BASE):
        raise InputError(f"seed={seed}, per_family={per_family} would grow library seeds "
                         f"outside [0, {EVAL_SEED_BASE}), the held-out evaluation seeds "
                         f"start there: use 0 <= seed < "
                         f"{EVAL_SEED_BASE // DEFAULT_SEED_STRIDE} and per_family <= "
                         f"{DEFAULT_SEED_STRIDE}")
    from .head import _STANDARD_HEAD_VERSION
    from .library import LIBRARY_VERSION

    # The cache depends on the library's and the head's geometry, not only on the options.
    path = cache_file("chs_default", [CHS_FORMAT_VERSION, LIBRARY_VERSION,
                                      _STANDARD_HEAD_VERSION, per_family, n_strands, k, m,
                                      seed, DEFAULT_STEP_3D], cache_dir)
    if path.exists() and not rebuild:
        try:
            db = CHSDatabase.load(path)
            if "provenance" not in db.meta:  # cached before provenance was recorded
                db.meta["provenance"] = _default_provenance(db.sources, per_family, seed)
            return db
        except CHSError as exc:
            log.warning("rebuilding the default CHS database: %s", exc.message)
    jobs = min(2, os.cpu_count() or 1) if jobs is None else int(jobs)
    db = _build_default(per_family=int(per_family), n_strands=int(n_strands), k=int(k),
                        m=int(m), seed=int(seed), progress=progress, jobs=jobs)
    tmp = path.with_suffix(".tmp")
    db.save(tmp)
    os.replace(tmp, path)
    return db


def _default_style_seed(seed: int, replica: int) -> int:
    """Seed of the ``replica``-th default-library hairstyle of a family."""
    return int(seed) * DEFAULT_SEED_STRIDE + int(replica)


def _without(mapping: dict, keys) -> dict:
    """``mapping`` less ``keys``."""
    return {k: v for k, v in mapping.items() if k not in keys}


def _default_provenance(sources, per_family: int, seed: int) -> dict:
    """``{source: {family, seed, parameters}}`` of the default library's hairstyles.

    The parameters are those :func:`~struct2hair.library.generate_hairstyle` samples from
    the seed (:func:`~struct2hair.library.sample_parameters`), so they are recomputed
    without growing any strand.
    """
    from .library import FAMILIES, sample_parameters

    out = {}
    for fam in FAMILIES:
        for r in range(int(per_family)):
            src = f"{fam}_{r:03d}"
            style_seed = _default_style_seed(seed, r)
            out[src] = {"family": fam, "seed": style_seed,
                        "parameters": sample_parameters(fam, style_seed)}
    wanted = set(map(str, sources))
    return {k: v for k, v in out.items() if k in wanted}


def _library_hairstyle(family: str, seed: int, n_strands: int) -> Strands:
    """One procedural hairstyle on the standard head (top level: picklable for workers)."""
    from .head import standard_head
    from .library import generate_hairstyle

    return generate_hairstyle(family, standard_head(), seed=seed, n_strands=n_strands)[0]


def _build_default(*, per_family, n_strands, k, m, seed, progress, jobs) -> CHSDatabase:
    from functools import partial

    from .library import FAMILIES, LIBRARY_VERSION

    items = [(f"{fam}_{r:03d}", partial(_library_hairstyle, fam, _default_style_seed(seed, r),
                                        n_strands))
             for fam in FAMILIES for r in range(per_family)]
    provenance = _default_provenance([s for s, _ in items], per_family, seed)
    db = build_chs_database(items, k=k, m=m, seed=seed, progress=progress, jobs=jobs,
                            provenance=provenance)
    built = set(map(str, db.sources))
    db.meta["library"] = {"families": list(FAMILIES), "per_family": per_family,
                          "n_strands": n_strands, "version": LIBRARY_VERSION,
                          "generate_seconds": db.meta.get("load_seconds"),
                          "head": "standard",
                          # The same provenance, in the library's own terms (params
                          # without the family and seed keys).
                          "sources": {source: {"family": p["family"], "seed": p["seed"],
                                               "params": _without(p["parameters"],
                                                                  ("family", "seed"))}
                                      for source, p in provenance.items() if source in built}}
    return db


def _as_points(points, name: str, allow_empty: bool = False) -> np.ndarray:
    try:
        x = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a numeric (n, D) array") from None
    if x.ndim != 2 or x.shape[1] not in (2, 3):
        raise InputError(f"{name} must have shape (n, 2) or (n, 3), got {x.shape}")
    if not allow_empty and len(x) == 0:
        raise InputError(f"{name} is empty")
    if not np.isfinite(x).all():
        raise InputError(f"{name} contains NaN or infinite values")
    return x
