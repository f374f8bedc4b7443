"""The ``fitted`` reconstruction: a retrieved whole hairstyle, deformed to the photo.

Where the thesis path lifts ~50 sketch strokes to 3D and diffuses them over the scalp,
this path starts from a whole example hairstyle (Hu et al. 2015; AutoHair, Chai et al.
2016), so the hair the photo cannot see comes from a real hairstyle:

1. **retrieval** (:func:`~struct2hair.retrieval.rank_hairstyles`): the library
   hairstyles whose projection through the fitted camera best matches the hair region
   and its orientation map, after a length-class filter;
2. **guides**: the best few (scores within a margin of the best, of its texture and
   within :data:`BLEND_LENGTH_RATIO` of its mean strand length) regenerated at guide
   resolution from their ``(family, seed, params)``, more guides for a better score
   (where the hair's region runs off the frame's bottom, loose hair or a tied tail that
   hangs on past the frame is grown, and compared for the length rule, at the median
   of its family's length or tail length range above the length at which it is seen
   to reach past the frame, :func:`_unseen_median`: the photo cannot show how long it
   is, only that it is that long at least; and without the seed's smooth field of
   length variation over the scalp, :func:`_unseen_params`; loose hair the photo sees
   end inside the frame keeps its own);
3. **deformation** (:func:`~struct2hair.deform.deform_strands`): each winner's guides
   warped in the image plane so that their silhouette fills the hair region, depth
   kept, roots on the scalp, the head never penetrated (:func:`_deform_each`);
4. **densify**: ``n_strands`` scalp roots, each given to one of the winners (at random,
   in proportion to its weight times how much better than the others its guides near
   the root follow the photo's flow, :func:`_flow_shares`, seeded) and grown as the
   inverse-distance blend of that winner's three nearest deformed guides (offsets from
   their roots); a root the camera
   cannot see grows hair only where the winners have some (:func:`_prior_covers`: a
   bald crown's hidden back stays bare, where the photo cannot say otherwise);
5. **clip** (:func:`clip_to_region`): every strand is cut where it first shows over the
   background (a visible point outside the hair region dilated by the matting band) or
   hangs, hidden behind the neck, lower than the chin and than the hair the photo shows
   beside it (:func:`hanging_limit_rows`); strands whose visible root is already outside
   are dropped, and as many new roots between the head's own, where the hair survives,
   take their place (:func:`_refill`), so the result has the strands asked for;
6. **temples** (:func:`_fill_temples`): where the photo shows hair over the temples
   that the strands leave bare (the standard head's scalp ends at the brows' height
   beside the eyes), strands are rooted on the temples' skin the camera sees, grown and
   clipped as in 4-5, in place of as many of the scalp's;
7. **bare bands** (:func:`_fill_bare`): where the photo shows hair off the head beside
   the strands' silhouette that they leave bare (a winner thinner than the photo's hair
   beside a wider head, locks beside the neck), copies of the nearest visible strands
   are moved out over it in the image plane, roots kept, and clipped as in 5, in place
   of as many others.

References
----------
L. Hu, C. Ma, L. Luo, H. Li, *Single-view hair modeling using a hairstyle database*,
ACM TOG 34(4), 2015.  M. Chai, T. Shao, H. Wu, Y. Weng, K. Zhou, *AutoHair*, ACM TOG
35(4), 2016.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from .errors import InputError
from .masks import as_mask
from .retrieval import CURL_WEIGHT, CURL_WHOLE_INCOHERENCE, ORIENTATION_WEIGHT, is_curled
from .strands import Strands
from .vectors import unitize

__all__ = ["FittedResult", "fit_hairstyle", "densify_from_guides", "relax_kinks",
           "family_median_length",
           "clip_to_region",
           "hanging_limit_rows", "default_band_px", "default_snap_px", "guides_hsd",
           "fitted_pipeline_result"]


@dataclass
class FittedResult:
    """What :func:`fit_hairstyle` produced.

    Attributes
    ----------
    strands : Strands
        The hairstyle, head frame, metres.
    guides : Strands
        The deformed guide strands it was densified from.
    guide_sources : list of str
        ``"<family>-<seed>"`` of each guide, ``"<family>-<seed>-<tuck>"`` for a
        hairstyle swept behind the shoulders (``Candidate.tuck``).
    guide_roots : ndarray of int
        Head root index of each guide.
    candidates : list of dict
        The winners (:meth:`Candidate.to_dict` plus ``weight``), best first.
    meta : dict
        ``deform`` (silhouette IoU before / after), ``clip`` (strands cut, dropped,
        ``refilled`` from new scalp roots, rooted on the ``temples``, copied out over
        ``bare`` hair), ``timings``
        (seconds per step), ``n_ranked`` (hairstyles ranked), ``curl`` (the
        photo's orientation incoherence,
        :func:`~struct2hair.retrieval.photo_curliness`, None where nothing was
        measured, the probability of curls it gives,
        :func:`~struct2hair.retrieval.curled_probability`, which the ranking charges
        straight candidates for at ``curl_weight``, and where it was ``measured``:
        ``"below_nose"``, ``"whole_region"`` (``curl_whole_region``) or None),
        ``length_prior`` (a list of ``{source, parameter, length, median}``: the
        winners regrown at the median of their family's ``length`` or ``tail_length``
        range above their reach past the frame, :func:`_unseen_median`, and the buns at
        their family's median wound ``tail_length``, :func:`family_median_length`: the
        ``parameter``, from their own, metres).
    """

    strands: Strands
    guides: Strands
    guide_sources: list[str]
    guide_roots: np.ndarray
    candidates: list[dict]
    meta: dict = field(default_factory=dict)


#: Gabor wavelength (pixels of the working image) of the orientation map the fitted
#: method ranks and grows by: Chai et al. (2012)'s 4 px, not the thesis's 8 px
#: (:data:`~struct2hair.orientation.DEFAULT_WAVELENGTH`, kept by the thesis method).  At
#: 8 px a thin cap of hair combed back reads the shading and the outline's band rather
#: than its strands: on the tune set (master seed 1, exact trimap) the unrefined map is
#: 26.0 deg from the true front orientation at 8 px against 20.8 at 4 px, the refined one
#: 24.0 against 16.1 (the ponytails and buns 30-40 deg at 8 px, 20-29 at 5 px), and at
#: 8 px the ranking's flow term put the library ponytails whose true HairSale is 3 deg
#: behind tied-back cuts of 28 deg (case_035).  Only the ranking's flow term reads this
#: map in the pipeline (and ``fit_hairstyle(growth="volume")``).
ORIENTATION_WAVELENGTH = 4.0

#: A root the camera cannot see grows hair only within this many guide spacings (the
#: median distance between neighbouring guide roots) of a guide's root: the winners'
#: own scalp coverage (:func:`_prior_covers`).  Guides are spread evenly over the roots
#: a hairstyle grows from, so inside its coverage every root lies within about 0.7
#: spacings of one; 2.5 keeps a blend's sparser winners whole.
COVER_REACH = 2.5

#: Gaussian width (points of a 100-point strand, scaled with the point count) that
#: parts a guide's shape, blended between the nearest guides, from its waves and curls,
#: taken from the nearest guide alone (:func:`densify_from_guides`): a wave of 6 cm on a
#: 50 cm strand (12 points) keeps 89 % of its amplitude as detail, while bends longer than
#: about 25 points are blended.  Guides grow with their own phases, so a blend of three
#: averaged the coils away: on library hairstyles an afro's strands came out 15 %
#: shorter (per-strand length error 37 mm, 5 mm with the detail kept) and long waves
#: lost a fifth of their amplitude.  Only for winners with waves or curls
#: (:func:`_has_texture`).
DETAIL_SIGMA = 4.0

#: Gathered guide points per block of :func:`densify_from_guides` (about 5 MB).
_DENSIFY_POINTS = 200_000

#: Strand points per block of :func:`clip_to_region`.
_CLIP_POINTS = 262_144


def default_band_px(shape) -> int:
    """The margin the clip allows around the hair region: 0.2 % of the larger side of
    the image, at least 1 px (1 px at 512², 2 px at 1024²).

    The hair region is already the matte's 0.5 level, so a strand that shows beyond it
    is spill; a wider margin (1 %, 5 px at 512²) cost 4 points of front precision on the
    tuning set for under 1 point of recall."""
    return max(1, int(round(0.002 * max(int(shape[0]), int(shape[1])))))


def densify_from_guides(guides: Strands, head, roots, *, k: int = 3,
                        detail_sigma: float | None = None) -> Strands:
    """Strands at ``roots`` blended from the ``k`` nearest guides (inverse squared
    distance weights of the roots), every guide resampled to one point count.

    Guides on the other side of a parting from the nearest one (leaving their roots
    more than :data:`PART_TURN_DEG` from its direction, :func:`_same_side`) are not
    blended: the average of hair combed left and right would stand up off the parting.

    With ``detail_sigma`` only each guide's shape (its offsets from the root smoothed
    along the strand by a Gaussian of that many points, per 100 points) is blended; its
    detail, the rest (waves, curls), comes from the nearest guide alone, so that coils
    of different phases do not average each other away (:data:`DETAIL_SIGMA`).

    Parameters
    ----------
    guides : Strands
        Guide strands, all with the same point count, root first.
    head : Head
        Keeps every non-root point 1 mm outside.
    roots : ndarray, shape (N, 3)
        New roots on the scalp, metres.
    k : int
        Guides blended per strand.
    detail_sigma : float, optional
        Points (of a 100-point strand) of the smoothing that parts shape from detail;
        None blends the whole offsets.

    Returns
    -------
    Strands
        ``N`` strands with the guides' point count; ``points[offsets[i]] == roots[i]``.
    """
    counts = guides.counts
    if len(guides) == 0 or np.any(counts != counts[0]):
        raise InputError("guides must be a non-empty set of strands of one point count")
    n_pts = int(counts[0])
    if detail_sigma is not None and not (np.isfinite(detail_sigma) and detail_sigma > 0):
        raise InputError(f"detail_sigma must be a positive number of points, got "
                         f"{detail_sigma}")
    g = guides.points.astype(np.float64).reshape(len(guides), n_pts, 3)
    offsets = g - g[:, :1]
    detail = None
    if detail_sigma is not None:
        offsets, detail = _shape_and_detail(offsets, detail_sigma * n_pts / 100.0)
    roots = np.asarray(roots, np.float64)
    k = int(min(max(1, k), len(guides)))
    dist, idx = cKDTree(g[:, 0]).query(roots, k=k)
    dist, idx = dist.reshape(len(roots), k), idx.reshape(len(roots), k)
    w = 1.0 / (dist + 1e-3) ** 2
    if k > 1:
        w *= _same_side(offsets, idx)
    w /= w.sum(axis=1, keepdims=True)
    out = np.empty((len(roots), n_pts, 3), np.float32)
    # Blocks of strands: each strand is computed on its own, and the (N, k, points, 3)
    # gathered guide offsets of a whole 100,000-strand call would take 0.7 GB.
    block = max(1, _DENSIFY_POINTS // (k * n_pts))
    for s in range(0, len(roots), block):
        e = min(s + block, len(roots))
        pts = roots[s:e, None, :] + np.einsum("nk,nkpd->npd", w[s:e], offsets[idx[s:e]])
        if detail is not None:
            pts += detail[idx[s:e, 0]]
        body = pts[:, 1:].reshape(-1, 3)
        pts[:, 1:] = head.push_outside(body, margin=0.001).reshape(e - s, n_pts - 1, 3)
        pts[:, 0] = roots[s:e]
        out[s:e] = pts
    return Strands.from_array(out)


#: Share of a guide's points over which its leaving direction is read for
#: :func:`_same_side`.
PART_LEAD_SHARE = 0.1
#: Guides whose leaving directions differ by more than this (degrees) lie on two sides of
#: a parting or a crown's whorl and are not blended.
PART_TURN_DEG = 90.0


def _same_side(offsets: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(N, k) 1 where the ``k`` nearest guides of a root (``idx``, nearest first) leave
    their roots within :data:`PART_TURN_DEG` of the nearest one's direction, else 0.

    The blend of guides from two sides of a parting runs neither way: a strand rooted on
    the parting line would stand up or point at the face, where the photo shows the hair
    parted (HairSale's largest errors on straight hair lay along the parting).
    """
    lead = max(1, int(round(PART_LEAD_SHARE * (offsets.shape[1] - 1))))
    leave = unitize(offsets[:, lead])
    cos = np.einsum("nkd,nd->nk", leave[idx], leave[idx[:, 0]])
    same = (cos >= np.cos(np.deg2rad(PART_TURN_DEG))).astype(np.float64)
    same[:, 0] = 1.0  # the nearest guide always counts (a guide that has not left its root)
    return same


