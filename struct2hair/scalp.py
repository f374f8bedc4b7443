"""Bald, shaved and very short hair: told from the hair region and the skull outline.

The reconstruction of chapters 4–5 traces strands in the hair region and grows a full
head from them; on a bald head or a buzz cut there is nothing to trace, and it returns a
messy short hairstyle with strands sticking up.  Before it runs, :func:`assess_scalp`
compares the hair region with the scalp the fitted camera projects:

* ``crown_coverage``: the share of the visible scalp roots above the forehead (the
  upper half of the visible roots) whose pixel is hair;
* ``side_coverage``: the same for the lower half (temples, sides, back of the head);
* ``extent_m``: how far the hair reaches outside the projected skull outline (95th
  percentile of the distance of the hair pixels outside it, in metres through the
  camera's scale).  A camera fitted to the face landmarks is off by a few pixels, and
  an outline a few pixels off makes the hair on one side look that much thicker; with
  ``camera_slack`` the outline is moved to the place within that many pixels where the
  hair stands least far outside it, and ``extent_m`` is taken there (``protrusion_m``,
  a bump against the rest of the outline, against the camera's own outline);

* ``protrusion_m``: how much farther than the rest of the outline the hair stands off
  at its thickest place (the largest minus the median of the hair's greatest distance
  outside the skull outline in each of 72 directions from the skull's centre, metres): a
  knot or a tail seen beside or above the head, which a crop of even thickness lacks;

and calls the head ``"bald"`` when the crown is mostly skin, ``"buzz"`` when hair
covers it but stays within :data:`BUZZ_EXTENT_M` of the skull, else ``"hair"``.
:func:`short_hair_strands` grows uniform short strands (:data:`BUZZ_LENGTH_M`) on the
roots the photo shows covered (a bald head's fringe at the sides, or a buzz cut's
hairline) and, for a buzz cut, on the roots the photo cannot see.
"""

from __future__ import annotations

import cv2
import numpy as np

from .errors import InputError
from .masks import as_mask
from .strands import Strands

__all__ = ["BUZZ_EXTENT_M", "BUZZ_LENGTH_M", "BALD_CROWN_COVERAGE", "LANDMARK_CAMERA_SLACK",
           "assess_scalp", "hairline_convergence", "hairline_flow", "short_hair_strands"]

#: Hair within this distance (metres) of the skull outline is a buzz cut or a crop.
BUZZ_EXTENT_M = 0.015
#: A crown with less of its visible roots under hair than this is bald.
BALD_CROWN_COVERAGE = 0.25
#: Length of the uniform short strands of a buzz cut (and a bald head's fringe).
BUZZ_LENGTH_M = 0.010
#: How far (a share of the projected skull outline's width) the skull outline of a camera
#: fitted to the face landmarks may lie from the true one, for ``assess_scalp``'s
#: ``camera_slack``.  On the tuning set and two more renders of the short-hair families
#: (master seeds 3, 4; 512 px, skull outline about 160 px wide) the landmark camera's
#: outline lay 0.3-3.6 px (up to about 2 %) from the true one, mostly lower and about 1 %
#: smaller, which made the hair's 95th-percentile extent 1.5-4.6 mm thicker and turned 2
#: of the 4 buzz cuts (and 1 of the 3 receding crops) the true camera calls "buzz" into
#: "hair"; with this slack all 34 cases get the true camera's kind (a 3 % slack brought
#: 2 of the 8 short_straight crops to 15.0 mm, at the threshold, and letting the scale
#: move 1 % as well to 14.8 mm, under it: "buzz").
LANDMARK_CAMERA_SLACK = 0.02
#: Roots whose outward normal faces the camera at least this much are visible.
_VISIBLE_COS = 0.2


def _projected(camera, points: np.ndarray) -> np.ndarray:
    P = np.asarray(camera.P, np.float64)
    return points @ P[:, :3].T + P[:, 3]


