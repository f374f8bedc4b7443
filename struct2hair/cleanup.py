"""Strand clean-up: remove or trim what a real hairstyle would not have.

:func:`clean_strands` checks a set of 3D strands (head frame, metres, root first)
against the photo and against itself, strand by strand, and trims each strand at its
first defect (keeping the part from the root) or removes it:

* ``jump``: a segment far longer than the strand's typical segment (a teleport);
* ``reversal``: a turn sharper than ``max_turn_deg`` between consecutive segments;
* ``head``: points inside the head are pushed out (:meth:`Head.push_outside`);
* ``face``: points in front of the face (:class:`~struct2hair.diffusion.FaceKeepout`)
  are cut, except where the photo shows hair there (a fringe: the point projects into
  the hair region);
* ``background``: points that project, unhidden by the head, outside the photo's hair
  region dilated by the matting band;
* ``isolated``: points with no other strand within ``isolation_m`` (strands sticking
  out of the hair volume);
* ``length``: strands far shorter or longer than their neighbours (k nearest roots).

A strand trimmed to a single point is removed.  The report counts, per reason, the
strands it changed, plus ``removed``, ``input`` and ``output``.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .diffusion import FaceKeepout
from .errors import InputError
from .strands import Strands
from .volume import (
    _check_camera,
    _check_head,
    _check_mask,
    _disk,
    head_occlusion,
    project_points,
)

__all__ = ["CLEANUP_REASONS", "clean_strands"]

#: Depth, metres, below which a point counts as inside the head (SDF accuracy).
_PENETRATION_TOLERANCE = 0.0005
#: Report keys, in the order the checks run.
CLEANUP_REASONS = ("jump", "reversal", "head", "face", "background", "isolated", "length")


def _real(value, name: str, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
        raise InputError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and lo <= value <= hi):
        raise InputError(f"{name} must be in [{lo}, {hi}], got {value}")
    return value


def _first_true_per_strand(flags: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Local index of the first flagged point of each strand (count when none)."""
    counts = np.diff(offsets)
    strand = np.repeat(np.arange(counts.size), counts)
    local = np.arange(flags.size) - np.repeat(offsets[:-1], counts)
    first = counts.copy()
    hit = np.flatnonzero(flags)
    if hit.size:
        np.minimum.at(first, strand[hit], local[hit])
    return first


def _trim(strands: Strands, keep_counts: np.ndarray) -> Strands:
    """Keep the first ``keep_counts[i]`` points of strand ``i`` (0 drops it)."""
    counts = strands.counts
    keep_counts = np.minimum(keep_counts, counts)
    local = np.arange(strands.n_points) - np.repeat(strands.offsets[:-1], counts)
    mask = local < np.repeat(keep_counts, counts)
    kept = keep_counts > 0
    offsets = np.concatenate([[0], np.cumsum(keep_counts[kept])])
    return Strands(strands.points[mask], offsets)


@numba.njit(cache=True, nogil=True)
def _defect_cuts(points, offsets, jump_ratio, cos_turn):
    """Points to keep per strand before its first jump, then before its first reversal.

    A *jump* is a segment longer than ``jump_ratio`` times the strand's median
    segment; the strand keeps the points up to the segment's start.  A *reversal*
    is a point where the heading turns by more than ``acos(cos_turn)``, between
    consecutive segments or between the two-segment chords on either side (a hairpin
    spread over two segments); the strand keeps the points up to it.  Returns the
    counts after the jump cut and after both cuts (``counts`` where there is none).
    """
    n_strands = offsets.size - 1
    after_jump = np.empty(n_strands, np.int64)
    after_rev = np.empty(n_strands, np.int64)
    for i in range(n_strands):
        a, b = offsets[i], offsets[i + 1]
        n = b - a
        keep = n
        if n > 2:
            seg = np.empty(n - 1)
            for k in range(n - 1):
                d = 0.0
                for c in range(3):
                    e = points[a + k + 1, c] - points[a + k, c]
                    d += e * e
                seg[k] = math.sqrt(d)
            limit = jump_ratio * max(np.median(seg), 1e-6)
            for k in range(n - 1):
                if seg[k] > limit:
                    keep = k + 1
                    break
        after_jump[i] = keep
        cut = keep
        for j in range(1, keep - 1):
            for span in (1, 2):
                if j < span or j + span > keep - 1:
                    continue
                dot = 0.0
                ni = 0.0
                no = 0.0
                for c in range(3):
                    u = points[a + j, c] - points[a + j - span, c]
                    v = points[a + j + span, c] - points[a + j, c]
                    dot += u * v
                    ni += u * u
                    no += v * v
                if ni > 1e-24 and no > 1e-24 and dot < cos_turn * math.sqrt(ni * no):
                    cut = j + 1
                    break
            if cut < keep:
                break
        after_rev[i] = cut
    return after_jump, after_rev