def _has_texture(params: dict) -> bool:
    """Whether a library hairstyle grows waves or curls, the detail
    :func:`densify_from_guides` keeps from the nearest guide (straight hair's detail is
    the strands' own jitter, which the blend of the nearest guides smooths)."""
    return is_curled(params) or float(params.get("wave_amplitude", 0.0) or 0.0) > 0.0


def _shape_and_detail(offsets: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Strand offsets from their roots (N, points, 3) parted into a smooth shape (a
    Gaussian of ``sigma`` points along the strand, still 0 at the root) and the detail
    left over (waves and curls), which sum to the offsets."""
    from scipy.ndimage import gaussian_filter1d

    shape = gaussian_filter1d(offsets, sigma, axis=1, mode="nearest")
    shape -= shape[:, :1]
    return shape, offsets - shape


#: A turn between two segments of hanging hair counts as a kink when it exceeds this
#: (degrees) and :data:`KINK_RATIO` times the strand's median turn.  The library's long
#: hair turns by 40-70° in one segment where it meets the shoulder collider at the neck
#: cut (y ≈ -0.23 m on the standard head), while its waves turn by at most ~16° per
#: segment and curls by their median turn or so, so neither counts.
KINK_DEG = 20.0
KINK_RATIO = 2.5
#: Gaussian width (points) of the smoothing round a kink, the half-width (points) of
#: the zone round a kink that is smoothed fully, the points over which the smoothing
#: fades out beyond it (a symmetric box of ``2 * _KINK_FADE + 1`` points), and the passes.
_KINK_SIGMA = 2.5
_KINK_ZONE = 4
_KINK_FADE = 2
_KINK_PASSES = 3


def relax_kinks(strands: Strands, head, *, below_y: float | None = None,
                max_turn_deg: float = KINK_DEG, ratio: float = KINK_RATIO) -> Strands:
    """Spread the sharp bends of hanging hair over a few segments.

    Long library hairstyles drape over a shoulder collider that the head mesh does not
    have; where a strand meets it (at the height of the neck cut) it turns by up to 70°
    within one segment.  Seen from the side, every long strand then creases at the same
    height, and the creases draw a hard ring round the nape of a head that has nothing
    there to bend round.  Here every kink (a turn above ``max_turn_deg`` and ``ratio``
    times the strand's median turn, at a point below ``below_y``) has the points around
    it moved towards their Gaussian average along the strand, a few passes: fully within
    ``_KINK_ZONE - _KINK_FADE`` points of the kink, fading out to nothing at
    ``_KINK_ZONE + _KINK_FADE + 1`` points (so up to 6 points move on each side); every
    point farther away, the root, the strand's ends and its waves away from the kink
    stay where they are, and the corner becomes a drape of a few centimetres' radius
    (the strand is a few millimetres shorter round it).

    Parameters
    ----------
    strands : Strands
        Strands of one point count, root first, head frame, metres.
    head : Head
        Moved points are kept 1 mm outside it (:meth:`~struct2hair.head.Head.push_outside`).
    below_y : float, optional
        Only kinks at points lower than this (metres, head frame) are relaxed; default:
        the chin (landmark 8), so the fringe, partings and curls on the scalp are never
        touched.
    max_turn_deg : float
        Smallest turn between two consecutive segments that counts as a kink, degrees.
    ratio : float
        A kink also turns more than ``ratio`` times its strand's median turn.

    Returns
    -------
    Strands
        Same strands and point counts; strands without a kink are unchanged.

    References
    ----------
    Issue 10: "3D must be plausible from every side"; the shoulder collider of
    :mod:`struct2hair.library` (``_push_out_of_body``).
    """
    from scipy.ndimage import gaussian_filter1d, maximum_filter1d, uniform_filter1d

    if not (0.0 < float(max_turn_deg) < 180.0 and np.isfinite(ratio) and float(ratio) >= 0.0):
        raise InputError(f"max_turn_deg must be in (0, 180) and ratio finite and >= 0, got "
                         f"{max_turn_deg} and {ratio}")
    if below_y is not None and not np.isfinite(below_y):
        raise InputError(f"below_y must be a finite height in metres, got {below_y}")
    if len(strands) == 0:
        return strands
    if strands.dim != 3:
        raise InputError(f"relax_kinks needs 3D strands, got {strands.dim}D")
    counts = strands.counts
    if np.any(counts != counts[0]):
        raise InputError("relax_kinks needs strands of one point count")
    n_pts = int(counts[0])
    if n_pts < 4:
        return strands
    below = float(head.landmarks[8, 1]) if below_y is None else float(below_y)
    # Millimetre moves: single precision is plenty, and half the memory traffic.
    pts = strands.points.astype(np.float32, copy=True).reshape(len(strands), n_pts, 3)
    cos_max = np.float32(np.cos(np.radians(float(max_turn_deg))))
    moved = np.zeros(pts.shape[:2], bool)
    # A later pass can only find kinks in the strands the pass before smoothed.
    active = np.arange(len(strands))
    for _ in range(_KINK_PASSES):
        sub = pts[active]
        seg = np.diff(sub, axis=1)
        length = np.sqrt(np.einsum("nkd,nkd->nk", seg, seg))
        seg /= length[..., None] + np.float32(1e-12)
        # Turn k sits at point k + 1, between segments k and k + 1; a zero-length
        # segment (two points at one place) has no direction and makes no kink.
        cos = np.einsum("nkd,nkd->nk", seg[:, 1:], seg[:, :-1])
        flat = length < np.float32(1e-7)
        cos[flat[:, 1:] | flat[:, :-1]] = 1.0
        sharp = (cos < cos_max) & (sub[:, 1:-1, 1] < below)
        local = np.flatnonzero(sharp.any(axis=1))
        if not local.size:
            break
        turn = np.arccos(np.clip(cos[local], -1.0, 1.0))
        kink = sharp[local] & (turn > ratio * np.median(turn, axis=1, keepdims=True))
        keep = kink.any(axis=1)
        local, kink = local[keep], kink[keep]
        if not local.size:
            break
        rows = active[local]
        at = np.zeros((rows.size, n_pts), np.float32)
        at[:, 1:-1] = kink
        # Points near a kink move towards their Gaussian average along the strand,
        # fully near it and fading out symmetrically (no new kink where the zone ends);
        # the points beyond the fade, the rest of the strand below included, stay
        # where they are, so the hair keeps its fall and its ends.
        zone = maximum_filter1d(at, size=2 * _KINK_ZONE + 1, axis=1, mode="constant")
        weight = uniform_filter1d(zone, size=2 * _KINK_FADE + 1, axis=1, mode="constant")
        weight = np.clip(np.maximum(weight, at), 0.0, 1.0)
        weight[:, [0, -1]] = 0.0
        mine = sub[local]
        smooth = gaussian_filter1d(mine, _KINK_SIGMA, axis=1, mode="nearest")
        mine += weight[..., None] * (smooth - mine)
        pts[rows] = mine
        moved[rows] |= weight > 0.0
        active = rows
    if not moved.any():
        return strands
    # Only the moved points can have come closer to the head than densify left them.
    pts[moved] = head.push_outside(pts[moved], margin=0.001)
    return Strands.from_array(pts.astype(strands.points.dtype))


def default_snap_px(shape) -> int:
    """How far outside the clip's margin a strand point may show and still be moved back
    onto the region instead of ending its strand: 0.6 % of the larger side of the image
    (3 px at 512², about the silhouette mismatch the deformation leaves).  On the tuning
    set it kept 4 mm of mean strand length (tails, long hair) for 1 point of precision."""
    return max(1, int(round(0.006 * max(int(shape[0]), int(shape[1])))))


def hanging_limit_rows(allowed, head_mask, camera, head) -> np.ndarray:
    """The lowest image row, per column, down to which hair hidden by the head may hang.

    Hair behind the neck cannot hang lower than the hair the photo shows beside it:
    long hair behind the shoulders shows on both sides of the neck, and a bob that ends
    at the ear shows ending there.  So a column's limit is the lowest row of ``allowed``
    within half the head's silhouette width of it (a head's width of columns spans from
    behind the neck to the hair beside it), and never above the chin (landmark 8) or the
    lowest scalp root: above the chin the skull and face hide the hair, and nape hair
    behind them is the photo's to neither confirm nor deny.

    Parameters
    ----------
    allowed : ndarray (H, W) bool
        Where hair may show (the hair region dilated by the clip's band).
    head_mask : ndarray (H, W) bool
        The head's silhouette (:attr:`~struct2hair.retrieval.HeadOccluder.mask`).
    camera : AffineCamera
    head : Head

    Returns
    -------
    ndarray (W,) int64
        Image rows (pixels, v down); a point hidden by the head with a larger row in its
        column hangs below the photo's hair.
    """
    from scipy.ndimage import maximum_filter1d

    from .retrieval import project_points

    h, w = allowed.shape
    any_hair = allowed.any(axis=0)
    lowest = np.where(any_hair, h - 1 - np.argmax(allowed[::-1], axis=0), -1)
    columns = np.flatnonzero(head_mask.any(axis=0))
    reach = (int(columns[-1] - columns[0] + 1) // 2) if columns.size else 0
    lowest = maximum_filter1d(lowest, size=2 * reach + 1, mode="constant", cval=-1)
    rows = project_points(camera, np.vstack([head.roots, head.landmarks[8:9]]))[0][:, 1]
    return np.maximum(lowest, int(np.ceil(rows.max()))).astype(np.int64)


def clip_to_region(strands: Strands, camera, region, head, *, band_px: int | None = None,
                   snap_px: int | None = None, unseen=None,
                   body=None) -> tuple[Strands, dict]:
    """Cut every strand where it first shows over the portrait's background.

    A point *shows* when neither the head nor the body hides it
    (:class:`~struct2hair.retrieval.HeadOccluder`, with ``body`` its
    :class:`~struct2hair.retrieval.BodyOccluder`); it is over the background when it
    projects inside the image but outside the hair region dilated by ``band_px`` (the
    photo says nothing about hair beyond its frame).
    A point (not a root) that shows at most ``snap_px`` beyond that is first moved, in
    the image plane with its depth kept, to the nearest allowed pixel (and back out of
    the head): a long strand that strays a few pixels over the outline keeps its length
    instead of losing everything below the stray.
    A point the head hides *hangs* when it lies lower in the image than any hair the
    region shows within half the head's width of its column, and lower than the chin
    (:func:`hanging_limit_rows`): the photo would show such hair beside the neck or
    below the hair it ends with, so a retrieved hairstyle longer than the photo's hair
    does not hang on behind the neck.  A point the body hides never hangs: the shoulders
    hide the hair beside the neck too, and long hair behind them goes on down the back;
    where the region meets the body (the photo's hair goes behind it), the body's rows
    count as hair beside the neck for the limit, so the hair behind the neck goes on
    down with it.
    Each strand keeps the points before its first point still over the background or
    hanging; a strand left with fewer than two points is dropped.

    Parameters
    ----------
    strands : Strands
    camera : AffineCamera
    region : ndarray (H, W)
        Hair region (bool, alpha or uint8).
    head : Head
    band_px : int, optional
        Default :func:`default_band_px`.
    snap_px : int, optional
        Default :func:`default_snap_px`; 0 cuts at every stray.
    unseen : ndarray (H, W), optional
        Pixels a hat hides: the photo shows no background there, so a point over them
        is kept like one over the region.
    body : ndarray (H, W) of bool, optional
        The photo's body below the chin (:func:`~struct2hair.retrieval.body_mask`): hair
        behind it (down the back, behind the shoulders) is hidden, not cut as spill;
        hair in front of the chest outside the region is still cut.

    Returns
    -------
    strands : Strands
    report : dict
        ``{"cut": strands shortened, "dropped": strands removed, "snapped": points moved
        onto the region, "hanging": hidden points hanging below the photo's hair,
        "band_px": band}``.
    """
    return _clip(strands, _clip_frame(camera, region, head, band_px, snap_px, unseen, body))


@dataclass
class _ClipFrame:
    """What :func:`clip_to_region` derives from the portrait alone (region dilated by the
    band, head occluder, hanging limits), so that clipping several strand sets against
    one portrait (the refill) builds it once."""

    camera: object
    head: object
    allowed: np.ndarray
    occluder: object
    limit: np.ndarray
    band: int
    snap: int
    _nearest: tuple | None = None

    def nearest(self):
        """Distance to the allowed region and the nearest allowed pixel, per pixel."""
        if self._nearest is None:
            from scipy.ndimage import distance_transform_edt

            self._nearest = distance_transform_edt(~self.allowed, return_indices=True)
        return self._nearest


def _clip_frame(camera, region, head, band_px, snap_px, unseen, body=None) -> _ClipFrame:
    import cv2

    from .retrieval import (
        HeadOccluder,
        _body_border,
        _boundary,
        _check_body,
        _check_region,
        _check_unseen,
    )

    mask = _check_region(region, camera)
    h, w = mask.shape
    band = default_band_px(mask.shape) if band_px is None else int(band_px)
    if band < 0:
        raise InputError(f"band_px must be >= 0, got {band}")
    hat = _check_unseen(unseen, mask)
    allowed = mask if hat is None else mask | hat
    if band > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band + 1, 2 * band + 1))
        allowed = cv2.dilate(allowed.astype(np.uint8), kernel) > 0
    occluder = HeadOccluder(head, camera, (h, w), 1.0, body=_check_body(body, mask))
    reach = allowed
    if occluder.body is not None and _body_border(mask, _boundary(mask), occluder) is not None:
        # The photo's hair goes behind the shoulders beside the neck: the hair behind
        # the neck may hang as low as the body hides it.
        reach = allowed | occluder.body.mask
    limit = hanging_limit_rows(reach, occluder.mask, camera, head) + band
    snap = default_snap_px(mask.shape) if snap_px is None else int(snap_px)
    return _ClipFrame(camera, head, allowed, occluder, limit, band, snap)


def _clip(strands: Strands, frame: _ClipFrame) -> tuple[Strands, dict]:
    """:func:`clip_to_region` of ``strands`` against a prepared frame."""
    from .retrieval import project_points

    camera, head, allowed, occluder = frame.camera, frame.head, frame.allowed, frame.occluder
    limit, band, snap = frame.limit, frame.band, frame.snap
    h, w = allowed.shape
    bad = np.empty(len(strands.points), bool)
    hanging = np.zeros(len(strands.points), bool)
    # Point by point, in blocks that keep the temporaries small.
    for s in range(0, len(bad), _CLIP_POINTS):
        uv, depth = project_points(camera, strands.points[s:s + _CLIP_POINTS])
        by_head = occluder.hidden_by_head(uv, depth)
        by_body = occluder.hidden_by_body(uv, depth)
        hidden = by_head | by_body
        iu = np.round(uv[:, 0]).astype(np.int64)
        iv = np.round(uv[:, 1]).astype(np.int64)
        inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
        # Beyond the image frame the photo shows nothing either way: not background.
        ok = ~inside
        ok[inside] = allowed[iv[inside], iu[inside]]
        low = np.zeros_like(inside)
        low[inside] = iv[inside] > limit[iu[inside]]
        hanging[s:s + _CLIP_POINTS] = by_head & ~by_body & low
        bad[s:s + _CLIP_POINTS] = (~hidden & ~ok) | hanging[s:s + _CLIP_POINTS]
    n = len(strands)
    begin = strands.offsets[:-1]
    points = strands.points
    # Hanging points are hidden: no pixel of the region is theirs to be moved onto.
    moved = np.flatnonzero(bad & ~hanging) if snap > 0 else np.zeros(0, np.int64)
    # Roots stay where they grow.
    moved = moved[~np.isin(moved, begin)]
    if moved.size:
        from .retrieval import unproject_points

        # Only the stray points are projected again: the blocks above keep no uv.
        uv, depth = project_points(camera, points[moved])
        # The same points as in the blocks, so inside the frame; clipped all the same.
        iu = np.clip(np.round(uv[:, 0]).astype(np.int64), 0, w - 1)
        iv = np.clip(np.round(uv[:, 1]).astype(np.int64), 0, h - 1)
        dist, (near_v, near_u) = frame.nearest()
        close = dist[iv, iu] <= snap
        moved, iu, iv, depth = moved[close], iu[close], iv[close], depth[close]
        if moved.size:
            target = np.stack([near_u[iv, iu], near_v[iv, iu]], axis=1).astype(np.float64)
            points = points.copy()
            points[moved] = head.push_outside(unproject_points(camera, target, depth),
                                              margin=0.001).astype(points.dtype)
            bad[moved] = False
    out, keep, survive = _cut_at_first(strands, points, bad)
    report = {"cut": int(np.count_nonzero((keep < strands.counts) & survive)),
              "dropped": int(n - np.count_nonzero(survive)), "snapped": int(moved.size),
              "hanging": int(np.count_nonzero(hanging)), "band_px": band}
    return out, report


def _cut_at_first(strands: Strands, points: np.ndarray, bad: np.ndarray
                  ) -> tuple[Strands, np.ndarray, np.ndarray]:
    """Each strand of ``strands`` (with ``points`` for its points) up to its first
    ``bad`` point (per point, bool), exclusive; strands left with fewer than two points
    are dropped.

    Returns
    -------
    strands : Strands
    keep : ndarray of int
        Points kept per input strand.
    survive : ndarray of bool
        Which input strands are in the result.
    """
    begin, end = strands.offsets[:-1], strands.offsets[1:]
    # Each strand's first bad point: the first bad index at or after its start, when it
    # comes before its end.
    bad_at = np.flatnonzero(bad)
    first = bad_at[np.minimum(np.searchsorted(bad_at, begin), max(len(bad_at) - 1, 0))] \
        if len(bad_at) else np.full(len(strands), np.iinfo(np.int64).max)
    keep = np.where((first >= begin) & (first < end), first - begin, strands.counts)
    survive = keep >= 2
    starts = begin[survive]
    lengths = keep[survive]
    # The kept points, in order: +1 where a kept run starts, -1 where it ends.
    edge = np.zeros(len(bad) + 1, np.int64)
    edge[starts] += 1
    edge[starts + lengths] -= 1
    out = Strands(points[np.cumsum(edge[:-1]) > 0],
                  np.concatenate([[0], np.cumsum(lengths)]))
    return out, keep, survive


def fit_hairstyle(region, camera, head, library, *, theta=None, confidence=None,
                  n_strands: int = 10_000, seed: int = 0, n_combine: int = 3,
                  n_guides: int = 1500, combine_margin: float = 0.02,
                  band_px: int | None = None, growth: str = "interpolate",
                  cleanup: bool = False, hidden_weight: float = 0.0,
                  hidden_layer_m: float = 0.0, unseen=None, relax: bool = True,
                  orientation_weight: float = ORIENTATION_WEIGHT,
                  curl_weight: float = CURL_WEIGHT, curl_field=None,
                  curl_whole_region: bool = False, body=None, temples: bool = True,
                  bare: bool = True,
                  comb: bool = False, flow_align: bool = False,
                  flow_margin_px: float = 0.0, progress=None) -> FittedResult:
    """Reconstruct a hairstyle by retrieval, deformation, densification and clipping.

    Parameters
    ----------
    region : ndarray (H, W)
        The portrait's hair region.
    camera : AffineCamera
        The portrait's camera (fitted to the face, or given).
    head : Head
    library : RetrievalLibrary
        Built on ``head`` (:func:`~struct2hair.retrieval.default_retrieval_library`).
    theta, confidence : ndarray (H, W), optional
        The photo's orientation map and confidence (ranking by flow).
    n_strands : int
        Strands of the result (1 to 200,000); those the clip drops are replaced from new
        roots where the photo shows hair.
    seed : int
        Seed of the root assignment among winners and of extra roots.
    n_combine : int
        At most this many winners are combined (the best variant of each library
        hairstyle, ``Candidate.tuck``), all of the best one's texture (curled
        or not, :func:`~struct2hair.retrieval.is_curled`) and length (mean strand
        lengths within :data:`BLEND_LENGTH_RATIO`; where the region runs off the
        frame's bottom edge, :data:`FRAME_BOTTOM_SHARE`, a loose or tied winner's at
        the length it is grown at there, :func:`_unseen_median`).
    n_guides : int
        Guide strands over all winners.
    combine_margin : float
        Winners beyond the best one count when their score is within this of the
        best's; weights ``exp(-(score - best) / margin)``.
    band_px : int, optional
        Matting band of the clip (:func:`default_band_px`).
    growth : {"interpolate", "volume"}
        ``interpolate``: each strand the blend of its winner's nearest deformed guides;
        ``volume``: strands grown along the 3D orientation field of a hair volume made
        from the deformed guides, carved to the region and constrained by the photo's
        orientation map (:mod:`struct2hair.volume`; lengths then come from the volume).
    cleanup : bool
        Also run :func:`struct2hair.cleanup.clean_strands` (jumps, reversals, face,
        isolated points, length outliers) after the clip.
    hidden_weight : float
        Prior against hair the photo cannot see
        (:func:`~struct2hair.retrieval.rank_hairstyles`); 0 (default) is off.
    hidden_layer_m : float
        Hidden hair within this distance of the head (metres) is left out of that prior
        (:func:`~struct2hair.retrieval.rank_hairstyles`); 0 (default): all of it counts.
    unseen : ndarray (H, W), optional
        Pixels the photo does not show: a hat (``HairRegion.headwear``) or letterbox
        bars (:func:`~struct2hair.image_io.padding_bars`; the pipeline passes both): the
        hair under them comes from the prior, neither matched to an outline nor clipped
        away.
    relax : bool
        Spread the sharp bends of hanging hair (:func:`relax_kinks`) where the library's
        long hair drapes over its shoulder collider at the neck cut (default on).  It
        acts on the strands densified from the guides (``growth="interpolate"``); the
        volume growth and the guides themselves (and so :func:`guides_hsd`) keep the
        prior's bends.
    orientation_weight : float
        Weight of the flow term in the ranking
        (:func:`~struct2hair.retrieval.rank_hairstyles`); the pipeline lowers it where
        the photo's orientation map cannot show the strands' direction (a buzz cut).
    curl_weight : float
        Weight of the curl prior in the ranking
        (:func:`~struct2hair.retrieval.rank_hairstyles`); 0 is off.
    curl_field : (theta, confidence), optional
        The photo's *unrefined* orientation map and its confidence
        (``orientation_map(..., refine_passes=0)``, at
        :data:`~struct2hair.retrieval.CURL_WAVELENGTH`, which its thresholds were set
        at), which the curl prior's incoherence
        (:func:`~struct2hair.retrieval.photo_curliness`) is measured on: the refined
        map reads a ringlet as coherent.  Default: ``theta`` and ``confidence``.  The
        incoherence and the probability of curls it gives are recorded in
        ``meta["curl"]`` (with ``measured``: ``"below_nose"``, ``"whole_region"`` or
        None).
    curl_whole_region : bool
        Where too little hair lies below the nose to read, read the whole region
        instead, against :data:`~struct2hair.retrieval.CURL_WHOLE_INCOHERENCE` (short
        curls); the pipeline sets it where its scalp pre-step finds hair thicker than a
        buzz cut (``extent_m`` at least ``scalp.BUZZ_EXTENT_M``).  Default off.
    body : ndarray (H, W) of bool, optional
        The photo's body below the chin (:func:`~struct2hair.retrieval.body_mask`): the
        hair behind it is hidden in the ranking, the deformation, the volume growth's
        carving and the clip (:class:`~struct2hair.retrieval.BodyOccluder`), so long
        hair that falls behind the shoulders is neither charged nor cut for it; only
        where the photo's hair goes behind it
        (:func:`~struct2hair.retrieval.body_behind_hair`).  Default: the head alone.
    temples : bool, optional
        After the clip, root strands on the temples' skin where the photo shows hair
        that the strands leave bare (:func:`_fill_temples`; default on).
    bare : bool, optional
        Then copy strands out over the hair the photo shows off the head beside the
        strands' silhouette that they leave bare (:func:`_fill_bare`;
        ``meta["clip"]["bare"]`` the count; default on).
    comb : bool, optional
        After the clip, turn the buzz-length strands about their roots to the way the
        photo's confident orientation map combs them
        (:func:`~struct2hair.flow_align.comb_to_flow`; ``meta["clip"]["comb"]`` says how
        many).  The pipeline sets it where the ranking's flow term is off for hair
        within the buzz thickness (``pipeline.SHORT_HAIR_ORIENTATION_WEIGHT``): the
        silhouette cannot choose a buzz cut's combing, the photo can.  Default off.
    flow_align : bool, optional
        Last, bend the visible strands onto ``theta`` where ``confidence`` is high
        (:func:`~struct2hair.flow_align.align_to_flow`; ``meta["clip"]["flow_align"]``
        says how many).  Default off: on the tune set it brought the front flow
        closer to the truth's (HairSale -0.55°) and the 3D points farther (F1 at
        3 mm / 30° -0.014), see ``docs/reconstruction.md``.
    flow_margin_px : float, optional
        The ranking reads the photo's flow only this many pixels inside the region
        (:func:`~struct2hair.retrieval.rank_hairstyles`,
        :func:`~struct2hair.retrieval.flow_support`).  Default 0, the whole region;
        the pipeline sets 8 px (two wavelengths of the map,
        ``pipeline.KNOT_FLOW_MARGIN``) where the region's outline shows a knot or a
        tail, where the map's outline band reads the edge rather than the strands (see
        ``docs/reconstruction.md``).
    progress : callable, optional
        ``progress("fitting", fraction)`` after each step (:mod:`struct2hair.progress`).

    Returns
    -------
    FittedResult
    """
    from .diffusion import scalp_roots
    from .retrieval import (
        body_behind_hair,
        curled_probability,
        photo_curliness,
        rank_hairstyles,
        regenerate,
    )

    n_strands = int(n_strands)
    if not 1 <= n_strands <= 200_000:
        raise InputError(f"n_strands must be between 1 and 200000, got {n_strands}")
    if int(n_combine) < 1 or int(n_guides) < 3:
        raise InputError("n_combine must be >= 1 and n_guides >= 3")
    if growth not in ("interpolate", "volume"):
        raise InputError(f"growth must be 'interpolate' or 'volume', got {growth!r}")
    timings: dict[str, float] = {}
    report = progress or (lambda stage, fraction: None)
    t0 = time.perf_counter()
    # One decision for the ranking, the deformation and the clip: a body that the
    # photo's hair goes behind nowhere hides no hair (a bob's strands hanging down the
    # back are spill over visible shoulders, in the clip as in the ranking).
    body = body_behind_hair(region, body, head, camera)
    curl_theta, curl_confidence = (theta, confidence) if curl_field is None else curl_field
    face_uv = camera.project(head.landmarks)
    incoherence = (photo_curliness(curl_theta, region, face_uv, curl_confidence)
                   if curl_theta is not None else float("nan"))
    measured = "below_nose" if np.isfinite(incoherence) else None
    curl_probability = curled_probability(incoherence)
    if measured is None and curl_whole_region and curl_theta is not None:
        # Short hair: nothing below the nose; its curls show over the whole region,
        # read against the higher ramp that a crop's turning flow stays under.
        incoherence = photo_curliness(curl_theta, region, face_uv, curl_confidence,
                                      below_nose=False)
        if np.isfinite(incoherence):
            measured = "whole_region"
            curl_probability = curled_probability(incoherence, CURL_WHOLE_INCOHERENCE)
    ranked = rank_hairstyles(library, head, camera, region, theta=theta,
                             confidence=confidence, hidden_weight=hidden_weight,
                             hidden_layer_m=hidden_layer_m, unseen=unseen,
                             orientation_weight=orientation_weight,
                             curl_weight=curl_weight, body=body,
                             curl_probability=curl_probability,
                             flow_margin_px=flow_margin_px)
    best = ranked[0].score
    # One variant per library hairstyle: its swept-back variants (retrieval.TUCK_SIDES)
    # are the same strands, and blending them would give it two or three shares.
    top, seen = [], set()
    for c in ranked:
        if c.index not in seen and len(top) < int(n_combine):
            seen.add(c.index)
            top.append(c)
    # No patchwork of lengths, whether or not the photo shows where the hair ends:
    # where its region runs off the frame's bottom, a loose winner whose hair (or a
    # tied winner whose tail) goes on past the frame is grown at the median of its
    # family's length (tail length) range above its reach (_unseen_median) and
    # compared at it, so two seeds of one family still blend, but a cut or gathered
    # winner does not blend with hair twice its length (a very_long portrait blended
    # with a shoulder-length cut had a third of its strands 30 cm short).
    # The clip's frame now: its head (and body) occluder also tells which winners'
    # hair the photo sees ending inside the frame (_unseen_median).
    frame = _clip_frame(camera, region, head, band_px, None, unseen, body)
    grown_at = ({c.index: _unseen_median(c, library, camera, np.shape(region),
                                         occluder=frame.occluder) for c in top}
                if not _ends_in_frame(region) else {})
    winners = [c for c in top
               if c.score - best <= combine_margin
               and _blendable(ranked[0], c, library, grown_at=grown_at)]
    weights = np.exp(-(np.array([c.score for c in winners]) - best) / max(combine_margin, 1e-9))
    weights /= weights.sum()
    timings["retrieval"] = time.perf_counter() - t0
    report("fitting", 0.3)

    t0 = time.perf_counter()
    n_roots = len(head.roots)
    parts, sources, roots_idx = [], [], []
    # One search tree over the head's roots, for the guides' roots and the coverage test.
    head_tree = cKDTree(np.asarray(head.roots, np.float64))
    # Where the photo does not show where the hair ends, the length a loose winner (a
    # tied winner's tail) hangs to below the frame, and how that length varies over the
    # scalp, are its library seed's, not the photo's: grow it at its family's median
    # given the reach (_unseen_median) and without the seed's length field
    # (_unseen_params).  The length wound into a bun's knot no view shows at all: a
    # bun is grown at its family's median tail (family_median_length).
    length_prior = []
    for cand, wgt in zip(winners, weights, strict=True):
        n_g = int(np.clip(round(n_guides * wgt), 3, n_roots))
        plan = _regrown_at(cand, grown_at)
        if plan is None:
            grown = regenerate(cand, head, n_strands=n_g, n_points=100)
        else:
            parameter, median, params = plan
            grown = regenerate(replace(cand, params=params), head, n_strands=n_g,
                               n_points=100)
            length_prior.append({"source": f"{cand.family}-{cand.seed}",
                                 "parameter": parameter,
                                 "length": float(cand.params[parameter]), "median": median})
        parts.append(grown)
        tuck = "" if cand.tuck == "none" else f"-{cand.tuck}"
        sources += [f"{cand.family}-{cand.seed}{tuck}"] * len(grown)
        # The head roots the guides grow from (a horseshoe or a receded hairline grows
        # from part of the scalp, fewer than n_g on a head with few roots).
        roots_idx.append(_nearest_head_roots(head_tree, grown.roots))
    guides = Strands(np.concatenate([p.points for p in parts]),
                     np.concatenate([[0], np.cumsum(np.concatenate([p.counts for p in parts]))]))
    timings["guides"] = time.perf_counter() - t0
    report("fitting", 0.5)

    t0 = time.perf_counter()
    guides, deform_info = _deform_each(guides, [len(p) for p in parts], camera, region, head,
                                       unseen=unseen, body=body)
    timings["deformation"] = time.perf_counter() - t0
    report("fitting", 0.7)

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    starts = np.concatenate([[0], np.cumsum([len(p) for p in parts])])
    roots_of = guides.points[guides.offsets[:-1]]
    covers = _prior_covers([roots_of[starts[i]:starts[i + 1]] for i in range(len(winners))],
                           head, camera, head_tree=head_tree)
    per_guide = guides.points.reshape(len(guides), -1, 3)
    # Each winner's guides scored against the photo's flow, so a root goes to the winner
    # whose combing the photo shows near it (_flow_shares).
    flow_shares = None
    # (The volume growth draws no owners.)
    if (len(winners) > 1 and growth != "volume" and theta is not None
            and confidence is not None):
        flow_shares = _flow_shares(
            [roots_of[starts[i]:starts[i + 1]] for i in range(len(winners))],
            [_guide_flow_error(per_guide[starts[i]:starts[i + 1]], camera, theta,
                               confidence, as_mask(region), frame.occluder)
             for i in range(len(winners))], weights)

    def grow(roots):
        """One strand per root (metres, (N, 3)) where the prior or the photo may have
        hair (:func:`_prior_covers`): from the volume or the winners' guides, each root
        given to a winner that may grow it."""
        may = covers(roots)
        keep = may.any(axis=1)
        roots, may = roots[keep], may[keep]
        if growth == "volume":
            return _grow_in_volume(guides, head, camera, region, roots, theta, confidence,
                                   band_px, seed, unseen, body)
        owner = _owners(may, weights if flow_shares is None else flow_shares(roots), rng)
        dense = np.zeros((len(roots), 100, 3), np.float32)
        for i in range(len(winners)):
            mine = owner == i
            if mine.any():
                own = Strands.from_array(per_guide[starts[i]:starts[i + 1]])
                sigma = DETAIL_SIGMA if _has_texture(winners[i].params) else None
                dense[mine] = densify_from_guides(own, head, roots[mine],
                                                  detail_sigma=sigma).points.reshape(
                    -1, 100, 3)
        dense = _off_shoulders(dense, head)
        if not relax:
            return Strands.from_array(dense)
        return relax_kinks(Strands.from_array(dense), head)

    strands = grow(scalp_roots(head, n_strands, seed=seed))
    timings["densify"] = time.perf_counter() - t0
    report("fitting", 0.9)

    t0 = time.perf_counter()
    strands, clip_report = _clip(strands, frame)
    strands, clip_report["refilled"] = _refill(strands, n_strands, grow, frame, head, seed)
    clip_report["temples"] = 0
    if temples and len(strands):
        strands, clip_report["temples"] = _fill_temples(strands, region, grow, frame, head,
                                                        head_tree, seed)
    clip_report["bare"] = 0
    if bare and len(strands):
        t_bare = time.perf_counter()
        strands, clip_report["bare"] = _fill_bare(strands, region, frame, head, seed)
        timings["bare"] = time.perf_counter() - t_bare
    if cleanup and len(strands):
        from .cleanup import clean_strands

        strands, clip_report["cleanup"] = clean_strands(
            strands, head, camera=camera, region_mask=region,
            band_px=default_band_px(np.shape(region)) if band_px is None else band_px)
    # The bare bands' copies are timed on their own (``timings["bare"]``).
    timings["clip"] = time.perf_counter() - t0 - timings.get("bare", 0.0)
    # The photo's flow, last: a buzz cut combed by it (comb), the visible strands bent
    # onto it (flow_align); each timed and reported under its own name.
    from . import flow_align as flow_steps

    for wanted, name, step in ((comb, "comb", flow_steps.comb_to_flow),
                               (flow_align, "flow_align", flow_steps.align_to_flow)):
        if wanted and theta is not None and confidence is not None and len(strands):
            t0 = time.perf_counter()
            strands, clip_report[name] = step(strands, camera, head, theta, confidence,
                                              region, occluder=frame.occluder)
            timings[name] = time.perf_counter() - t0
    report("fitting", 1.0)
    candidates = [dict(c.to_dict(), weight=float(w)) for c, w in zip(winners, weights,
                                                                     strict=True)]
    return FittedResult(strands=strands, guides=guides, guide_sources=sources,
                        guide_roots=np.concatenate(roots_idx), candidates=candidates,
                        meta={"deform": deform_info, "clip": clip_report,
                              "timings": timings, "n_ranked": len(ranked),
                              "curl": {"incoherence": (float(incoherence)
                                                       if np.isfinite(incoherence) else None),
                                       "probability": curl_probability,
                                       "measured": measured},
                              "length_prior": length_prior})


def _deform_each(guides: Strands, sizes: list, camera, region, head, *, unseen=None,
                 body=None) -> tuple[Strands, dict]:
    """Each winner's guides (``sizes`` strands each, in order) warped onto the region on
    their own (:func:`~struct2hair.deform.deform_each`).

    A root grows from one winner's guides (:func:`_owners`), so each winner's hair must
    fill the region by itself.  One warp of the union moved each winner by the union's
    outline: a cut that already matched the region was pulled in where a larger winner
    overshot it (a bob blended with a long cut: its own silhouette IoU 0.96 → 0.85), and
    a receding cut blended with a crop was dragged forward over its own sides (tune
    case_015).

    Returns
    -------
    guides : Strands
        The deformed guides, in the same order.
    info : dict
        The best (first) winner's :func:`~struct2hair.deform.deform_strands` info, and
        ``per_winner``: every winner's.
    """
    from .deform import deform_each

    bounds = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    per_guide = guides.points.reshape(len(guides), -1, 3)
    warped, infos = deform_each([Strands.from_array(per_guide[start:stop])
                                 for start, stop in zip(bounds[:-1], bounds[1:], strict=True)],
                                camera, region, head, unseen=unseen, body=body)
    return (Strands.from_array(np.concatenate([w.points.reshape(len(w), -1, 3)
                                               for w in warped])),
            dict(infos[0], per_winner=infos))


def _off_shoulders(dense: np.ndarray, head) -> np.ndarray:
    """Strands (n, points, 3) with every point but the roots kept out of the library's
    shoulder ellipsoid (:func:`~struct2hair.library.body_centre`) by the library's own
    margin, and then out of the head (1 mm).

    The library grows its hair outside the ellipsoid, but the deformation moves the
    guides in the image plane alone: on HairNet 1 it drew the swept-back hair of the
    left side sideways into the shoulders (2.7 % of that side's points more than 2 mm
    inside), where a body would hide it from the front and the side view showed it
    falling through the shoulder.  On the tune set (master seed 1, no body, no sweep)
    the deformed hair of very_long fell through the shoulders the truth drapes over, and
    ponytails' tails too: side IoU very_long 0.655 -> 0.776, ponytail and tied_back
    +0.02, all 38 cases 0.861 -> 0.869, length error 47.4 -> 47.5 mm.

    References
    ----------
    The shoulder collider of :mod:`struct2hair.library` (``_push_out_of_body``).
    """
    from .library import _Frame, _push_out_of_body
    from .retrieval import _TUCK_BODY_MARGIN_M

    frame = _Frame(head)
    points = dense[:, 1:].reshape(-1, 3).astype(np.float64)
    pushed = _push_out_of_body(points, frame, _TUCK_BODY_MARGIN_M * frame.scale)
    moved = np.any(pushed != points, axis=1)
    if not moved.any():
        return dense
    pushed[moved] = head.push_outside(pushed[moved], margin=0.001)
    out = dense.copy()
    out[:, 1:] = pushed.reshape(len(dense), -1, 3).astype(dense.dtype)
    return out


#: Largest ratio of the mean strand lengths of two ranked hairstyles the fitted method
#: still blends (longer over shorter).  Each densified strand takes the lengths of one
#: winner drawn by weight, so blending a 36 cm and a 21 cm curly (tune case_007) gives a
#: patchwork whose length error is about the weighted mean of each winner's (89 mm
#: before the clip, against 20 mm for the best one grown alone): where the photo cannot
#: tell the lengths apart (hair hidden behind the head or below the frame) the
#: best-scored winner's lengths are the answer (below the frame, loose hair's at its
#: family's median given its reach past the frame, :func:`_unseen_median`).
#: 1.15 is about 5 cm on shoulder-length hair, the length error the evaluation asks for
#: (issue #10, 40 mm); chosen from that, not swept.
BLEND_LENGTH_RATIO = 1.15


#: Hair whose region comes this close to the frame's bottom edge (a share of the image's
#: height) runs off the frame: the photo does not show where it ends.
FRAME_BOTTOM_SHARE = 0.01


def _ends_in_frame(region) -> bool:
    """Whether the photo shows where the hair ends: its region keeps clear of the
    frame's bottom edge (:data:`FRAME_BOTTOM_SHARE`)."""
    mask = as_mask(region, what="the hair region")
    rows = max(1, int(round(FRAME_BOTTOM_SHARE * mask.shape[0])))
    return not mask[-rows:].any()


