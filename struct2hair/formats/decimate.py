"""Fewer strands and fewer points for real-time assets, with the error they cost.

A reconstruction has 10,000 strands of 100 evenly spaced points; most of those points
lie on nearly straight stretches.  :func:`simplify_strands` keeps, per strand, only the
points that the Ramer–Douglas–Peucker test needs to stay within a distance tolerance,
:func:`decimate_strands` adds the user's strand and point budgets, and
:func:`polyline_error` measures what any of it (or quantisation) lost.
"""

from __future__ import annotations

import numba
import numpy as np

from ..errors import InputError
from ..strands import Strands

__all__ = ["simplify_strands", "decimate_strands", "polyline_error", "DEFAULT_TOLERANCE"]

#: Default simplification tolerance, metres (a third of a hair-card millimetre budget).
DEFAULT_TOLERANCE = 3e-4


@numba.njit(cache=True)
def _rdp_keep(points, offsets, tolerance, keep):  # pragma: no cover - compiled
    """Mark the points Ramer–Douglas–Peucker keeps, strand by strand (explicit stack)."""
    stack = np.empty((points.shape[0] + 2, 2), np.int64)
    tol2 = tolerance * tolerance
    for s in range(offsets.size - 1):
        a0, b0 = offsets[s], offsets[s + 1] - 1
        keep[a0] = True
        keep[b0] = True
        top = 0
        stack[0, 0], stack[0, 1] = a0, b0
        top = 1
        while top > 0:
            top -= 1
            a, b = stack[top, 0], stack[top, 1]
            if b - a < 2:
                continue
            ax, ay, az = points[a, 0], points[a, 1], points[a, 2]
            dx, dy, dz = points[b, 0] - ax, points[b, 1] - ay, points[b, 2] - az
            dd = dx * dx + dy * dy + dz * dz
            worst, worst_d = -1, tol2
            for i in range(a + 1, b):
                px, py, pz = points[i, 0] - ax, points[i, 1] - ay, points[i, 2] - az
                t = (px * dx + py * dy + pz * dz) / dd if dd > 0 else 0.0
                t = min(max(t, 0.0), 1.0)
                ex, ey, ez = px - t * dx, py - t * dy, pz - t * dz
                d = ex * ex + ey * ey + ez * ez
                if d > worst_d:
                    worst, worst_d = i, d
            if worst >= 0:
                keep[worst] = True
                stack[top, 0], stack[top, 1] = a, worst
                stack[top + 1, 0], stack[top + 1, 1] = worst, b
                top += 2


def simplify_strands(strands: Strands, tolerance: float = DEFAULT_TOLERANCE) -> Strands:
    """Drop the points of each strand that its simplified polyline passes within
    ``tolerance`` of (Ramer–Douglas–Peucker); roots and tips are always kept.

    Parameters
    ----------
    strands : Strands
        3-D strands, metres.
    tolerance : float, optional
        Largest distance (metres) from any dropped point to the simplified polyline.

    Returns
    -------
    Strands
        The same strands with fewer points; every original point lies within
        ``tolerance`` of its strand's simplified polyline.

    References
    ----------
    U. Ramer, "An iterative procedure for the polygonal approximation of plane curves",
    CGIP 1972; D. Douglas & T. Peucker, Cartographica 1973.
    """
    if not np.isfinite(tolerance) or tolerance < 0:
        raise InputError(f"tolerance must be a non-negative number of metres, got {tolerance}")
    if strands.n_points == 0 or tolerance == 0:
        return strands
    points = np.ascontiguousarray(strands.points, dtype=np.float64)
    keep = np.zeros(strands.n_points, dtype=bool)
    _rdp_keep(points, strands.offsets.astype(np.int64), float(tolerance), keep)
    counts = np.add.reduceat(keep.astype(np.int64), strands.offsets[:-1])
    return Strands(strands.points[keep], np.concatenate([[0], np.cumsum(counts)]))


def decimate_strands(strands: Strands, *, n_strands: int | None = None,
                     n_points: int | None = None, tolerance: float | None = None,
                     seed: int = 0) -> Strands:
    """Fewer strands (a seeded, spatially uniform subset), then fewer points per strand.

    Parameters
    ----------
    strands : Strands
    n_strands : int, optional
        Keep this many strands (all when None or larger than the hairstyle).  The subset
        is a seeded random choice, kept in the original order, so density stays even.
    n_points : int, optional
        Resample every kept strand to this many evenly spaced points (≥ 2).
    tolerance : float, optional
        Then drop points within this distance of the simplified polyline, metres (see
        :func:`simplify_strands`).
    seed : int, optional
        Seed of the strand subset.

    Returns
    -------
    Strands
    """
    if n_strands is not None:
        n_strands = int(n_strands)
        if n_strands < 1:
            raise InputError(f"n_strands must be at least 1, got {n_strands}")
        if n_strands < strands.n_strands:
            rng = np.random.default_rng(seed)
            strands = strands.subset(np.sort(rng.choice(strands.n_strands, n_strands,
                                                        replace=False)))
    if n_points is not None:
        n_points = int(n_points)
        if n_points < 2:
            raise InputError(f"n_points must be at least 2, got {n_points}")
        strands = strands.resample(count=n_points)
    if tolerance is not None:
        strands = simplify_strands(strands, tolerance)
    return strands


def polyline_error(original: Strands, approximation: Strands) -> float:
    """Largest distance (metres) from a point of ``original`` to the polyline of the
    same strand in ``approximation`` (one-sided Hausdorff distance, strand by strand).

    Raises
    ------
    InputError
        If the two have different strand counts.
    """
    if original.n_strands != approximation.n_strands:
        raise InputError(f"strand counts differ: {original.n_strands} vs "
                         f"{approximation.n_strands}")
    if original.n_points == 0:
        return 0.0
    return float(_polyline_error(np.ascontiguousarray(original.points, np.float64),
                                 original.offsets.astype(np.int64),
                                 np.ascontiguousarray(approximation.points, np.float64),
                                 approximation.offsets.astype(np.int64)))


@numba.njit(cache=True)
def _polyline_error(p, po, q, qo):  # pragma: no cover - compiled
    worst = 0.0
    for s in range(po.size - 1):
        q0, q1 = qo[s], qo[s + 1]
        for i in range(po[s], po[s + 1]):
            best = np.inf
            if q1 - q0 == 1:
                best = ((p[i] - q[q0]) ** 2).sum()
            for j in range(q0, q1 - 1):
                d = q[j + 1] - q[j]
                dd = (d * d).sum()
                v = p[i] - q[j]
                t = (v * d).sum() / dd if dd > 0 else 0.0
                t = min(max(t, 0.0), 1.0)
                e = v - t * d
                best = min(best, (e * e).sum())
            worst = max(worst, best)
    return np.sqrt(worst)