def _visible(camera, normals: np.ndarray) -> np.ndarray:
    from .render import view_direction

    return normals @ view_direction(camera) > _VISIBLE_COS


def _covered(uv: np.ndarray, hair: np.ndarray) -> np.ndarray:
    h, w = hair.shape[:2]
    u = np.clip(np.round(uv[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.round(uv[:, 1]).astype(int), 0, h - 1)
    return _inside(uv, hair.shape) & hair[v, u]


def _inside(uv: np.ndarray, shape) -> np.ndarray:
    return (uv[:, 0] >= 0) & (uv[:, 0] < shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < shape[0])


def _skull_mask(camera, head, size) -> np.ndarray:
    """The projected head's silhouette (its convex hull), uint8 0/1 of ``size``."""
    skull = np.zeros(size, np.uint8)
    outline = cv2.convexHull(np.round(_projected(camera, np.asarray(
        head.vertices, np.float64))).astype(np.int32))
    cv2.fillConvexPoly(skull, outline, 1)
    return skull


def _outline_offsets(skull: np.ndarray, slack: float) -> np.ndarray:
    """Integer pixel offsets (dx, dy) within ``slack`` times the skull's width of zero."""
    xs = np.flatnonzero(skull.any(axis=0))
    radius = slack * float(xs[-1] - xs[0] + 1) if xs.size else 0.0
    r = int(np.floor(radius))
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
    keep = dx ** 2 + dy ** 2 <= radius ** 2
    return np.stack([dx[keep], dy[keep]], axis=1)


def _extent_px(ys: np.ndarray, xs: np.ndarray, dist: np.ndarray) -> float:
    """95th percentile of the distance outside the outline of the hair pixels (ys, xs)
    that lie outside it (0 when none do), pixels; (ys, xs) index ``dist``."""
    d = dist[ys, xs]
    d = d[d > 0]
    return float(np.percentile(d, 95)) if d.size else 0.0


def _least_extent(hair: np.ndarray, skull: np.ndarray, slack: float) -> float:
    """The hair's 95th-percentile extent outside the skull outline (pixels) with the
    outline moved, within ``slack`` of its width, to where that extent is least.

    One distance map of the outline, padded by the largest move so that the moved
    outline never leaves it (hair near the frame's edge is measured as it is, with no
    outline coming in from outside); moving the outline by (dx, dy) is reading the hair
    at (-dx, -dy) on it.  Only hair within the move of the outline or outside it can
    lie outside a moved outline, so the rest is left out of the search.
    """
    offsets = _outline_offsets(skull, slack)
    r = int(np.abs(offsets).max()) if offsets.size else 0
    padded = cv2.copyMakeBorder(skull, r, r, r, r, cv2.BORDER_CONSTANT, value=0)
    dist = cv2.distanceTransform((padded == 0).astype(np.uint8), cv2.DIST_L2, 5)
    depth = cv2.distanceTransform(skull, cv2.DIST_L2, 5)
    ys, xs = np.nonzero(hair & (depth <= r + 1))
    return min(_extent_px(ys - dy + r, xs - dx + r, dist) for dx, dy in offsets)


def assess_scalp(hair_mask, camera, head, *, headwear=None,
                 camera_slack: float = 0.0) -> dict:
    """How much of the scalp the photo shows under hair, and how thick the hair is.

    Parameters
    ----------
    hair_mask : array_like (H, W) or None
        The hair region (bool, 0/1, 0/255 or alpha); None when none was found.
    camera : AffineCamera
        The portrait's camera (head metres → pixels).
    head : Head
        The head the camera was fitted to (its roots, normals and mesh).
    headwear : array_like (H, W), optional
        Pixels recognised as a hat: the roots under it are unknown, not bald.
    camera_slack : float
        How far the camera's skull outline may lie from the true one, as a share of its
        width (0 to 0.1; :data:`LANDMARK_CAMERA_SLACK` for a camera fitted to the face
        landmarks, 0 for a known camera): ``extent_m`` is taken with the outline moved,
        within that many pixels, to where the hair stands least far outside it;
        ``protrusion_m`` (a bump relative to the rest) against the camera's own outline.

    Returns
    -------
    dict
        ``kind`` (``"bald"``, ``"buzz"`` or ``"hair"``), ``crown_coverage``,
        ``side_coverage``, ``extent_m``, ``protrusion_m``, ``crown_seen``.  Roots
        projecting outside the picture or under headwear are left out; a crown the
        photo does not show (hat, cropped) is ``"hair"``: the reconstruction decides.

    References
    ----------
    Thesis §5.1 (the camera that projects the head into the portrait).
    """
    try:
        slack_ok = 0.0 <= float(camera_slack) <= 0.1
    except (TypeError, ValueError):
        slack_ok = False
    if not slack_ok:
        raise InputError(f"camera_slack must be a number within 0 to 0.1, got {camera_slack!r}")
    roots = np.asarray(head.roots, np.float64)
    visible = _visible(camera, np.asarray(head.root_normals, np.float64))
    if not visible.any():
        raise InputError("no scalp root faces the camera: the camera does not look at "
                         "the head")
    if hair_mask is None:
        return {"kind": "bald", "crown_coverage": 0.0, "side_coverage": 0.0, "extent_m": 0.0,
                "protrusion_m": 0.0, "crown_seen": 1.0}
    size = np.shape(hair_mask)
    hair = as_mask(hair_mask, what="the hair mask")
    uv = _projected(camera, roots[visible])
    covered = _covered(uv, hair)
    # Above the forehead = the upper half of the visible roots in the image.
    crown = uv[:, 1] <= np.median(uv[:, 1])
    known = _inside(uv, size)
    if headwear is not None:
        known &= ~_covered(uv, as_mask(headwear, size, what="the headwear mask"))
    seen_crown, seen_side = crown & known, ~crown & known
    crown_cov = float(covered[seen_crown].mean()) if seen_crown.any() else 1.0
    side_cov = float(covered[seen_side].mean()) if seen_side.any() else 1.0
    crown_seen = float(seen_crown.sum() / max(crown.sum(), 1))
    skull = _skull_mask(camera, head, size)
    dist = cv2.distanceTransform((skull == 0).astype(np.uint8), cv2.DIST_L2, 5)
    outside = hair & (skull == 0)
    extent = protrusion = 0.0
    scale = max(float(camera.decompose()[1]), 1e-9)
    if outside.any():
        extent = (_least_extent(hair, skull, float(camera_slack)) if camera_slack > 0
                  else float(np.percentile(dist[outside], 95))) / scale
        # The knot's bump is taken against the camera's own outline: moving the outline
        # towards the thickest side (the least extent) would flatten the bump it
        # measures, and KNOT_PROTRUSION_M was tuned without the slack.
        protrusion = _thickness_bump(outside, dist, skull) / scale
    if crown_seen < 0.5:
        kind = "hair"  # the photo does not show the crown: nothing to tell
    elif crown_cov < BALD_CROWN_COVERAGE:
        kind = "bald"
    elif extent < BUZZ_EXTENT_M:
        kind = "buzz"
    else:
        kind = "hair"
    return {"kind": kind, "crown_coverage": round(crown_cov, 3),
            "side_coverage": round(side_cov, 3), "extent_m": round(extent, 4),
            "protrusion_m": round(protrusion, 4), "crown_seen": round(crown_seen, 3)}


#: Directions round the skull's centre in which the outline's hair thickness is taken.
_OUTLINE_DIRECTIONS = 72


def _thickness_bump(outside: np.ndarray, dist: np.ndarray, skull: np.ndarray) -> float:
    """Pixels by which the hair's thickest place outside the skull outline exceeds its
    median thickness over the directions (from the skull's centre) that have hair."""
    ys, xs = np.nonzero(outside)
    cy, cx = (float(np.mean(a)) for a in np.nonzero(skull))
    angle = np.arctan2(ys - cy, xs - cx)
    bins = ((angle + np.pi) / (2 * np.pi) * _OUTLINE_DIRECTIONS).astype(np.int64)
    thickness = np.zeros(_OUTLINE_DIRECTIONS)
    np.maximum.at(thickness, bins % _OUTLINE_DIRECTIONS, dist[ys, xs])
    thickness = thickness[thickness > 0]
    return float(thickness.max() - np.median(thickness))


#: Half-width (eye spans, outer eye corners) of the columns over the forehead in which
#: :func:`hairline_convergence` compares the hair's coverage (set by hand: the forehead's
#: width between the temples).
_FOREHEAD_HALF_WIDTH = 0.6
#: The forehead skin sample of :func:`hairline_convergence`: rows from this far to that
#: far above the brows (eye spans), over the same columns at half their width (set by
#: hand: forehead skin below any hairline).
_SKIN_ROWS = (0.35, 0.2)
#: Hair and skin colours closer than this (CIELAB distance, 8-bit Lab units) cannot be
#: told apart pixel by pixel: :func:`hairline_convergence` says nothing (set by hand).
_MIN_HAIR_SKIN_DISTANCE = 20.0
#: Hair drawn to a tie lies side by side over the top of the head: a top third less
#: covered than this is a cap too sparse to read (on the tuning set and a seed-3 set
#: nearly every 4,000-strand render covered 0.85-1.0 of it (one 0.84), 1,000-strand
#: caps 0.63-0.80, with the hairline of a sparse clipper cut as thin as a bun's).
_DENSE_TOP = 0.85
#: A lowest third covered less than this is a hair region spilled over the forehead
#: skin, not a hairline (a spilled automatic region measured 0.0, the sleekest bun 0.41).
_MIN_HAIRLINE_SHARE = 0.3


#: The least uncovered share :func:`_strand_density` reads: the colour test tells the
#: covered share to about a percent (highlights and shading pass for skin or hair), and a
#: floor of half a pixel instead made a fully covered top's density grow with its pixel
#: count, so that any cap covered in full over the top read as converging unless its
#: hairline was covered above 0.9 (a solid buzz cut, common in photos); at this floor a
#: fully covered top reads as converging only with a hairline covered at most 0.77.  No
#: decision on the tuning renders moved (their covered tops are 0.90-1.0).
_MIN_UNCOVERED = 0.01


def _strand_density(covered_share: float) -> float:
    """Strand density (strand widths per unit length, up to a common factor) that covers
    ``covered_share`` of the scalp: a Boolean model of strands laid down at random covers
    ``c = 1 - exp(-density * width)``, so the density is ``-ln(1 - c)`` (Hall 1988, ch. 3),
    the uncovered share taken as at least :data:`_MIN_UNCOVERED`."""
    return -float(np.log(max(1.0 - covered_share, _MIN_UNCOVERED)))


def _forehead_band(hair: np.ndarray, landmarks_uv):
    """The brows' centre (pixels), the eye span, the columns ``c0:c1`` over the forehead
    (within :data:`_FOREHEAD_HALF_WIDTH` eye spans of the brows' centre) and the rows
    above the brows where the hair region has pixels in them."""
    from .landmarks import check_landmarks_uv

    lm, ocular = check_landmarks_uv(landmarks_uv)
    brow = lm[17:27].mean(axis=0)
    w = hair.shape[1]
    c0 = int(np.clip(round(brow[0] - _FOREHEAD_HALF_WIDTH * ocular), 0, w))
    c1 = int(np.clip(round(brow[0] + _FOREHEAD_HALF_WIDTH * ocular), 0, w))
    rows = np.flatnonzero(hair[:, c0:c1].any(axis=1))
    # Only the hair above the brows: a tail hanging below the chin is not the hairline.
    return brow, ocular, c0, c1, rows[rows < brow[1]]


def _hairline_shares(image, hair_mask, landmarks_uv) -> list[float] | None:
    """Covered share of the hair region's top, middle and lowest third over the forehead
    (see :func:`hairline_convergence`), or None where they cannot be read."""
    hair = as_mask(hair_mask, what="the hair mask")
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[:2] != hair.shape or img.shape[2] < 3:
        raise InputError(f"the image of shape {img.shape} does not fit the hair mask "
                         f"{hair.shape}")
    if img.dtype != np.uint8:
        raise InputError(f"hairline_convergence needs an 8-bit RGB image, got {img.dtype}")
    brow, ocular, c0, c1, rows = _forehead_band(hair, landmarks_uv)
    h = hair.shape[0]
    band = hair[:, c0:c1]
    if rows.size < 6:
        return None
    # Only the forehead's columns are compared: convert just those.
    lab = cv2.cvtColor(np.ascontiguousarray(img[:, c0:c1, :3]),
                       cv2.COLOR_RGB2LAB).astype(np.float64)
    top, bottom = int(rows.min()), int(rows.max()) + 1
    cuts = np.round(np.linspace(top, bottom, 4)).astype(int)
    s0 = int(np.clip(round(brow[1] - _SKIN_ROWS[0] * ocular), 0, h))
    s1 = int(np.clip(round(brow[1] - _SKIN_ROWS[1] * ocular), 0, h))
    q = (c1 - c0) // 4
    skin_px = lab[s0:s1, q:c1 - c0 - q][~band[s0:s1, q:c1 - c0 - q]]
    top_px = lab[cuts[0]:cuts[1]][band[cuts[0]:cuts[1]]]
    if len(skin_px) < 10 or len(top_px) < 10:
        return None
    skin, hair_colour = np.median(skin_px, axis=0), np.median(top_px, axis=0)
    if np.linalg.norm(hair_colour - skin) < _MIN_HAIR_SKIN_DISTANCE:
        return None
    covered = (np.linalg.norm(lab - hair_colour, axis=2)
               < np.linalg.norm(lab - skin, axis=2)) & band
    return [float(covered[a:b].sum()) / max(int(band[a:b].sum()), 1)
            for a, b in zip(cuts[:-1], cuts[1:], strict=True)]


def hairline_convergence(image, hair_mask, landmarks_uv) -> float | None:
    """How many times denser the strands lie over the top of the head than at the front
    hairline.

    Over the forehead (the columns within :data:`_FOREHEAD_HALF_WIDTH` eye spans of the
    brows' centre) the hair region's rows are cut in thirds; in each third a region
    pixel counts as covered when its colour lies nearer the hair's (the median of the
    top third) than the forehead skin's (CIELAB).  Strands laid side by side at random
    cover a share ``c = 1 - exp(-density * width)`` of the scalp, so each third's strand
    density is ``-ln(1 - c)`` (:func:`_strand_density`), and their ratio hardly moves
    with how many strands there are, which the ratio of the covered shares does (a
    3,500-strand clipper cut thins towards its hairline as much as an 8,000-strand bun);
    a top covered in full says only that its density is high, and is read at the floor
    :data:`_MIN_UNCOVERED`.  Hair gathered to a tie behind the head runs from every root
    towards the tie, so the strands converge as they go up: at the hairline each covers
    only its own root's line and the skin shows between them, while over the top they
    lie side by side.  A crop or a clipper cut keeps each strand near its root; its
    ratio is the foreshortening of the top seen from the front alone (renders of 3,500
    to 8,000 strands, given trimap: clipper cuts 1.8-3.0, buzz cuts 1.5-2.3, hair drawn
    to a tie 3.2-6.2).

    Parameters
    ----------
    image : ndarray (H, W, 3) uint8
        The portrait (RGB).
    hair_mask : array_like (H, W)
        The hair region.
    landmarks_uv : ndarray (68, 2)
        The face's landmarks in the image (pixels).

    Returns
    -------
    float or None
        Strand density of the top third over that of the lowest third (about 1 to 3:
        hair that stays near its roots; more: converging towards the top); None when the
        region does not reach over the forehead, the hair's colour cannot be told from
        the skin's there, the top is too sparsely covered to read (:data:`_DENSE_TOP`)
        or the lowest third is mostly skin (a region spilled over the forehead,
        :data:`_MIN_HAIRLINE_SHARE`).

    Raises
    ------
    InputError
        An image that is not 8-bit RGB of the mask's size, or landmarks that are not 68
        finite points (:func:`~struct2hair.landmarks.check_landmarks_uv`).

    References
    ----------
    Thesis §5.1 (the landmarks); the ``tied_back``/``bun`` families of
    :mod:`struct2hair.library` (strands drawn to a tie point behind the head); Hall 1988
    (coverage by a Boolean model).

    Examples
    --------
    >>> from struct2hair.scalp import _strand_density
    >>> round(_strand_density(0.95) / _strand_density(0.6), 2)
    3.27
    """
    shares = _hairline_shares(image, hair_mask, landmarks_uv)
    if shares is None or shares[0] < _DENSE_TOP or shares[2] < _MIN_HAIRLINE_SHARE:
        return None
    return _strand_density(shares[0]) / _strand_density(shares[2])


#: Fewest region pixels with an orientation over the forehead for
#: :func:`hairline_flow` to read (set by hand: a few rows of the band).
_MIN_FLOW_PIXELS = 20


def hairline_flow(theta, confidence, hair_mask, landmarks_uv) -> float | None:
    """How well the strands over the forehead point to the top of the hair there.

    Over the forehead's columns (those of :func:`hairline_convergence`), each region
    pixel above the brows compares the photo's strand direction with the direction from
    the pixel to the top of the region over the brows' centre; the result is the mean
    ``|cos|`` of the angle between them, weighted by the orientation's confidence.  Hair
    gathered to a tie behind the head runs from every root up over the top towards the
    tie, so seen from the front its strands converge on the top of the head (renders of
    buns, ties and ponytails with the knot hidden, given and automatic region, master
    seeds 1 and 3-8: 0.53-0.70); hair combed back without a tie reads alike (receding
    crops 0.63-0.76), which :func:`hairline_convergence` tells apart.  A clipper or buzz
    cut's strands are a few millimetres long and seen end-on: its orientation map
    follows the shading, in bands round the skull's outline, across that direction
    (0.35-0.50), whatever its coverage ratio reads.

    Parameters
    ----------
    theta : ndarray (H, W)
        The photo's orientation map (radians, undirected, image axes: x right, y down;
        NaN where none), :class:`~struct2hair.orientation.OrientationField` ``theta``.
    confidence : ndarray (H, W) or None
        Its confidence (eq. 4.15); None weighs every pixel alike.
    hair_mask : array_like (H, W)
        The hair region.
    landmarks_uv : ndarray (68, 2)
        The face's landmarks in the image (pixels).

    Returns
    -------
    float or None
        Between 0 (every strand across the direction to the top) and 1 (every strand
        along it); about 0.64 for directions at random.  None when the region does not
        reach over the forehead or too few of its pixels there have an orientation.

    Raises
    ------
    InputError
        A map or confidence of another size than the mask, or landmarks that are not
        68 finite points (:func:`~struct2hair.landmarks.check_landmarks_uv`).

    References
    ----------
    Thesis §4.2 (the orientation map and its confidence, eqs. 4.11-4.15); the
    ``tied_back``/``bun``/``ponytail`` families of :mod:`struct2hair.library`.

    Examples
    --------
    >>> import numpy as np
    >>> from struct2hair.head import standard_head
    >>> from struct2hair.eval_set import eval_camera
    >>> camera = eval_camera(256)
    >>> lm = camera.project(standard_head().landmarks)
    >>> hair = np.zeros((256, 256), bool)
    >>> hair[40:int(lm[19, 1]) - 5, 60:200] = True
    >>> vertical = np.where(hair, np.pi / 2, np.nan)
    >>> round(hairline_flow(vertical, None, hair, lm), 2)  # combed straight up
    0.83
    >>> round(hairline_flow(np.where(hair, 0.0, np.nan), None, hair, lm), 2)  # across
    0.42
    """
    hair = as_mask(hair_mask, what="the hair mask")
    th = np.asarray(theta, np.float64)
    conf = np.ones(hair.shape) if confidence is None else np.asarray(confidence, np.float64)
    if th.shape != hair.shape or conf.shape != hair.shape:
        raise InputError(f"the orientation map {th.shape} and its confidence {conf.shape} "
                         f"must have the hair mask's size {hair.shape}")
    brow, _, c0, c1, rows = _forehead_band(hair, landmarks_uv)
    if rows.size < 6:
        return None
    band = np.zeros(hair.shape, bool)
    band[rows, c0:c1] = hair[rows, c0:c1]
    band &= np.isfinite(th) & np.isfinite(conf)
    vv, uu = np.nonzero(band)
    if len(vv) < _MIN_FLOW_PIXELS:
        return None
    weight = np.clip(conf[vv, uu], 0.0, None) + 1e-6
    toward_top = np.arctan2(rows.min() - vv, brow[0] - uu)
    return float((np.abs(np.cos(th[vv, uu] - toward_top)) * weight).sum() / weight.sum())


def short_hair_strands(head, camera, hair_mask, *, kind: str, n_strands: int,
                       length_m: float = BUZZ_LENGTH_M, n_points: int = 5,
                       seed: int = 0) -> Strands:
    """Uniform short strands on the roots the photo shows under hair.

    Parameters
    ----------
    head : Head
    camera : AffineCamera
    hair_mask : array_like (H, W) or None
        The hair region; None = no hair seen.
    kind : {"bald", "buzz"}
        ``"bald"``: only the visible roots under hair (a fringe; none = an empty
        hairstyle); ``"buzz"``: those and every root the camera cannot see.
    n_strands : int
        Largest number of strands (an evenly spread subset of the roots).
    length_m : float
        Strand length in metres, along the root's normal (at most 15 mm).
    n_points : int
        Points per strand.
    seed : int
        Seed of the root subset.

    Returns
    -------
    Strands
        3D strands in the head frame (possibly none).
    """
    if kind not in ("bald", "buzz"):
        raise InputError(f"kind must be 'bald' or 'buzz', got {kind!r}")
    if not 0 < length_m <= 0.015:
        raise InputError(f"short strands are at most 15 mm long, got {length_m} m")
    roots = np.asarray(head.roots, np.float64)
    normals = np.asarray(head.root_normals, np.float64)
    visible = _visible(camera, normals)
    keep = np.zeros(len(roots), bool)
    if hair_mask is not None:
        keep[visible] = _covered(_projected(camera, roots[visible]),
                                 as_mask(hair_mask, what="the hair mask"))
    if kind == "buzz":
        # Every root the photo cannot see, by the same test as the visible ones: roots
        # seen at a grazing angle (0 <= cos < _VISIBLE_COS) left out made a bald stripe
        # round the head between the visible hair and the back.
        keep |= ~visible
    idx = np.flatnonzero(keep)
    if idx.size == 0:
        return Strands.empty(3)
    if idx.size > n_strands:
        idx = np.sort(np.random.default_rng(seed).choice(idx, n_strands, replace=False))
    t = np.linspace(0.0, length_m, n_points)
    pts = roots[idx, None, :] + normals[idx, None, :] * t[None, :, None]
    return Strands.from_array(pts.astype(np.float32))