def _mean_length(library, index: int) -> float:
    """Mean strand length (metres) of a retrieval library hairstyle's stored strands."""
    pts = np.asarray(library.points[int(index)], np.float64)
    return float(np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1).mean())


def _blendable(best, other, library=None, *, grown_at=None) -> bool:
    """Whether ranked hairstyle ``other`` may be blended with the ``best`` one: not
    across textures, where the straight strands of one under the curls of another hang
    as a wall of vertical strands below the curls (knots are blended: on the tune set
    using a ponytail or bun alone lost as much as it won), and, given the retrieval
    ``library`` the candidates index, not across lengths: their mean strand lengths
    within :data:`BLEND_LENGTH_RATIO` of each other, a winner's scaled to the length it
    is grown at where ``grown_at`` (library index -> metres or None,
    :func:`_unseen_median`) names one."""
    if is_curled(best.params) != is_curled(other.params):
        return False
    if library is None or best.index == other.index:
        return True
    grown_at = grown_at or {}

    def length(cand):
        stored = _mean_length(library, cand.index)
        plan = _regrown_at(cand, grown_at)
        if plan is None:
            return stored
        parameter, target, _ = plan
        return _grown_length(stored, parameter, float(cand.params[parameter]), target)

    a, b = length(best), length(other)
    return max(a, b) <= BLEND_LENGTH_RATIO * max(min(a, b), 1e-9)


