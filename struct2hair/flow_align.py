"""Bending the strands the photo shows onto the photo's own flow.

Two ways, for two kinds of hair:

- :func:`comb_to_flow` turns each buzz-length strand rigidly about its root's normal
  (in the scalp's tangent plane) to the combing the photo's orientation map shows: a
  buzz cut's silhouette cannot choose its combing, so the pipeline runs it after the
  retrieval wherever it takes the ranking's flow term out for a buzz cut (on by
  default there);
- :func:`align_to_flow` bends the visible part of any strand in the image plane (off
  by default: see below).

The fitted method's strands come from a library hairstyle warped to the hair region's
outline (:mod:`struct2hair.deform`): the outline moves, the combing does not, so the
flow of a retrieved crop (where its parting lies, how its strands fan over the crown)
is the library seed's.  Where the portrait's orientation map is confident it is far
closer to the true flow than that: on the tune set (master seed 1, exact trimap, the
4 px map, refined) its upper half of confidence lies 4-9° from the true front flow of
the short, receding and long straight or wavy renders, where the fitted strands lie
13-18° from it.

Here every strand's projection is moved, in the image plane with each point's depth
kept, to the least-squares compromise between three wishes (Chai et al. 2012's strands
that follow the image's orientation field, written as a chain of springs):

- each visible segment ``i`` (between points ``i`` and ``i + 1``) over the hair region
  should point along the photo's orientation at its midpoint (signed to agree with the
  segment, the map being undirected) with its own projected length, weighted by the
  map's confidence there (:func:`_segment_weights`);
- every other segment keeps its own vector (weight 1), so that the rest of a strand
  follows its turned part instead of kinking where the photo's flow ends;
- every point stays where it is, weakly (a reach of :data:`REACH_PX` pixels along the
  strand) and firmly within a few pixels of the region's outline (:data:`EDGE_PX`), so
  that the silhouette the deformation matched is kept.

For one strand of points ``p_0`` (the root, fixed) ... ``p_{K-1}`` this is, per image
axis, the tridiagonal system (:func:`_spring_system`)

    -w_{j-1} p_{j-1} + (w_{j-1} + w_j + lambda) p_j - w_j p_{j+1}
        = w_{j-1} g_{j-1} - w_j g_j + lambda p0_j,

``g_i`` the wished segment, ``lambda`` the point's anchor and ``w_{K-1} = 0``, solved
for every strand at once by the Thomas algorithm (:func:`_solve_tridiagonal`).

Measured on the tune set (master seed 1, 14 cases, exact trimap and camera; see
``docs/reconstruction.md``): HairSale 11.42 -> 10.87°, front IoU and precision the
same, F1 at 3 mm / 30° 0.853 -> 0.839 (long hair's visible strands move by millimetres
in 3D).  Off by default (``fit_hairstyle(flow_align=False)``).

References
----------
M. Chai, L. Wang, Y. Weng, Y. Yu, B. Guo, K. Zhou, *Single-view hair modeling for portrait
manipulation*, ACM TOG 31(4), 2012 (strands traced along the image's orientation field).
L. H. Thomas (1949), the tridiagonal algorithm (``docs/REFERENCES.md``).
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .strands import Strands

__all__ = ["align_to_flow", "comb_to_flow", "segment_flow_error", "REACH_PX", "EDGE_PX",
           "CONFIDENCE_FULL", "MAX_TURN_DEG", "COMB_LENGTHS_M", "COMB_ANGLES_DEG",
           "COMB_NEIGHBOURS"]

#: How far along a strand (pixels of the image) an aligned run may drift from where
#: it was before its anchors pull it back: the anchor of a point is
#: ``(segment length / REACH_PX)^2``, so a turn of a whole crop (20-100 px long) is
#: free and the reach does not depend on how finely a strand is sampled.
REACH_PX = 200.0

#: Points within about this many pixels of the hair region's outline are held there
#: (anchor ``exp(-distance / EDGE_PX)``): the deformation matched the outline, and a
#: turned strand that drifts past it is spill.  On 14 tune cases (F1 at 3 mm / 30°,
#: HairSale): 6 px gave 0.848 / 11.08°, 3 px 0.839 / 10.87°, 2 px 0.825 / 10.71°.
EDGE_PX = 3.0

#: Orientation confidence (the refined map's) at which a segment's wish weighs as
#: much as the rest of the strand's wish to keep its shape; ramped from 0.
CONFIDENCE_FULL = 0.5

#: A segment more than this many degrees from the photo's orientation is left to its
#: shape: there the map reads something other than these strands (skin between
#: sparse hair, a parting's edge, a curl's shading) more often than they are off.
MAX_TURN_DEG = 60.0


def _check_flow(theta, confidence, region):
    """The photo's orientation map, its confidence (float64) and the hair region (bool),
    checked to be images of one shape."""
    from .masks import as_mask

    theta = np.asarray(theta, np.float64)
    confidence = np.asarray(confidence, np.float64)
    if theta.ndim != 2 or theta.shape != confidence.shape:
        raise InputError("theta and confidence must be two images of one shape")
    hair = as_mask(region, what="the hair region")
    if hair.shape != theta.shape:
        raise InputError(f"the hair region is {hair.shape[0]}x{hair.shape[1]}, the "
                         f"orientation map {theta.shape[0]}x{theta.shape[1]}")
    return theta, confidence, hair


def _map_at_segments(uv, theta, confidence, hair):
    """The map at the midpoint of every segment of strands ``uv`` (N, K, 2), pixels:
    the segments (N, K-1, 2), the orientation there (0 where there is none) and the
    confidence (0 where there is no orientation, off the image or off the region)."""
    h, w = theta.shape
    seg = np.diff(uv, axis=1)
    mid = 0.5 * (uv[:, 1:] + uv[:, :-1])
    iu = np.round(mid[..., 0]).astype(np.int64)
    iv = np.round(mid[..., 1]).astype(np.int64)
    inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
    iu, iv = np.clip(iu, 0, w - 1), np.clip(iv, 0, h - 1)
    th = theta[iv, iu]
    conf = np.where(np.isfinite(th) & inside & hair[iv, iu],
                    np.nan_to_num(confidence[iv, iu]), 0.0)
    return seg, np.nan_to_num(th), conf


def segment_flow_error(points, camera, theta, confidence, hair, occluder):
    """The angle of every segment of strands ``points`` (N, K, 3), head frame, metres, to
    the photo's orientation map, and the segment's weight.

    Returns
    -------
    angle : ndarray (N, K-1)
        Radians, 0 to π/2 (the map is undirected).
    weight : ndarray (N, K-1)
        The map's confidence at the segment times its projected length (pixels); 0 where
        the head hides the segment (``occluder.hidden_by_head``) or the map has nothing
        there (:func:`_map_at_segments`).
    """
    from .retrieval import project_points

    n, k = points.shape[:2]
    uv, depth = project_points(camera, points.reshape(-1, 3))
    seen = ~occluder.hidden_by_head(uv, depth).reshape(n, k)
    seg, th, conf = _map_at_segments(uv.reshape(n, k, 2), theta, confidence, hair)
    conf = np.where(seen[:, 1:] & seen[:, :-1], conf, 0.0)
    angle = np.abs(np.arctan2(seg[..., 1], seg[..., 0]) - th) % np.pi
    return np.minimum(angle, np.pi - angle), conf * np.sqrt((seg ** 2).sum(axis=2))


def _undirected_cos(dx, dy, theta):
    """``|cos|`` of the angle between segments ``(dx, dy)`` and undirected
    orientations ``theta`` (radians), and the sign that turns ``theta`` onto the
    segment's direction."""
    c, s = np.cos(theta), np.sin(theta)
    dot = dx * c + dy * s
    norm = np.sqrt(dx * dx + dy * dy)
    return np.abs(dot) / np.maximum(norm, 1e-12), np.where(dot < 0, -1.0, 1.0)


