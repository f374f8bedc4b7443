"""Full-head hair diffusion from a hair shape descriptor (thesis §5.3, Alg. 5.1).

The few strokes of an HSD are the initial strand set ``S``; the head's scalp roots not
yet grown are ``X``.  Every round, each strand of ``S`` claims its ``m`` nearest roots of
``X`` (a *patch*, ``m = patch_size``); all claimed roots are grown at once from their
neighbouring strands of ``S``, appended to ``S`` and removed from ``X``, until ``X`` is
empty.  As ``S`` grows each round grows more strands (until ``X`` runs short), the
local shape of the HSD strokes is kept and the strands between them vary smoothly.

Each new strand is built in two phases:

* **length** (§5.3.1): a multiquadric radial basis function (eq. 5.5-5.7) interpolates
  the lengths of the root's ``n_neighbours`` nearest HSD strokes (the original strokes,
  not grown strands: a grown strand's length is itself an interpolation, and using it
  again would smear the centres' lengths across the scalp round after round).  The
  value is clamped to the neighbours' range, so a length always lies between those of
  its neighbouring centres.  Roots far from every stroke (the back of the head, which
  a portrait does not show) relax toward the strokes' median length instead of copying
  the nearest visible strokes (``length_coverage``).  An optional *fringe* region
  (the front ``fringe_ratio`` of the scalp) takes its lengths only from the strokes
  rooted inside it, scaled by ``fringe_length`` (Table 5.1), and the rest only from
  the strokes outside it;
* **direction** (§5.3.2): starting at the root, ``r(s + δs) = r(s) + r'(s) δs`` with
  ``r'(s)`` the weighted k-NN regression (eq. 5.8) over the nodes, at the same arc
  length ``s``, of the ``u`` nearest strands of ``S`` (among the ``2u + 2`` with the
  nearest roots; ``u`` grows 1.5 times per round).  All strands of a round are
  grown independently by a compiled kernel; every new node is pushed out of the head
  along the SDF gradient and, unless it is fringe hair, out of the volume in front of
  the face (:class:`FaceKeepout`), so that hair falls beside the face, not across it.

Every strand is integrated with ``n_points`` nodes (100 by default); the output can be
resampled at a fixed ``step`` in metres instead.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, fields

import numba
import numpy as np
from scipy.spatial import cKDTree

from .errors import InputError
from .progress import Progress
from .strands import Strands
from .threads import worker_threads

__all__ = [
    "DiffusionOptions",
    "DiffusionResult",
    "FaceKeepout",
    "MIN_STRANDS",
    "MAX_STRANDS",
    "diffuse",
    "diffuse_hairstyle",
    "direction_neighbour_count",
    "fringe_mask",
    "multiquadric",
    "multiquadric_matrix",
    "rbf_lengths",
    "regrow_from_chs",
    "scalp_roots",
]

#: Fewest and most strands a full-head diffusion may grow.
MIN_STRANDS = 1_000
MAX_STRANDS = 100_000
#: Most strokes an HSD given to the diffusion may have (a sketch has ~50; a library
#: hairstyle's CHS centres a few hundred at most).
_MAX_STROKES = 20_000
#: Weights of height and of distance from the midline in the fringe score (see
#: :func:`fringe_mask`): the region is the front hairline centre, not the temples,
#: whose long side hair would otherwise mix with the fringe.
_FRONT_Y = 0.6
_FRONT_X = 0.5
#: Most nodes (strands x points per strand) one diffusion holds, about 0.7 GB of arrays.
_MAX_NODES = 20_000_000
#: Relative ridge added to every RBF system (times the largest |phi| of the system): it
#: keeps the solve finite when two centres (nearly) coincide.
_RBF_RIDGE = 1e-9
#: Queries per batched RBF solve, so that (batch, k, k) stays small.
_RBF_BATCH = 16_384


def _integer(default: int, lo: int, hi: int):
    """An integer option field with its default and its range ``[lo, hi]``."""
    return field(default=default, metadata={"range": {"lo": lo, "hi": hi, "integer": True}})


def _real(default: float | None, lo: float, hi: float, *, open_lo: bool = False,
          open_hi: bool = False):
    """A real option field with its default and its range (``open_*``: bound excluded)."""
    return field(default=default, metadata={"range": {"lo": lo, "hi": hi, "open_lo": open_lo,
                                                      "open_hi": open_hi}})


def _check_in_range(name: str, value, *, lo, hi, integer: bool = False, open_lo: bool = False,
                    open_hi: bool = False) -> None:
    """Raise :class:`InputError` unless option ``name``'s ``value`` is a number in range.

    An integer option must be an integer (``bool`` is not); a real one any finite
    number.  The message names the option, the range and the value.
    """
    if integer:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise InputError(f"{name} must be an integer, got {value!r}")
        if not lo <= value <= hi:
            raise InputError(f"{name} must be in [{lo}, {hi}], got {value}")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
        raise InputError(f"{name} must be a number, got {value!r}")
    value = float(value)
    bad = (not math.isfinite(value) or value < lo or value > hi
           or (open_lo and value == lo) or (open_hi and value == hi))
    if bad:
        lo_b, hi_b = "(" if open_lo else "[", ")" if open_hi else "]"
        raise InputError(f"{name} must be in {lo_b}{lo}, {hi}{hi_b}, got {value}")


@dataclass(frozen=True)
class DiffusionOptions:
    """Parameters of the full-head diffusion (Alg. 5.1).

    Parameters
    ----------
    n_strands : int
        Strands to grow, one per scalp root, in [1000, 100000].  When the head has
        exactly this many roots each root grows one strand; with fewer, extra roots are
        sampled on the scalp between them; with more, a seeded subset is used.
    patch_size : int
        ``m``: roots claimed by every strand of ``S`` per round (Fig. 5.4 compares 10,
        25 and 50).
    rbf_beta : float
        ``β`` of the multiquadric ``φ(r) = (-1)^⌈β⌉ (r² + c²)^β`` (eq. 5.5); positive,
        not an integer.  0.5 is Hardy's multiquadric.
    rbf_c : float
        Shape parameter ``c`` of eq. 5.5, in metres, ``c >= 0``.  About the size of a
        neighbourhood of centres (0.1 m) makes the interpolant nearly flat between
        centres: smaller values pull lengths between centres down (pure MQ has no
        constant term), larger ones make the small systems ill-conditioned.
    n_neighbours : int
        HSD strokes (centres) whose lengths the RBF of a root interpolates (the ``m``
        of §5.3.1; kept small, as §5.4.2 advises, to keep lengths local).
    fringe_ratio : float
        Fraction of the scalp roots, those nearest the front hairline centre (see
        :func:`fringe_mask`), forming the fringe region, in [0, 1).  0 disables fringe
        handling.
    fringe_length : float
        Proportion in [0, 1] scaling the length of fringe strands (Table 5.1: 1/3 to
        1/2 looks natural).  0 disables fringe handling; 1 keeps the interpolated
        length but still separates the region.
    n_points : int
        Nodes per grown strand (integration steps + 1), at least 2.
    step : float or None
        If given, the output strands are resampled with this spacing, in metres.
    u0, u_growth : float
        Search range of the direction regression: ``u`` in round ``i`` is
        ``u0 * u_growth**i`` (§5.3.2: ``u0 = 1.5``, ``u_{i+1} = 1.5 u_i``), turned into
        a neighbour count by :func:`direction_neighbour_count`.
    max_direction_neighbours : int
        Cap on that count: once ``u`` is large the weights ``ω_i = Σd - d_i`` are
        nearly uniform and more neighbours only blur and cost time.
    margin : float
        Distance, in metres, that :meth:`Head.push_outside` keeps nodes off the head.
    seed : int
        Seed of every random choice (root sampling when ``n_strands`` differs from the
        head's root count).
    length_coverage : float
        Radius, in units of the spacing the HSD's strokes would have if spread evenly
        over the scalp, within which a root's length is the RBF value; farther from
        every stroke the length relaxes toward the strokes' median (see
        :func:`rbf_lengths` and the module notes), so that roots the portrait does not
        show (the back of the head) do not copy the nearest visible strokes.  0 turns
        the relaxation off.
    face_keepout : bool
        Keep every strand outside the fringe region out of the volume in front of the
        face (:class:`FaceKeepout`, from the head's landmarks): such strands fall beside
        the face instead of across it.

    Raises
    ------
    InputError
        If a value is out of range.

    References
    ----------
    Thesis §5.3, Alg. 5.1; eq. 5.5-5.8; §5.3.1 (fringe hairs, Table 5.1).

    Examples
    --------
    >>> DiffusionOptions(n_strands=2000, patch_size=10).patch_size
    10
    """

    n_strands: int = _integer(10_000, MIN_STRANDS, MAX_STRANDS)
    patch_size: int = _integer(25, 1, 10_000)
    rbf_beta: float = _real(0.5, 0.0, 10.0, open_lo=True)
    rbf_c: float = _real(0.1, 0.0, 10.0)
    n_neighbours: int = _integer(6, 1, 1_000)
    fringe_ratio: float = _real(0.0, 0.0, 1.0, open_hi=True)
    fringe_length: float = _real(0.4, 0.0, 1.0)
    n_points: int = _integer(100, 2, 2_000)
    step: float | None = _real(None, 0.0, 1.0, open_lo=True)
    u0: float = _real(1.5, 0.0, 1e6, open_lo=True)
    u_growth: float = _real(1.5, 1.0, 100.0)
    max_direction_neighbours: int = _integer(16, 1, 1_000)
    margin: float = _real(0.002, 0.0, 0.05)
    seed: int = _integer(0, 0, 2**63 - 1)
    length_coverage: float = _real(1.0, 0.0, 100.0)
    face_keepout: bool = True

    def __post_init__(self) -> None:
        for spec in fields(self):
            value = getattr(self, spec.name)
            # A field whose default is None (``step``) may stay None.
            if "range" in spec.metadata and not (value is None and spec.default is None):
                _check_in_range(spec.name, value, **spec.metadata["range"])
        if not isinstance(self.face_keepout, (bool, np.bool_)):
            raise InputError(f"face_keepout must be True or False, got {self.face_keepout!r}")
        if float(self.rbf_beta).is_integer():
            raise InputError(f"rbf_beta must not be an integer (eq. 5.5), got {self.rbf_beta}")
        if self.n_strands * self.n_points > _MAX_NODES:
            raise InputError(f"n_strands x n_points = {self.n_strands} x {self.n_points} "
                             f"exceeds {_MAX_NODES:,} nodes (several GB of memory); lower "
                             f"n_points")

    @property
    def fringe_enabled(self) -> bool:
        """Whether the fringe region gets special handling (both parameters non-zero)."""
        return self.fringe_ratio > 0 and self.fringe_length > 0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class DiffusionResult:
    """Everything a diffusion produced (for tests, benchmarks and pictures).

    Attributes
    ----------
    strands : Strands
        The grown strands, strand ``i`` rooted at ``roots[i]``.
    roots : ndarray, shape (N, 3)
        The scalp roots grown, in metres.
    round_index : ndarray, shape (N,)
        Round of Alg. 5.1 that grew each root (0 is the first).
    target_lengths : ndarray, shape (N,)
        Length of each strand given by the RBF (after fringe scaling), in metres.
    length_neighbours : ndarray, shape (N, k)
        Indices of the HSD strokes each length was interpolated from (-1 pads the
        rows of a fringe side with fewer than ``k`` strokes).
    fringe : ndarray of bool, shape (N,)
        Roots in the fringe region (all False when fringe handling is off).
    rounds_grown : list of int
        Strands grown per round.
    timings : dict
        Seconds spent, over all rounds, on the claims (every strand's nearest free
        roots), the candidate neighbours of the new strands and their growth.
    """

    strands: Strands
    roots: np.ndarray
    round_index: np.ndarray
    target_lengths: np.ndarray
    length_neighbours: np.ndarray
    fringe: np.ndarray
    rounds_grown: list[int] = field(default_factory=list)
    timings: dict = field(default_factory=dict)

    @property
    def n_rounds(self) -> int:
        return len(self.rounds_grown)


# ---------------------------------------------------------------------- RBF (eq. 5.5-5.7)
def multiquadric(r, beta: float = 0.5, c: float = 0.1) -> np.ndarray:
    """The multiquadric radial function ``φ(r) = (-1)^⌈β⌉ (r² + c²)^β``.

    Parameters
    ----------
    r : array_like
        Radial distances, in metres.
    beta : float
        Exponent, positive and not an integer.
    c : float
        Shape parameter, in metres.

    Returns
    -------
    ndarray
        ``φ(r)``, same shape as ``r``.

    References
    ----------
    Thesis eq. 5.5 (after Cheng 2012).

    Examples
    --------
    >>> float(multiquadric(0.0, 0.5, 1.0))
    -1.0
    """
    r = np.asarray(r, dtype=np.float64)
    sign = -1.0 if math.ceil(beta) % 2 else 1.0
    return sign * (r * r + c * c) ** beta


def multiquadric_matrix(centres, beta: float = 0.5, c: float = 0.1) -> np.ndarray:
    """The interpolation matrices ``(φ(||x_i - x_j||))`` of eq. 5.7, batched.

    Parameters
    ----------
    centres : array_like, shape (..., k, 3)
        Centre positions, in metres; leading axes are independent systems.
    beta, c : float
        Parameters of :func:`multiquadric`.

    Returns
    -------
    ndarray, shape (..., k, k)

    References
    ----------
    Thesis eq. 5.7.
    """
    x = np.asarray(centres, dtype=np.float64)
    r = np.linalg.norm(x[..., :, None, :] - x[..., None, :, :], axis=-1)
    return multiquadric(r, beta, c)


def _solve_rbf(matrices: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Coefficients ``a`` of eq. 5.7 for a stack of systems, with a small ridge.

    The multiquadric matrix of distinct centres is non-singular (Micchelli), but two
    centres at (almost) the same root make it (almost) singular; the ridge, relative to
    the system's scale, keeps the coefficients finite there.
    """
    k = matrices.shape[-1]
    scale = np.abs(matrices).max(axis=(-2, -1), keepdims=True)
    scale = np.where(scale > 0, scale, 1.0)
    regular = matrices + _RBF_RIDGE * scale * np.eye(k)
    try:
        return np.linalg.solve(regular, values[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.einsum("...ij,...j->...i", np.linalg.pinv(regular), values)


def rbf_lengths(queries, centre_roots, centre_lengths, *, n_neighbours: int = 6,
                beta: float = 0.5, c: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate strand lengths at roots from their nearest centres (eq. 5.5-5.7).

    For every query root the ``n_neighbours`` nearest centre roots are found with a
    KD-tree; the small multiquadric systems of all queries are solved at once on
    stacked matrices, the interpolant (eq. 5.6) is evaluated at the query, and the
    result is clamped to the [min, max] of the neighbours' lengths.

    Parameters
    ----------
    queries : array_like, shape (Q, 3)
        Roots to give a length to, in metres.
    centre_roots : array_like, shape (C, 3)
        Roots of the centres (HSD strokes), in metres.
    centre_lengths : array_like, shape (C,)
        Their lengths, in metres.
    n_neighbours : int
        Centres per query (capped at ``C``).
    beta, c : float
        Multiquadric parameters (eq. 5.5); ``c`` in metres.

    Returns
    -------
    lengths : ndarray, shape (Q,)
        Interpolated lengths, in metres.
    neighbours : ndarray, shape (Q, k)
        Indices into the centres of the neighbours used.

    Raises
    ------
    InputError
        If there is no centre or the shapes do not match.

    References
    ----------
    Thesis §5.3.1, eq. 5.5 (M-Q function), 5.6 (interpolant), 5.7 (coefficients).

    Examples
    --------
    >>> roots = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    >>> lengths, _ = rbf_lengths([[0.05, 0, 0]], roots, [0.2, 0.4], n_neighbours=2)
    >>> bool(0.2 <= lengths[0] <= 0.4)
    True
    """
    q = np.asarray(queries, dtype=np.float64).reshape(-1, 3)
    x = np.asarray(centre_roots, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(centre_lengths, dtype=np.float64).ravel()
    if x.shape[0] == 0:
        raise InputError("length interpolation needs at least one centre")
    if v.shape[0] != x.shape[0]:
        raise InputError(f"{x.shape[0]} centre roots but {v.shape[0]} centre lengths")
    k = int(min(max(n_neighbours, 1), x.shape[0]))
    if q.shape[0] == 0:
        return np.zeros(0), np.zeros((0, k), np.int64)
    _, nb = cKDTree(x).query(q, k=k)
    nb = np.asarray(nb, dtype=np.int64).reshape(q.shape[0], k)
    out = np.empty(q.shape[0])
    for start in range(0, q.shape[0], _RBF_BATCH):
        sl = slice(start, start + _RBF_BATCH)
        cx = x[nb[sl]]                                     # (B, k, 3)
        cv = v[nb[sl]]                                     # (B, k)
        coeff = _solve_rbf(multiquadric_matrix(cx, beta, c), cv)
        phi_q = multiquadric(np.linalg.norm(cx - q[sl, None, :], axis=-1), beta, c)
        interp = np.einsum("bk,bk->b", coeff, phi_q)
        out[sl] = np.clip(interp, cv.min(axis=1), cv.max(axis=1))
    return out, nb


# ---------------------------------------------------------------------- helpers
def direction_neighbour_count(round_index: int, u0: float = 1.5, growth: float = 1.5,
                              cap: int = 16) -> int:
    """Neighbour count of the direction regression in a round (§5.3.2).

    The thesis grows the real-valued search range ``u_{i+1} = 1.5 u_i`` from
    ``u0 = 1.5``; round ``i`` uses ``ceil(u0 * growth**i)`` neighbours, at least 2 (one
    neighbour would give the weight ``ω = Σd - d = 0``) and at most ``cap``.

    Examples
    --------
    >>> [direction_neighbour_count(i) for i in range(6)]
    [2, 3, 4, 6, 8, 12]
    """
    u = u0 * growth ** int(round_index)
    # The small tolerance keeps e.g. 1.5 * 1.5**2 = 3.375 from rounding up past 4.
    return int(min(max(2, math.ceil(u - 1e-9)), max(cap, 2)))


def fringe_mask(points, reference_roots, ratio: float) -> np.ndarray:
    """Which points lie in the fringe region: the front ``ratio`` of the scalp.

    Roots are ranked by their *frontness* ``z + 0.6 y - 0.5 |x|`` (toward the face, up
    the forehead, near the midline: the front hairline centre, so that the temples are
    not fringe); the region is bounded by the ``1 - ratio`` quantile of the frontness
    of the scalp roots ``reference_roots``.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Points to classify (roots), in metres.
    reference_roots : array_like, shape (M, 3)
        The scalp roots that define the region (its size is ``ratio`` of them).
    ratio : float
        In [0, 1); 0 gives an empty region.

    Returns
    -------
    ndarray of bool, shape (N,)

    References
    ----------
    Thesis §5.3.1, fringe hairs: "the special area is set as 20% of the whole scalp".
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if ratio <= 0:
        return np.zeros(p.shape[0], bool)
    ref = np.asarray(reference_roots, dtype=np.float64).reshape(-1, 3)
    threshold = np.quantile(_frontness(ref), 1.0 - ratio)
    return _frontness(p) >= threshold


def _frontness(points: np.ndarray) -> np.ndarray:
    """How far toward the front hairline centre a root is, in metres.

    ``z + FRONT_Y * y - FRONT_X * |x|``: forward, high on the forehead, and near the
    midline (the temples, as far forward as the forehead, are not fringe).
    """
    return points[:, 2] + _FRONT_Y * points[:, 1] - _FRONT_X * np.abs(points[:, 0])


def scalp_roots(head, n_strands: int, seed: int = 0) -> np.ndarray:
    """``n_strands`` roots on the head's scalp, in metres, shape (n_strands, 3).

    The head's own roots when it has exactly ``n_strands``; an evenly spread subset
    (:meth:`Head.spread_root_indices`, else a seeded random one) when it has more; when
    it has fewer, all of them plus extra roots placed at a random offset (up to half the
    local root spacing, in the tangent plane) from random roots and
    projected back onto the head surface along the SDF gradient.

    Parameters
    ----------
    head : Head
        The head (``roots``, ``root_normals``, ``signed_distance``, ``sdf_gradient``).
    n_strands : int
        Number of roots wanted.
    seed : int
        Seed of the random choices.

    Returns
    -------
    ndarray, shape (n_strands, 3), float64
    """
    roots = np.asarray(head.roots, dtype=np.float64)
    n_head = roots.shape[0]
    if n_head == 0:
        raise InputError("the head has no scalp roots to grow hair from")
    if n_strands == n_head:
        return roots.copy()
    rng = np.random.default_rng(seed)
    if n_strands < n_head:
        if hasattr(head, "spread_root_indices"):  # an evenly spread (farthest-point) subset
            return roots[np.sort(head.spread_root_indices(n_strands))]
        return roots[np.sort(rng.choice(n_head, n_strands, replace=False))]
    extra = n_strands - n_head
    spacing = cKDTree(roots).query(roots, k=min(2, n_head))[0]
    spacing = spacing[:, -1] if spacing.ndim == 2 else np.full(n_head, 0.005)
    base = rng.integers(n_head, size=extra)
    normals = np.asarray(head.root_normals, dtype=np.float64)[base]
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    offset = rng.normal(size=(extra, 3))
    offset -= np.sum(offset * normals, axis=1, keepdims=True) * normals
    offset /= np.maximum(np.linalg.norm(offset, axis=1, keepdims=True), 1e-12)
    offset *= (0.5 * spacing[base] * np.sqrt(rng.random(extra)))[:, None]
    new = roots[base] + offset
    for _ in range(2):  # Newton steps onto the zero level set of the SDF
        sd = np.asarray(head.signed_distance(new), dtype=np.float64)
        grad = np.asarray(head.sdf_gradient(new), dtype=np.float64)
        new = new - sd[:, None] * grad
    return np.concatenate([roots, new])


def _dense_strokes(strokes: Strands, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Strokes resampled to ``n_points`` nodes: positions (H, n, 3) and lengths (H,)."""
    dense = strokes.resample(count=n_points).as_array().astype(np.float32)
    return dense, strokes.lengths()


def _segment_directions(points: np.ndarray) -> np.ndarray:
    """Unit direction of every segment of dense strands, (S, n - 1, 3) float32."""
    seg = np.diff(points.astype(np.float32), axis=1)
    norm = np.linalg.norm(seg, axis=-1, keepdims=True)
    return np.where(norm > 0, seg / np.where(norm > 0, norm, 1), 0).astype(np.float32)


@numba.njit(cache=True, nogil=True)
def _strand_directions(points, out):
    """:func:`_segment_directions` of one (n, 3) float32 strand into ``out`` (n - 1, 3)
    (the same float32 arithmetic, so the same values)."""
    for k in range(points.shape[0] - 1):
        a = points[k + 1, 0] - points[k, 0]
        b = points[k + 1, 1] - points[k, 1]
        c = points[k + 1, 2] - points[k, 2]
        norm = np.float32(math.sqrt(np.float32(a * a + b * b + c * c)))
        if norm > 0:
            out[k, 0] = a / norm
            out[k, 1] = b / norm
            out[k, 2] = c / norm
        else:
            out[k, 0] = 0.0
            out[k, 1] = 0.0
            out[k, 2] = 0.0


def _workers(neighbours: int) -> int:
    """Threads for a KD-tree query returning ``neighbours`` neighbours in all: the
    worker's cores (:func:`~struct2hair.threads.worker_threads`) for big queries, one
    for small ones (threads cost more than they save)."""
    return worker_threads() if neighbours >= 200_000 else 1


def _spatial_rank(points: np.ndarray, bits: int = 10) -> np.ndarray:
    """Rank of each point (N, 3) along a Morton (Z-order) curve over its bounding box.

    Points close in space get close ranks (mostly), which is all the growth needs:
    it orders work for cache locality and never changes a result.
    """
    p = np.asarray(points, dtype=np.float64)
    lo, hi = p.min(axis=0), p.max(axis=0)
    q = ((p - lo) / np.maximum(hi - lo, 1e-12) * ((1 << bits) - 1)).astype(np.uint64)
    code = np.zeros(p.shape[0], np.uint64)
    for bit in range(bits):
        for axis in range(3):
            code |= ((q[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return np.argsort(np.argsort(code, kind="stable"), kind="stable")


def _regression_weights(distances: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Normalised weights ``ω_i² / Σ ω_j²`` with ``ω_i = (Σ_j d_j) - d_i`` (eq. 5.8).

    Only ``valid`` neighbours count (the others get weight 0).  When every ω is zero (a
    single valid neighbour, or all at the same node) the valid neighbours share equal
    weights; a row with no valid neighbour is all zeros.
    """
    if valid is None:
        valid = np.ones(distances.shape, bool)
    d = np.where(valid, distances, 0.0)
    omega = np.where(valid, d.sum(axis=-1, keepdims=True) - d, 0.0)
    w = omega * omega
    total = w.sum(axis=-1, keepdims=True)
    count = valid.sum(axis=-1, keepdims=True)
    uniform = valid / np.maximum(count, 1)
    return np.where(total > 0, w / np.where(total > 0, total, 1), uniform)


def _candidate_count(u: int) -> int:
    """Direction candidates for ``u`` neighbours: at each arc length the ``u``
    neighbours are the nearest of the ``2u + 2`` strands with the nearest roots."""
    return 2 * int(u) + 2


#: Turn toward -Y per unit of arc length, in 1/metres, of a strand that has outgrown
#: every candidate neighbour (it falls under gravity instead of going straight on).
_GRAVITY_TURN = 8.0

# ---------------------------------------------------------------------- face keep-out
#: Landmarks (iBUG) of the jaw contour, the brows, the chin and the nose tip.
_JAW = np.arange(0, 17)
_BROWS = np.arange(17, 27)
_CHIN, _NOSE_TIP = 8, 30


@dataclass(frozen=True)
class FaceKeepout:
    """The volume in front of the face that non-fringe hair stays out of.

    Real hair is tucked behind the ears or falls beside the face; only a fringe hangs
    in front of it.  The diffusion interpolates directions between HSD strokes, and
    side or top strands whose neighbours run over the forehead would otherwise cross
    the face.  The keep-out is an elliptic cylinder along the face's forward axis, in
    a frame built from the head's 68 iBUG landmarks:

    * *lateral* axis from the outer corner of one eye (36) to the other (45); *up*
      from the chin (8) toward the brows (17-26), made orthogonal to it; *forward*
      their cross product, signed toward the nose tip (30);
    * origin midway between the ends of the jaw contour (0, 16), just in front of the
      ears;
    * cross-section (lateral x up): the ellipse spanning the chin to the highest brow
      point in height and the jaw contour's width;
    * it starts at the depth of the jaw ends (the front of the ears) and extends
      forward without bound.

    A node of a kept-out strand that falls inside is moved sideways, in the lateral
    direction, onto the ellipse, on its own side of the face (the root's side near the
    midline).  A strand coming down over the forehead thus slides round the face
    outline, and the forehead above the brows (where a fringe ends) stays free.

    Attributes
    ----------
    frame : ndarray, shape (4, 3)
        Origin, lateral, up and forward unit axes, in the head frame (metres).
    shape : ndarray, shape (4,)
        Centre height, half-width, half-height and front depth of the cylinder, in
        metres, in that frame.

    References
    ----------
    Thesis §5.3.1: only the fringe region's hair falls over the forehead (fringe hairs,
    Table 5.1); the keep-out makes that true of the grown strands.

    Examples
    --------
    >>> from struct2hair.head import standard_head
    >>> head = standard_head(n_roots=1000)
    >>> keepout = FaceKeepout.from_landmarks(head.landmarks)
    >>> bool(keepout.contains(head.landmarks[[30]] + [0, 0, 0.02])[0])
    True
    """

    frame: np.ndarray
    shape: np.ndarray

    @classmethod
    def from_landmarks(cls, landmarks) -> FaceKeepout:
        """The keep-out of a head from its (68, 3) iBUG landmarks, in metres."""
        lm = np.asarray(landmarks, dtype=np.float64)
        if lm.shape != (68, 3) or not np.isfinite(lm).all():
            raise InputError(f"the face keep-out needs 68 finite 3D landmarks, got shape "
                             f"{lm.shape}")
        lateral = lm[45] - lm[36]
        up = lm[_BROWS].mean(axis=0) - lm[_CHIN]
        if np.linalg.norm(lateral) < 1e-6 or np.linalg.norm(up) < 1e-6:
            raise InputError("the head's landmarks are degenerate (eyes or brows and chin "
                             "coincide)")
        lateral /= np.linalg.norm(lateral)
        up -= np.dot(up, lateral) * lateral
        up /= np.linalg.norm(up)
        forward = np.cross(lateral, up)
        origin = 0.5 * (lm[_JAW[0]] + lm[_JAW[-1]])
        if np.dot(lm[_NOSE_TIP] - origin, forward) < 0:
            forward = -forward
        frame = np.stack([origin, lateral, up, forward])
        local = (lm - origin) @ frame[1:].T
        bottom, top = local[_CHIN, 1], local[_BROWS, 1].max()
        half_width = np.abs(local[_JAW, 0]).max()
        depth = 0.5 * (local[_JAW[0], 2] + local[_JAW[-1], 2])
        shape = np.array([0.5 * (bottom + top), half_width, 0.5 * (top - bottom), depth])
        if not (shape[1] > 0 and shape[2] > 0):
            raise InputError("the head's landmarks give an empty face region")
        return cls(frame, shape)

    def to_face(self, points) -> np.ndarray:
        """Points (N, 3) in the keep-out frame: (lateral, up, forward), metres."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        # a contiguous matrix: matmul with the transposed view is a slow loop
        return (p - self.frame[0]) @ np.ascontiguousarray(self.frame[1:].T)

    def contains(self, points) -> np.ndarray:
        """Whether each point (N, 3), in metres, lies inside the keep-out."""
        a, b, c = self.to_face(points).T
        return (c > self.shape[3]) & ((a / self.shape[1]) ** 2
                                      + ((b - self.shape[0]) / self.shape[2]) ** 2 < 1)

    def penetration(self, points) -> np.ndarray:
        """Lateral distance, in metres, each point would move to leave the keep-out
        (0 outside)."""
        a, b, _ = self.to_face(points).T
        tb = np.clip((b - self.shape[0]) / self.shape[2], -1, 1)
        half = self.shape[1] * np.sqrt(1 - tb ** 2)
        return np.where(self.contains(points), half - np.abs(a), 0.0)



@dataclass
class _Guide:
    """Strands new strands follow: dense nodes, segment directions, lengths, a weight."""

    candidates: np.ndarray   # (n_new, K) indices into points, nearest roots first
    u: int                   # neighbours of the regression, <= K
    points: np.ndarray       # (S, n, 3)
    dirs: np.ndarray         # (S, n - 1, 3)
    lengths: np.ndarray      # (S,)
    weight: float = 1.0      # γ_k of eq. 6.1 (1 for a plain diffusion)


def _grow_batch(roots: np.ndarray, lengths: np.ndarray, guides: list[_Guide], head,
                margin: float, n_points: int, keepout: FaceKeepout | None = None,
                keep: np.ndarray | None = None, out: np.ndarray | None = None,
                out_dirs: np.ndarray | None = None) -> np.ndarray:
    """Integrate new strands, ``r(s + δs) = r(s) + r'(s) δs`` (eq. 5.8, 6.1).

    Node ``k`` of strand ``i`` is at arc length ``s = k δs_i``, ``δs_i = L_i / (n-1)``.
    ``r'(s)`` is the γ-weighted sum over the guides of their weighted k-NN regressions
    (one guide with γ = 1 for Alg. 5.1; one per HSD for blending, eq. 6.1), normalised
    to unit length: among a guide's candidate strands that reach arc length ``s`` (a
    shorter one has no node there), the ``u`` whose nodes at ``s`` are nearest to the
    new node are the neighbours, and their segment directions at ``s`` are averaged
    with the weights ``ω_i²``, ``ω_i = Σ d - d_i``.  A strand with no neighbour left
    goes on from its own heading, turning down under gravity.  Each new node is pushed
    out of the head (the head's SDF grid, as :meth:`Head.push_outside`) and, for the
    strands flagged in ``keep``, out of the face keep-out, then put back at distance
    ``δs`` from the previous node, so that the strand keeps exactly its length.

    The strands of one call are independent (they follow the guides only), so the
    compiled kernel grows them in parallel, one strand at a time through all its nodes.

    ``out``, when given, is the C-contiguous float32 (n_new, n_points, 3) array the
    strands are written into, and ``out_dirs`` (n_new, n_points - 1, 3) the one their
    segment directions are written into (the diffusion passes the rows of its strand
    store, so no round's strands are copied or traversed again).

    Returns
    -------
    ndarray, shape (n_new, n_points, 3), float32
    """
    n_new = roots.shape[0]
    if out is None:
        out = np.empty((n_new, n_points, 3), np.float32)
    if n_new == 0:
        return out
    grid = head.sdf_grid
    points, dirs, guide_lengths, candidates = _stack_guides(guides)
    g0 = guides[0]
    first_dir = g0.dirs[g0.candidates[:, 0], 0].astype(np.float64)
    if keepout is None:
        keep = np.zeros(n_new, bool)
        frame, shape = np.zeros((4, 3)), np.zeros(4)
        side = np.ones(n_new)
    else:
        keep = np.ones(n_new, bool) if keep is None else np.asarray(keep, bool)
        frame, shape = keepout.frame, keepout.shape
        side = np.where(keepout.to_face(roots)[:, 0] >= 0, 1.0, -1.0)
    _grow_kernel(np.ascontiguousarray(roots, np.float64),
                 np.asarray(lengths, np.float64) / (n_points - 1), first_dir, candidates,
                 np.array([min(g.u, g.candidates.shape[1]) for g in guides], np.int64),
                 np.array([g.weight for g in guides], np.float64),
                 points, dirs, guide_lengths, grid.table,
                 np.asarray(grid.origin, np.float64), float(grid.cell), float(margin),
                 keep, side, frame, shape, out,
                 np.zeros((0, 1, 3), np.float32) if out_dirs is None else out_dirs)
    return out


def _stack_guides(guides: list[_Guide]):
    """The guides' strands in one array and their candidates as (G, n, K) indices into
    it (-1 pads a guide with fewer candidates)."""
    if len(guides) == 1:
        g = guides[0]
        return (np.ascontiguousarray(g.points, np.float32),
                np.ascontiguousarray(g.dirs, np.float32),
                np.ascontiguousarray(g.lengths, np.float64),
                np.ascontiguousarray(g.candidates[None], np.int64))
    k = max(g.candidates.shape[1] for g in guides)
    cand = np.full((len(guides), guides[0].candidates.shape[0], k), -1, np.int64)
    offset = 0
    for i, g in enumerate(guides):
        cand[i, :, :g.candidates.shape[1]] = g.candidates + offset
        offset += g.points.shape[0]
    return (np.concatenate([g.points for g in guides]).astype(np.float32),
            np.concatenate([g.dirs for g in guides]).astype(np.float32),
            np.concatenate([np.asarray(g.lengths, np.float64) for g in guides]), cand)


# ---------------------------------------------------------------------- compiled growth
@numba.njit(cache=True, nogil=True, inline="always")
def _sdf_query(table, origin, cell, x, y, z):
    """Trilinear signed distance and gradient of a head's SDF grid at one point.

    The same rule as the head's grid query: inside the grid trilinear interpolation
    of ``(d, dd/dx, dd/dy, dd/dz)``; beyond it, the border value plus the distance to
    the border, with the direction away from the grid as gradient.
    """
    gx = (x - origin[0]) / cell
    gy = (y - origin[1]) / cell
    gz = (z - origin[2]) / cell
    nx, ny, nz = table.shape[0], table.shape[1], table.shape[2]
    cx = min(max(gx, 0.0), nx - 1.0)
    cy = min(max(gy, 0.0), ny - 1.0)
    cz = min(max(gz, 0.0), nz - 1.0)
    i = min(int(cx), nx - 2)
    j = min(int(cy), ny - 2)
    k = min(int(cz), nz - 2)
    fx, fy, fz = cx - i, cy - j, cz - k
    # Four scalars, not an array: this runs for every node of every strand, and a heap
    # allocation per call cost more than the interpolation.
    d = _trilinear(table, i, j, k, 0, fx, fy, fz)
    ddx = _trilinear(table, i, j, k, 1, fx, fy, fz)
    ddy = _trilinear(table, i, j, k, 2, fx, fy, fz)
    ddz = _trilinear(table, i, j, k, 3, fx, fy, fz)
    dx, dy, dz = (gx - cx) * cell, (gy - cy) * cell, (gz - cz) * cell
    gap = math.sqrt(dx * dx + dy * dy + dz * dz)
    if gap > 0:
        return d + gap, dx / gap, dy / gap, dz / gap
    return d, ddx, ddy, ddz


@numba.njit(cache=True, nogil=True, inline="always")
def _trilinear(table, i, j, k, c, fx, fy, fz):
    """Trilinear interpolation of channel ``c`` of ``table`` in cell (i, j, k)."""
    c00 = table[i, j, k, c] * (1 - fx) + table[i + 1, j, k, c] * fx
    c10 = table[i, j + 1, k, c] * (1 - fx) + table[i + 1, j + 1, k, c] * fx
    c01 = table[i, j, k + 1, c] * (1 - fx) + table[i + 1, j, k + 1, c] * fx
    c11 = table[i, j + 1, k + 1, c] * (1 - fx) + table[i + 1, j + 1, k + 1, c] * fx
    return (c00 * (1 - fy) + c10 * fy) * (1 - fz) + (c01 * (1 - fy) + c11 * fy) * fz


@numba.njit(cache=True, nogil=True)
def _push_point(p, table, origin, cell, margin, iterations):
    """:meth:`Head.push_outside` for one point, in place."""
    for _ in range(iterations):
        d, qx, qy, qz = _sdf_query(table, origin, cell, p[0], p[1], p[2])
        if d >= margin:
            return
        gn = math.sqrt(qx * qx + qy * qy + qz * qz)
        amount = margin - d + 1e-5
        if gn > 1e-9:
            p[0] += amount * qx / gn
            p[1] += amount * qy / gn
            p[2] += amount * qz / gn
        else:
            p[1] += amount


@numba.njit(cache=True, nogil=True)
def _keep_out_of_face(p, root_side, frame, shape):
    """Move a point inside the face keep-out sideways onto its boundary, in place.

    ``frame`` rows: origin, lateral, up and forward unit axes; ``shape``: centre height,
    half-width, half-height and front depth of the elliptic cylinder (see
    :class:`FaceKeepout`).
    """
    a = b = c = 0.0
    for t in range(3):
        d = p[t] - frame[0, t]
        a += d * frame[1, t]
        b += d * frame[2, t]
        c += d * frame[3, t]
    if c <= shape[3]:
        return
    tb = (b - shape[0]) / shape[2]
    if tb * tb >= 1.0:
        return
    half = shape[1] * math.sqrt(1.0 - tb * tb)
    if abs(a) >= half:
        return
    side = root_side if abs(a) < 0.005 else (1.0 if a > 0 else -1.0)
    shift = side * (half + 1e-4) - a
    for t in range(3):
        p[t] += shift * frame[1, t]


@numba.njit(cache=True, nogil=True, parallel=True)
def _grow_kernel(roots, ds, first_dir, candidates, us, weights, points, dirs, lengths,
                 table, origin, cell, margin, keep, root_side, frame, shape, out, out_dirs):
    """Integrate every new strand of a round (eq. 5.8, 6.1), one strand per thread.

    ``candidates`` (G, n, K) index the stacked guide strands (``points``, ``dirs``,
    ``lengths``), -1 padding; guide ``g`` regresses over its ``us[g]`` nearest live
    candidates and weighs in with ``weights[g]``.  Strands are independent within a
    round, so the result does not depend on the thread count.  When ``out_dirs`` has
    a row per strand, each finished strand's segment directions are written there
    (:func:`_segment_directions`, while its nodes are still in cache).
    """
    n_new = roots.shape[0]
    n_points = out.shape[1]
    n_guides, n_cand = candidates.shape[0], candidates.shape[2]
    gravity = _GRAVITY_TURN
    # One index per neighbour (strand, segment) instead of two: the insertion below
    # moves one array less.
    n_seg = dirs.shape[1]
    flat_dirs = dirs.reshape((dirs.shape[0] * n_seg, 3))
    for i in numba.prange(n_new):
        best_d = np.empty(n_cand)
        best_q = np.empty(n_cand, np.int64)   # row of the neighbour's segment in flat_dirs
        cur = roots[i].copy()
        prev = first_dir[i].copy()
        step = ds[i]
        new = np.empty(3)
        direction = np.empty(3)
        # Per candidate, once per strand: its length and node spacing (the candidates'
        # lengths are random reads; the division result is the same every node).
        cand_len = np.empty((n_guides, n_cand))
        cand_sp = np.empty((n_guides, n_cand))
        for g in range(n_guides):
            for jj in range(n_cand):
                j = candidates[g, i, jj]
                length = lengths[j] if j >= 0 else -1.0
                cand_len[g, jj] = length
                cand_sp[g, jj] = max(length / (n_points - 1), 1e-12)
        out[i, 0] = cur
        for k in range(n_points - 1):
            s = k * step
            direction[0] = 0.0
            direction[1] = 0.0
            direction[2] = 0.0
            for g in range(n_guides):
                count = 0
                u = us[g]
                for jj in range(n_cand):
                    length = cand_len[g, jj]
                    if length < s * (1 - 1e-9):   # also skips the -1 padding
                        continue
                    j = candidates[g, i, jj]
                    pos = s / cand_sp[g, jj]
                    i0 = min(max(int(pos), 0), n_points - 2)
                    frac = min(max(pos - i0, 0.0), 1.0)
                    d2 = 0.0
                    for c in range(3):
                        node = points[j, i0, c] + (points[j, i0 + 1, c] - points[j, i0, c]) * frac
                        diff = node - cur[c]
                        d2 += diff * diff
                    # keep the u nearest, sorted (insertion into a short list)
                    if count < u:
                        slot = count
                        count += 1
                    elif d2 < best_d[count - 1]:
                        slot = count - 1
                    else:
                        continue
                    while slot > 0 and best_d[slot - 1] > d2:
                        best_d[slot] = best_d[slot - 1]
                        best_q[slot] = best_q[slot - 1]
                        slot -= 1
                    best_d[slot] = d2
                    best_q[slot] = j * n_seg + i0
                if count == 0:
                    continue
                total_d = 0.0
                for t in range(count):
                    best_d[t] = math.sqrt(best_d[t])
                    total_d += best_d[t]
                total_w = 0.0
                for t in range(count):
                    omega = total_d - best_d[t]
                    best_d[t] = omega * omega
                    total_w += best_d[t]
                for t in range(count):
                    w = best_d[t] / total_w if total_w > 0 else 1.0 / count
                    for c in range(3):
                        direction[c] += weights[g] * w * flat_dirs[best_q[t], c]
            norm = math.sqrt(direction[0] ** 2 + direction[1] ** 2 + direction[2] ** 2)
            if norm > 1e-9:
                for c in range(3):
                    direction[c] /= norm
            else:
                # outgrew every candidate (or they cancel): go on, turning down
                direction[0] = prev[0]
                direction[1] = prev[1] - gravity * step
                direction[2] = prev[2]
                fn = max(math.sqrt(direction[0] ** 2 + direction[1] ** 2
                                   + direction[2] ** 2), 1e-12)
                for c in range(3):
                    direction[c] /= fn
            for c in range(3):
                new[c] = cur[c] + direction[c] * step
            _push_point(new, table, origin, cell, margin, 6)
            if keep[i]:
                _keep_out_of_face(new, root_side[i], frame, shape)
                _push_point(new, table, origin, cell, margin, 6)
            sl = math.sqrt((new[0] - cur[0]) ** 2 + (new[1] - cur[1]) ** 2
                           + (new[2] - cur[2]) ** 2)
            for c in range(3):
                prev[c] = (new[c] - cur[c]) / sl if sl > 0 else direction[c]
                cur[c] += prev[c] * step
            for c in range(3):
                out[i, k + 1, c] = cur[c]
        if out_dirs.shape[0] == n_new:
            _strand_directions(out[i], out_dirs[i])


# ---------------------------------------------------------------------- Alg. 5.1
def _validate_hsd(hsd) -> Strands:
    strokes = getattr(hsd, "strokes", None)
    if not isinstance(strokes, Strands):
        raise InputError(f"expected an HSD with Strands strokes, got {type(hsd).__name__}")
    if strokes.dim != 3:
        raise InputError(f"HSD strokes must be 3D, got dimension {strokes.dim}")
    if len(strokes) == 0:
        raise InputError("the HSD has no strokes to diffuse from")
    if len(strokes) > _MAX_STROKES:
        raise InputError(f"the HSD has {len(strokes)} strokes; at most {_MAX_STROKES} "
                         f"are allowed")
    lengths = strokes.lengths()
    short = np.flatnonzero((strokes.counts < 2) | (lengths <= 1e-6))
    if short.size:
        raise InputError(f"HSD strokes need at least two points and a positive length; "
                         f"stroke(s) {short[:10].tolist()} have none")
    return strokes


def _check_head(head) -> None:
    missing = [name for name in ("roots", "root_normals", "landmarks", "signed_distance",
                                 "sdf_gradient", "push_outside", "sdf_grid")
               if not hasattr(head, name)]
    if missing:
        raise InputError(f"expected a Head, got {type(head).__name__} without "
                         f"{', '.join(missing)}")


def diffuse(hsd, head, options: DiffusionOptions | None = None, *,
            progress: Progress | None = None) -> DiffusionResult:
    """Grow a full head of strands from an HSD (Alg. 5.1), with diagnostics.

    Parameters
    ----------
    hsd : HSD
        The hair shape descriptor: 3D strokes in the head frame, metres, root first.
    head : Head
        The head whose scalp roots are grown and whose SDF keeps strands outside.
    options : DiffusionOptions, optional
        Parameters; defaults to ``DiffusionOptions()`` (10,000 strands, m = 25).
    progress : callable, optional
        ``progress("diffusion", fraction)`` with the fraction of roots grown (0 to 1)
        after every round (:mod:`struct2hair.progress`).

    Returns
    -------
    DiffusionResult
        Strands (``n_points`` nodes each, or resampled at ``step`` metres) and per-root
        diagnostics (round, length, fringe membership).

    Raises
    ------
    InputError
        If the options, the HSD or the head are unusable.

    References
    ----------
    Thesis §5.3: Alg. 5.1 (patch-wise growth), eq. 5.5-5.7 (multiquadric lengths),
    eq. 5.8 (weighted k-NN orientation), §5.3.1 and Table 5.1 (fringe hairs).

    Examples
    --------
    >>> from struct2hair.head import standard_head
    >>> from struct2hair.hsd import HSD
    >>> head = standard_head(n_roots=1000)
    >>> roots, normals = head.roots[:20], head.root_normals[:20]
    >>> strokes = np.stack([roots + t * (0.05 * normals - [0, 0.1, 0])
    ...                     for t in np.linspace(0, 1, 10)], axis=1)
    >>> result = diffuse(HSD(Strands.from_array(strokes)), head,
    ...                  DiffusionOptions(n_strands=1000, n_points=20))
    >>> len(result.strands), bool(result.n_rounds >= 2)
    (1000, True)
    """
    options = options or DiffusionOptions()
    if not isinstance(options, DiffusionOptions):
        raise InputError(f"options must be DiffusionOptions, got {type(options).__name__}")
    strokes = _validate_hsd(hsd)
    _check_head(head)
    n_points = options.n_points
    roots = scalp_roots(head, options.n_strands, options.seed)
    n_roots = roots.shape[0]

    centre_points, centre_lengths = _dense_strokes(strokes, n_points)
    centre_roots = centre_points[:, 0].astype(np.float64)
    target, length_nb, fringe = _root_lengths(roots, head, centre_roots, centre_lengths,
                                              options)
    keepout = FaceKeepout.from_landmarks(head.landmarks) if options.face_keepout else None

    # S: the HSD strokes followed by the strands grown so far, as dense arrays.  Grown
    # strands are written straight into these rows (``row_of_root``), each round's in
    # a space-filling-curve order of their roots: a strand's candidates are the strands
    # rooted nearest it, so neighbouring new strands (grown one after another by a
    # thread) share most of them and find their nodes in cache instead of in memory —
    # at 100,000 strands the store is ~0.25 GB and the growth was memory-bound.
    n_hsd = centre_points.shape[0]
    s_points = np.empty((n_hsd + n_roots, n_points, 3), np.float32)
    s_points[:n_hsd] = centre_points
    s_dirs = np.empty((n_hsd + n_roots, n_points - 1, 3), np.float32)
    s_dirs[:n_hsd] = _segment_directions(centre_points)
    s_lengths = np.empty(n_hsd + n_roots)
    s_lengths[:n_hsd] = centre_lengths
    s_roots = np.empty((n_hsd + n_roots, 3))   # roots of S, contiguous, for the KD-trees
    s_roots[:n_hsd] = centre_roots
    n_s = n_hsd
    curve = _spatial_rank(roots)

    row_of_root = np.empty(n_roots, np.int64)
    round_index = np.full(n_roots, -1, np.int64)
    remaining = np.ones(n_roots, bool)
    rounds_grown: list[int] = []
    timings = {"claims": 0.0, "neighbours": 0.0, "growth": 0.0}
    while remaining.any():
        t0 = time.perf_counter()
        free = np.flatnonzero(remaining)
        m = min(options.patch_size, free.size)
        _, claimed = cKDTree(roots[free]).query(s_roots[:n_s], k=m,
                                                workers=_workers(n_s * m))
        is_claimed = np.zeros(free.size, bool)
        is_claimed[np.asarray(claimed).reshape(-1)] = True   # = np.unique, in O(n)
        new = free[is_claimed]
        new = new[np.argsort(curve[new], kind="stable")]
        t1 = time.perf_counter()
        u = min(direction_neighbour_count(len(rounds_grown), options.u0, options.u_growth,
                                          options.max_direction_neighbours), n_s)
        n_cand = min(_candidate_count(u), n_s)
        _, nb = cKDTree(s_roots[:n_s]).query(roots[new], k=n_cand,
                                             workers=_workers(new.size * n_cand))
        nb = np.asarray(nb, dtype=np.int64).reshape(new.size, n_cand)
        guide = _Guide(nb, u, s_points[:n_s], s_dirs[:n_s], s_lengths[:n_s])
        rows = slice(n_s, n_s + new.size)
        t2 = time.perf_counter()
        _grow_batch(roots[new], target[new], [guide], head, options.margin, n_points,
                    keepout, ~fringe[new], out=s_points[rows], out_dirs=s_dirs[rows])
        timings["claims"] += t1 - t0
        timings["neighbours"] += t2 - t1
        timings["growth"] += time.perf_counter() - t2
        s_lengths[rows] = target[new]
        s_roots[rows] = s_points[rows, 0]   # the stored (float32) root, as before
        row_of_root[new] = np.arange(n_s, n_s + new.size)
        n_s += new.size
        remaining[new] = False
        round_index[new] = len(rounds_grown)
        rounds_grown.append(int(new.size))
        if progress is not None:
            progress("diffusion", float(1.0 - remaining.mean()))

    result = Strands.from_array(s_points[row_of_root])
    if options.step is not None:
        result = result.resample(step=options.step)
    return DiffusionResult(result, roots, round_index, target, length_nb, fringe,
                           rounds_grown, timings)


def _stroke_spacing(head, n_strokes: int) -> float:
    """Root spacing, in metres, of ``n_strokes`` strokes spread evenly over the scalp.

    The head's roots cover the scalp evenly, so ``n`` strokes spread over it sit
    ``sqrt(N / n)`` root spacings apart (N head roots).
    """
    head_roots = np.asarray(head.roots, dtype=np.float64)
    if head_roots.shape[0] < 2:
        return 0.0
    sample = head_roots[:: max(1, head_roots.shape[0] // 2000)]
    spacing = np.median(cKDTree(head_roots).query(sample, k=2)[0][:, 1])
    return float(spacing * math.sqrt(head_roots.shape[0] / max(n_strokes, 1)))


def _relax_uncovered(queries, centre_roots, centre_lengths, lengths, radius: float,
                     covering_roots=None):
    """Lengths of roots far from every centre relaxed toward the centres' median.

    The RBF of a root the HSD does not cover (the back of the head, for a sketch of
    the visible hair) would copy whatever centres happen to be nearest.  Like a kriging
    prediction with a constant mean, the length reverts to the centres' typical
    (median) length with the distance ``d`` to the nearest centre: the weight of the
    interpolated value is 1 up to ``radius`` and ``exp(-((d - radius) / radius)²)``
    beyond it.  Coverage is measured to ``covering_roots`` (default ``centre_roots``):
    every HSD stroke, when the fringe region takes its lengths from its own strokes
    only, since a root beside the fringe is covered even if not by its own side.
    """
    if radius <= 0 or centre_roots.shape[0] < 2:
        return lengths
    covering = centre_roots if covering_roots is None else covering_roots
    d = cKDTree(covering).query(queries)[0]
    w = np.exp(-(np.maximum(d - radius, 0.0) / radius) ** 2)
    return w * lengths + (1 - w) * np.median(centre_lengths)


def _root_lengths(roots, head, centre_roots, centre_lengths, options):
    """Target length per root (§5.3.1), with the fringe region kept apart."""
    kw = dict(n_neighbours=options.n_neighbours, beta=options.rbf_beta, c=options.rbf_c)
    k = min(options.n_neighbours, centre_roots.shape[0])
    radius = options.length_coverage * _stroke_spacing(head, centre_roots.shape[0])
    if not options.fringe_enabled:
        lengths, nb = rbf_lengths(roots, centre_roots, centre_lengths, **kw)
        lengths = _relax_uncovered(roots, centre_roots, centre_lengths, lengths, radius)
        return lengths, nb, np.zeros(roots.shape[0], bool)
    head_roots = np.asarray(head.roots, dtype=np.float64)
    fringe = fringe_mask(roots, head_roots, options.fringe_ratio)
    centre_fringe = fringe_mask(centre_roots, head_roots, options.fringe_ratio)
    lengths = np.empty(roots.shape[0])
    neighbours = np.full((roots.shape[0], k), -1, np.int64)
    for region, centres in ((fringe, centre_fringe), (~fringe, ~centre_fringe)):
        if not region.any():
            continue
        # A side without its own centres (e.g. an HSD with no front stroke) falls back
        # to all of them rather than failing.
        pool = np.flatnonzero(centres) if centres.any() else np.arange(centre_roots.shape[0])
        vals, nb = rbf_lengths(roots[region], centre_roots[pool], centre_lengths[pool], **kw)
        lengths[region] = _relax_uncovered(roots[region], centre_roots[pool],
                                           centre_lengths[pool], vals, radius, centre_roots)
        neighbours[np.flatnonzero(region)[:, None], np.arange(nb.shape[1])] = pool[nb]
    lengths[fringe] *= options.fringe_length
    return lengths, neighbours, fringe


def diffuse_hairstyle(hsd, head, options: DiffusionOptions | None = None, *,
                      progress: Progress | None = None) -> Strands:
    """Grow a full head of strands from an HSD (Alg. 5.1); see :func:`diffuse`.

    Parameters
    ----------
    hsd : HSD
        3D strokes, head frame, metres, root first.
    head : Head
        The head to grow on.
    options : DiffusionOptions, optional
        Parameters (10,000 strands, m = 25 by default).
    progress : callable, optional
        See :func:`diffuse`.

    Returns
    -------
    Strands
        ``options.n_strands`` strands, strand ``i`` rooted at scalp root ``i``.

    References
    ----------
    Thesis §5.3, Alg. 5.1, eq. 5.5-5.8.
    """
    return diffuse(hsd, head, options, progress=progress).strands


def regrow_from_chs(db, source: str, head, options: DiffusionOptions | None = None, *,
                    progress: Progress | None = None) -> Strands:
    """Grow a library hairstyle back from its own HSD, its CHS centres (§5.4.2).

    Parameters
    ----------
    db : CHSDatabase
        The critical hair shape database holding the hairstyle's centres.
    source : str
        Id of the hairstyle in the database.
    head : Head
        The head it grew on.
    options : DiffusionOptions, optional
        Diffusion parameters; ``n_strands`` defaults to the head's root count (clamped
        to the allowed range) so that strand ``i`` grows from head root ``i``.
    progress : callable, optional
        See :func:`diffuse`.

    Returns
    -------
    Strands
        The regrown hairstyle.

    Raises
    ------
    CHSError
        If ``source`` is not in the database.

    References
    ----------
    Thesis §5.4.2: a library hairstyle's HSD is its critical hair shape centres; the
    hairstyle diffused from it is compared with the original.
    """
    from .hsd import hsd_from_chs

    hsd = hsd_from_chs(db, source)
    if options is None:
        n = int(np.clip(len(np.asarray(head.roots)), MIN_STRANDS, MAX_STRANDS))
        options = DiffusionOptions(n_strands=n)
    return diffuse_hairstyle(hsd, head, options, progress=progress)
