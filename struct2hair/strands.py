"""Ragged, vectorised strand store.

A :class:`Strands` holds any number of polylines (3D hair strands in the head frame, in
metres, or 2D image strands in pixels) as one ``float32`` point array plus an offsets
array, so that every operation (lengths, tangents, resampling) is a handful of numpy
calls over all strands at once rather than a Python loop per strand.

The first point of every strand is its root.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence

import numpy as np

from .errors import InputError

__all__ = ["Strands"]


class Strands:
    """A set of polylines stored as ``points`` (P, D) and ``offsets`` (S + 1,).

    Strand ``i`` is ``points[offsets[i]:offsets[i + 1]]``; every strand has at least one
    point; ``D`` is 2 (image strands, pixels) or 3 (hair strands, metres).

    Parameters
    ----------
    points : array_like, shape (P, D)
        All points, strand after strand. Stored as ``float32``.
    offsets : array_like, shape (S + 1,)
        Start of each strand in ``points``; ``offsets[0] == 0`` and
        ``offsets[-1] == P``; strictly increasing (no empty strand).

    Raises
    ------
    InputError
        If the arrays are inconsistent or any coordinate is NaN or infinite.

    Examples
    --------
    >>> s = Strands.from_list([[[0, 0, 0], [0, 1, 0]], [[1, 0, 0], [1, 0, 2], [1, 0, 3]]])
    >>> len(s), s.counts.tolist(), s.lengths().tolist()
    (2, [2, 3], [1.0, 3.0])
    """

    __slots__ = ("points", "offsets")

    def __init__(self, points, offsets):
        pts = np.ascontiguousarray(points, dtype=np.float32)
        off = np.ascontiguousarray(offsets, dtype=np.int64)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3):
            raise InputError(f"strand points must have shape (P, 2) or (P, 3), got {pts.shape}")
        if off.ndim != 1 or off.size < 1:
            raise InputError("strand offsets must be a 1-D array with at least one entry")
        if off[0] != 0 or off[-1] != pts.shape[0]:
            raise InputError(
                f"strand offsets must start at 0 and end at the point count {pts.shape[0]}, "
                f"got {int(off[0])}..{int(off[-1])}"
            )
        if off.size > 1 and np.any(np.diff(off) < 1):
            raise InputError("every strand needs at least one point (offsets must increase)")
        if not np.isfinite(pts).all():
            raise InputError("strand points contain NaN or infinite coordinates")
        self.points = pts
        self.offsets = off

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_list(cls, strands: Iterable[Sequence], dim: int | None = None) -> Strands:
        """Build from a sequence of (n_i, D) arrays (empty sequence allowed)."""
        arrays = []
        for i, s in enumerate(strands):
            a = np.asarray(s, dtype=np.float32)
            if a.ndim == 1 and a.size in (2, 3):
                a = a[None]  # a single point
            if a.ndim != 2 or a.shape[1] not in (2, 3):
                raise InputError(f"strand {i} must be an (n, 2) or (n, 3) array, got {a.shape}")
            if dim is not None and a.shape[1] != dim:
                raise InputError(f"strand {i} has dimension {a.shape[1]}, expected {dim}")
            if arrays and a.shape[1] != arrays[0].shape[1]:
                raise InputError(f"strand {i} has dimension {a.shape[1]}, strand 0 has "
                                 f"{arrays[0].shape[1]}")
            arrays.append(a)
        if not arrays:
            return cls.empty(dim or 3)
        counts = np.array([a.shape[0] for a in arrays], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(counts)])
        return cls(np.concatenate(arrays, axis=0), offsets)

    @classmethod
    def from_array(cls, array) -> Strands:
        """Build from a dense (S, L, D) array: S strands of L points each."""
        arr = np.asarray(array, dtype=np.float32)
        if arr.ndim != 3:
            raise InputError(f"expected an (S, L, D) array, got shape {arr.shape}")
        s, n, d = arr.shape
        return cls(arr.reshape(s * n, d), np.arange(s + 1, dtype=np.int64) * n)

    @classmethod
    def empty(cls, dim: int = 3) -> Strands:
        return cls(np.zeros((0, dim), np.float32), np.zeros(1, np.int64))

    @classmethod
    def concat(cls, parts: Sequence[Strands]) -> Strands:
        """Join strand sets of the same dimension, in order."""
        parts = list(parts)
        if not parts:
            return cls.empty()
        dims = {p.dim for p in parts}
        if len(dims) != 1:
            raise InputError(f"cannot concatenate strands of dimensions {sorted(dims)}")
        counts = np.concatenate([p.counts for p in parts])
        return cls(np.concatenate([p.points for p in parts]),
                   np.concatenate([[0], np.cumsum(counts)]))

    # ------------------------------------------------------------------ basic views
    @property
    def dim(self) -> int:
        return int(self.points.shape[1])

    @property
    def n_strands(self) -> int:
        return int(self.offsets.size - 1)

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    def __len__(self) -> int:
        return self.n_strands

    @property
    def counts(self) -> np.ndarray:
        """Points per strand, shape (S,)."""
        return np.diff(self.offsets)

    @property
    def roots(self) -> np.ndarray:
        """First point of every strand, shape (S, D)."""
        return self.points[self.offsets[:-1]]

    @property
    def tips(self) -> np.ndarray:
        """Last point of every strand, shape (S, D)."""
        return self.points[self.offsets[1:] - 1]

    def strand_index(self) -> np.ndarray:
        """Index of the strand each point belongs to, shape (P,)."""
        return np.repeat(np.arange(self.n_strands), self.counts)

    def __getitem__(self, key):
        if isinstance(key, (int, np.integer)):
            i = int(key)
            if i < 0:
                i += self.n_strands
            if not 0 <= i < self.n_strands:
                raise IndexError(f"strand {key} out of range for {self.n_strands} strands")
            return self.points[self.offsets[i]:self.offsets[i + 1]]
        return self.subset(key)

    def __iter__(self) -> Iterator[np.ndarray]:
        for i in range(self.n_strands):
            yield self.points[self.offsets[i]:self.offsets[i + 1]]

    def to_list(self) -> list[np.ndarray]:
        return np.split(self.points, self.offsets[1:-1]) if self.n_strands else []

    def subset(self, index) -> Strands:
        """Strands selected by a slice, a boolean mask or an index array (order kept)."""
        idx = np.arange(self.n_strands)[index]
        idx = np.atleast_1d(idx)
        if idx.size == 0:
            return Strands.empty(self.dim)
        counts = self.counts[idx]
        starts = self.offsets[idx]
        new_off = np.concatenate([[0], np.cumsum(counts)])
        gather = np.repeat(starts - new_off[:-1], counts) + np.arange(new_off[-1])
        return Strands(self.points[gather], new_off)

    def with_points(self, points) -> Strands:
        """Same topology, new coordinates (e.g. after a transform)."""
        return Strands(points, self.offsets)

    def copy(self) -> Strands:
        return Strands(self.points.copy(), self.offsets.copy())

    def __eq__(self, other) -> bool:
        return (isinstance(other, Strands) and np.array_equal(self.offsets, other.offsets)
                and np.array_equal(self.points, other.points))

    __hash__ = None  # mutable arrays inside

    def allclose(self, other: Strands, atol: float = 1e-6) -> bool:
        return (np.array_equal(self.offsets, other.offsets)
                and self.points.shape == other.points.shape
                and bool(np.allclose(self.points, other.points, atol=atol)))

    def __repr__(self) -> str:
        return f"Strands(n_strands={self.n_strands}, n_points={self.n_points}, dim={self.dim})"

    # ------------------------------------------------------------------ geometry
    def segment_lengths(self) -> np.ndarray:
        """Length of the segment leaving each point (0 at each strand's last point), (P,)."""
        seg = np.zeros(self.n_points, np.float64)
        if self.n_points > 1:
            d = np.linalg.norm(np.diff(self.points.astype(np.float64), axis=0), axis=1)
            seg[:-1] = d
        seg[self.offsets[1:] - 1] = 0.0
        return seg

    def cumulative_lengths(self) -> np.ndarray:
        """Arc length from the root to every point (chord length), (P,) float64."""
        seg = self.segment_lengths()
        cum = np.cumsum(seg) - seg
        base = cum[self.offsets[:-1]] if self.n_strands else np.zeros(0)
        return cum - np.repeat(base, self.counts)

    def lengths(self) -> np.ndarray:
        """Arc length of every strand (polyline length), (S,) float64."""
        if self.n_strands == 0:
            return np.zeros(0)
        return np.add.reduceat(self.segment_lengths(), self.offsets[:-1])

    def tangents(self) -> np.ndarray:
        """Unit tangent at every point, (P, D) float32.

        Central differences inside a strand, one-sided at its ends; a one-point strand
        or a zero-length segment gets a zero vector.
        """
        p = self.points.astype(np.float64)
        n = self.n_points
        if n == 0:
            return np.zeros_like(self.points)
        nxt = np.minimum(np.arange(n) + 1, n - 1)
        prv = np.maximum(np.arange(n) - 1, 0)
        first = self.offsets[:-1]
        last = self.offsets[1:] - 1
        nxt[last] = last
        prv[first] = first
        t = p[nxt] - p[prv]
        norm = np.linalg.norm(t, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(norm > 0, t / np.where(norm > 0, norm, 1), 0.0)
        return t.astype(np.float32)

    def resample(self, count: int | None = None, step: float | None = None) -> Strands:
        """Resample every strand at equal arc-length spacing on a cubic spline.

        Exactly one of ``count`` and ``step`` is given.  With ``count`` every strand gets
        ``count`` points from root to tip; with ``step`` the points are ``step`` apart
        (in the strands' unit) from the root, the last one at most ``step`` short of
        the tip, so a strand shorter than ``step`` keeps only its root.

        The curve through the points is the chord-length-parameterised cubic Hermite
        spline (Catmull-Rom tangents), C1 and exact at the input points; all strands
        are evaluated at once.

        Parameters
        ----------
        count : int, optional
            Points per resampled strand, at least 1.
        step : float, optional
            Spacing between consecutive points, > 0.

        Returns
        -------
        Strands
            New strands, same dimension.

        References
        ----------
        Thesis §3.2.3, Fig. 3.8: strands are fitted by a cubic spline and resampled with
        identical distance between consecutive points before the Hausdorff distance.
        """
        if (count is None) == (step is None):
            raise InputError("give exactly one of count and step")
        if self.n_strands == 0:
            return Strands.empty(self.dim)
        lengths = self.lengths()
        if count is not None:
            count = int(count)
            if count < 1:
                raise InputError(f"count must be at least 1, got {count}")
            n_out = np.full(self.n_strands, count, np.int64)
            spacing = lengths / max(count - 1, 1)
        else:
            step = float(step)
            if not np.isfinite(step) or step <= 0:
                raise InputError(f"step must be a positive number, got {step}")
            n_out = np.floor(lengths / step + 1e-9).astype(np.int64) + 1
            spacing = np.full(self.n_strands, step)
        out_off = np.concatenate([[0], np.cumsum(n_out)])
        tgt_strand = np.repeat(np.arange(self.n_strands), n_out)
        local = np.arange(out_off[-1]) - np.repeat(out_off[:-1], n_out)
        s = np.minimum(local * spacing[tgt_strand], lengths[tgt_strand])
        return Strands(_hermite_eval(self, s, tgt_strand), out_off)

    def as_array(self) -> np.ndarray:
        """Dense (S, L, D) view; all strands must have the same point count L."""
        counts = self.counts
        if counts.size and np.any(counts != counts[0]):
            raise InputError("as_array needs strands of equal point counts; resample first")
        n = int(counts[0]) if counts.size else 0
        return self.points.reshape(self.n_strands, n, self.dim)


def _hermite_eval(strands: Strands, s: np.ndarray, strand_of: np.ndarray) -> np.ndarray:
    """Evaluate the chord-length cubic Hermite spline of each strand at arc lengths ``s``.

    ``strand_of[k]`` names the strand of query ``k``.  All queries are located with one
    ``searchsorted`` on the strands laid end to end along a single global arc axis.
    """
    p = strands.points.astype(np.float64)
    off = strands.offsets
    counts = strands.counts
    cum = strands.cumulative_lengths()
    lengths = strands.lengths()
    # Lay strands end to end with a gap of 1 so their arcs never overlap.
    base = np.concatenate([[0.0], np.cumsum(lengths + 1.0)[:-1]])
    glob = cum + np.repeat(base, counts)
    q = s + base[strand_of]
    j = np.searchsorted(glob, q, side="right") - 1
    lo = off[strand_of]
    hi = np.maximum(off[strand_of + 1] - 2, lo)  # last segment start
    j = np.clip(j, lo, hi)
    j1 = np.where(counts[strand_of] == 1, j, j + 1)
    t0 = cum[j]
    h = cum[j1] - t0
    safe_h = np.where(h > 0, h, 1.0)
    u = np.clip(np.where(h > 0, (s - t0) / safe_h, 0.0), 0.0, 1.0)[:, None]
    m = _catmull_rom_derivatives(p, cum, off)
    u2 = u * u
    u3 = u2 * u
    hh = h[:, None]
    out = ((2 * u3 - 3 * u2 + 1) * p[j] + (u3 - 2 * u2 + u) * hh * m[j]
           + (-2 * u3 + 3 * u2) * p[j1] + (u3 - u2) * hh * m[j1])
    return out.astype(np.float32)


def _catmull_rom_derivatives(p, cum, off):
    """d p / d s at every point: central chord difference inside a strand, and the
    parabolic end condition ``m0 = 2 (p1 - p0) / h0 - m1`` at its ends (exact for a
    quadratic, where a one-sided chord would halve the accuracy of the end segments)."""
    n = p.shape[0]
    a = np.arange(n) - 1
    b = np.arange(n) + 1
    first, last = off[:-1], off[1:] - 1
    a[first] += 1
    b[last] -= 1
    dt = (cum[b] - cum[a])[:, None]
    dp = p[b] - p[a]
    m = np.where(dt > 0, dp / np.where(dt > 0, dt, 1.0), 0.0)
    long_enough = (last - first) >= 2  # a third point gives the interior tangent
    f, lst = first[long_enough], last[long_enough]
    for end, nxt in ((f, f + 1), (lst, lst - 1)):
        h = np.abs(cum[nxt] - cum[end])[:, None]
        chord = (p[nxt] - p[end]) * np.where(end < nxt, 1.0, -1.0)[:, None]
        ok = h[:, 0] > 0
        m[end[ok]] = 2 * chord[ok] / h[ok] - m[nxt[ok]]
    return m