def _segment_weights(cos_turn, confidence, visible, full, max_turn_deg):
    """A segment's flow weight: its confidence ramped to 1 at ``full``, 0 where it is
    not ``visible`` or turns by more than ``max_turn_deg``."""
    w = np.clip(confidence / full, 0.0, 1.0)
    w[~visible] = 0.0
    w[cos_turn < np.cos(np.radians(max_turn_deg))] = 0.0
    return w


def _spring_system(p0, g, w, lam):
    """The tridiagonal system of the springs for one image axis.

    ``p0`` (N, K) the points' coordinates (the root first, fixed), ``g`` (N, K-1) the
    wished segments, ``w`` (N, K-1) their weights, ``lam`` (N, K-1) the anchors of
    points 1 .. K-1.  Returns ``sub, diag, sup, rhs``, each (N, K-1), for the unknowns
    ``p_1 .. p_{K-1}``."""
    w_next = np.zeros_like(w)
    w_next[:, :-1] = w[:, 1:]                    # w_j, zero past the tip
    g_next = np.zeros_like(g)
    g_next[:, :-1] = g[:, 1:]
    diag = w + w_next + lam
    sub = -w
    sup = -w_next
    rhs = w * g - w_next * g_next + lam * p0[:, 1:]
    rhs[:, 0] += w[:, 0] * p0[:, 0]              # the fixed root
    sub[:, 0] = 0.0
    return sub, diag, sup, rhs


