"""2D hair strand tracing, connection and root-to-tip orientation (thesis ch. 4).

The orientation field of a portrait is converted into 2D strands by growing a curve from
regularly spaced seeds in both directions along the field (Algorithm 4.1, §4.2).  The
tracing loop is a compiled numba kernel, parallel over tracers, with the bilinear sampling
of the doubled-angle field inside it (:func:`_trace_kernel`); the numpy version that
advances all tracers together as arrays (:func:`_trace_lockstep`) is kept as its tested
reference.  Seeds go in batches in confidence order and each batch skips the seeds that
already lie on accepted strands, since many seeds trace the same curve; the traced curves
are de-duplicated greedily with an occupancy grid (longest first).  Segments cut by
occlusion or bad illumination are then joined with the asymmetric end-to-end distance of
eq. 4.16 (§4.3.1), and each strand is turned so it runs from its root to its tip.

Conventions (docs/ARCHITECTURE.md): points are ``(u, v)`` pixels, ``u`` the column and
``v`` the row; an orientation angle ``θ`` in ``[0, π)`` is the undirected direction
``±(cos θ, sin θ)``.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial import cKDTree

from .errors import InputError
from .masks import as_mask
from .strands import Strands

__all__ = [
    "DEFAULT_C_LOW",
    "TracingParameters",
    "seed_points",
    "trace_strands",
    "connect_strands",
    "orient_root_to_tip",
    "upper_centroid",
]

#: Default confidence threshold ``c_low`` of Algorithm 4.1, in the units of the field's
#: ``confidence``.  :mod:`struct2hair.orientation` divides the eq. 4.15 confidence by its
#: mean over the hair, so 1.0 is the average confidence of the portrait's hair: the thesis
#: sets ``c_low = 1.0`` ("relatively high compared to Chai et al. 2012") to keep only
#: well-defined wisps, and on the mean-normalised scale that is exactly the same choice.
DEFAULT_C_LOW = 1.0

#: Largest number of seeds traced in lockstep at once; seeds beyond it are traced in
#: further batches (which also skip seeds already covered by accepted strands).
_BATCH_SEEDS = 256
#: Batch of the numpy lockstep reference tracer, whose per-step overhead wants big batches.
_NUMPY_BATCH_SEEDS = 4096
#: Threads of the parallel tracing kernel.  A batch is a few ms of work: on the 2-core
#: machine the parallel launch and spin-wait of a second thread cost more CPU (and, under
#: load, more wall-clock) time than they save (docs/sketch.md), so one by default.
_TRACE_THREADS = 1
#: Bound on the points a batch may record (≈ 24 bytes each): long traces on a large
#: image get smaller batches instead of an unbounded allocation.
_MAX_BATCH_POINTS = 8_000_000


@dataclass(frozen=True)
class TracingParameters:
    """The parameters of :func:`trace_strands`, resolved to absolute values.

    Attributes
    ----------
    seed_spacing : float
        Distance between seeds on the grid, in pixels.
    step : float
        Tracing step, in pixels.
    c_low : float
        Confidence threshold, in the units of the field's ``confidence`` array.
    theta_max : float
        Largest bend per step (radians) accepted to leave the uncertain state.
    max_turn : float
        A bend per step larger than this in a confident region ends a strand (a sharp
        reversal: a parting, a crossing wisp), radians.
    safe_points : int
        Steps a tracer may take through uncertain pixels before it stops.
    max_length, min_length : float
        Longest traced length per direction and shortest kept strand, in pixels.
    overlap_radius : float
        Pixels within this distance of an accepted strand count as covered, in pixels.
    max_overlap : float
        A strand with more than this fraction of its points covered is a duplicate.
    """

    seed_spacing: float
    step: float
    c_low: float
    theta_max: float
    max_turn: float
    safe_points: int
    max_length: float
    min_length: float
    overlap_radius: float
    max_overlap: float

    def to_dict(self) -> dict:
        return {k: (int(v) if k == "safe_points" else float(v))
                for k, v in self.__dict__.items()}


# ---------------------------------------------------------------------------- field access
def _field_arrays(field, mask=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate an orientation field; return ``theta``, ``confidence`` and the hair mask.

    ``field`` is any object with ``theta`` and ``confidence`` (H, W) arrays, such as
    :class:`struct2hair.orientation.OrientationField`; ``theta`` is NaN outside the hair.
    """
    if not (hasattr(field, "theta") and hasattr(field, "confidence")):
        raise InputError("field must have 'theta' and 'confidence' arrays "
                         "(an OrientationField from struct2hair.orientation)")
    theta = np.asarray(field.theta, dtype=np.float32)
    conf = np.asarray(field.confidence, dtype=np.float32)
    if theta.ndim != 2 or theta.shape != conf.shape:
        raise InputError(f"field theta {theta.shape} and confidence {conf.shape} must be "
                         "(H, W) arrays of the same shape")
    if min(theta.shape) < 2:
        raise InputError(f"orientation field of shape {theta.shape} is too small to trace")
    valid = np.isfinite(theta)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != theta.shape:
            raise InputError(f"mask of shape {mask.shape} does not match the orientation "
                             f"field of shape {theta.shape}")
        # The one mask convention: bool, 0/1, 0/255 or alpha, cut at half coverage.
        valid &= as_mask(mask, what="the tracing mask")
    return theta, np.where(np.isfinite(conf), conf, 0.0).astype(np.float32), valid


def _sampling_stack(theta: np.ndarray, confidence: np.ndarray,
                    valid: np.ndarray) -> np.ndarray:
    """(H·W, 4) table of the doubled-angle vector, confidence and inside flag.

    The undirected angle is interpolated through its doubled-angle vector
    ``(cos 2θ, sin 2θ)``, which is continuous across the wrap-around at 0 ≡ π.
    """
    stack = np.zeros((theta.size, 4), np.float32)
    inside = np.flatnonzero(valid)  # only the hair pixels need the trigonometry
    doubled = 2.0 * theta.reshape(-1)[inside].astype(np.float64)
    stack[inside, 0] = np.cos(doubled)
    stack[inside, 1] = np.sin(doubled)
    stack[inside, 2] = confidence.reshape(-1)[inside]
    stack[inside, 3] = 1.0
    return stack