def family_median_length(family: str, parameter: str = "length") -> float | None:
    """The median of a length parameter the library draws for ``family``.

    Parameters
    ----------
    family : str
        A family of :data:`struct2hair.library.FAMILIES`.
    parameter : {"length", "tail_length"}
        The scalp hair's ``length`` (default) or a tied tail's ``tail_length`` below
        its tie.

    Returns
    -------
    float or None
        Metres: the middle of the family's uniform range in ``hairstyle_families.toml``,
        for a bun's tail ``2 pi bun_radius`` times its turns at the middle of both
        ranges; ``None`` where the parameter is not drawn from a range (afro's coiled
        length, a loose family's fixed tail).

    Raises
    ------
    InputError
        An unknown family or parameter.

    Examples
    --------
    >>> family_median_length("long_straight") > family_median_length("bob")
    True
    >>> family_median_length("ponytail", "tail_length")
    0.4
    >>> round(family_median_length("bun", "tail_length"), 3)
    0.305
    """
    wound = _wound_tail_median(family) if parameter == "tail_length" else None
    if wound is not None:
        return wound
    span = _family_length_range(family, parameter)
    return None if span is None else float(0.5 * (span[0] + span[1]))


def _wound_tail_median(family: str) -> float | None:
    """The median tail (metres) a family that coils it into a bun draws: ``2 pi
    bun_radius`` times the turns (``hairstyle_families.toml``'s ``bun_turns``), both at
    the middle of their ranges, capped at its ``max``; None for a family whose tail is
    no bun's."""
    from .library import _check_family, _family_draws

    _check_family(family)
    draws = _family_draws()[family]
    spec, radius = draws.get("tail_length"), draws.get("bun_radius")
    if not (isinstance(spec, dict) and "bun_turns" in spec and isinstance(radius, list)):
        return None
    turns = 0.5 * (spec["bun_turns"][0] + spec["bun_turns"][1])
    return float(min(2.0 * np.pi * 0.5 * (radius[0] + radius[1]) * turns, spec["max"]))


