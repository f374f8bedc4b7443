"""Applications of the HSD: blending hairstyles and editing them (thesis ch. 6).

Both work on the hair shape descriptor and then diffuse a full head from it (§5.3):

* :func:`blend_hsds` (§6.1, eq. 6.1) mixes ``K`` HSDs with weights ``γ_k`` summing to
  1: follicles are picked near every HSD root, a stroke is grown from each follicle
  along the γ-weighted mix of the HSDs' orientation fields (and with the γ-weighted mix
  of their lengths), and the full head is diffused from those blended strokes;
* :func:`edit_hsd` (§6.2) cuts, extends or curls every stroke, or adds a fringe, by
  cutting HSD strokes or appending strokes to the HSD, as the thesis does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from .diffusion import (
    DiffusionOptions,
    FaceKeepout,
    _candidate_count,
    _grow_batch,
    _Guide,
    _segment_directions,
    _validate_hsd,
    diffuse_hairstyle,
    fringe_mask,
    rbf_lengths,
    scalp_roots,
)
from .errors import InputError
from .hsd import HSD
from .progress import Progress
from .strands import Strands
from .vectors import unitize

__all__ = [
    "blend_hsds",
    "blended_hsd",
    "edit_hsd",
    "cut_strokes",
    "extend_strokes",
    "curl_strokes",
    "fringe_strokes",
]

#: Gravity pull of extended strokes: how far toward -Y the direction turns per unit of
#: extension (0: straight on along the end tangent, 1: straight down at the tip).
_EXTEND_GRAVITY = 0.6
#: Spacing of the nodes appended by an extension or generated for a fringe, in metres.
_EDIT_STEP = 0.004
#: Distance over which a curl's radius ramps up from the root, in metres (the root
#: stays on the scalp).
_CURL_RAMP = 0.015
#: Strokes in a generated fringe.
_FRINGE_STROKES = 16


# ====================================================================== blending (§6.1)
def _check_weights(weights, k: int) -> np.ndarray:
    try:
        w = np.asarray(weights, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise InputError(f"blend weights must be numbers, got {weights!r}") from None
    if w.size != k:
        raise InputError(f"need one blend weight per HSD: {w.size} weights for {k} HSDs")
    if not np.isfinite(w).all() or (w < 0).any():
        raise InputError(f"blend weights must be finite and non-negative, got {w.tolist()}")
    if abs(w.sum() - 1.0) > 1e-6:
        raise InputError(f"blend weights must sum to 1 (eq. 6.1), got {w.tolist()} "
                         f"summing to {w.sum():.6g}")
    return w


def blend_hsds(hsds: Sequence[HSD], weights, head, options: DiffusionOptions | None = None,
               *, follicles_per_root: int = 1, n_neighbours: int = 2,
               progress: Progress | None = None) -> tuple[HSD, Strands]:
    """Blend ``K`` hairstyles through their HSDs and diffuse the result (eq. 6.1).

    1. Follicles ``F``: the ``e = follicles_per_root`` nearest scalp roots of every
       root of every HSD with a non-zero weight (an HSD weighted 0 contributes
       nothing, not even follicles).
    2. From every follicle a stroke is grown (in lockstep, pushed out of the head) with
       ``f'(s) = Σ_k γ_k Σ_j ω_j² r'_j(h_k) / Σ_j ω_j²`` over the ``u = n_neighbours``
       nearest strokes of each HSD ``k`` at the same arc length (eq. 6.1, weights ω of
       eq. 5.8), and the length ``Σ_k γ_k l_k(f)``, ``l_k`` the multiquadric
       interpolation (eq. 5.5-5.7) of HSD ``k``'s stroke lengths.
    3. Those strokes form the blended HSD, from which the full head is diffused (§5.3).

    Parameters
    ----------
    hsds : sequence of HSD
        The hairstyles to blend (at least one).
    weights : sequence of float
        ``γ_k``, non-negative, summing to 1.
    head : Head
        The head.
    options : DiffusionOptions, optional
        Diffusion parameters (also the RBF parameters and the root set).
    follicles_per_root : int
        ``e``: follicles picked per HSD root, at least 1.
    n_neighbours : int
        ``u``: strokes of each HSD the orientation is regressed from, at least 1.
    progress : callable, optional
        ``progress(stage, fraction)``, passed to the diffusion.

    Returns
    -------
    hsd : HSD
        The blended HSD (one stroke per follicle); ``meta["weights"]`` holds γ.
    strands : Strands
        The full-head hairstyle diffused from it.

    Raises
    ------
    InputError
        If there is no HSD, the weights do not match, are negative or do not sum to 1.

    References
    ----------
    Thesis §6.1, eq. 6.1 (orientation blending), §5.3 (diffusion).

    Examples
    --------
    >>> # hsd, strands = blend_hsds([hsd_a, hsd_b], [0.3, 0.7], standard_head())
    """
    options = options or DiffusionOptions()
    hsd = blended_hsd(hsds, weights, head, options, follicles_per_root=follicles_per_root,
                      n_neighbours=n_neighbours)
    return hsd, diffuse_hairstyle(hsd, head, options, progress=progress)


def blended_hsd(hsds: Sequence[HSD], weights, head, options: DiffusionOptions | None = None,
                *, follicles_per_root: int = 1, n_neighbours: int = 2) -> HSD:
    """The blended HSD of :func:`blend_hsds` (steps 1 and 2), without the diffusion.

    Parameters and errors as :func:`blend_hsds`.

    Returns
    -------
    HSD
        One stroke per follicle, grown along the γ-weighted orientation field (eq. 6.1).

    References
    ----------
    Thesis §6.1, eq. 6.1.
    """
    hsds = list(hsds)
    if not hsds:
        raise InputError("blending needs at least one HSD")
    gamma = _check_weights(weights, len(hsds))
    for name, value, lo in (("follicles_per_root", follicles_per_root, 1),
                            ("n_neighbours", n_neighbours, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
            raise InputError(f"{name} must be an integer >= {lo}, got {value!r}")
    options = options or DiffusionOptions()
    strokes = [_validate_hsd(h) for h in hsds]
    roots = scalp_roots(head, options.n_strands, options.seed)
    n_points = options.n_points
    active = np.flatnonzero(gamma > 0)

    tree = cKDTree(roots)
    e = int(min(follicles_per_root, roots.shape[0]))
    picked = [np.asarray(tree.query(strokes[k].roots, k=e)[1]).reshape(-1) for k in active]
    follicles = np.unique(np.concatenate(picked))
    f_roots = roots[follicles]

    lengths = np.zeros(follicles.size)
    guides = []
    for k in active:
        dense = strokes[k].resample(count=n_points).as_array().astype(np.float32)
        stroke_lengths = strokes[k].lengths()
        lk, _ = rbf_lengths(f_roots, dense[:, 0], stroke_lengths,
                            n_neighbours=options.n_neighbours, beta=options.rbf_beta,
                            c=options.rbf_c)
        lengths += gamma[k] * lk
        u = int(min(n_neighbours, dense.shape[0]))
        n_cand = int(min(_candidate_count(u), dense.shape[0]))
        nb = np.asarray(cKDTree(dense[:, 0]).query(f_roots, k=n_cand)[1], np.int64)
        guides.append(_Guide(nb.reshape(follicles.size, n_cand), u, dense,
                             _segment_directions(dense), stroke_lengths, float(gamma[k])))
    keepout = FaceKeepout.from_landmarks(head.landmarks) if options.face_keepout else None
    blended = _grow_batch(f_roots, lengths, guides, head, options.margin, n_points, keepout)
    provenance = [{"source": "blend", "follicle": int(i), "distance": 0.0} for i in follicles]
    meta = {"kind": "blend", "weights": gamma.tolist(),
            "sources": [h.meta.get("source") for h in hsds],
            "follicles_per_root": e, "n_neighbours": int(n_neighbours)}
    return HSD(Strands.from_array(blended), provenance, meta)


# ====================================================================== editing (§6.2)
def cut_strokes(strokes: Strands, fraction) -> Strands:
    """Cut every stroke to ``fraction`` of its length (the root part is kept).

    Parameters
    ----------
    strokes : Strands
        Strokes, root first.
    fraction : float or array_like, shape (S,)
        Kept fraction of the length per stroke, in (0, 1].

    Returns
    -------
    Strands
        Every stroke's polyline up to arc length ``fraction * length``; the new tip is
        interpolated on the segment where the cut falls, so the new length is exact.

    Examples
    --------
    >>> s = Strands.from_list([[[0, 0, 0], [0, 1, 0], [0, 2, 0]]])
    >>> cut_strokes(s, 0.25).lengths().tolist()
    [0.5]
    """
    frac = np.broadcast_to(np.asarray(fraction, dtype=np.float64), (len(strokes),))
    if not np.isfinite(frac).all() or (frac <= 0).any() or (frac > 1).any():
        raise InputError(f"cut fractions must be in (0, 1], got {np.unique(frac)[:5].tolist()}")
    if len(strokes) == 0:
        return strokes.copy()
    cum = strokes.cumulative_lengths()
    owner = strokes.strand_index()
    target = (frac * strokes.lengths())[owner]
    keep = cum < target - 1e-12
    keep[strokes.offsets[:-1]] = True  # the root stays
    kept_counts = np.add.reduceat(keep.astype(np.int64), strokes.offsets[:-1])
    last_kept = strokes.offsets[:-1] + kept_counts - 1        # global index of last kept
    nxt = np.minimum(last_kept + 1, strokes.offsets[1:] - 1)
    p = strokes.points.astype(np.float64)
    seg = np.linalg.norm(p[nxt] - p[last_kept], axis=1)
    remaining = frac * strokes.lengths() - cum[last_kept]
    t = np.where(seg > 0, np.clip(remaining / np.where(seg > 0, seg, 1), 0, 1), 0)
    tips = p[last_kept] + t[:, None] * (p[nxt] - p[last_kept])
    new_counts = kept_counts + 1
    offsets = np.concatenate([[0], np.cumsum(new_counts)])
    out = np.empty((offsets[-1], 3))
    body = np.ones(offsets[-1], bool)
    body[offsets[1:] - 1] = False
    out[body] = p[keep]
    out[offsets[1:] - 1] = tips
    return Strands(out, offsets)


def extend_strokes(strokes: Strands, fraction: float, head=None, *,
                   gravity: float = _EXTEND_GRAVITY, margin: float = 0.002) -> Strands:
    """Lengthen every stroke by ``fraction`` of its length, falling under gravity.

    The extension continues from the tip along the stroke's end direction, turning
    toward ``-Y`` (down) as it grows; with a head, every new node is pushed out of it and
    put back at the step distance, so the added length is exact.

    Parameters
    ----------
    strokes : Strands
        Strokes, root first, at least two points each.
    fraction : float
        Added length as a fraction of each stroke's length, > 0.
    head : Head, optional
        Keeps the extension outside the head.
    gravity : float
        How far the direction turns down over the extension, in [0, 1].
    margin : float
        Distance kept from the head, in metres.

    Returns
    -------
    Strands
        Each stroke with ``(1 + fraction) * length``.
    """
    fraction = float(fraction)
    if len(strokes) == 0:
        return strokes.copy()
    lengths = strokes.lengths()
    added = fraction * lengths
    n_new = int(np.clip(math.ceil(added.max() / _EDIT_STEP), 2, 400))
    step = added / n_new
    tips = strokes.tips.astype(np.float64)
    prev = strokes.points[np.maximum(strokes.offsets[1:] - 2, 0)].astype(np.float64)
    heading = unitize(tips - prev, fallback=np.array([0.0, -1.0, 0.0]))
    down = np.array([0.0, -1.0, 0.0])
    current = tips
    nodes = []
    for j in range(1, n_new + 1):
        w = gravity * j / n_new
        direction = unitize((1 - w) * heading + w * down, fallback=down)
        candidate = current + direction * step[:, None]
        if head is not None:
            pushed = np.asarray(head.push_outside(candidate, margin=margin), np.float64)
            direction = unitize(pushed - current, fallback=direction)
            candidate = current + direction * step[:, None]
        current = candidate
        nodes.append(current)
    extension = np.stack(nodes, axis=1)                            # (S, n_new, 3)
    return _append_dense(strokes, extension)


def curl_strokes(strokes: Strands, radius: float, *, pitch: float | None = None,
                 head=None, margin: float = 0.002) -> Strands:
    """Curl every stroke: a helix of ``radius`` around its path, same fibre length.

    The offset ``radius (cos(2πs/λ) n(s) + sin(2πs/λ) b(s))`` is added along a
    rotation-minimising frame ``(n, b)`` of the stroke (the radius ramping up over the
    first 1.5 cm so the root stays put); the curled stroke is then cut back to the
    stroke's length, as a real curled fibre keeps its length and shortens its span.

    Parameters
    ----------
    strokes : Strands
        Strokes, root first.
    radius : float
        Helix radius, in metres, > 0.
    pitch : float, optional
        Helix pitch ``λ`` (arc length per turn), in metres; defaults to 5 radii.
    head : Head, optional
        Keeps the curled strokes outside the head.
    margin : float
        Distance kept from the head, in metres.

    Returns
    -------
    Strands
        Curled strokes with the original lengths.
    """
    radius = float(radius)
    pitch = 5.0 * radius if pitch is None else float(pitch)
    if len(strokes) == 0:
        return strokes.copy()
    lengths = strokes.lengths()
    n = int(np.clip(math.ceil(lengths.max() / min(_EDIT_STEP, pitch / 12)), 8, 2000))
    dense = strokes.resample(count=n).as_array().astype(np.float64)     # (S, n, 3)
    tangent = unitize(np.gradient(dense, axis=1), fallback=np.array([0.0, -1.0, 0.0]))
    normal = _rotation_minimising_normals(tangent)
    binormal = np.cross(tangent, normal)
    s = np.linspace(0.0, 1.0, n)[None, :] * lengths[:, None]           # arc length (S, n)
    phase = 2 * np.pi * s / pitch
    amplitude = radius * np.clip(s / _CURL_RAMP, 0, 1)
    curled = dense + amplitude[..., None] * (np.cos(phase)[..., None] * normal
                                             + np.sin(phase)[..., None] * binormal)
    if head is not None:
        flat = np.asarray(head.push_outside(curled[:, 1:].reshape(-1, 3), margin=margin))
        curled[:, 1:] = flat.reshape(curled.shape[0], n - 1, 3)
    out = Strands.from_array(curled)
    return cut_strokes(out, np.clip(lengths / np.maximum(out.lengths(), 1e-12), 1e-9, 1))


def fringe_strokes(head, *, ratio: float = 0.2, db=None, count: int = _FRINGE_STROKES,
                   seed: int = 0, margin: float = 0.002) -> Strands:
    """Front strokes for a fringe: CHS fringe centres, or grown over the forehead.

    With a CHS database, its centres rooted in the fringe region (the front ``ratio`` of
    the scalp, :func:`~struct2hair.diffusion.fringe_mask`) that hang down in front of the
    forehead (tip lower than the root and ahead of it, ending above the eyes' height)
    are the candidates; ``count`` of them are drawn.  Without one (or without such
    centres), strokes are grown from ``count`` evenly spread fringe roots: forward, then
    falling over the forehead to 1 cm above the eyebrows (landmarks 17-26), kept outside
    the head.

    Parameters
    ----------
    head : Head
        The head (roots, normals, landmarks, SDF).
    ratio : float
        Fraction of the scalp forming the fringe region, in (0, 1).
    db : CHSDatabase, optional
        Source of fringe centres.
    count : int
        Strokes wanted, at least 1.
    seed : int
        Seed of the draw.
    margin : float
        Distance kept from the head, in metres.

    Returns
    -------
    Strands
        Fringe strokes, root first, metres.

    References
    ----------
    Thesis §6.2 (adding fringe hair by appending fringe strokes) and §5.3.1.
    """
    rng = np.random.default_rng(seed)
    head_roots = np.asarray(head.roots, dtype=np.float64)
    brow_y = float(np.asarray(head.landmarks)[17:27, 1].mean()) + 0.01
    if db is not None and len(db) > 0:
        pts = np.asarray(db.points, dtype=np.float64)
        front = fringe_mask(pts[:, 0], head_roots, ratio)
        tips = pts[:, -1]
        hangs = (tips[:, 1] < pts[:, 0, 1]) & (tips[:, 2] > pts[:, 0, 2]) & \
                (tips[:, 1] > brow_y - 0.03)
        pool = np.flatnonzero(front & hangs)
        if pool.size:
            chosen = rng.choice(pool, size=min(count, pool.size), replace=False)
            return Strands.from_array(pts[np.sort(chosen)])
    region = np.flatnonzero(fringe_mask(head_roots, head_roots, ratio))
    if region.size == 0:
        raise InputError(f"the fringe region (ratio {ratio}) holds no scalp root")
    picks = _spread(head_roots[region], min(count, region.size), rng)
    start = head_roots[region[picks]]
    normal = unitize(np.asarray(head.root_normals, np.float64)[region[picks]],
                   fallback=np.array([0.0, 0.0, 1.0]))
    heading = unitize(normal + np.array([0.0, 0.0, 0.6]), fallback=np.array([0.0, 0.0, 1.0]))
    current = start.copy()
    nodes = [current]
    done = np.zeros(len(start), bool)
    stop_at = np.full(len(start), -1)
    max_steps = 80
    for j in range(1, max_steps + 1):
        heading = unitize(heading + np.array([0.0, -0.18, 0.02]), fallback=heading)
        candidate = current + heading * _EDIT_STEP
        pushed = np.asarray(head.push_outside(candidate, margin=margin), np.float64)
        current = np.where(done[:, None], current, pushed)
        nodes.append(current)
        reached = ~done & (current[:, 1] <= brow_y)
        stop_at[reached] = j
        done |= reached
        if done.all():
            break
    stop_at[stop_at < 0] = len(nodes) - 1
    dense = np.stack(nodes, axis=1)
    return Strands.from_list([dense[i, :max(stop_at[i], 1) + 1] for i in range(len(start))])


def edit_hsd(hsd: HSD, *, cut: float | None = None, extend: float | None = None,
             curl: float | None = None, fringe: bool = False, db=None, head=None,
             seed: int = 0, fringe_ratio: float = 0.2, curl_pitch: float | None = None
             ) -> HSD:
    """Edit a hairstyle through its HSD (§6.2): cut, extend, curl or add a fringe.

    Edits apply in the order cut, extend, curl, fringe; re-diffuse the returned HSD
    (:func:`~struct2hair.diffusion.diffuse_hairstyle`) for the full head.

    Parameters
    ----------
    hsd : HSD
        The descriptor to edit.
    cut : float, optional
        Keep this fraction of every stroke's length, in (0, 1].
    extend : float, optional
        Add this fraction of every stroke's length, in (0, 5]; the tip continues along
        its end direction and falls under gravity.
    curl : float, optional
        Helix radius, in metres, in (0, 0.05]: every stroke winds around its old path
        (pitch ``curl_pitch``, default 5 radii) and keeps its length.
    fringe : bool
        Add a fringe: strokes from the CHS database's fringe centres (``db``) or grown
        over the forehead, appended to the HSD; the existing strokes rooted in the
        fringe region are cut to the fringe's length.  Needs ``head``.
        ``meta["fringe_ratio"]`` records the region for the re-diffusion.
    db : CHSDatabase, optional
        Source of fringe strokes.
    head : Head, optional
        Keeps edited strokes outside the head; required for ``fringe``.
    seed : int
        Seed of random draws (fringe strokes).
    fringe_ratio : float
        Fringe region as a fraction of the scalp, in (0, 1).
    curl_pitch : float, optional
        Arc length per curl turn, in metres.

    Returns
    -------
    HSD
        The edited descriptor; ``meta["edits"]`` lists the edits applied, appended
        strokes have provenance ``{"source": "edit:fringe"}``.

    Raises
    ------
    InputError
        If no edit is asked for, a value is out of range, or ``fringe`` has no head.

    References
    ----------
    Thesis §6.2 (hairstyle editing by HSD manipulation), Fig. 6.2.

    Examples
    --------
    >>> hsd = HSD(Strands.from_list([[[0, 0.1, 0], [0, 0.0, 0.0]]]))
    >>> round(float(edit_hsd(hsd, cut=0.5).strokes.lengths()[0]), 6)
    0.05
    """
    if not isinstance(hsd, HSD):
        raise InputError(f"expected an HSD, got {type(hsd).__name__}")
    strokes = _validate_hsd(hsd)
    if cut is None and extend is None and curl is None and not fringe:
        raise InputError("no edit asked for: give cut, extend, curl or fringe")
    _check_range("cut", cut, 0.0, 1.0)
    _check_range("extend", extend, 0.0, 5.0)
    _check_range("curl", curl, 0.0, 0.05)
    if curl_pitch is not None:
        _check_range("curl_pitch", curl_pitch, 0.0, 1.0)
    if fringe:
        _check_range("fringe_ratio", fringe_ratio, 0.0, 1.0, closed_hi=False)
        if head is None:
            raise InputError("adding a fringe needs the head (its front roots and brows)")
    provenance = [dict(p) for p in hsd.provenance]
    meta = dict(hsd.meta)
    edits = list(meta.get("edits", []))
    if cut is not None:
        strokes = cut_strokes(strokes, cut)
        edits.append({"cut": float(cut)})
    if extend is not None:
        strokes = extend_strokes(strokes, extend, head)
        edits.append({"extend": float(extend)})
    if curl is not None:
        strokes = curl_strokes(strokes, curl, pitch=curl_pitch, head=head)
        edits.append({"curl": float(curl), "pitch": curl_pitch or 5.0 * float(curl)})
    if fringe:
        added = fringe_strokes(head, ratio=fringe_ratio, db=db, seed=seed)
        added = added.resample(count=int(max(strokes.counts.max(), 2)))
        in_front = fringe_mask(strokes.roots, head.roots, fringe_ratio)
        if in_front.any():
            limit = float(added.lengths().max())
            keep = np.minimum(1.0, limit / np.maximum(strokes.lengths(), 1e-12))
            strokes = cut_strokes(strokes, np.where(in_front, keep, 1.0))
        strokes = Strands.concat([strokes, added])
        provenance += [{"source": "edit:fringe", "distance": 0.0} for _ in range(len(added))]
        edits.append({"fringe": True, "ratio": float(fringe_ratio), "strokes": len(added),
                      "from_chs": db is not None})
        meta["fringe_ratio"] = float(fringe_ratio)
    meta["edits"] = edits
    return HSD(strokes, provenance, meta)


# ====================================================================== helpers
def _check_range(name: str, value, lo: float, hi: float, *, closed_hi: bool = True) -> None:
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
        raise InputError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= lo or v > hi or (not closed_hi and v == hi):
        raise InputError(f"{name} must be in ({lo}, {hi}{']' if closed_hi else ')'}, "
                         f"got {value}")


def _rotation_minimising_normals(tangent: np.ndarray) -> np.ndarray:
    """Normals of a rotation-minimising frame along dense strokes (double reflection).

    Parameters
    ----------
    tangent : ndarray, shape (S, n, 3)
        Unit tangents.

    Returns
    -------
    ndarray, shape (S, n, 3)
        Unit normals, each perpendicular to its tangent, turning as little as possible.

    References
    ----------
    Wang, Jüttler, Zheng and Liu (2008), Computation of rotation minimizing frames.
    """
    s, n, _ = tangent.shape
    ref = np.where(np.abs(tangent[:, 0, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    first = unitize(np.cross(tangent[:, 0], ref), fallback=np.array([1.0, 0.0, 0.0]))
    normals = np.empty_like(tangent)
    normals[:, 0] = first
    for i in range(n - 1):
        t0, t1, r0 = tangent[:, i], tangent[:, i + 1], normals[:, i]
        # Reflect the frame across the bisector plane of the tangents, then across the
        # plane of the new tangent: the rotation about the tangent is minimal.
        v1 = t1 - t0
        c1 = np.maximum(np.sum(v1 * v1, axis=1, keepdims=True), 1e-24)
        r_l = r0 - (2 / c1) * np.sum(v1 * r0, axis=1, keepdims=True) * v1
        t_l = t0 - (2 / c1) * np.sum(v1 * t0, axis=1, keepdims=True) * v1
        v2 = t1 - t_l
        c2 = np.maximum(np.sum(v2 * v2, axis=1, keepdims=True), 1e-24)
        r1 = r_l - (2 / c2) * np.sum(v2 * r_l, axis=1, keepdims=True) * v2
        r1 -= np.sum(r1 * t1, axis=1, keepdims=True) * t1
        normals[:, i + 1] = unitize(r1, fallback=r0)
    return normals


def _spread(points: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``count`` evenly spread points (farthest-point from a random start)."""
    chosen = [int(rng.integers(points.shape[0]))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(count - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(points - points[nxt], axis=1))
    return np.array(chosen, dtype=np.int64)


def _append_dense(strokes: Strands, extension: np.ndarray) -> Strands:
    """Append ``extension[i]`` (n_new, 3) after the tip of stroke ``i``."""
    n_new = extension.shape[1]
    counts = strokes.counts + n_new
    offsets = np.concatenate([[0], np.cumsum(counts)])
    out = np.empty((offsets[-1], 3))
    local = np.arange(offsets[-1]) - np.repeat(offsets[:-1], counts)
    owner = np.repeat(np.arange(len(strokes)), counts)
    old = local < strokes.counts[owner]
    out[old] = strokes.points
    out[~old] = extension.reshape(-1, 3)
    return Strands(out, offsets)