def _solve_tridiagonal(sub, diag, sup, rhs):
    """Thomas algorithm for many tridiagonal systems at once, (N, M) each; the systems
    are diagonally dominant where every anchor is positive, so no pivoting is needed."""
    m = diag.shape[1]
    c = np.empty_like(diag)
    d = np.empty_like(rhs)
    c[:, 0] = sup[:, 0] / diag[:, 0]
    d[:, 0] = rhs[:, 0] / diag[:, 0]
    for j in range(1, m):
        denom = diag[:, j] - sub[:, j] * c[:, j - 1]
        c[:, j] = sup[:, j] / denom
        d[:, j] = (rhs[:, j] - sub[:, j] * d[:, j - 1]) / denom
    x = np.empty_like(d)
    x[:, -1] = d[:, -1]
    for j in range(m - 2, -1, -1):
        x[:, j] = d[:, j] - c[:, j] * x[:, j + 1]
    return x


def align_to_flow(strands: Strands, camera, head, theta, confidence, region, *,
                  reach_px: float = REACH_PX, edge_px: float = EDGE_PX,
                  full: float = CONFIDENCE_FULL,
                  max_turn_deg: float = MAX_TURN_DEG,
                  occluder=None) -> tuple[Strands, dict]:
    """Bend the visible part of every strand onto the photo's orientation map.

    Parameters
    ----------
    strands : Strands
        Strands (any point counts), root first, head frame, metres.
    camera : AffineCamera
        The portrait's camera.
    head : Head
        Hides the hair behind it (:class:`~struct2hair.retrieval.HeadOccluder`); moved
        points are kept 1 mm outside it.
    theta, confidence : ndarray (H, W)
        The photo's orientation map (radians, undirected) and its confidence; NaN or 0
        where there is none.
    region : ndarray (H, W)
        The hair region (bool, alpha or uint8): only segments over it follow the map,
        and points near its outline are held (:data:`EDGE_PX`).
    reach_px, edge_px : float
        :data:`REACH_PX`, :data:`EDGE_PX` (pixels, positive).
    full : float
        Confidence at which a segment's wish weighs fully (:data:`CONFIDENCE_FULL`).
    max_turn_deg : float
        :data:`MAX_TURN_DEG`, in (0, 90].
    occluder : HeadOccluder, optional
        The head's occluder through ``camera`` at the map's size (the clip's, reused);
        default: built here.

    Returns
    -------
    strands : Strands
        The same strands and point counts, roots unchanged; a strand with no segment
        over confident flow is returned exactly as it was.
    report : dict
        ``{"aligned": segments that follow the map, "strands": strands bent,
        "moved_px": mean image move of their points}``.

    Raises
    ------
    InputError
        Maps or region of different shapes, or a non-positive setting.

    References
    ----------
    Chai et al. (2012); issue #10 item 3 ("a 3D orientation field whose visible part
    follows the dense 2D orientation map").

    """
    from scipy.ndimage import distance_transform_edt

    from .retrieval import HeadOccluder, project_points, unproject_points

    theta, confidence, hair = _check_flow(theta, confidence, region)
    settings = (reach_px, edge_px, full)
    if not all(np.isfinite(x) and x > 0 for x in settings) or not 0 < max_turn_deg <= 90:
        raise InputError(f"reach_px, edge_px and full must be positive and max_turn_deg "
                         f"in (0, 90], got {settings} and {max_turn_deg}")
    none = {"aligned": 0, "strands": 0, "moved_px": 0.0}
    counts = np.asarray(strands.counts, np.int64)
    if len(strands) == 0 or counts.max() < 2:
        return strands, none
    # Strands of any point counts, padded to the longest with their last point; the
    # padding's segments have no weight, so it moves nothing real.
    k = int(counts.max())
    start = np.asarray(strands.offsets[:-1], np.int64)
    index = start[:, None] + np.minimum(np.arange(k)[None, :], counts[:, None] - 1)
    real = np.arange(k)[None, :] < counts[:, None]
    flat = strands.points.astype(np.float64)
    uv_all, depth_all = project_points(camera, flat)
    h, w = theta.shape
    occluder = occluder or HeadOccluder(head, camera, (h, w))
    hidden = occluder.hidden_by_head(uv_all, depth_all)[index]
    uv = uv_all[index]
    seg, th, conf = _map_at_segments(uv, theta, confidence, hair)
    cos_turn, sign = _undirected_cos(seg[..., 0], seg[..., 1], th)
    visible = ~hidden[:, 1:] & ~hidden[:, :-1] & real[:, 1:]
    flow = _segment_weights(cos_turn, conf, visible, float(full), float(max_turn_deg))
    bent = np.flatnonzero((flow > 0).any(axis=1))
    if not bent.size:
        return strands, none
    # Only the strands with a wish are solved; the others stay exactly as they were.
    uv, seg, real, hidden = uv[bent], seg[bent], real[bent], hidden[bent]
    flow, th, sign = flow[bent], th[bent], sign[bent]
    length = np.sqrt((seg ** 2).sum(axis=2))
    wished = np.stack([np.cos(th), np.sin(th)], axis=2) * (sign * length)[..., None]
    keep = (flow == 0) & real[:, 1:]
    wished[keep] = seg[keep]
    weight = np.where(keep, 1.0, flow)
    # The anchors' reach is in pixels, not in segments: a strand's segments are 0.2 px
    # long on a buzz cut and 5 px on long hair.
    step = np.nanmedian(np.where(real[:, 1:], length, np.nan), axis=1)
    lam = (np.maximum(step, 1e-3) / float(reach_px)) ** 2
    inside_d = distance_transform_edt(hair)
    pu = np.clip(np.round(uv[..., 0]).astype(np.int64), 0, w - 1)
    pv = np.clip(np.round(uv[..., 1]).astype(np.int64), 0, h - 1)
    d = np.where(hidden, np.inf, inside_d[pv, pu])
    lam = lam[:, None] + np.exp(-d / float(edge_px))[:, 1:]
    new = np.empty_like(uv)
    new[:, 0] = uv[:, 0]
    for axis in range(2):
        sub, diag, sup, rhs = _spring_system(uv[..., axis], wished[..., axis], weight, lam)
        new[:, 1:, axis] = _solve_tridiagonal(sub, diag, sup, rhs)
    moved = real.copy()
    moved[:, 0] = False
    rows = index[bent][moved]
    out = flat.copy()
    out[rows] = head.push_outside(unproject_points(camera, new[moved], depth_all[rows]),
                                  margin=0.001)
    shift = np.linalg.norm(new[moved] - uv[moved], axis=1)
    return (Strands(out.astype(strands.points.dtype), strands.offsets),
            {"aligned": int((flow > 0).sum()), "strands": int(bent.size),
             "moved_px": float(shift.mean()) if shift.size else 0.0})