def _family_length_range(family: str, parameter: str) -> tuple[float, float] | None:
    """The uniform range (metres) the library draws ``parameter`` from for ``family``
    (:func:`family_median_length`'s checks), or None where it is no plain range."""
    from .library import _check_family, _family_draws

    _check_family(family)
    if parameter not in ("length", "tail_length"):
        raise InputError(f"parameter must be 'length' or 'tail_length', got {parameter!r}")
    spec = _family_draws()[family].get(parameter)
    if not (isinstance(spec, list) and len(spec) == 2):
        return None
    return float(spec[0]), float(spec[1])


def _unseen_parameter(params: dict) -> str | None:
    """The parameter that alone sets how far a library hairstyle hangs, or None.

    ``"length"`` for loose hair (no ponytail, no bun), ``"tail_length"`` for hair tied
    to a tail (a ponytail or a tie at the back, no bun: each strand is its way to the
    tie plus the tail, as :func:`~struct2hair.library.generate_hairstyle` grows it);
    uncut (no cut line, whose height sets the length instead) and not curled (a curl's
    length is coiled, :func:`~struct2hair.retrieval.is_curled`) in both cases.  A
    bun's coil is None: it never hangs.
    """
    if is_curled(params) or float(params.get("cut_height", -1.0)) > -1.0:
        return None
    if float(params.get("bun", 0.0)) != 0.0:
        return None
    return "length" if float(params.get("ponytail", 0.0)) == 0.0 else "tail_length"


def _regrown_at(cand, grown_at: dict) -> tuple[str, float, dict] | None:
    """``(parameter, metres, parameters)``: what a winner is regrown at in place of its
    own parameters, or None: below the frame its hanging length's median (``grown_at``,
    :func:`_unseen_median`, :func:`_unseen_params`), else a bun's wound tail at its
    family's median (:func:`family_median_length`)."""
    median = grown_at.get(cand.index)
    if median is not None:
        return (_unseen_parameter(cand.params), float(median),
                _unseen_params(cand.params, median))
    if not _is_bun(cand.params):
        return None
    wound = family_median_length(cand.family, "tail_length")
    return None if wound is None else ("tail_length", wound,
                                       {**cand.params, "tail_length": wound})


def _is_bun(params: dict) -> bool:
    """Whether a library hairstyle's tail is coiled into a bun."""
    return float(params.get("bun", 0.0)) != 0.0 and float(params.get("ponytail", 0.0)) != 0.0


def _unseen_params(params: dict, median: float) -> dict:
    """The parameters a winner whose hair runs off the frame is grown with: its length
    (tail length, :func:`_unseen_parameter`) at the ``median`` the photo leaves
    (:func:`_unseen_median`), and no ``length_variation``.

    The library varies every strand's length by a smooth random field of the seed
    (``length_variation``, 4-12 % of the length in the families' ranges), and where the
    photo does not show the ends it cannot show that field either: the truth's is
    independent of the winner's, and against an unknown field of zero median no field
    is the least expected error (the median again).  On the tune set (master seed 1,
    given camera) the ten cases whose winners are grown off the frame change: length
    error 26.1 -> 24.7 mm over all 38 cases, side IoU 0.897 -> 0.896; on master seeds 5
    and 6 (12 cases each of the families that run off the frame) 64.2 -> 57.3 and
    62.7 -> 57.1 mm, side IoU 0.821 -> 0.855 and 0.849 -> 0.865 (docs/reconstruction.md).

    >>> _unseen_params({"length": 0.3, "length_variation": 0.08, "ponytail": 0.0}, 0.45)
    {'length': 0.45, 'length_variation': 0.0, 'ponytail': 0.0}
    """
    return {**params, _unseen_parameter(params): float(median), "length_variation": 0.0}


def _grown_length(stored, parameter: str, own: float, value: float):
    """A strand's (or a mean) arc length, metres, once its hairstyle's ``parameter``
    goes from ``own`` to ``value``: scalp hair in proportion (every strand keeps its
    share of the length), a tail by the difference (the way to the tie stays; the
    library scales the tail by the strand's length variation too, at most 6 %, which
    this leaves out)."""
    if parameter == "length":
        return stored * value / own
    return stored + (value - own)