def _isolated_points(strands: Strands, radius: float) -> np.ndarray:
    """Points with no point of another strand within about ``radius`` metres.

    Points are binned in cells of ``radius``; a point is isolated when no other
    strand has a point in its cell's 3x3x3 neighbourhood.  Exact set lookups on
    sorted integer keys, per distinct cell and per distinct (cell, strand) pair rather
    than per point, so the cost is about linear in the points.
    """
    p = strands.points.astype(np.float64)
    strand = strands.strand_index().astype(np.int64)
    cell = np.floor((p - p.min(axis=0)) / radius).astype(np.int64) + 1
    dims = cell.max(axis=0) + 2
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    base = int(strand.max()) + 1
    pair_keys, pair_of_point = np.unique(key * base + strand, return_inverse=True)
    pair_cell, pair_strand = pair_keys // base, pair_keys % base
    cells, cell_of_pair, strands_in_cell = np.unique(pair_cell, return_inverse=True,
                                                     return_counts=True)
    offsets = [(dx * dims[1] + dy) * dims[2] + dz
               for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)]
    # Distinct strands summed over each cell's neighbourhood (a strand in several of
    # the cells counts several times; so does the point's own strand, removed below).
    around = np.zeros(cells.size, np.int64)
    for off in offsets:
        k = cells + off
        pos = np.minimum(np.searchsorted(cells, k), cells.size - 1)
        around += np.where(cells[pos] == k, strands_in_cell[pos], 0)
    own = np.zeros(pair_keys.size, np.int64)
    for off in offsets:
        k = (pair_cell + off) * base + pair_strand
        pos = np.minimum(np.searchsorted(pair_keys, k), pair_keys.size - 1)
        own += pair_keys[pos] == k
    others = around[cell_of_pair] - own
    return (others == 0)[pair_of_point.reshape(-1)]


def _length_outliers(strands: Strands, ratio: float, k: int) -> np.ndarray:
    """Strands whose length is ``ratio`` times above or below their neighbours' median."""
    n = len(strands)
    if n < 3:
        return np.zeros(n, bool)
    roots = strands.roots.astype(np.float64)
    lengths = strands.lengths()
    kk = min(k + 1, n)
    _, nb = cKDTree(roots).query(roots, k=kk)
    med = np.median(lengths[nb[:, 1:]], axis=1)
    floor = 0.005  # below 5 mm a strand is a stub: compare in absolute terms
    a = np.maximum(lengths, floor)
    b = np.maximum(med, floor)
    return (a > ratio * b) | (a * ratio < b)