#: Strands this long (metres, arc length) are combed round to the photo's flow by
#: :func:`comb_to_flow`: a buzz cut's (the library's 1.5-3 cm), not a shaved head's
#: stubble (0.7-1.2 cm, 10-15 px at 512², whose map reads the shading: on the tune
#: set and master seeds 3 and 4 combing them turned 3 of 6 shaved heads 1-3° worse),
#: nor a crop's (a turned 5-10 cm strand leaves the silhouette: short_straight front
#: IoU 0.95 -> 0.75).
COMB_LENGTHS_M = (0.013, 0.04)

#: The turns about the root's normal :func:`comb_to_flow` tries, degrees.
COMB_ANGLES_DEG = tuple(float(a) for a in range(-40, 41, 5))

#: Roots whose costs are pooled before a turn is chosen: neighbouring strands of a
#: cut lie combed alike, and one strand's few visible pixels are noise.
COMB_NEIGHBOURS = 64

#: Every how many points a strand is scored by (:func:`comb_to_flow`).
_COMB_STRIDE = 10

#: At most this many strands are scored (evenly spread over the chosen ones); every
#: strand takes the turn of the nearest scored root (the pooling spans several anyway).
_COMB_SCORED = 2000


def _turned(offsets, normals, angle):
    """Offsets (N, K, 3) turned by ``angle`` (radians, (N,) or a number) about unit
    ``normals`` (N, 3) (Rodrigues' formula)."""
    a = np.broadcast_to(np.asarray(angle, np.float64), (len(offsets),))[:, None, None]
    n = normals[:, None, :]
    along = np.einsum("nkd,nd->nk", offsets, normals)[..., None]
    return (offsets * np.cos(a) + np.cross(np.broadcast_to(n, offsets.shape), offsets)
            * np.sin(a) + n * along * (1.0 - np.cos(a)))


