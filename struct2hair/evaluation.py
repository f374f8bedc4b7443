"""Quality metrics for reconstructed hairstyles.

The thesis judges results by eye ("there is no benchmark", §5.4); these are the numbers
the single-view hair literature uses instead:

* 2D, HairStep-style: the IoU of the rendered and reference hair masks, and *HairSale*,
  the mean angle between the rendered and reference strand directions over the
  intersection of the two masks; the IoU split into mask *precision* (how much of the
  rendered hair lies on reference hair: 1 − spill) and *recall* (how much of the reference
  hair is covered: 1 − holes), since one IoU hides which of the two went wrong;
* 3D: Chamfer distance both ways, and strand-point precision / recall / F1 where a point
  matches when a point of the other set lies within a distance **and** its tangent is
  within an angle (2 mm / 20°, 3 mm / 30°, 4 mm / 40°);
* the error of strand lengths, strands paired by their roots.

All metrics take plain arrays or :class:`~struct2hair.strands.Strands` and are
deterministic (subsampling, when asked, takes a seed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .errors import InputError
from .masks import as_mask
from .strands import Strands
from .threads import worker_threads

__all__ = [
    "F1_THRESHOLDS",
    "PointMatch",
    "mask_iou",
    "mask_precision_recall",
    "hair_sale",
    "chamfer_mm",
    "point_f1",
    "strand_length_error_mm",
    "score_2d",
    "score_3d",
]

#: (distance in metres, angle in degrees) pairs used in the literature.
F1_THRESHOLDS: tuple[tuple[float, float], ...] = ((0.002, 20.0), (0.003, 30.0), (0.004, 40.0))


def mask_iou(mask_a, mask_b) -> float:
    """Intersection over union of two hair masks of the same shape.

    Each mask may be bool, 0/1, 0/255 or a float alpha (:func:`~struct2hair.masks.as_mask`);
    a soft matte counts as hair where its coverage is at least 0.5.

    Two empty masks agree perfectly (1.0); one empty mask against a non-empty one is 0.0.

    Examples
    --------
    >>> a = np.zeros((4, 4), bool); a[:2] = True
    >>> b = np.zeros((4, 4), bool); b[1:3] = True
    >>> round(mask_iou(a, b), 3)
    0.333
    """
    a = as_mask(mask_a, what="mask_a")
    b = as_mask(mask_b, what="mask_b")
    if a.shape != b.shape:
        raise InputError(f"masks differ in shape: {a.shape} vs {b.shape}")
    union = np.count_nonzero(a | b)
    if union == 0:
        return 1.0
    return float(np.count_nonzero(a & b) / union)


def mask_precision_recall(mask_ref, mask_pred) -> tuple[float, float]:
    """Precision and recall of a predicted mask against a reference mask.

    Parameters
    ----------
    mask_ref, mask_pred : array_like of bool, shape (H, W)
        Reference and predicted masks.

    Returns
    -------
    precision : float
        Fraction of predicted pixels that are reference pixels (1 − spill onto the
        background).  An empty prediction has precision 0 unless the reference is empty
        too (then 1): an empty result never scores better than a wrong one.
    recall : float
        Fraction of reference pixels the prediction covers (1 − holes).  An empty
        reference gives 1.

    Examples
    --------
    >>> ref = np.zeros((4, 4), bool); ref[:2] = True          # 8 pixels
    >>> pred = np.zeros((4, 4), bool); pred[1:4] = True       # 12 pixels, 4 on ref
    >>> [round(x, 3) for x in mask_precision_recall(ref, pred)]
    [0.333, 0.5]
    """
    a = np.asarray(mask_ref, bool)
    b = np.asarray(mask_pred, bool)
    if a.shape != b.shape:
        raise InputError(f"masks differ in shape: {a.shape} vs {b.shape}")
    n_ref, n_pred = np.count_nonzero(a), np.count_nonzero(b)
    hit = np.count_nonzero(a & b)
    recall = 1.0 if n_ref == 0 else hit / n_ref
    if n_pred == 0:
        precision = 1.0 if n_ref == 0 else 0.0
    else:
        precision = hit / n_pred
    return float(precision), float(recall)


def _undirected_angle_deg(theta_a, theta_b) -> np.ndarray:
    """Angle between two undirected 2D orientations (radians mod π), in degrees in [0, 90]."""
    d = np.abs(np.asarray(theta_a, np.float64) - np.asarray(theta_b, np.float64)) % np.pi
    return np.degrees(np.minimum(d, np.pi - d))


def hair_sale(theta_ref, theta_pred, mask_ref, mask_pred) -> float:
    """HairSale: mean orientation difference over the intersection of two hair masks.

    Parameters
    ----------
    theta_ref, theta_pred : ndarray, shape (H, W)
        Strand direction per pixel in radians (undirected, any range; taken mod π).
    mask_ref, mask_pred : ndarray of bool, shape (H, W)
        Hair masks.

    Returns
    -------
    float
        Mean angle in degrees, in [0, 90]. With an empty intersection there is nothing
        to compare and the worst value, 90, is returned (so that an empty prediction
        never scores better than a wrong one).

    References
    ----------
    Zheng et al., *HairStep* (CVPR 2023), §5: HairSale over the mask intersection.
    """
    ref, pred = as_mask(mask_ref, what="mask_ref"), as_mask(mask_pred, what="mask_pred")
    if ref.shape != pred.shape:
        raise InputError("orientation maps and masks must share one shape")
    m = ref & pred
    if np.shape(theta_ref) != m.shape or np.shape(theta_pred) != m.shape:
        raise InputError("orientation maps and masks must share one shape")
    if not m.any():
        return 90.0
    a = np.asarray(theta_ref)[m]
    b = np.asarray(theta_pred)[m]
    ok = np.isfinite(a) & np.isfinite(b)
    if not ok.any():
        return 90.0
    return float(_undirected_angle_deg(a[ok], b[ok]).mean())


def _points_and_tangents(strands: Strands, max_points: int | None, seed: int):
    pts = strands.points.astype(np.float64)
    tan = strands.tangents().astype(np.float64)
    if max_points is not None and pts.shape[0] > max_points:
        idx = np.random.default_rng(seed).choice(pts.shape[0], max_points, replace=False)
        idx.sort()
        pts, tan = pts[idx], tan[idx]
    return pts, tan


def chamfer_mm(gt: Strands, pred: Strands, *, max_points: int | None = 200_000,
               seed: int = 0) -> dict:
    """Chamfer distance between two strand point sets, both ways, in millimetres.

    Returns
    -------
    dict
        ``gt_to_pred`` (mean distance from each reference point to the nearest predicted
        point; measures completeness), ``pred_to_gt`` (accuracy) and ``mean`` of the two.
        ``None`` values where a set is empty.
    """
    if gt.n_points == 0 or pred.n_points == 0:
        return {"gt_to_pred": None, "pred_to_gt": None, "mean": None}
    g, _ = _points_and_tangents(gt, max_points, seed)
    p, _ = _points_and_tangents(pred, max_points, seed + 1)
    workers = worker_threads()
    d_gp = cKDTree(p).query(g, workers=workers)[0].mean() * 1000.0
    d_pg = cKDTree(g).query(p, workers=workers)[0].mean() * 1000.0
    return {"gt_to_pred": float(d_gp), "pred_to_gt": float(d_pg), "mean": float((d_gp + d_pg) / 2)}


@dataclass(frozen=True)
class PointMatch:
    """Precision, recall and F1 at one distance / angle threshold."""

    distance_mm: float
    angle_deg: float
    precision: float
    recall: float
    f1: float

    def to_dict(self) -> dict:
        return {k: float(v) for k, v in self.__dict__.items()}


def _neighbours(src_p, src_t, dst_tree, dst_t, dist, k):
    """Distances to, and tangent cosines with, the ``k`` nearest destination points of
    every source point within ``dist``.

    One query at the largest threshold serves every smaller one: the neighbours within
    a smaller distance are a prefix of these (nearest first), exactly what a query
    bounded at that distance would return.
    """
    k = min(k, dst_tree.n)
    d, idx = dst_tree.query(src_p, k=k, distance_upper_bound=dist, workers=worker_threads())
    if k == 1:
        d, idx = d[:, None], idx[:, None]
    idx = np.where(np.isfinite(d), idx, 0)
    # Undirected tangents: a strand traced tip-to-root still lies along the same hair.
    cos = np.abs(np.einsum("nd,nkd->nk", src_t, dst_t[idx]))
    return d, cos


def _matched_fraction(d, cos, dist, cos_min) -> float:
    """Fraction of source points with a neighbour within ``dist`` and the angle."""
    if d.shape[0] == 0:
        return 0.0
    return float(np.mean(np.any((d <= dist) & (cos >= cos_min), axis=1)))


def point_f1(gt: Strands, pred: Strands, thresholds=F1_THRESHOLDS, *, k: int = 16,
             max_points: int | None = 200_000, seed: int = 0) -> list[PointMatch]:
    """Strand-point precision / recall / F1 under distance **and** angle thresholds.

    A predicted point is correct when a reference point lies within ``distance`` of it
    and their tangents differ by less than ``angle`` (precision); symmetrically for the
    reference points (recall).  The angle test looks at the ``k`` nearest points inside
    the distance, which is exact whenever fewer than ``k`` points fall in that ball.

    Parameters
    ----------
    gt, pred : Strands
        Reference and predicted strands, in metres.
    thresholds : sequence of (float, float)
        (distance in metres, angle in degrees) pairs.
    k : int
        Neighbours examined per point.
    max_points : int or None
        Random subsample of points per set (seeded) to bound the cost.

    Returns
    -------
    list of PointMatch
    """
    if gt.n_points == 0 or pred.n_points == 0:
        return [PointMatch(d * 1000, a, 0.0, 0.0, 0.0) for d, a in thresholds]
    g, gt_t = _points_and_tangents(gt, max_points, seed)
    p, pt_t = _points_and_tangents(pred, max_points, seed + 1)
    for dist, angle in thresholds:
        if dist <= 0 or not 0 < angle <= 90:
            raise InputError(f"bad threshold ({dist} m, {angle} deg)")
    g_tree, p_tree = cKDTree(g), cKDTree(p)
    reach = max(d for d, _ in thresholds)
    p_d, p_cos = _neighbours(p, pt_t, g_tree, gt_t, reach, k)  # precision side
    g_d, g_cos = _neighbours(g, gt_t, p_tree, pt_t, reach, k)  # recall side
    out = []
    for dist, angle in thresholds:
        cos_min = float(np.cos(np.radians(angle)))
        precision = _matched_fraction(p_d, p_cos, dist, cos_min)
        recall = _matched_fraction(g_d, g_cos, dist, cos_min)
        f1 = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
        out.append(PointMatch(dist * 1000.0, angle, precision, recall, f1))
    return out


def strand_length_error_mm(gt: Strands, pred: Strands) -> dict:
    """Error of strand lengths, each predicted strand paired with the reference strand
    whose root is nearest to its root.

    Returns
    -------
    dict
        ``mean_abs`` and ``median_abs`` errors in millimetres, ``mean_relative`` (fraction
        of the reference length), and ``root_distance_mm`` (mean distance of the paired
        roots, which says how meaningful the pairing is). ``None`` values if a set is empty.
    """
    if len(gt) == 0 or len(pred) == 0:
        return {"mean_abs": None, "median_abs": None, "mean_relative": None,
                "root_distance_mm": None}
    d, idx = cKDTree(gt.roots).query(pred.roots, workers=worker_threads())
    lg = gt.lengths()[idx]
    lp = pred.lengths()
    err = np.abs(lp - lg)
    rel = err / np.maximum(lg, 1e-6)
    return {"mean_abs": float(err.mean() * 1000), "median_abs": float(np.median(err) * 1000),
            "mean_relative": float(rel.mean()), "root_distance_mm": float(d.mean() * 1000)}


def score_3d(gt: Strands, pred: Strands, *, max_points: int | None = 200_000,
             seed: int = 0, chamfer: bool = True) -> dict:
    """All 3D scores of ``pred`` against ``gt`` as a JSON-ready dict.

    ``chamfer=False`` leaves the Chamfer distance out (``None`` values), a third of the
    cost, for evaluations that do not report it.
    """
    if gt.dim != 3 or pred.dim != 3:
        raise InputError("3D scores need 3D strands")
    return {
        "chamfer_mm": chamfer_mm(gt, pred, max_points=max_points, seed=seed) if chamfer
        else {"gt_to_pred": None, "pred_to_gt": None, "mean": None},
        "point_f1": [m.to_dict() for m in point_f1(gt, pred, max_points=max_points, seed=seed)],
        "strand_length_error_mm": strand_length_error_mm(gt, pred),
        "n_strands": {"gt": len(gt), "pred": len(pred)},
    }


def score_2d(mask_ref, theta_ref, mask_pred, theta_pred) -> dict:
    """2D scores: hair-mask IoU, precision, recall and HairSale (degrees)."""
    precision, recall = mask_precision_recall(mask_ref, mask_pred)
    return {"iou": mask_iou(mask_ref, mask_pred), "precision": precision, "recall": recall,
            "hair_sale_deg": hair_sale(theta_ref, theta_pred, mask_ref, mask_pred)}