def _bilinear(table: np.ndarray, shape: tuple[int, int], u: np.ndarray,
              v: np.ndarray) -> np.ndarray:
    """Bilinear samples of a flattened (H·W, C) ``table`` at pixel positions ``(u, v)``.

    Positions are clamped to the image; callers stop tracers that leave it.
    """
    h, w = shape
    u = np.clip(u, 0.0, w - 1.000001)
    v = np.clip(v, 0.0, h - 1.000001)
    u0 = u.astype(np.int64)
    v0 = v.astype(np.int64)
    fu = (u - u0)[:, None]
    fv = (v - v0)[:, None]
    i = v0 * w + u0
    top = table[i]
    top += (table[i + 1] - top) * fu
    bottom = table[i + w]
    bottom += (table[i + w + 1] - bottom) * fu
    top += (bottom - top) * fv
    return top


def _directions_from_doubled(c2: np.ndarray, s2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit direction ``(cos θ, sin θ)`` of the doubled-angle vector ``(cos 2θ, sin 2θ)``.

    Half-angle formulas instead of ``θ = ½ atan2``: ``cos θ = √((1 + cos 2θ) / 2)``,
    ``sin θ = ±√((1 − cos 2θ) / 2)`` with the sign of ``sin 2θ``, so θ ∈ (−π/2, π/2]; a
    zero vector (no orientation) gives θ = 0.
    """
    r = np.hypot(c2, s2)
    c = np.divide(c2, r, out=np.ones_like(r), where=r > 0)
    du = np.sqrt(np.maximum(0.5 * (1.0 + c), 0.0))
    dv = np.sqrt(np.maximum(0.5 * (1.0 - c), 0.0))
    dv[s2 < 0] *= -1.0
    return du, dv


# ---------------------------------------------------------------------------- seeds
def seed_points(valid: np.ndarray, spacing: float = 5.0, *, confidence=None,
                min_confidence: float | None = None) -> np.ndarray:
    """Seeds on a regular grid inside the hair, ``(N, 2)`` float ``(u, v)`` pixels.

    Parameters
    ----------
    valid : (H, W) bool array
        Hair pixels (where the orientation field is defined).
    spacing : float
        Grid spacing, in pixels (thesis §4.2: "placing seed point among every 5 pixels").
    confidence : (H, W) array, optional
        Confidence map; with ``min_confidence`` only seeds where it reaches that value are
        kept.
    min_confidence : float, optional
        Absolute confidence a seed needs.

    Returns
    -------
    ndarray of shape (N, 2), float64
        Seed positions, ordered by decreasing confidence when ``confidence`` is given
        (the most reliable curves are traced first), else row by row.

    Examples
    --------
    >>> seed_points(np.ones((10, 10), bool), 5).tolist()
    [[2.0, 2.0], [7.0, 2.0], [2.0, 7.0], [7.0, 7.0]]
    """
    valid = np.asarray(valid, dtype=bool)
    spacing = float(spacing)
    if not np.isfinite(spacing) or spacing < 1.0:
        raise InputError(f"seed spacing must be at least 1 pixel, got {spacing}")
    h, w = valid.shape
    off = spacing / 2.0
    rows = np.arange(off, h, spacing).astype(np.int64)
    cols = np.arange(off, w, spacing).astype(np.int64)
    vv, uu = np.meshgrid(rows, cols, indexing="ij")
    keep = valid[vv, uu]
    if confidence is not None and min_confidence is not None:
        keep &= np.asarray(confidence)[vv, uu] >= min_confidence
    seeds = np.stack([uu[keep], vv[keep]], axis=1).astype(np.float64)
    if confidence is not None and seeds.size:
        c = np.asarray(confidence)[vv[keep], uu[keep]]
        seeds = seeds[np.argsort(-c, kind="stable")]
    return seeds


# ---------------------------------------------------------------------------- tracing
def _resolve_parameters(shape, *, seed_spacing, step, c_low, theta_max, max_turn,
                        safe_points, max_length, min_length, overlap_radius,
                        max_overlap) -> TracingParameters:
    for name, value, lo in (("seed_spacing", seed_spacing, 1.0), ("step", step, 0.05)):
        if not np.isfinite(value) or value < lo:
            raise InputError(f"{name} must be at least {lo} pixel, got {value}")
    if not (0.0 < theta_max <= np.pi / 2):
        raise InputError(f"theta_max must be in (0, π/2] radians, got {theta_max}")
    if not (0.0 < max_turn <= np.pi / 2):
        raise InputError(f"max_turn must be in (0, π/2] radians, got {max_turn}")
    if int(safe_points) < 1:
        raise InputError(f"safe_points must be at least 1, got {safe_points}")
    if not (np.isfinite(c_low) and c_low >= 0):
        raise InputError(f"c_low must be a non-negative number, got {c_low}")
    if not (0.0 < max_overlap <= 1.0):
        raise InputError(f"max_overlap must be in (0, 1], got {max_overlap}")
    max_len = float(max(shape)) if max_length is None else float(max_length)
    min_len = 2.0 * seed_spacing if min_length is None else float(min_length)
    if not (max_len > 0 and np.isfinite(max_len)):
        raise InputError(f"max_length must be a positive number of pixels, got {max_length}")
    if max_len > 8 * max(shape):  # a trace circling in a vortex would run that long
        raise InputError(f"max_length {max_len:g} px exceeds 8 times the image's larger "
                         f"side ({8 * max(shape)} px)")
    if min_len < 0:
        raise InputError(f"min_length must be >= 0 pixels, got {min_length}")
    radius = float(overlap_radius)
    if not (np.isfinite(radius) and radius >= 0):
        raise InputError(f"overlap_radius must be >= 0 pixels, got {overlap_radius}")
    return TracingParameters(
        seed_spacing=float(seed_spacing), step=float(step), c_low=float(c_low),
        theta_max=float(theta_max), max_turn=float(max_turn), safe_points=int(safe_points),
        max_length=max_len, min_length=min_len, overlap_radius=radius,
        max_overlap=float(max_overlap))


def _trace_lockstep(table, shape, seeds, directions, params: TracingParameters):
    """Advance every tracer at once following Algorithm 4.1.

    Parameters
    ----------
    table : (H·W, 4) float32
        :func:`_sampling_stack` output.
    seeds : (T, 2) float64
        Start of every tracer (each seed appears twice, once per direction).
    directions : (T, 2) float64
        Initial unit direction of every tracer.

    Returns
    -------
    steps : (K,) int64, tracer : (K,) int64, points : (K, 2) float32
        Every recorded point with its step number (1-based) and tracer, in step order.
    counts : (T,) int64
        Points kept per tracer after the trailing extrapolated (uncertain) run is cut.

    References
    ----------
    Thesis Algorithm 4.1: in the certain state a pixel with ``C < c_low`` switches to the
    uncertain state, keeps the previous direction and spends one safe point; in the
    uncertain state the tracer recovers when ``C > c_low`` or the bend is below
    ``θ_max``, otherwise it keeps extrapolating; it stops when the safe points are spent.
    """
    h, w = shape
    n = seeds.shape[0]
    pu, pv = seeds[:, 0].copy(), seeds[:, 1].copy()
    du, dv = directions[:, 0].copy(), directions[:, 1].copy()
    certain = np.ones(n, bool)
    budget = np.full(n, params.safe_points, np.int64)
    last_certain = np.zeros(n, np.int64)  # last step whose direction came from the field
    taken = np.zeros(n, np.int64)
    active = np.arange(n)
    max_steps = int(np.ceil(params.max_length / params.step))
    cos_turn = np.cos(params.max_turn)
    cos_theta_max = np.cos(params.theta_max)
    step = params.step
    rec_step, rec_tracer, rec_u, rec_v = [], [], [], []
    for k in range(1, max_steps + 1):
        if active.size == 0:
            break
        u, v = pu[active], pv[active]
        prev_u, prev_v = du[active], dv[active]
        sample = _bilinear(table, shape, u, v)
        inside = (sample[:, 3] >= 0.5) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
        fu, fv = _directions_from_doubled(sample[:, 0], sample[:, 1])
        cos_bend = fu * prev_u + fv * prev_v
        flip = cos_bend < 0  # the field is undirected: take the sign that agrees
        fu[flip] *= -1.0
        fv[flip] *= -1.0
        cos_bend = np.abs(cos_bend)
        low = sample[:, 2] < params.c_low
        cert = certain[active]
        to_uncertain = cert & low
        recover = ~cert & (~low | (cos_bend > cos_theta_max))
        use_prev = to_uncertain | (~cert & ~recover)
        reversal = ~use_prev & (cos_bend < cos_turn)
        bud = np.where(recover, params.safe_points, budget[active] - use_prev)
        go = inside & ~reversal & (bud > 0)
        # the current point was recorded last step; it is outside the hair: drop it
        outside = active[~inside]
        taken[outside] = np.maximum(taken[outside] - 1, 0)
        last_certain[outside] = np.minimum(last_certain[outside], taken[outside])
        live = active[go]
        keep_dir = use_prev[go]
        nu = np.where(keep_dir, prev_u[go], fu[go])
        nv = np.where(keep_dir, prev_v[go], fv[go])
        u_new = u[go] + step * nu
        v_new = v[go] + step * nv
        pu[live], pv[live] = u_new, v_new
        du[live], dv[live] = nu, nv
        certain[live] = (cert[go] & ~low[go]) | recover[go]
        budget[live] = bud[go]
        taken[live] += 1
        from_field = live[~keep_dir]
        last_certain[from_field] = taken[from_field]
        rec_step.append(np.full(live.size, k, np.int32))
        rec_tracer.append(live.astype(np.int32))
        rec_u.append(u_new.astype(np.float32))
        rec_v.append(v_new.astype(np.float32))
        active = live
    if active.size:  # stopped by max_length: the last point has not been checked yet
        sample = _bilinear(table, shape, pu[active], pv[active])
        outside = active[sample[:, 3] < 0.5]
        taken[outside] = np.maximum(taken[outside] - 1, 0)
        last_certain[outside] = np.minimum(last_certain[outside], taken[outside])
    # Points produced by extrapolation at the end of a trace were never confirmed.
    counts = np.minimum(taken, last_certain)
    if rec_step:
        points = np.stack([np.concatenate(rec_u), np.concatenate(rec_v)], axis=1)
        return (np.concatenate(rec_step).astype(np.int64),
                np.concatenate(rec_tracer).astype(np.int64), points, counts)
    return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2), np.float32), counts


def _assemble_bidirectional(seeds, steps, tracer, points, counts) -> Strands:
    """Join the backward trace (reversed), the seed and the forward trace of every seed.

    Tracer ``i`` is seed ``i``'s forward trace and tracer ``i + N`` its backward trace.
    """
    n = seeds.shape[0]
    keep = steps <= counts[tracer]
    steps, tracer, points = steps[keep], tracer[keep], points[keep]
    fwd_n = counts[:n]
    bwd_n = counts[n:]
    per_seed = fwd_n + bwd_n + 1
    offsets = np.concatenate([[0], np.cumsum(per_seed)])
    out = np.empty((offsets[-1], 2), np.float32)
    out[offsets[:-1] + bwd_n] = seeds
    seed_of = tracer % n
    is_fwd = tracer < n
    # forward point k goes after the seed; backward point k goes k places before it
    slot = offsets[seed_of] + bwd_n[seed_of] + np.where(is_fwd, steps, -steps)
    out[slot] = points
    return Strands(out, offsets)


def _disk_offsets(radius: float) -> np.ndarray:
    r = int(np.floor(radius))
    dv, du = np.mgrid[-r:r + 1, -r:r + 1]
    inside = dv * dv + du * du <= radius * radius + 1e-9
    return np.stack([dv[inside], du[inside]], axis=1)


def _greedy_deduplicate(strands: Strands, occupancy: np.ndarray,
                        params: TracingParameters) -> Strands:
    """The strands kept by a greedy longest-first occupancy pass.

    Strands are visited longest first.  One with at most ``max_overlap`` of its points on
    pixels already covered (within ``overlap_radius``) by accepted strands is accepted
    whole.  One mostly covered is a duplicate of longer strands, but the runs of it that
    leave them (a strand that merges into a wisp and then continues alone) are new hair:
    those uncovered runs at least ``min_length`` and five seed spacings long are accepted
    as strands of their own.  The loop is over strands; each strand's points are handled
    as one array.  ``occupancy`` is updated in place.
    """
    h, w = occupancy.shape
    lengths = (strands.counts - 1) * params.step  # traced points are one step apart
    order = np.argsort(-lengths, kind="stable")
    order = order[lengths[order] >= params.min_length]
    pix = np.rint(strands.points).astype(np.int64)
    np.clip(pix[:, 0], 0, w - 1, out=pix[:, 0])
    np.clip(pix[:, 1], 0, h - 1, out=pix[:, 1])
    flat = pix[:, 1] * w + pix[:, 0]
    disk = _disk_offsets(params.overlap_radius)
    occ = occupancy.reshape(-1)
    # A salvaged run must be a real continuation, not the wobble of a near-duplicate in
    # and out of the coverage band: at least five seed spacings long.
    min_run = max(params.min_length, 5.0 * params.seed_spacing)
    min_points = int(np.ceil(min_run / params.step)) + 1
    first, last = [], []  # accepted pieces as global point ranges [first, last)
    off = strands.offsets
    for i in order:
        a, b = int(off[i]), int(off[i + 1])
        covered = occ[flat[a:b]]
        if covered.mean() <= params.max_overlap:
            runs = [(a, b)]
        else:
            edge = np.diff(np.concatenate([[0], (~covered).astype(np.int8), [0]]))
            starts, stops = np.flatnonzero(edge == 1), np.flatnonzero(edge == -1)
            good = stops - starts >= min_points
            runs = [(a + int(s0), a + int(s1)) for s0, s1 in zip(starts[good], stops[good],
                                                                 strict=True)]
        for r0, r1 in runs:
            first.append(r0)
            last.append(r1)
            p = pix[r0:r1]
            vv = np.clip(p[:, None, 1] + disk[None, :, 0], 0, h - 1)
            uu = np.clip(p[:, None, 0] + disk[None, :, 1], 0, w - 1)
            occ[(vv * w + uu).reshape(-1)] = True
    if not first:
        return Strands.empty(2)
    first_a, last_a = np.asarray(first, np.int64), np.asarray(last, np.int64)
    counts = last_a - first_a
    new_off = np.concatenate([[0], np.cumsum(counts)])
    gather = np.repeat(first_a - new_off[:-1], counts) + np.arange(new_off[-1])
    return Strands(strands.points[gather], new_off)


# ---------------------------------------------------------------------------- numba kernels
@numba.njit(cache=True, nogil=True, inline="always")
def _sample_at(table, h, w, u, v):
    """Bilinear sample of the (H·W, 4) table at ``(u, v)`` (clamped), as in :func:`_bilinear`."""
    uc = min(max(u, 0.0), w - 1.000001)
    vc = min(max(v, 0.0), h - 1.000001)
    u0 = int(uc)
    v0 = int(vc)
    fu = uc - u0
    fv = vc - v0
    i = v0 * w + u0
    c2 = 0.0
    s2 = 0.0
    conf = 0.0
    inside = 0.0
    for c in range(4):
        top = table[i, c] + (table[i + 1, c] - table[i, c]) * fu
        bottom = table[i + w, c] + (table[i + w + 1, c] - table[i + w, c]) * fu
        value = top + (bottom - top) * fv
        if c == 0:
            c2 = value
        elif c == 1:
            s2 = value
        elif c == 2:
            conf = value
        else:
            inside = value
    return c2, s2, conf, inside


@numba.njit(cache=True, nogil=True, inline="always")
def _half_angle(c2, s2):
    """Scalar :func:`_directions_from_doubled`."""
    r = math.hypot(c2, s2)
    c = c2 / r if r > 0 else 1.0
    du = math.sqrt(max(0.5 * (1.0 + c), 0.0))
    dv = math.sqrt(max(0.5 * (1.0 - c), 0.0))
    if s2 < 0:
        dv = -dv
    return du, dv


@numba.njit(cache=True, nogil=True, parallel=True)
def _trace_kernel(table, h, w, seeds, directions, step, c_low, cos_theta_max, cos_turn,
                  safe_points, max_steps, out):
    """Algorithm 4.1 for every tracer, in parallel over tracers.

    Tracer ``t`` writes its ``k``-th point to ``out[t, k - 1]``; returns the points kept
    per tracer (the trailing extrapolated run cut), exactly the rules of
    :func:`_trace_lockstep`.
    """
    n = seeds.shape[0]
    counts = np.zeros(n, np.int64)
    for t in numba.prange(n):
        u = seeds[t, 0]
        v = seeds[t, 1]
        du = directions[t, 0]
        dv = directions[t, 1]
        certain = True
        budget = safe_points
        last_certain = 0
        taken = 0
        finished = False
        for _ in range(max_steps):
            c2, s2, conf, flag = _sample_at(table, h, w, u, v)
            inside = flag >= 0.5 and 0.0 <= u <= w - 1 and 0.0 <= v <= h - 1
            fu, fv = _half_angle(c2, s2)
            cos_bend = fu * du + fv * dv
            if cos_bend < 0:  # the field is undirected: take the sign that agrees
                fu = -fu
                fv = -fv
                cos_bend = -cos_bend
            low = conf < c_low
            recover = (not certain) and ((not low) or cos_bend > cos_theta_max)
            use_prev = (certain and low) or ((not certain) and not recover)
            reversal = (not use_prev) and cos_bend < cos_turn
            bud = safe_points if recover else budget - (1 if use_prev else 0)
            if not inside:  # the current point was recorded last step: drop it
                taken = max(taken - 1, 0)
                last_certain = min(last_certain, taken)
            if not inside or reversal or bud <= 0:
                finished = True
                break
            if not use_prev:
                du = fu
                dv = fv
            u += step * du
            v += step * dv
            certain = (certain and not low) or recover
            budget = bud
            out[t, taken, 0] = u
            out[t, taken, 1] = v
            taken += 1
            if not use_prev:
                last_certain = taken
        if not finished:  # stopped by max_length: the last point is not checked yet
            flag = _sample_at(table, h, w, u, v)[3]
            if flag < 0.5:
                taken = max(taken - 1, 0)
                last_certain = min(last_certain, taken)
        counts[t] = min(taken, last_certain)
    return counts


@numba.njit(cache=True, nogil=True)
def _assemble_kernel(seeds, out, counts):
    """Backward trace (reversed), seed and forward trace of every seed, as one ragged array."""
    n = seeds.shape[0]
    offsets = np.zeros(n + 1, np.int64)
    for i in range(n):
        offsets[i + 1] = offsets[i] + counts[i] + counts[n + i] + 1
    points = np.empty((offsets[n], 2), np.float32)
    for i in range(n):
        j = offsets[i]
        for k in range(counts[n + i] - 1, -1, -1):
            points[j, 0] = out[n + i, k, 0]
            points[j, 1] = out[n + i, k, 1]
            j += 1
        points[j, 0] = seeds[i, 0]
        points[j, 1] = seeds[i, 1]
        j += 1
        for k in range(counts[i]):
            points[j, 0] = out[i, k, 0]
            points[j, 1] = out[i, k, 1]
            j += 1
    return points, offsets


@numba.njit(cache=True, nogil=True)
def _dedup_kernel(pix, offsets, order, occ, h, w, disk, max_overlap, min_points):
    """:func:`_greedy_deduplicate`'s pass as one compiled loop; ``occ`` (H·W) in place.

    Returns the accepted pieces as global point ranges ``[first, last)``.
    """
    first = np.empty(pix.shape[0], np.int64)
    last = np.empty(pix.shape[0], np.int64)
    n_kept = 0
    for i in order:
        a = offsets[i]
        b = offsets[i + 1]
        n_cov = 0
        for p in range(a, b):
            if occ[pix[p, 1] * w + pix[p, 0]]:
                n_cov += 1
        start = n_kept
        if n_cov / (b - a) <= max_overlap:
            first[n_kept] = a
            last[n_kept] = b
            n_kept += 1
        else:  # keep the uncovered runs long enough to be a continuation of their own
            run = -1
            for p in range(a, b + 1):
                free = p < b and not occ[pix[p, 1] * w + pix[p, 0]]
                if free and run < 0:
                    run = p
                elif not free and run >= 0:
                    if p - run >= min_points:
                        first[n_kept] = run
                        last[n_kept] = p
                        n_kept += 1
                    run = -1
        for r in range(start, n_kept):
            for p in range(first[r], last[r]):
                for d in range(disk.shape[0]):
                    vv = min(max(pix[p, 1] + disk[d, 0], 0), h - 1)
                    uu = min(max(pix[p, 0] + disk[d, 1], 0), w - 1)
                    occ[vv * w + uu] = True
    return first[:n_kept], last[:n_kept]


def _deduplicate_compiled(strands: Strands, occupancy: np.ndarray,
                          params: TracingParameters) -> Strands:
    """:func:`_greedy_deduplicate` with its loop over strands compiled (same result)."""
    h, w = occupancy.shape
    # traced points are exactly one step apart: a strand's length is its step count
    lengths = (strands.counts - 1) * params.step
    order = np.argsort(-lengths, kind="stable")
    order = order[lengths[order] >= params.min_length]
    pix = np.rint(strands.points).astype(np.int64)
    np.clip(pix[:, 0], 0, w - 1, out=pix[:, 0])
    np.clip(pix[:, 1], 0, h - 1, out=pix[:, 1])
    min_run = max(params.min_length, 5.0 * params.seed_spacing)
    min_points = int(np.ceil(min_run / params.step)) + 1
    first, last = _dedup_kernel(pix, strands.offsets, order, occupancy.reshape(-1), h, w,
                                _disk_offsets(params.overlap_radius).astype(np.int64),
                                params.max_overlap, min_points)
    if first.size == 0:
        return Strands.empty(2)
    counts = last - first
    new_off = np.concatenate([[0], np.cumsum(counts)])
    gather = np.repeat(first - new_off[:-1], counts) + np.arange(new_off[-1])
    return Strands(strands.points[gather], new_off)


@contextmanager
def _numba_threads(n: int):
    """Run numba's parallel kernels on at most ``n`` threads inside the block."""
    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(before)


def _trace_batches(theta, conf, valid, seeds, params: TracingParameters, *,
                   engine: str = "numba", batch_seeds: int | None = None) -> list[Strands]:
    """Trace ``seeds`` batch by batch and de-duplicate; the kept strands of each batch.

    Seeds go in confidence order, so the first batch traces the most reliable curves;
    every later batch first drops the seeds that already lie on an accepted strand (a
    seed on a covered pixel traces a curve that is there already, and most seeds are
    such).  ``engine="numba"`` traces with :func:`_trace_kernel` (parallel over tracers)
    and de-duplicates with :func:`_dedup_kernel`; ``"numpy"`` uses the lockstep array
    version :func:`_trace_lockstep` and :func:`_greedy_deduplicate`, the reference the
    compiled kernels are tested against.
    """
    shape = theta.shape
    table = _sampling_stack(theta, conf, valid)
    occupancy = np.zeros(shape, bool)
    kept_parts = []
    max_steps = int(np.ceil(params.max_length / params.step))
    default = _BATCH_SEEDS if engine == "numba" else _NUMPY_BATCH_SEEDS
    batch_size = int(np.clip(_MAX_BATCH_POINTS // (2 * max_steps), 1,
                             default if batch_seeds is None else batch_seeds))
    cos_theta_max, cos_turn = math.cos(params.theta_max), math.cos(params.max_turn)
    for start in range(0, seeds.shape[0], batch_size):
        batch = seeds[start:start + batch_size]
        if start:  # later batches skip seeds that already lie on an accepted strand
            si = batch.astype(np.int64)
            batch = batch[~occupancy[si[:, 1], si[:, 0]]]
            if batch.shape[0] == 0:
                continue
        sample = _bilinear(table, shape, batch[:, 0], batch[:, 1])
        d0 = np.stack(_directions_from_doubled(sample[:, 0], sample[:, 1]), axis=1)
        tracers = np.concatenate([batch, batch])
        dirs = np.concatenate([d0, -d0]).astype(np.float64)
        if engine == "numba":
            out = np.empty((tracers.shape[0], max_steps, 2), np.float32)
            with _numba_threads(_TRACE_THREADS):
                counts = _trace_kernel(table, shape[0], shape[1], tracers, dirs,
                                       params.step, params.c_low, cos_theta_max, cos_turn,
                                       params.safe_points, max_steps, out)
            points, offsets = _assemble_kernel(batch.astype(np.float32), out, counts)
            kept_parts.append(_deduplicate_compiled(Strands(points, offsets), occupancy,
                                                    params))
        else:
            steps, tracer, pts, counts = _trace_lockstep(table, shape, tracers, dirs, params)
            raw = _assemble_bidirectional(batch.astype(np.float32), steps, tracer, pts,
                                          counts)
            kept_parts.append(_greedy_deduplicate(raw, occupancy, params))
    return kept_parts


def trace_strands(field, mask=None, *, seed_spacing: float = 5.0, step: float = 1.0,
                  c_low: float = DEFAULT_C_LOW, theta_max: float = np.pi / 6,
                  max_turn: float = np.pi / 3, safe_points: int = 5,
                  max_length: float | None = None, min_length: float | None = None,
                  seed_min_confidence: bool = False, overlap_radius: float = 1.5,
                  max_overlap: float = 0.5, return_parameters: bool = False):
    """Trace 2D hair strands through an orientation field (Algorithm 4.1).

    Seeds are placed every ``seed_spacing`` pixels inside the hair; from each seed a
    curve is grown in both directions, all seeds in lockstep.  At every step ``θ`` and
    the confidence are sampled bilinearly (θ through its doubled-angle vector) and the
    sign of ``(cos θ, sin θ)`` that agrees with the previous direction is taken.  A
    tracer stops when it leaves the hair, when its safe points are spent in an uncertain
    run, after ``max_length`` pixels, or on a sharp reversal (a confident bend of more
    than ``max_turn`` in one step).  Trailing extrapolated points are dropped, strands
    shorter than ``min_length`` are dropped, and strands mostly covered by longer ones
    are reduced to the runs that leave them (greedy, longest first).

    Parameters
    ----------
    field : OrientationField
        ``theta`` (H, W) radians in [0, π), NaN outside the hair, and ``confidence``.
    mask : (H, W) array, optional
        Hair mask (bool, or alpha in [0, 1] thresholded at 0.5); intersected with the
        pixels where ``theta`` is defined.
    seed_spacing : float
        Seed grid spacing, in pixels (thesis: 5).
    step : float
        Tracing step, in pixels.
    c_low : float
        Confidence threshold, in the units of ``field.confidence``.  Fields from
        :func:`struct2hair.orientation.orientation_map` are normalised to a mean of 1 over
        the hair, so ``c_low`` reads as a fraction of the average confidence; default
        :data:`DEFAULT_C_LOW` (the thesis's 1.0).
    theta_max : float
        Bend per step (radians) below which an uncertain tracer recovers.
    max_turn : float
        Bend per step (radians) that ends a strand in a confident region.
    safe_points : int
        Safe-point budget of the uncertain state (thesis: 5).
    max_length : float, optional
        Longest trace in each direction, in pixels; default the image's larger side.
    min_length : float, optional
        Shortest strand kept, in pixels; default ``2 · seed_spacing``.
    seed_min_confidence : bool
        Only seed where the confidence reaches ``c_low``.
    overlap_radius : float
        Coverage radius of accepted strands for de-duplication, in pixels.  Seeds on the
        same curve trace it within about a pixel of each other (bilinear sampling and
        Euler steps drift by that much), so 1.5 px marks "the same curve" while two
        curves a few pixels apart both stay: the sketch clusters need many strands.
    max_overlap : float
        Fraction of covered points above which a strand is a duplicate: only its
        uncovered runs of at least ``min_length`` and ``5 · seed_spacing`` are kept.
    return_parameters : bool
        Also return the resolved :class:`TracingParameters`.

    Returns
    -------
    Strands
        2D strands in ``(u, v)`` pixels, ``step`` apart, in tracing order (backward end
        first; run :func:`orient_root_to_tip` to put roots first).  With
        ``return_parameters``, a ``(strands, parameters)`` tuple.

    Raises
    ------
    InputError
        If the field or a parameter is malformed.

    References
    ----------
    Thesis §4.2 and Algorithm 4.1; seed spacing of 5 pixels (Fig. 4.11).  Paris et al.
    (2004) and Chai et al. (2012) for the uncertain-state tracing it follows.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> theta = np.zeros((40, 60), np.float32)          # horizontal hair everywhere
    >>> field = SimpleNamespace(theta=theta, confidence=np.ones_like(theta))
    >>> s = trace_strands(field, seed_spacing=10)
    >>> len(s), bool(np.ptp(s[0][:, 1]) == 0)
    (4, True)
    """
    theta, conf, valid = _field_arrays(field, mask)
    shape = theta.shape
    params = _resolve_parameters(
        shape, seed_spacing=seed_spacing, step=step, c_low=c_low,
        theta_max=theta_max, max_turn=max_turn, safe_points=safe_points,
        max_length=max_length, min_length=min_length, overlap_radius=overlap_radius,
        max_overlap=max_overlap)
    seeds = seed_points(valid, params.seed_spacing, confidence=conf,
                        min_confidence=params.c_low if seed_min_confidence else None)
    if seeds.shape[0] == 0:
        out = Strands.empty(2)
        return (out, params) if return_parameters else out
    kept_parts = _trace_batches(theta, conf, valid, seeds, params)
    out = Strands.concat(kept_parts) if kept_parts else Strands.empty(2)
    if out.n_strands:
        out = out.subset(np.argsort(-out.lengths(), kind="stable"))
    return (out, params) if return_parameters else out


# ---------------------------------------------------------------------------- connection
def _end_tangents(strands: Strands, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit tangents at the head and tail of every strand, each (S, 2).

    The tangent is the chord from the point about ``reach`` pixels inside the strand to
    the end point, which is steadier than the last segment alone.
    """
    cum = strands.cumulative_lengths()
    off = strands.offsets
    first, last = off[:-1], off[1:] - 1
    gidx = np.arange(strands.n_points)
    from_tail = strands.lengths()[strands.strand_index()] - cum
    # the farthest point within `reach` of the head, and likewise from the tail
    head_in = np.maximum.reduceat(np.where(cum <= reach, gidx, -1), first)
    tail_in = np.minimum.reduceat(
        np.where(from_tail <= reach, gidx, np.iinfo(np.int64).max), first)
    head_in = np.where(head_in == first, np.minimum(first + 1, last), head_in)
    tail_in = np.where(tail_in == last, np.maximum(last - 1, first), tail_in)
    p = strands.points.astype(np.float64)
    th = p[first] - p[head_in]
    tt = p[last] - p[tail_in]

    def unit(x):
        n = np.linalg.norm(x, axis=1, keepdims=True)
        return np.where(n > 0, x / np.where(n > 0, n, 1), 0.0)

    return unit(th), unit(tt)


def connect_strands(strands: Strands, field=None, *, epsilon: float = 8.0,
                    max_angle: float = np.pi / 6, tangent_reach: float = 5.0,
                    allow_reverse: bool = True) -> Strands:
    """Join segments of one strand cut apart by occlusion (§4.3.1, eq. 4.16).

    The cost of attaching the head ``q_j^h`` of segment ``j`` to the tail ``p_i^t`` of
    segment ``i`` is ``‖p_i^t − q_j^h‖`` when it is below ``epsilon`` and the two ends'
    directions differ by less than ``max_angle`` (else ∞).  Pairs are joined greedily
    from the smallest cost; every end is used once and chains never close into cycles.

    Because a traced segment has no intrinsic direction, with ``allow_reverse`` every
    end of every segment may play the tail or the head: joining two tails (or two heads)
    means the second segment is reversed when the chain is assembled.  This is the same
    as evaluating eq. 4.16 on each segment and on its reversed copy, with the constraint
    that a segment is used in one direction only.

    Parameters
    ----------
    strands : Strands
        2D segments, ``(u, v)`` pixels.
    field : OrientationField, optional
        When given, a join whose gap midpoint falls outside the hair (``theta`` NaN) is
        refused: the gap must be bridged through hair.
    epsilon : float
        Largest end-to-end gap, in pixels.
    max_angle : float
        Largest direction difference σ between the joined ends, radians (thesis π/6).
        Both the end tangents (tail's outgoing vs head's incoming direction) and the gap
        chord (tail's outgoing direction vs the direction of the gap) must agree within
        it, so that side-by-side parallel segments are not zig-zagged together.
    tangent_reach : float
        Arc length over which an end tangent is measured, in pixels.
    allow_reverse : bool
        Consider reversing segments (see above).

    Returns
    -------
    Strands
        The connected strands (unjoined segments unchanged), longest first.

    References
    ----------
    Thesis §4.3.1, eq. 4.16 and Fig. 4.13.

    Examples
    --------
    >>> a = np.stack([np.arange(0, 20.0), np.zeros(20)], 1)
    >>> b = np.stack([np.arange(23, 40.0), np.zeros(17)], 1)
    >>> joined = connect_strands(Strands.from_list([a, b]))
    >>> len(joined), joined.counts.tolist()
    (1, [37])
    """
    if not isinstance(strands, Strands) or strands.dim != 2:
        raise InputError("connect_strands needs 2D Strands in (u, v) pixels")
    if not (np.isfinite(epsilon) and epsilon > 0):
        raise InputError(f"epsilon must be a positive number of pixels, got {epsilon}")
    if not (0 < max_angle <= np.pi):
        raise InputError(f"max_angle must be in (0, π] radians, got {max_angle}")
    n = strands.n_strands
    if n < 2:
        return strands.copy()
    head_out, tail_out = _end_tangents(strands, float(tangent_reach))
    # end e: strand e // 2, e % 2 == 0 the head, 1 the tail
    ends = np.empty((2 * n, 2), np.float64)
    ends[0::2] = strands.roots
    ends[1::2] = strands.tips
    out_dir = np.empty((2 * n, 2), np.float64)
    out_dir[0::2] = head_out
    out_dir[1::2] = tail_out
    pairs = cKDTree(ends).query_pairs(float(epsilon), output_type="ndarray")
    if pairs.size == 0:
        return _longest_first(strands)
    a, b = pairs[:, 0], pairs[:, 1]
    keep = (a // 2) != (b // 2)
    if not allow_reverse:  # only tail -> head joins
        keep &= (a % 2) != (b % 2)
    a, b = a[keep], b[keep]
    gap = ends[b] - ends[a]
    dist = np.linalg.norm(gap, axis=1)
    cos_max = np.cos(max_angle)
    # a's outgoing direction must match b's incoming one (= minus b's outward tangent)
    ok = np.einsum("ij,ij->i", out_dir[a], -out_dir[b]) > cos_max
    # and a gap of more than a pixel must continue along both ends' directions
    with np.errstate(invalid="ignore", divide="ignore"):
        chord = gap / np.where(dist > 0, dist, 1.0)[:, None]
    long_gap = dist > 1.0
    ok &= ~long_gap | ((np.einsum("ij,ij->i", out_dir[a], chord) > cos_max)
                       & (np.einsum("ij,ij->i", -out_dir[b], chord) > cos_max))
    if field is not None:
        theta = np.asarray(field.theta)
        mid = np.rint(0.5 * (ends[a] + ends[b])).astype(np.int64)
        mid[:, 0] = np.clip(mid[:, 0], 0, theta.shape[1] - 1)
        mid[:, 1] = np.clip(mid[:, 1], 0, theta.shape[0] - 1)
        ok &= np.isfinite(theta[mid[:, 1], mid[:, 0]])
    a, b, dist = a[ok], b[ok], dist[ok]
    order = np.argsort(dist, kind="stable")
    link = np.full(2 * n, -1, np.int64)  # partner end of every joined end
    parent = np.arange(n)

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for ea, eb in zip(a[order].tolist(), b[order].tolist(), strict=True):
        if link[ea] >= 0 or link[eb] >= 0:
            continue
        ra, rb = find(ea // 2), find(eb // 2)
        if ra == rb:  # would close a cycle
            continue
        parent[ra] = rb
        link[ea] = eb
        link[eb] = ea
    return _longest_first(_assemble_chains(strands, link))


def _assemble_chains(strands: Strands, link: np.ndarray) -> Strands:
    """Walk the chains of joined segments and concatenate them (reversing as needed)."""
    n = strands.n_strands
    visited = np.zeros(n, bool)
    off = strands.offsets
    pieces = []
    # a chain starts at a segment with a free end; every chain has two (no cycles)
    for s in range(n):
        if visited[s]:
            continue
        if link[2 * s] >= 0 and link[2 * s + 1] >= 0:
            continue  # an interior segment: reached from its chain's start
        entry = 2 * s if link[2 * s] < 0 else 2 * s + 1  # the free end starts the chain
        seg = s
        chain = []
        while True:
            visited[seg] = True
            forward = entry % 2 == 0  # entering at the head: keep order
            idx = np.arange(off[seg], off[seg + 1])
            chain.append(idx if forward else idx[::-1])
            exit_end = 2 * seg + (1 if forward else 0)
            nxt = link[exit_end]
            if nxt < 0:
                break
            seg, entry = nxt // 2, nxt
        pieces.append(np.concatenate(chain))
    counts = np.array([p.size for p in pieces], np.int64)
    return Strands(strands.points[np.concatenate(pieces)],
                   np.concatenate([[0], np.cumsum(counts)]))


def _longest_first(strands: Strands) -> Strands:
    return strands.subset(np.argsort(-strands.lengths(), kind="stable"))


# ---------------------------------------------------------------------------- root to tip
def upper_centroid(mask, fraction: float = 0.25) -> np.ndarray:
    """Estimate of the projected scalp centre from a hair mask, ``(u, v)`` pixels.

    The centroid of the hair pixels in the top ``fraction`` of the region's rows: for a
    portrait this lies over the crown, where the roots of the visible strands converge.

    Parameters
    ----------
    mask : (H, W) array
        Hair mask (bool or alpha, > 0.5 is hair).
    fraction : float
        Share of the region's height (from its top row) averaged.

    Returns
    -------
    ndarray of shape (2,)
        ``(u, v)`` of the estimate.

    Examples
    --------
    >>> m = np.zeros((10, 10), bool); m[2:10, 3:7] = True
    >>> upper_centroid(m).tolist()
    [4.5, 2.5]
    """
    m = np.asarray(mask)
    m = m if m.dtype == bool else m > 0.5
    rows, cols = np.nonzero(m)
    if rows.size == 0:
        raise InputError("the hair mask is empty: no scalp centre can be estimated")
    top, bottom = rows.min(), rows.max()
    sel = rows <= top + fraction * (bottom - top)
    return np.array([cols[sel].mean(), rows[sel].mean()])


def orient_root_to_tip(strands: Strands, scalp_center_uv=None, *, mask=None,
                       tie_tolerance: float = 1.0) -> Strands:
    """Reverse strands as needed so that each runs from its root to its tip.

    Rule: the end nearer the projected scalp centre is the root.  The scalp centre is
    ``scalp_center_uv`` when given (the reconstruction stage passes the projection of
    the head's scalp centre); otherwise the :func:`upper_centroid` of ``mask``; otherwise
    the same estimate from the strands' own points (centre column of their bounding box,
    a quarter of the way down from its top).  When both ends are equally far (within
    ``tie_tolerance`` pixels) hair is taken to fall downward: the upper end (smaller
    ``v``) is the root.

    Parameters
    ----------
    strands : Strands
        2D strands, ``(u, v)`` pixels.
    scalp_center_uv : array_like of shape (2,), optional
        Projected scalp centre, in pixels.
    mask : (H, W) array, optional
        Hair mask used to estimate the scalp centre when it is not given.
    tie_tolerance : float
        Distance difference below which both ends count as equally far, in pixels.

    Returns
    -------
    Strands
        Same strands, same order, each root first.

    References
    ----------
    Thesis §4.3 and §5.1: the sketch strokes are attached to the scalp by their root
    ends, so the 2D strands must start at the end facing the scalp.

    Examples
    --------
    >>> s = Strands.from_list([[[5, 40], [5, 20], [5, 10]]])
    >>> orient_root_to_tip(s, scalp_center_uv=(5, 0))[0][:, 1].tolist()
    [10.0, 20.0, 40.0]
    """
    if not isinstance(strands, Strands) or strands.dim != 2:
        raise InputError("orient_root_to_tip needs 2D Strands in (u, v) pixels")
    if strands.n_strands == 0:
        return strands.copy()
    if scalp_center_uv is not None:
        try:
            centre = np.asarray(scalp_center_uv, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            centre = np.zeros(0)
        if centre.shape != (2,) or not np.isfinite(centre).all():
            raise InputError(f"scalp_center_uv must be two finite pixel coordinates, "
                             f"got {scalp_center_uv!r}")
    elif mask is not None:
        centre = upper_centroid(mask)
    else:
        lo = strands.points.min(axis=0).astype(np.float64)
        hi = strands.points.max(axis=0).astype(np.float64)
        centre = np.array([0.5 * (lo[0] + hi[0]), lo[1] + 0.25 * (hi[1] - lo[1])])
    heads = strands.roots.astype(np.float64)
    tails = strands.tips.astype(np.float64)
    dh = np.linalg.norm(heads - centre, axis=1)
    dt = np.linalg.norm(tails - centre, axis=1)
    tie = np.abs(dh - dt) <= tie_tolerance
    flip = np.where(tie, tails[:, 1] < heads[:, 1], dt < dh)
    return _reverse_some(strands, flip)


def _reverse_some(strands: Strands, flip: np.ndarray) -> Strands:
    """Reverse the point order of the strands where ``flip`` is set (vectorised)."""
    off = strands.offsets
    counts = strands.counts
    sid = strands.strand_index()
    local = np.arange(strands.n_points) - off[sid]
    src = np.where(flip[sid], off[sid] + counts[sid] - 1 - local, off[sid] + local)
    return Strands(strands.points[src], off.copy())