def comb_to_flow(strands: Strands, camera, head, theta, confidence, region, *,
                 lengths=COMB_LENGTHS_M, angles=COMB_ANGLES_DEG,
                 neighbours: int = COMB_NEIGHBOURS,
                 occluder=None) -> tuple[Strands, dict]:
    """Turn short strands about their roots' normals to the way the photo combs them.

    A buzz cut's silhouette is its skull's: whichever way the library crop that wins
    is combed, its outline fits, so the ranking cannot choose the combing (and the
    pipeline takes its flow term out for hair this thin,
    ``pipeline.SHORT_HAIR_ORIENTATION_WEIGHT``), while the photo's orientation map,
    where confident, shows it (on tune-set buzz case_000 its upper half of confidence
    lies 5° from the true flow, the retrieved strands 16°).  Every strand of
    ``lengths`` is tried turned by each of ``angles`` about the scalp's normal at its
    root (a rigid turn in the scalp's tangent plane: the strand keeps its shape,
    length and root), scored by the confidence- and length-weighted angle between its
    visible segments over the region and the map; the scores of its ``neighbours``
    nearest roots are pooled and the best turn taken.  Strands with nothing visible
    near them are left as they are.

    Parameters
    ----------
    strands : Strands
        Strands (any point counts), root first, head frame, metres.
    camera : AffineCamera
    head : Head
        Hides the hair behind it; turned points are kept 1 mm outside it; its distance
        field gives the roots' normals.
    theta, confidence : ndarray (H, W)
        The photo's orientation map (radians, undirected) and its confidence.
    region : ndarray (H, W)
        The hair region: only segments over it are scored.
    lengths : (float, float)
        Arc lengths (metres) of the strands turned (:data:`COMB_LENGTHS_M`).
    angles : sequence of float
        Turns tried, degrees (:data:`COMB_ANGLES_DEG`; 0 among them).
    neighbours : int
        Roots pooled (:data:`COMB_NEIGHBOURS`).
    occluder : HeadOccluder, optional
        As in :func:`align_to_flow`.

    Returns
    -------
    strands : Strands
        Same strands, counts and roots.
    report : dict
        ``{"combed": strands turned, "mean_turn_deg": their mean absolute turn}``.

    Raises
    ------
    InputError
        Maps or region of different shapes, or settings out of range.

    References
    ----------
    Chai et al. (2012) (strands follow the image's orientation field); issue #10 ("the
    visible part follows the dense 2D orientation map").
    """
    from scipy.spatial import cKDTree

    from .retrieval import HeadOccluder

    theta, confidence, hair = _check_flow(theta, confidence, region)
    lo, hi = (float(x) for x in lengths)
    turns = np.radians(np.asarray(angles, np.float64))
    if not (0 <= lo < hi) or turns.size == 0 or not np.any(turns == 0) or int(neighbours) < 1:
        raise InputError(f"lengths must be 0 <= lo < hi metres, angles must hold 0 and "
                         f"neighbours be >= 1, got {lengths}, {angles}, {neighbours}")
    none = {"combed": 0, "mean_turn_deg": 0.0}
    if len(strands) == 0:
        return strands, none
    arc = strands.lengths()
    chosen = np.flatnonzero((arc >= lo) & (arc <= hi) & (strands.counts >= 2))
    if not chosen.size:
        return strands, none
    all_counts = np.asarray(strands.counts, np.int64)[chosen]
    all_start = np.asarray(strands.offsets[:-1], np.int64)[chosen]
    pts = strands.points.astype(np.float64)
    all_root = pts[all_start]
    all_normals = head.sdf_grid.query(all_root)[1]
    all_normals /= np.maximum(np.linalg.norm(all_normals, axis=1, keepdims=True), 1e-12)
    # The strands scored: every m-th chosen one (deterministic), pooled over as many
    # roots as ``neighbours`` of all the chosen ones span.
    step = max(1, int(np.ceil(len(chosen) / _COMB_SCORED)))
    scored = np.arange(0, len(chosen), step)
    pool = max(1, int(round(int(neighbours) / step)))
    counts, start = all_counts[scored], all_start[scored]
    # Scored on every _COMB_STRIDE-th point (and the tip): a buzz strand's 100 points
    # lie a fraction of a pixel apart.
    k = int(counts.max())
    at = np.unique(np.concatenate([np.arange(0, k, _COMB_STRIDE), [k - 1]]))
    index = start[:, None] + np.minimum(at[None, :], counts[:, None] - 1)
    root, normals = all_root[scored], all_normals[scored]
    offsets = pts[index] - root[:, None]
    h, w = theta.shape
    occluder = occluder or HeadOccluder(head, camera, (h, w))
    cost = np.empty((turns.size, len(scored)))
    weight = np.empty_like(cost)
    for j, a in enumerate(turns):
        q = root[:, None] + _turned(offsets, normals, a)
        d, wt = segment_flow_error(q, camera, theta, confidence, hair, occluder)
        cost[j], weight[j] = (wt * d).sum(axis=1), wt.sum(axis=1)
    # Pooled over the nearest roots, each turn's cost over the weight the strands have
    # as they are (a turn that hides a strand does not win by showing less of it).
    tree = cKDTree(root)
    nb = tree.query(root, k=min(pool, len(scored)))[1].reshape(len(scored), -1)
    zero = int(np.flatnonzero(turns == 0)[0])
    pooled = cost[:, nb].sum(axis=2) / np.maximum(weight[zero][nb].sum(axis=1), 1e-12)
    best = turns[np.argmin(pooled, axis=0)]
    best[weight[zero][nb].sum(axis=1) <= 0] = 0.0
    pick = best[tree.query(all_root)[1]]
    moved = np.flatnonzero(pick != 0)
    if not moved.size:
        return strands, none
    # Whole strands turn (every point, not only the scored ones), padded to one count.
    n_pts = all_counts[moved]
    full = all_start[moved, None] + np.minimum(np.arange(int(n_pts.max()))[None, :],
                                               n_pts[:, None] - 1)
    body = np.arange(full.shape[1])[None, :] < n_pts[:, None]
    body[:, 0] = False
    m_root = all_root[moved]
    turned = m_root[:, None] + _turned(pts[full] - m_root[:, None], all_normals[moved],
                                       pick[moved])
    rows = full[body]
    out = pts.copy()
    out[rows] = head.push_outside(turned[body], margin=0.001)
    return (Strands(out.astype(strands.points.dtype), strands.offsets),
            {"combed": int(moved.size),
             "mean_turn_deg": float(np.degrees(np.abs(pick[moved])).mean())})