#: A loose winner at least this share of whose strands end in sight inside the frame
#: (:func:`_seen_ending_share`) keeps its own length off the frame too: the photo
#: shows where that share of its hair ends, and the ranking chose its length by it.
#: Between the shares measured on the tune set's off-frame winners (master seed 1):
#: 0.43-0.51 for asymmetric cuts, whose short side ends at the jaw (their own lengths
#: 0.24-0.28 m against truths of 0.24, the family's median 0.285), and 0 to 0.19 for
#: long, wavy and very long hair, whose few tips in sight are a layer's.
SEEN_ENDING_SHARE = 0.25


def _seen_ending_share(points, camera, shape, occluder) -> float:
    """The share of strands (points (n, m, 3), metres) whose tips project inside the
    frame of ``shape`` (above its bottom :data:`FRAME_BOTTOM_SHARE`) where neither the
    head nor the body (``occluder``, :class:`~struct2hair.retrieval.HeadOccluder`)
    hides them: hair the photo would show ending."""
    from .retrieval import project_points

    tips = np.asarray(points, np.float64)[:, -1]
    if not len(tips):
        return 0.0
    uv, depth = project_points(camera, tips)
    h, w = int(shape[0]), int(shape[1])
    rows = max(1, int(round(FRAME_BOTTOM_SHARE * h)))
    inside = ((uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0)
              & (uv[:, 1] < h - rows))
    hidden = occluder.hidden(uv, depth) if occluder is not None else np.zeros(len(tips), bool)
    return float((inside & ~hidden).mean())


def _frame_reach(points, parameter: str, own: float, camera, shape, occluder,
                 quantile: float = 0.02) -> float:
    """The least value of a hairstyle's hanging ``parameter`` (metres; its strands,
    points (n, m, 3), stored at ``own``) at which its hair is seen crossing the frame's
    bottom row: per strand, the arc length at which it first projects below the frame
    (the stored polyline, or past its tip along its last segment, which a hanging
    strand or tail goes on along), turned into the parameter's value as
    :func:`_grown_length` grows it, where the crossing lies within the frame's width
    and ``occluder`` hides it neither by the head nor by the body; the ``quantile`` of
    that over the strands (a few strays do not set it).
    ``inf`` where no strand is seen to cross, or none heads down."""
    from .retrieval import project_points

    pts = np.asarray(points, np.float64)
    n, m = pts.shape[:2]
    seg = np.linalg.norm(np.diff(pts, axis=1), axis=2)
    arc = np.concatenate([np.zeros((n, 1)), np.cumsum(seg, axis=1)], axis=1)
    total = arc[:, -1]
    rows = project_points(camera, pts.reshape(-1, 3))[0][:, 1].reshape(n, m)
    bottom = float(shape[0]) - 1.0
    below = rows > bottom
    crossed = below.any(axis=1)
    # Where a strand crosses the bottom row: between its last point in the frame and
    # its first below it, in proportion (a root below the frame crosses at its root).
    after = np.maximum(np.argmax(below, axis=1), 1)
    before, idx = after - 1, np.arange(n)
    rise = rows[idx, after] - rows[idx, before]
    share = np.clip((bottom - rows[idx, before]) / np.where(rise > 0, rise, 1.0), 0.0, 1.0)
    share = np.where(below[:, 0], 0.0, share)
    inner = arc[idx, before] + share * seg[idx, before]
    inner_at = (pts[idx, before] + share[:, None] * (pts[idx, after] - pts[idx, before]))
    # Past the tip: on along the last segment, so many rows down per metre of arc.
    step = np.maximum(seg[:, -1], 1e-9)
    down = (rows[:, -1] - rows[:, -2]) / step
    extra = np.where(down > 1e-6, (bottom - rows[:, -1]) / np.where(down > 1e-6, down, 1.0),
                     np.inf)
    at = np.where(crossed, inner, total + extra)
    where = np.where(crossed[:, None], inner_at,
                     pts[:, -1] + np.where(np.isfinite(extra), extra, 0.0)[:, None]
                     * (pts[:, -1] - pts[:, -2]) / step[:, None])
    uv, depth = project_points(camera, where)
    uv[:, 1] = np.minimum(uv[:, 1], bottom)  # seen at the frame's last row
    hidden = occluder.hidden(uv, depth) if occluder is not None else np.zeros(n, bool)
    # Seen only within the frame's width: hair leaving by a side edge is not seen
    # reaching the bottom.
    within = (uv[:, 0] >= 0) & (uv[:, 0] <= float(shape[1]) - 1.0)
    seen = np.isfinite(at) & within & ~hidden
    if not seen.any():
        return float("inf")
    value = (own * at / np.maximum(total, 1e-9) if parameter == "length"
             else own + (at - total))
    return float(np.quantile(value[seen], quantile))


def _unseen_median(cand, library, camera, shape, occluder=None) -> float | None:
    """The length (metres) a ranked winner is grown at where the photo's hair runs off
    the frame's bottom and the photo cannot show how far it goes on: the median of its
    family's range of the parameter that sets how far it hangs
    (:func:`_unseen_parameter`: loose hair's ``length``, a tied tail's
    ``tail_length``) above the value at which it is seen reaching past the frame, or
    None for its own.

    The ranking cannot tell two lengths of loose hair apart once both hang past the
    frame (nothing below the frame is background), so among the near-ties of one
    family the winner's length is its library seed's: on the tune set (master seed 1)
    the long_straight winners of a 43 cm truth hung 57-60 cm, those of a 54 cm truth
    42-60 cm, blended as a patchwork of both.  A tail that runs off the frame is the
    same: tune-set tied_back case_029's winners had 20 and 22 cm tails where the
    truth's is 33 cm.  The library draws both uniformly (``hairstyle_families.toml``),
    and the photo's hair runs past the frame, so the truth's value is at least the one
    at which the winner's hair is seen reaching past it (:func:`_frame_reach`): the
    middle of the range above that is the length with the least expected error (the
    median given the photo; the family's median, :func:`family_median_length`, where
    the whole range reaches); the seed's other parameters (waves, variation, side and
    back factors, the tie) are kept (scalp hair: each strand kept to the same share of
    its arc length; a tail: each strand changed by about the same amount,
    :func:`_grown_length`).  A winner that could not reach within the range keeps its
    own, and so does loose hair of which the photo sees a good share end inside the frame
    (:data:`SEEN_ENDING_SHARE`, :func:`_seen_ending_share`): an asymmetric cut whose long
    side runs off the frame while its short side ends at the jaw, which sets the
    length the ranking chose (a tail hangs behind the neck, which hides its end from
    the synthetic renders' occluder only in part, and is left to the frame test).  One
    decision for the blend's length rule (:func:`_blendable`) and the guides grown.

    Parameters
    ----------
    cand : Candidate
        A ranked winner.
    library : RetrievalLibrary
        The library ``cand`` indexes.
    camera : AffineCamera
    shape : (int, int)
        The portrait's ``(height, width)``, pixels.
    occluder : HeadOccluder, optional
        The head (and body) through ``camera`` on that raster
        (:class:`~struct2hair.retrieval.HeadOccluder`), which hides tips and
        crossings from the photo; without it nothing is hidden.

    Returns
    -------
    float or None
        The median of that parameter's range above the reach, metres, or None (the
        winner keeps its own).
    """
    parameter = _unseen_parameter(cand.params)
    if parameter is None:
        return None
    span = _family_length_range(cand.family, parameter)
    own = float(cand.params.get(parameter, 0.0))
    if span is None or own <= 0:
        return None
    pts = np.asarray(library.points[int(cand.index)], np.float64)
    if (parameter == "length"
            and _seen_ending_share(pts, camera, shape, occluder) >= SEEN_ENDING_SHARE):
        return None
    reach = _frame_reach(pts, parameter, own, camera, shape, occluder)
    if not reach < span[1]:
        return None
    value = 0.5 * (max(span[0], reach) + span[1])
    return None if abs(value - own) < 1e-6 else float(value)


#: Extra roots drawn per strand still missing, over the survival rate of the first pass
#: (the second pass should rarely fall short), and the rounds of refilling.
_REFILL_MARGIN = 1.15
_REFILL_ROUNDS = 2


def _nearest_head_roots(head_tree, points: np.ndarray) -> np.ndarray:
    """Index of the head root nearest to each point (N, 3), metres, in ``head_tree``
    (a ``cKDTree`` over the head's roots)."""
    return head_tree.query(np.asarray(points, np.float64))[1].astype(np.int64)


def _owners(may: np.ndarray, weights: np.ndarray, rng) -> np.ndarray:
    """The winner each root is grown from: drawn in proportion to ``weights`` ((W,), or
    (N, W) per root) among the winners that may grow it (``may``, (N, W) bool, every row
    with one at least).

    Where every winner may, the draw is ``rng.choice(W, N, p=weights)``'s own (one
    uniform number per root against the cumulative weights), so hairstyles that cover
    the whole scalp keep their results bit for bit."""
    weights = np.asarray(weights, np.float64)
    per_root = weights if weights.ndim == 2 else weights[None, :]
    cdf = np.cumsum(np.where(may, per_root, 0.0), axis=1)
    cdf /= cdf[:, -1:]
    return np.count_nonzero(cdf <= rng.random(len(may))[:, None], axis=1)


#: Where the winners' guides near a root follow the photo's flow unequally, the root's
#: draw among them (:func:`_owners`) is weighted by ``exp(-excess / FLOW_SHARE_DEG)``,
#: the excess the winner's flow error there has over the best winner's (degrees).  A
#: root given to each winner at random in proportion to its weight alone interleaves
#: two combings wherever the winners disagree: on a receding hairline blended with a
#: short crop (tune case_015) the crop's strands swept forward lay as bands across the
#: receding cut's combed-back sides, 15 deg of HairSale against 8 for the best winner
#: alone.
FLOW_SHARE_DEG = 5.0
#: A root's flow error for a winner: the mean over that winner's this many nearest
#: guides (by root) that the photo sees.
FLOW_SHARE_NEIGHBOURS = 8


def _guide_flow_error(guides: np.ndarray, camera, theta, confidence, region,
                      occluder) -> np.ndarray:
    """Each guide's mean angle to the photo's orientation map where the photo sees it.

    Parameters
    ----------
    guides : ndarray (G, K, 3)
        Guide strands, head frame, metres.
    camera : AffineCamera
    theta, confidence : ndarray (H, W)
        The photo's undirected orientation (radians, image axes) and its confidence.
    region : ndarray (H, W) of bool
        The photo's hair region: the map counts only there.
    occluder : HeadOccluder
        Hides the segments behind the head.

    Returns
    -------
    ndarray (G,)
        Degrees, the segments weighted by confidence and projected length; NaN for a
        guide no segment of which the photo shows.
    """
    from .flow_align import segment_flow_error

    diff, weight = segment_flow_error(guides, camera, theta, confidence, region, occluder)
    total = weight.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 1e-9, np.degrees((weight * diff).sum(axis=1) / total), np.nan)


def _flow_shares(winner_roots: list, winner_errors: list, weights: np.ndarray):
    """A rule ``shares(roots (N, 3)) -> (N, W)``: the winners' per-root weights,
    ``weights`` times ``exp(-excess / FLOW_SHARE_DEG)``, the excess of the winner's flow
    error near the root (the mean of :func:`_guide_flow_error` over its
    :data:`FLOW_SHARE_NEIGHBOURS` nearest seen guides, ``winner_roots[i]`` (G_i, 3) and
    ``winner_errors[i]`` (G_i,)) over the best winner's there.  A winner the photo sees
    nowhere keeps its weight."""
    weights = np.asarray(weights, np.float64)
    seen_guides = []
    for own, err in zip(winner_roots, winner_errors, strict=True):
        seen = np.isfinite(err)
        seen_guides.append((cKDTree(np.asarray(own, np.float64)[seen]), err[seen])
                           if seen.any() else None)

    def shares(roots: np.ndarray) -> np.ndarray:
        roots = np.asarray(roots, np.float64)
        local = np.full((len(roots), len(seen_guides)), np.inf)
        for i, guides in enumerate(seen_guides):
            if guides is not None:
                tree, err = guides
                kk = min(FLOW_SHARE_NEIGHBOURS, len(err))
                nb = tree.query(roots, k=kk)[1].reshape(len(roots), kk)
                local[:, i] = err[nb].mean(axis=1)
        best = local.min(axis=1, keepdims=True)
        excess = np.where(np.isfinite(local), local - best, 0.0)
        return weights[None, :] * np.exp(-excess / FLOW_SHARE_DEG)

    return shares