def clean_strands(strands: Strands, head, *, camera=None, region_mask=None,
                  band_px: float | None = None, face_keepout=None,
                  max_turn_deg: float = 120.0, jump_ratio: float = 6.0,
                  length_ratio: float = 3.0, length_neighbours: int = 8,
                  isolation_m: float = 0.012, margin: float = 0.001
                  ) -> tuple[Strands, dict[str, int]]:
    """Trim or remove the strands a real hairstyle would not have.

    Parameters
    ----------
    strands : Strands
        3D strands, head frame, metres, root first.
    head : Head
        The head (its SDF, its landmarks for the face keep-out).
    camera : AffineCamera, optional
        The portrait's camera; with ``region_mask`` it enables the ``background`` check
        and lets a fringe the photo shows stay in front of the face.
    region_mask : array_like, shape (H, W), optional
        The portrait's hair region (bool, alpha or 0-255).
    band_px : float, optional
        Slack around the region, pixels (the matting band); default 4 px.
    face_keepout : FaceKeepout or bool, optional
        The volume in front of the face hair must stay out of (default
        :meth:`FaceKeepout.from_landmarks` of ``head.landmarks``; ``False`` turns the
        check off).
    max_turn_deg : float
        Sharpest turn between consecutive segments, degrees (a reversal beyond it).
    jump_ratio : float
        A segment longer than this many times the strand's median segment is a jump.
    length_ratio : float
        A strand longer than ``length_ratio`` times, or shorter than ``1 /
        length_ratio`` times, the median length of its ``length_neighbours`` nearest
        strands (by root) is removed (0 turns the check off).
    length_neighbours : int
        Neighbours of the length check.
    isolation_m : float
        A point with no point of another strand within about this distance, metres,
        sticks out of the hair: the strand is cut there (0 turns the check off).
    margin : float
        Distance head-penetrating points are pushed out to, metres.

    Returns
    -------
    strands : Strands
        The cleaned strands (clean input strands come back unchanged, in order).
    report : dict of str to int
        Strands changed per reason (:data:`CLEANUP_REASONS`), and ``removed``,
        ``input`` and ``output`` counts.

    Raises
    ------
    InputError
        If an argument is malformed (e.g. a region mask without a camera).

    Examples
    --------
    >>> from struct2hair.head import standard_head
    >>> head = standard_head(n_roots=1000)
    >>> s = Strands.from_array(head.roots[:20, None] + np.linspace(0, 0.05, 10)[:, None]
    ...                        * head.root_normals[:20, None])
    >>> cleaned, report = clean_strands(s, head, isolation_m=0.05)
    >>> cleaned == s, report["removed"]
    (True, 0)
    """
    if not isinstance(strands, Strands) or strands.dim != 3:
        raise InputError("clean_strands needs 3D Strands")
    _check_head(head)
    cos_turn = math.cos(math.radians(_real(max_turn_deg, "max_turn_deg", 1.0, 180.0)))
    jump_ratio = _real(jump_ratio, "jump_ratio", 1.0, 1e6)
    length_ratio = _real(length_ratio, "length_ratio", 0.0, 1e6)
    if 0 < length_ratio <= 1:
        raise InputError(f"length_ratio must be 0 (off) or above 1, got {length_ratio}")
    if isinstance(length_neighbours, bool) or not isinstance(length_neighbours,
                                                             (int, np.integer)) \
            or not 1 <= length_neighbours <= 1000:
        raise InputError(f"length_neighbours must be an integer in [1, 1000], got "
                         f"{length_neighbours!r}")
    isolation_m = _real(isolation_m, "isolation_m", 0.0, 1.0)
    margin = _real(margin, "margin", 0.0, 0.05)
    if (camera is None) != (region_mask is None):
        raise InputError("give both camera and region_mask (or neither)")
    cam = _check_camera(camera) if camera is not None else None
    mask = _check_mask(region_mask) if region_mask is not None else None
    band = 4.0 if band_px is None else _real(band_px, "band_px", 0.0, 1000.0)
    if face_keepout is None or face_keepout is True:
        keepout = FaceKeepout.from_landmarks(head.landmarks)
    elif face_keepout is False:
        keepout = None
    elif isinstance(face_keepout, FaceKeepout):
        keepout = face_keepout
    else:
        raise InputError(f"face_keepout must be a FaceKeepout, True, False or None, got "
                         f"{type(face_keepout).__name__}")

    report = {reason: 0 for reason in CLEANUP_REASONS}
    report["input"] = len(strands)
    ids = np.arange(len(strands))   # input index of each current strand
    s = strands
    if len(s) == 0:
        report.update(removed=0, output=0)
        return s, report

    def apply(flags: np.ndarray | None, reason: str | None, first: np.ndarray | None = None):
        """Cut every strand before its first flagged point (or to ``first`` points)."""
        nonlocal s, ids
        if first is None:
            first = _first_true_per_strand(flags, s.offsets)
        changed = first < s.counts
        if reason is not None:
            report[reason] += int(np.count_nonzero(changed))
        keep = np.where(first < 2, 0, first)   # a lone root is no strand
        keep = np.where(changed, keep, s.counts)
        alive = keep > 0
        s = _trim(s, keep)
        ids = ids[alive]

    # 1. jumps and reversals (cut at the defect; the segment before it stays)
    after_jump, after_rev = _defect_cuts(s.points.astype(np.float64), s.offsets,
                                         jump_ratio, cos_turn)
    report["reversal"] += int(np.count_nonzero(after_rev < after_jump))
    apply(None, "jump", first=after_jump)
    alive = after_jump >= 2
    apply(None, None, first=np.minimum(after_rev[alive], s.counts))   # counted above

    # 2. head penetration: push out
    if len(s):
        sd = np.asarray(head.signed_distance(s.points))
        # The SDF is accurate to a fraction of a millimetre, and roots sit on the
        # surface: only deeper points count, and roots are never moved.
        inside = sd < -_PENETRATION_TOLERANCE
        inside[s.offsets[:-1]] = False
        if inside.any():
            strand = s.strand_index()
            report["head"] += int(np.unique(strand[inside]).size)
            pts = s.points.copy()
            pts[inside] = head.push_outside(pts[inside], margin=margin)
            s = s.with_points(pts)

    visible_hair = None
    if cam is not None and len(s):
        grown = ndimage.binary_dilation(mask, structure=_disk(band)) if band >= 1 else mask
        uv = project_points(cam, s.points)
        col, row = np.rint(uv[:, 0]).astype(np.int64), np.rint(uv[:, 1]).astype(np.int64)
        inside_img = (row >= 0) & (row < mask.shape[0]) & (col >= 0) & (col < mask.shape[1])
        on_hair = np.zeros(s.n_points, bool)
        on_hair[inside_img] = grown[row[inside_img], col[inside_img]]
        visible_hair = on_hair

    # 3. face keep-out: hair in front of the face, unless the photo shows hair there
    if keepout is not None and len(s):
        in_face = keepout.contains(s.points)
        if visible_hair is not None:
            in_face &= ~visible_hair
        apply(in_face, "face")
        if visible_hair is not None:
            uv = project_points(cam, s.points)
            col, row = np.rint(uv[:, 0]).astype(np.int64), np.rint(uv[:, 1]).astype(np.int64)
            inside_img = ((row >= 0) & (row < mask.shape[0]) & (col >= 0)
                          & (col < mask.shape[1]))
            visible_hair = np.zeros(s.n_points, bool)
            visible_hair[inside_img] = grown[row[inside_img], col[inside_img]]

    # 4. background: projects off the hair region, and the head does not hide it
    if visible_hair is not None and len(s):
        off = ~visible_hair
        if off.any():
            hidden = head_occlusion(head, cam, s.points[off])
            off[np.flatnonzero(off)[hidden]] = False
        apply(off, "background")

    # 5. isolated points (sticking out of the hair)
    if isolation_m > 0 and len(s) > 1:
        apply(_isolated_points(s, isolation_m), "isolated")

    # 6. length outliers against the neighbours
    if length_ratio > 0 and len(s) >= 3:
        bad = _length_outliers(s, length_ratio, int(length_neighbours))
        report["length"] += int(np.count_nonzero(bad))
        s = s.subset(np.flatnonzero(~bad))
        ids = ids[~bad]

    report["output"] = len(s)
    report["removed"] = report["input"] - len(s)
    return s, report