def _prior_covers(guide_roots, head, camera, *, head_tree=None):
    """A test ``covers(roots) -> (N, W) bool``: which of the ``W`` winners may grow
    hair from each root.

    Every winner may grow a root facing the camera, whatever the prior says: the photo
    shows whether it has hair there, and the clip drops the strands of the roots it
    shows bare (under headwear or a letterbox bar the clip keeps them, and there the
    winners' hair over a bald crown facing the camera is accepted: the ranking's prior
    already prefers hair under a hat, ``retrieval.UNSEEN_HAIR_WEIGHT``).  A root the
    camera cannot see is grown only by a winner with hair there, within
    :data:`COVER_REACH` of that winner's guide spacing from one of its guides' roots:
    densifying every root from its nearest guides would grow a horseshoe's or a receded
    hairline's hair over the bald scalp behind the crown, where the photo cannot cut it
    (bald_sides, seen from the side: a tuft on the back of the crown that neither the
    photo nor the prior has).

    Parameters
    ----------
    guide_roots : list of ndarray (G_i, 3)
        Each winner's guide roots, metres.  Each winner's spacing is its own: the
        winners' guides are spread over much the same roots, so in the union they can
        coincide and the union's spacing says nothing.  A winner of one guide covers
        every root.
    head : Head
        Its roots and their normals give a new root's facing (the nearest head root's).
    camera : AffineCamera
        The portrait's camera.
    head_tree : scipy.spatial.cKDTree, optional
        A search tree over ``head.roots`` already built (default: built here).

    Returns
    -------
    callable
        ``covers(roots (N, 3)) -> (N, W) bool``.
    """
    from .scalp import _visible

    reach = []
    for own in guide_roots:
        own = np.unique(np.asarray(own, np.float64), axis=0)  # a spacing, not 0
        tree = cKDTree(own)
        spacing = (float(np.median(tree.query(own, k=2)[0][:, 1])) if len(own) > 1
                   else np.inf)
        reach.append((tree, COVER_REACH * spacing))
    if head_tree is None:
        head_tree = cKDTree(np.asarray(head.roots, np.float64))
    normals = np.asarray(head.root_normals, np.float64)

    def covers(roots: np.ndarray) -> np.ndarray:
        roots = np.asarray(roots, np.float64)
        facing = _visible(camera, normals[head_tree.query(roots)[1]])
        return np.stack([facing | (tree.query(roots)[0] <= radius)
                         for tree, radius in reach], axis=1).reshape(len(roots), len(reach))

    return covers


def _refill(strands: Strands, n_strands: int, grow, frame: _ClipFrame, head,
            seed: int) -> tuple[Strands, int]:
    """Top the clipped strands back up to ``n_strands`` from new roots where hair survives.

    The clip drops the strands whose roots show where the photo has no hair (a receding
    hairline, a bald crown); the strands asked for then belong to the rest of the scalp.
    New roots are drawn between the head's own (:func:`~struct2hair.diffusion.scalp_roots`'
    jittered extras, uniform over the scalp), grown and clipped like the first ones, and
    the first survivors fill the gap, so the density stays even over the hair.

    Returns
    -------
    strands : Strands
        ``n_strands`` strands, unless the new roots survive far less than the first ones.
    added : int
        Strands added.
    """
    from .diffusion import scalp_roots

    n_head = len(head.roots)
    added = []
    missing = n_strands - len(strands)
    for attempt in range(_REFILL_ROUNDS):
        if missing <= 0 or not len(strands):
            break
        survival = len(strands) / n_strands
        count = min(int(np.ceil(missing / survival * _REFILL_MARGIN)) + 8, 4 * n_strands)
        roots = scalp_roots(head, n_head + count, seed=seed + 1 + attempt)[n_head:]
        extra, _ = _clip(grow(roots), frame)
        extra = extra.subset(np.arange(min(missing, len(extra))))
        added.append(extra)
        missing -= len(extra)
    if not added:
        return strands, 0
    return Strands.concat([strands, *added]), sum(len(a) for a in added)


#: The temple zone :func:`_fill_temples` may root hair in, in the head frame: beside the
#: eyes (``|x|`` beyond the outer eye corners, iBUG 36 and 45), above the jaw contour's
#: third point (iBUG 2 and 14, about the ear lobes' height) and no more than this many
#: metres behind the contour's top (iBUG 0 and 16, in front of the ears): the skin where
#: sideburns and the hair over the temples lie.  The standard head's scalp stops at the
#: brows' height there.
TEMPLE_BEHIND_M = 0.02
#: Head mesh vertices farther than this (metres), or than the roots' median spacing
#: where that is wider (a head with few roots), from every scalp root are skin; the
#: scalp's vertices are counted on every this many.
_SCALP_REACH_M = 0.004
_SCALP_SAMPLE_STRIDE = 10
#: Seed stream of the temple roots' and the strands' they replace choice.
_TEMPLE_SEED_OFFSET = 7
#: At most this share of the strands is rooted on the temples.
TEMPLE_MAX_SHARE = 0.15
#: About this many of the strands draw the silhouette the bare temples are read from.
_TEMPLE_SILHOUETTE_STRANDS = 3000


def _scalp_reach(head_tree) -> float:
    """How far (metres) from its nearest scalp root a head vertex is still scalp
    (:data:`_SCALP_REACH_M`, or the roots' median spacing on a head with few roots)."""
    roots = head_tree.data[::_SCALP_SAMPLE_STRIDE]
    spacing = float(np.median(head_tree.query(roots, k=2)[0][:, 1]))
    return max(_SCALP_REACH_M, spacing)


def _temple_floor(head) -> float:
    """Head-frame height (metres) of the temple zone's floor: the ear lobes (iBUG 2, 14)."""
    lm = np.asarray(head.landmarks, np.float64)
    return float(max(lm[2, 1], lm[14, 1]))


def _temple_zone(head, vertices: np.ndarray) -> np.ndarray:
    """Which head-frame ``vertices`` lie in the temple zone (:data:`TEMPLE_BEHIND_M`):
    on each side beyond that side's outer eye corner."""
    lm = np.asarray(head.landmarks, np.float64)
    corners = lm[[36, 45], 0]
    x = vertices[:, 0]
    beside = (x > corners.max()) | (x < corners.min())
    back_z = min(lm[0, 2], lm[16, 2]) - TEMPLE_BEHIND_M
    return beside & (vertices[:, 1] > _temple_floor(head)) & (vertices[:, 2] > back_z)


def _shown_silhouette(strands: Strands, frame: _ClipFrame) -> np.ndarray:
    """The hair region the strands' visible part covers through the frame's camera.

    Every strand's silhouette costs 0.28 s at 512² for 10,000 strands; an evenly spread
    :data:`_TEMPLE_SILHOUETTE_STRANDS` of them, closed as the silhouette is, cover the
    hair.
    """
    from .retrieval import hair_silhouette

    spread = np.unique(np.linspace(0, len(strands) - 1, min(len(strands),
                                                            _TEMPLE_SILHOUETTE_STRANDS))
                       .round().astype(np.int64))
    return hair_silhouette(strands.subset(spread), frame.camera, frame.occluder.shape,
                           occluder=frame.occluder)


def _fill_temples(strands: Strands, region, grow, frame: _ClipFrame, head, head_tree,
                  seed: int) -> tuple[Strands, int]:
    """Strands rooted on the temples' skin where the photo shows hair the strands leave
    bare; the strand count kept.

    The standard head's scalp ends at the brows' height beside the eyes, so hair the
    photo shows over the temples and in front of the ears (sideburns, an afro's or a
    curly crop's sides) has no root there: the strands around it lie on the side of the
    skull, 4-20 cm behind the temple's skin, which hides them (on the afro
    figaro_Frame00469 the band beside her face was 23,000 of the 34,000 hair pixels the
    front render missed; maskgan_1's 12,000 of 23,000).  Head vertices of the temple
    zone (:func:`_temple_zone`) that the camera sees, off the scalp, over hair pixels
    the strands' visible silhouette does not cover, become roots, as many as the scalp
    has per vertex (at most :data:`TEMPLE_MAX_SHARE` of the strands), grown from the
    winners' guides like the scalp's (the nearest guides, at the hairline above) and
    clipped to the photo's hair; as many of the scalp's strands (a seeded choice) make
    room for the survivors.

    Returns
    -------
    strands : Strands
    added : int
        Strands rooted on the temples.
    """
    from .retrieval import _check_region, project_points

    mask = _check_region(region, frame.camera)
    occluder = frame.occluder
    h, w = occluder.shape
    shown = _shown_silhouette(strands, frame)
    bare = mask & ~shown & occluder.mask
    if not bare.any():
        return strands, 0
    verts = np.asarray(head.vertices, np.float64)
    reach = _scalp_reach(head_tree)
    zone = _temple_zone(head, verts)
    zone[zone] = head_tree.query(verts[zone])[0] > reach  # skin, not scalp
    if not zone.any():
        return strands, 0
    uv, depth = project_points(frame.camera, verts[zone])
    iu = np.clip(np.round(uv[:, 0]).astype(np.int64), 0, w - 1)
    iv = np.clip(np.round(uv[:, 1]).astype(np.int64), 0, h - 1)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    seen = inside & ~occluder.hidden_by_head(uv, depth)
    pick = np.flatnonzero(zone)[seen & bare[iv, iu]]
    if not len(pick):
        return strands, 0
    # The scalp's share of the (evenly spaced) vertices, from every tenth of them.
    sample = verts[::_SCALP_SAMPLE_STRIDE]
    scalp = _SCALP_SAMPLE_STRIDE * int(np.count_nonzero(head_tree.query(sample)[0] <= reach))
    count = min(int(round(len(strands) * len(pick) / max(scalp, 1))),
                int(TEMPLE_MAX_SHARE * len(strands)), len(pick))
    if count < 1:
        return strands, 0
    rng = np.random.default_rng(seed + _TEMPLE_SEED_OFFSET)
    roots = verts[rng.choice(pick, size=count, replace=False)]
    grown = grow(roots)
    # Hair on the temples, not a beard: each strand ends where it leaves the zone's
    # height, at the ear lobes (a curl's guide hangs on down the cheek, where the photo's
    # hair is the curls hanging beside the face from above).
    grown, _, _ = _cut_at_first(grown, grown.points,
                                grown.points[:, 1] < _temple_floor(head))
    extra, _ = _clip(grown, frame)
    if not len(extra):
        return strands, 0
    keep = np.sort(rng.choice(len(strands), size=max(0, len(strands) - len(extra)),
                              replace=False))
    return Strands.concat([strands.subset(keep), extra]), len(extra)


#: Hair the photo shows off the head and beside the strands' silhouette, no farther from
#: it than this share of the image's larger side, is filled by :func:`_fill_bare`: about
#: 2 cm on a head 200 px tall in a 512 px portrait, the bands a thinner winner leaves.
BARE_REACH_SHARE = 0.04
#: Bare hair narrower than this share of the image's larger side is left as it is
#: (:func:`_fill_bare` opens the bare pixels by a disc of that diameter, 10 px at 512²):
#: where the deformation met the region's outline it leaves slivers, and filling them
#: is spill.  The least width at which no case of the tune set (master seed 1, exact
#: trimap and given camera, and the automatic region with the landmark camera) lost
#: front IoU or precision: with no opening their precision fell 0.973 -> 0.964 (exact
#: trimap) and 0.922 -> 0.910 (automatic region), at 0.01 very_long case_018's
#: automatic region lost 0.014.
BARE_MIN_WIDTH_SHARE = 0.02
#: At most this share of the strands is copied out over bare hair.
BARE_MAX_SHARE = 0.15
#: Bare hair under this share of the image's pixels is left as it is (the matting
#: band's stragglers along the outline).
_BARE_MIN_SHARE = 0.0005
#: Arc length (metres) over which a copy's move fades out rootward of the point that
#: lay nearest the bare hair: above it the copy keeps its donor's course.
BARE_BEND_M = 0.05
#: The first centimetres of a copy never move (the deformation's root ramp), so its
#: root stays on the scalp.
_BARE_ROOT_RAMP_M = 0.03
#: Seed stream of :func:`_fill_bare`'s choices.
_BARE_SEED_OFFSET = 11


def _bare_offsets(bare: np.ndarray, nearest: np.ndarray, count: int, rng
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``count`` pixels drawn from ``bare`` (uniformly, without replacement) as image
    positions ``(u, v)``, and for each the pixel ``nearest`` names (rows, then columns:
    ``distance_transform_edt``'s indices of the nearest shown pixel)."""
    near_v, near_u = nearest
    flat = np.flatnonzero(bare.ravel())
    pick = flat[rng.choice(len(flat), size=count, replace=False)]
    tv, tu = np.divmod(pick, bare.shape[1])
    target = np.stack([tu, tv], axis=1).astype(np.float64)
    source = np.stack([near_u[tv, tu], near_v[tv, tu]], axis=1).astype(np.float64)
    return target, source


def _fill_bare(strands: Strands, region, frame: _ClipFrame, head,
               seed: int) -> tuple[Strands, int]:
    """Copies of the strands beside hair the photo shows off the head and the strands
    leave bare, bent out over it; the strand count kept.

    The deformation matches the strands' outline to the region's with one smooth field,
    and the clip takes off what spills, but a winner thinner than the photo's hair
    beside a head wider than the standard one, or the locks hanging beside the neck,
    leave bands of the region bare: on the ten masked photos 1.6-15 % of the region, off
    the head's silhouette.  Pixels of such a band (hair region, off the head, not
    covered by the strands' visible silhouette and within :data:`BARE_REACH_SHARE` of
    it) are drawn at the density the visible strands have over their silhouette (at
    most :data:`BARE_MAX_SHARE` of the strands); each takes the visible strand point
    nearest to the silhouette pixel nearest to it, and a copy of that point's strand is
    moved in the image plane by the offset between the two pixels, depth kept: in full
    from that point on to the tip, fading over :data:`BARE_BEND_M` rootward of it, never
    within :data:`_BARE_ROOT_RAMP_M` of the root (whose place on the scalp stays).  The
    copies are kept out of the head and clipped like every strand (:func:`_clip`), and
    as many of the other strands (a seeded choice) make room for the survivors.

    Hair over the head's own silhouette (an ear or a temple the photo shows covered) is
    left bare: a copy moved there would have to be lifted in depth onto the skin, which
    from the side showed as loose strands in front of the ears on the masked photos.

    Returns
    -------
    strands : Strands
    added : int
        Copies added.
    """
    import cv2
    from scipy.ndimage import distance_transform_edt
    from scipy.spatial import cKDTree

    from .deform import _arc_weights
    from .retrieval import _check_region, project_points, unproject_points

    mask = _check_region(region, frame.camera)
    occluder, camera = frame.occluder, frame.camera
    h, w = occluder.shape
    shown = _shown_silhouette(strands, frame)
    if not shown.any():
        return strands, 0
    distance, nearest = distance_transform_edt(~shown, return_indices=True)
    bare = mask & ~shown & ~occluder.mask & (distance <= BARE_REACH_SHARE * max(h, w))
    # Only bands wider than the outline's slivers (BARE_MIN_WIDTH_SHARE).
    radius = max(1, int(round(BARE_MIN_WIDTH_SHARE * max(h, w) / 2)))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    bare = cv2.morphologyEx(bare.astype(np.uint8), cv2.MORPH_OPEN, disc) > 0
    n_bare = int(bare.sum())
    if n_bare < _BARE_MIN_SHARE * h * w:
        return strands, 0
    uv, depth = project_points(camera, strands.points)
    seen = (~occluder.hidden(uv, depth) & (uv[:, 0] >= 0) & (uv[:, 0] < w)
            & (uv[:, 1] >= 0) & (uv[:, 1] < h))
    if not seen.any():
        return strands, 0
    owner = strands.strand_index()
    # Copies at the density the visible strands have over their silhouette.
    count = min(int(round(len(np.unique(owner[seen])) * n_bare / int(shown.sum()))),
                int(BARE_MAX_SHARE * len(strands)), n_bare)
    if count < 1:
        return strands, 0
    rng = np.random.default_rng(seed + _BARE_SEED_OFFSET)
    target, source = _bare_offsets(bare, nearest, count, rng)
    seen_points = np.flatnonzero(seen)
    donor_point = seen_points[cKDTree(uv[seen_points]).query(source)[1]]
    donor = owner[donor_point]
    copies = strands.subset(donor)
    arc = copies.cumulative_lengths()
    at = np.repeat(strands.cumulative_lengths()[donor_point], copies.counts)
    fade = np.where(arc >= at, 1.0, np.exp(-((at - arc) / BARE_BEND_M) ** 2))
    weight = _arc_weights(copies, _BARE_ROOT_RAMP_M) * fade
    points = copies.points.astype(np.float64)
    c_uv, c_depth = project_points(camera, points)
    c_uv += weight[:, None] * np.repeat(target - source, copies.counts, axis=0)
    moved = head.push_outside(unproject_points(camera, c_uv, c_depth), margin=0.001)
    moved[copies.offsets[:-1]] = points[copies.offsets[:-1]]
    extra, _ = _clip(Strands(moved.astype(strands.points.dtype), copies.offsets), frame)
    if not len(extra):
        return strands, 0
    keep = np.sort(rng.choice(len(strands), size=max(0, len(strands) - len(extra)),
                              replace=False))
    return Strands.concat([strands.subset(keep), extra]), len(extra)

def _grow_in_volume(guides, head, camera, region, roots, theta, confidence, band_px, seed,
                    unseen=None, body=None):
    """Strands grown from ``roots`` in the hair volume of the deformed guides; voxels the
    photo's ``body`` hides (behind the shoulders) are kept as the head's are."""
    from .retrieval import _check_region, _check_unseen
    from .volume import carve_to_region, constrain_orientation, grow_strands, volume_from_strands

    mask = _check_region(region, camera)
    band = default_band_px(mask.shape) if band_px is None else band_px
    hat = _check_unseen(unseen, mask)
    prior = volume_from_strands(guides, head)
    volume = carve_to_region(prior, camera, mask if hat is None else mask | hat, head=head,
                             band_px=band)
    if body is not None:
        volume = _restore_behind_body(prior, volume, camera, head, body)
    if theta is not None:
        conf = np.ones(mask.shape) if confidence is None else confidence
        volume = constrain_orientation(volume, camera, theta, conf, mask, head=head)
    return grow_strands(volume, head, roots, n_points=100, seed=seed)


def _restore_behind_body(prior, carved, camera, head, body):
    """``carved`` with the voxels of ``prior`` that the photo's body hides put back.

    :func:`~struct2hair.volume.carve_to_region` keeps the voxels the head hides; hair
    hanging down the back behind the shoulders projects onto the body, not the region,
    and the photo says nothing about it either (:class:`~struct2hair.retrieval.BodyOccluder`:
    only behind the shoulders' plane; hair in front of the chest stays carved).
    """
    from .retrieval import HeadOccluder, project_points
    from .volume import HairVolume

    idx = np.argwhere(prior.occupancy & ~carved.occupancy)
    if not idx.size:
        return carved
    occluder = HeadOccluder(head, camera, body.shape, 1.0, body=body)
    uv, depth = project_points(camera, prior.centres(idx))
    back = tuple(idx[occluder.hidden_by_body(uv, depth)].T)
    occ = carved.occupancy.copy()
    occ[back] = True
    ori = carved.orientation.copy()
    ori[back] = prior.orientation[back]
    return HairVolume(carved.origin, carved.voxel_size, occ, ori)


def guides_hsd(result: FittedResult, n_strokes: int, meta: dict | None = None):
    """An HSD of ``n_strokes`` evenly spread deformed guides of a fitted hairstyle.

    The fitted method has no sketch; its guides play the strokes' part, so that the
    applications built on HSDs (blending, editing) work on fitted results too.  Each
    stroke's provenance names its source hairstyle and head root.
    """
    from .head import farthest_point_order
    from .hsd import HSD

    n = int(min(max(1, n_strokes), len(result.guides)))
    order = np.sort(farthest_point_order(result.guides.roots.astype(np.float64), n))
    pts = result.guides.points.reshape(len(result.guides), -1, 3)[order]
    provenance = [{"source": result.guide_sources[i], "root": int(result.guide_roots[i]),
                   "method": "fitted"} for i in order]
    return HSD(Strands.from_array(pts), provenance, dict(meta or {}))


def fitted_pipeline_result(pipeline, opts, clock, *, image, region, hair, field, camera,
                           landmarks, residual, warnings, hidden_weight: float = 0.0,
                           hidden_layer_m: float = 0.0,
                           orientation_weight: float = ORIENTATION_WEIGHT, curl_field=None,
                           curl_whole_region: bool = False, comb: bool = False,
                           flow_margin_px: float = 0.0):
    """The ``fitting`` stage of :meth:`struct2hair.pipeline.Pipeline.run` for
    ``method="fitted"``: :func:`fit_hairstyle` on the pipeline's head and retrieval
    library, returned as a ``PipelineResult`` (sub-step timings under their names).
    ``hidden_weight``, ``hidden_layer_m`` and ``orientation_weight`` are
    :func:`fit_hairstyle`'s (the pipeline sets them for short hair); ``curl_field`` is
    the unrefined orientation field the curl prior reads (:func:`fit_hairstyle`'s
    ``curl_field``: the pipeline's Gabor map at
    :data:`~struct2hair.retrieval.CURL_WAVELENGTH`; default ``field``);
    ``curl_whole_region``, ``comb`` and ``flow_margin_px`` are :func:`fit_hairstyle`'s
    (the pipeline sets the first where its scalp pre-step finds hair thicker than a
    buzz cut, the second where it takes the ranking's flow term out for a buzz cut, the
    third where the region's outline shows a knot or a tail)."""
    from .pipeline import PipelineResult

    with clock.stage("fitting"):
        from .image_io import padding_bars
        from .retrieval import photo_body

        # The body below the chin hides long hair hanging behind the shoulders; a
        # letterbox bar shows nothing at all, like a hat.
        bars = padding_bars(image)
        body = photo_body(image, hair, camera, pipeline.head, bars=bars)
        unseen = bars.copy()
        if region is not None and region.headwear is not None:
            unseen |= region.headwear
        unseen = unseen if unseen.any() else None
        # The curl prior reads the unrefined map: the refinement carries a ringlet's
        # front diagonal across the ringlet (retrieval.CURL_INCOHERENCE).
        raw = field if curl_field is None else curl_field
        fitted = fit_hairstyle(hair, camera, pipeline.head, pipeline.retrieval,
                               theta=field.theta, confidence=field.confidence,
                               curl_field=(raw.theta, raw.confidence),
                               curl_whole_region=curl_whole_region,
                               n_strands=opts.n_strands, seed=opts.seed,
                               hidden_weight=hidden_weight, hidden_layer_m=hidden_layer_m,
                               orientation_weight=orientation_weight,
                               unseen=unseen, body=body, comb=comb,
                               flow_margin_px=flow_margin_px,
                               progress=clock.sub_progress("fitting"))
        height, width = hair.shape
        hsd = guides_hsd(fitted, opts.n_strokes, {
            "kind": "portrait", "method": "fitted", "options": opts.model_dump(),
            "image_size": [width, height], "residual_px": residual,
            "candidates": fitted.candidates, "curl": fitted.meta["curl"]})
    clip = fitted.meta["clip"]
    if clip["dropped"] > 0.2 * opts.n_strands:
        warnings.append(f"{clip['dropped']} of {opts.n_strands} scalp roots show where the "
                        "photo has no hair (a receding hairline or a hair region that misses "
                        "part of the hair): their strands grow from the rest of the scalp")
    clock.finish()
    timings = dict(clock.timings)
    for name, seconds in fitted.meta["timings"].items():
        timings[f"fitting.{name}"] = seconds
    return PipelineResult(strands=fitted.strands, hsd=hsd, camera=camera, sketch=None,
                          timings=timings, residual_px=residual, warnings=warnings,
                          landmarks=landmarks, image=image, region=region, method="fitted",
                          fitted=fitted)
