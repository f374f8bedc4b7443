"""Whole-hairstyle prior by retrieval: the library hairstyle that best matches a portrait.

Single-view hair modelling from a hairstyle database (Hu et al. 2015; AutoHair, Chai et
al. 2016) starts from a *whole* example hairstyle whose projection already looks like
the photo, so that the hair the photo cannot see (the back, under the visible layer,
behind the ears) comes from a real hairstyle instead of extrapolated strokes.  This
module keeps a compact *retrieval library* of the procedural hairstyles of
:mod:`struct2hair.library` (a few hundred strands of a few dozen points each, cached on
disk) and ranks it for one portrait:

1. **Length class**: where the hair region ends relative to the projected head
   landmarks (above the ears, at the ears, the jaw, the chin, below the chin;
   :func:`length_class`).  Candidates more than one class away from the portrait's are
   left out.
2. **Silhouette and flow distance** of each remaining candidate, projected through the
   portrait's camera with the head occluding the hair behind it
   (:func:`hair_silhouette`): the symmetric mean distance between the two hair-mask
   boundaries, in units of the eye span, plus the mean undirected angle between the
   candidate's strand directions and the photo's orientation map where the two masks
   overlap.
3. The best few are **regenerated** at guide resolution from their ``(family, seed,
   params)`` (:func:`regenerate`), for :mod:`struct2hair.fitted` to deform and combine.

The library's seeds (:data:`RETRIEVAL_SEED_BASE` upwards) are disjoint from the
evaluation sets' (:data:`struct2hair.eval_set.EVAL_SEED_BASE` upwards) and from the
default CHS database's (below 10,000 per master seed).

References
----------
L. Hu, C. Ma, L. Luo, H. Li, *Single-view hair modeling using a hairstyle database*,
ACM TOG 34(4), 2015 (retrieval by projected silhouette and direction, then combination).
M. Chai, T. Shao, H. Wu, Y. Weng, K. Zhou, *AutoHair: fully automatic hair modeling from a
single image*, ACM TOG 35(4), 2016 (database retrieval by hair-region and direction-map
distance).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

from .errors import InputError, NoHairError, Struct2HairError
from .progress import Progress, as_progress, track_progress
from .strands import Strands
from .vectors import row_norms

__all__ = [
    "RETRIEVAL_VERSION",
    "RETRIEVAL_SEED_BASE",
    "LENGTH_CLASSES",
    "ORIENTATION_WEIGHT",
    "RetrievalLibrary",
    "Candidate",
    "build_retrieval_library",
    "default_retrieval_library",
    "HeadOccluder",
    "BodyOccluder",
    "body_mask",
    "photo_body",
    "body_behind_hair",
    "hair_silhouette",
    "project_points",
    "unproject_points",
    "length_class",
    "rank_hairstyles",
    "flow_support",
    "regenerate",
    "TUCK_SIDES",
    "tuck_behind_shoulders",
    "CONTINUE_OCULAR",
    "photo_curliness",
    "is_curled",
    "curled_probability",
    "CURL_INCOHERENCE",
    "CURL_WHOLE_INCOHERENCE",
    "CURL_WAVELENGTH",
    "CURL_WEIGHT",
]

#: Bumped whenever the retrieval library's content for the same options changes.
RETRIEVAL_VERSION = 2

#: Seeds of retrieval hairstyles: ``RETRIEVAL_SEED_BASE + 1000 * family_index + j``.
#: Evaluation hairstyles start at 900,000, the default CHS database stays below 10,000.
RETRIEVAL_SEED_BASE = 500_000

#: Names of the length classes of :func:`length_class`, shortest first.
LENGTH_CLASSES = ("above_ears", "ears", "jaw", "chin", "below_chin")

_DEFAULT_COUNT = 204
_DEFAULT_STRANDS = 256
_DEFAULT_POINTS = 24
_WORK_SIDE = 128
#: Weight of the prior that a hat is worn over hair: the fraction of the camera-facing
#: scalp under the hat that a candidate leaves bare, added to its score.  The photo
#: shows nothing there, so without it a bald crown ties with a full one and the outline
#: of the visible side hair alone decides; most people under a hat have hair under it.
UNSEEN_HAIR_WEIGHT = 0.25
#: Weight of the mean orientation difference (in units of 90°) against the boundary
#: distance (in eye spans) in :func:`rank_hairstyles`: the default everywhere the
#: ranking is called (the fitted method, the pipeline's non-buzz cases).
ORIENTATION_WEIGHT = 0.5
#: Curl prior of :func:`rank_hairstyles`: the photo's hair below the nose shows curls
#: with a probability rising linearly from 0 at an orientation incoherence of
#: ``CURL_INCOHERENCE[0]`` to 1 at ``CURL_INCOHERENCE[1]`` (:func:`photo_curliness`),
#: and a straight (or waved) candidate pays ``CURL_WEIGHT`` times that probability.  At
#: the ranking's 128 px the flow of a curl averages out, so without it the silhouette
#: alone picks between a curly and a straight hairstyle of one outline (a curly
#: hairstyle's outline is no better than a shoulder-length or wavy one's, which win it
#: by 0.006-0.013 on the tune set).  One-sided: a coherent map is no evidence against
#: curls.  The incoherence is measured on the *unrefined*, confidence-weighted
#: orientation map (``refine_passes=0``, :func:`fit_hairstyle`'s ``curl_field``): the
#: refinement passes re-filter along the strands and carry the diagonal of a ringlet's
#: front turns across the whole ringlet, so on the refined map a ringlet reads as
#: coherent (the tune set's and master seed 3's curly portraits measured 0.14-0.20 on
#: it, HairNet 1's wind-blown straight hair 0.14).  On the unrefined map, weighted by
#: its confidence (JPEG noise and flyaways are weak responses), synthetic curly
#: portraits (tune set and master seed 3) measure 0.39-0.44 and afros 0.33-0.53, while
#: straight and wavy ones measure 0.02-0.27 (long_wavy the top) and the HairNet and
#: HairStep straight photos 0.20-0.24; the HairStep curly bob 0.50.  The ends sit
#: between those groups.  The weight, about half a typical winner's score, was set so
#: that the HairStep curly bob's curly candidates win (they are 0.03 behind without it);
#: it was not varied further.
CURL_INCOHERENCE = (0.28, 0.40)
CURL_WEIGHT = 0.15
#: The same prior where too little hair lies below the nose to read (short curls): the
#: incoherence over the whole region (``photo_curliness(..., below_nose=False)``) maps
#: to a probability of curls rising from 0 to 1 between these two.  Above the nose a
#: crop's, a parting's and a fringe's flow turns whatever the texture, so the ramp lies
#: higher: on the tune set (master seed 1, given trimap) short straight hair, bobs,
#: fringes and side partings measured 0.23-0.29 there and buzz cuts up to 0.42, tight
#: curls 0.49-0.58; on the real photos it was set on (astronaut 0.32; the HairStep
#: pixie, wavy bob and tousled crop 0.17-0.26) no straight hair reaches 0.42; the ramp
#: starts a margin above the buzz cuts.  Only where the scalp pre-step finds hair
#: thicker than a buzz cut (the pipeline's ``curl_whole_region``): a buzz cut's map
#: follows its shading.
CURL_WHOLE_INCOHERENCE = (0.45, 0.58)
#: Gabor wavelength (pixels) of the unrefined map :data:`CURL_INCOHERENCE` was set on:
#: the thesis's 8 px (:data:`~struct2hair.orientation.DEFAULT_WAVELENGTH`), whatever
#: wavelength the fitted method ranks by.  At 4 px the map is finer and less coherent
#: on real straight hair too (HairNet 1 0.24 -> 0.36, HairNet 2 0.20 -> 0.29, a curl
#: probability of 0.67 for straight red hair), while synthetic curls move 0.35-0.49 ->
#: 0.46-0.58: the thresholds would have to move with it, on too few real photos.
CURL_WAVELENGTH = 8.0
#: Window of that incoherence: a Gaussian of this many eye spans (σ), about a curl's
#: width at a portrait's scale; and the least hair below the nose it is measured on,
#: in squared eye spans (a bob's ends below the nose, 0.2-0.3 on the tune set, tell
#: nothing; a curly mane's, 1.4 and more, do).
CURL_WINDOW_OCULAR = 0.1
CURL_MIN_AREA_OCULAR2 = 0.75


# ====================================================================== library
@dataclass
class RetrievalLibrary:
    """Reduced procedural hairstyles to rank against a portrait.

    Attributes
    ----------
    points : ndarray, shape (n_styles, n_strands, n_points, 3), float32
        Every hairstyle's strands, root first, in the head frame, in metres.
    entries : list of dict
        ``{"family", "seed", "params"}`` of each hairstyle: enough to regenerate it at
        any resolution with :func:`~struct2hair.library.generate_hairstyle`.
    root_index : ndarray of int, shape (n_strands,)
        The head roots the reduced strands grow from.
    meta : dict
        ``head`` digest, ``library_version``, ``families``, build options.
    """

    points: np.ndarray
    entries: list[dict]
    root_index: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, np.float32)
        if self.points.ndim != 4 or self.points.shape[-1] != 3 or self.points.shape[2] < 2:
            raise InputError(f"retrieval points must have shape (styles, strands, points>=2, "
                             f"3), got {self.points.shape}")
        if len(self.entries) != len(self.points):
            raise InputError(f"{len(self.entries)} entries for {len(self.points)} hairstyles")
        self.root_index = np.asarray(self.root_index, np.int64)

    def __len__(self) -> int:
        return len(self.points)

    def without_families(self, families) -> RetrievalLibrary:
        """The library less every hairstyle of ``families`` (leave-one-family-out tests).

        Raises
        ------
        InputError
            When nothing would be left.
        """
        drop = {str(f) for f in ([families] if isinstance(families, str) else families)}
        keep = [i for i, e in enumerate(self.entries) if e["family"] not in drop]
        if not keep:
            raise InputError(f"leaving out {sorted(drop)} leaves no hairstyle")
        meta = {**self.meta, "without_families": sorted(drop)}
        return RetrievalLibrary(points=self.points[keep], entries=[self.entries[i] for i in keep],
                                root_index=self.root_index.copy(), meta=meta)

    def strands(self, i: int) -> Strands:
        """The reduced strands of hairstyle ``i``."""
        return Strands.from_array(self.points[int(i)])

    def save(self, path) -> None:
        """Write an ``.npz`` (atomically: a temporary file renamed)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, points=self.points, root_index=self.root_index,
                            entries=np.array(json.dumps(self.entries)),
                            meta=np.array(json.dumps(self.meta)))
        os.replace(tmp, path)

    @classmethod
    def load(cls, path) -> RetrievalLibrary:
        """Read a library written by :meth:`save` (:class:`InputError` if it is not one)."""
        try:
            with np.load(Path(path), allow_pickle=False) as z:
                return cls(points=z["points"], root_index=z["root_index"],
                           entries=json.loads(str(z["entries"])),
                           meta=json.loads(str(z["meta"])))
        except (OSError, KeyError, ValueError) as exc:
            raise InputError(f"{path} is not a retrieval library: {exc}") from None


def _head_digest(head) -> str:
    h = hashlib.sha1()
    for arr in (head.roots, head.landmarks, head.vertices):
        h.update(np.ascontiguousarray(arr, np.float32).tobytes())
    return h.hexdigest()[:12]


def _family_seed(family_index: int, j: int) -> int:
    return RETRIEVAL_SEED_BASE + 1000 * int(family_index) + int(j)


def build_retrieval_library(head, *, count: int = _DEFAULT_COUNT,
                            n_strands: int = _DEFAULT_STRANDS, n_points: int = _DEFAULT_POINTS,
                            families=None,
                            progress: Progress | bool | None = True) -> RetrievalLibrary:
    """Grow ``count`` reduced library hairstyles on ``head``, families cycling.

    Parameters
    ----------
    head : Head
        The head the hairstyles grow on (the reconstruction's head).
    count : int
        Number of hairstyles, 1 to 10,000 (default 204: every family many times).
    n_strands, n_points : int
        Strands per hairstyle (evenly spread roots) and points per strand.
    families : sequence of str, optional
        Default every family of :data:`struct2hair.library.FAMILIES`.
    progress : callable or bool
        ``progress("retrieval library", fraction)`` after each hairstyle
        (:mod:`struct2hair.progress`); ``True`` (default) for a tqdm bar, ``False`` for none.

    Returns
    -------
    RetrievalLibrary
        Hairstyle ``j`` of family ``f`` (its index in ``families``) has seed
        ``RETRIEVAL_SEED_BASE + 1000 f + j`` (its wisps) and parameters
        ``stratified_parameters(family, n_f, seed=RETRIEVAL_SEED_BASE + 1000 f)[j]``
        (:func:`struct2hair.library.stratified_parameters`, ``n_f`` the family's
        hairstyles): each family's hairstyles cover its parameter ranges evenly.
    """
    from .library import FAMILIES, generate_hairstyle, stratified_parameters

    families = tuple(families or FAMILIES)
    count = int(count)
    if not 1 <= count <= 10_000:
        raise InputError(f"count must be between 1 and 10000, got {count}")
    n_strands = int(n_strands)
    if not 1 <= n_strands <= len(head.roots):
        raise InputError(f"n_strands must be between 1 and {len(head.roots)}, got {n_strands}")
    # Each family's hairstyles cover its parameter ranges evenly (a Latin hypercube):
    # a random dozen leaves gaps the photo's hairstyle may fall in (no bun knot higher
    # than 6 cm above the eyes among the 12 drawn before).
    per_family = [len(range(fi, count, len(families))) for fi in range(len(families))]
    designs = [stratified_parameters(family, n, seed=_family_seed(fi, 0)) if n else []
               for fi, (family, n) in enumerate(zip(families, per_family, strict=True))]
    points, entries = [], []
    report = as_progress(progress, "retrieval library")
    for i in track_progress(range(count), report, "retrieval library", count):
        fi, j = i % len(families), i // len(families)
        seed = _family_seed(fi, j)
        strands, params = generate_hairstyle(families[fi], head, seed=seed,
                                             n_strands=n_strands, n_points=n_points,
                                             params=designs[fi][j])
        grown = strands.points.reshape(len(strands), n_points, 3)
        # A hairstyle that grows from part of the scalp (a horseshoe, a receded
        # hairline) has fewer roots than asked for on a head with few: its strands are
        # repeated, so every hairstyle keeps one shape in the library's array (the
        # silhouette splats the same hair; only its sample density differs).
        points.append(grown[np.resize(np.arange(len(grown)), n_strands)])
        entries.append({"family": families[fi], "seed": seed,
                        "params": {k: v for k, v in params.items()
                                   if k not in ("family", "seed")}})
    from .library import LIBRARY_VERSION

    meta = {"head": _head_digest(head), "library_version": LIBRARY_VERSION,
            "retrieval_version": RETRIEVAL_VERSION, "families": list(families),
            "count": count, "n_strands": n_strands, "n_points": n_points}
    return RetrievalLibrary(np.stack(points), entries,
                            np.sort(head.spread_root_indices(n_strands)), meta)


def default_retrieval_library(head=None, *, cache_dir=None, progress: Progress | bool | None = True,
                              count: int | None = None, rebuild: bool = False
                              ) -> RetrievalLibrary:
    """The retrieval library of ``head``, built once and cached on disk.

    The cache file ``retrieval_<key>.npz`` in ``cache_dir`` (default
    :func:`struct2hair.paths.data_dir`) is keyed by :data:`RETRIEVAL_VERSION`, the
    library's version and families, the head's geometry and the options, so a change
    of any of them builds a new one (about 20 s on 2 cores for the default).

    Parameters
    ----------
    head : Head, optional
        Default the standard head.
    cache_dir : path, optional
    progress : callable or bool
        Progress while building, as for :func:`build_retrieval_library`.
    count : int, optional
        Hairstyles in the library (default 204, or 12 per family when that is more).
    rebuild : bool
        Ignore an existing cache.

    Returns
    -------
    RetrievalLibrary
    """
    from .library import FAMILIES, LIBRARY_VERSION
    from .paths import cache_file

    if head is None:
        from .head import standard_head

        head = standard_head()
    if count is None:
        count = max(_DEFAULT_COUNT, 12 * len(FAMILIES))
    path = cache_file("retrieval", [RETRIEVAL_VERSION, LIBRARY_VERSION, list(FAMILIES),
                                    _head_digest(head), int(count), _DEFAULT_STRANDS,
                                    _DEFAULT_POINTS], cache_dir)
    if path.exists() and not rebuild:
        try:
            return RetrievalLibrary.load(path)
        except InputError:
            pass  # a damaged cache is rebuilt
    lib = build_retrieval_library(head, count=count, progress=progress)
    lib.save(path)
    return lib


# ====================================================================== projection
def project_points(camera, points) -> tuple[np.ndarray, np.ndarray]:
    """Image positions (pixels) and depths (metres) of head-frame points, (N, 2), (N,).

    The same numbers as :meth:`AffineCamera.project` / :meth:`~AffineCamera.depth`,
    computed with ``einsum``: a BLAS product of an (N, 3) by a (3, 2) matrix is many
    times slower on some builds, and the fitted path projects millions of points.
    """
    pts = np.asarray(points, np.float64)
    P = np.asarray(camera.P, np.float64)
    uv = np.einsum("nd,kd->nk", pts, P[:, :3]) + P[:, 3]
    return uv, np.einsum("nd,d->n", pts, np.asarray(camera.view_direction, np.float64))


def unproject_points(camera, uv, depth) -> np.ndarray:
    """Head-frame points with image position ``uv`` and depth ``depth`` (N, 3), as
    :meth:`AffineCamera.unproject` computes them (one 3x3 inverse, then ``einsum``)."""
    P = np.asarray(camera.P, np.float64)
    system = np.vstack([P[:, :3], camera.view_direction])
    inv = np.linalg.inv(system)
    rhs = np.column_stack([np.asarray(uv, np.float64) - P[:, 3], np.asarray(depth, np.float64)])
    return np.einsum("kd,nd->nk", inv, rhs)


#: Largest spacing (raster pixels) of the points :class:`HeadOccluder` spreads over each
#: head triangle for the front depth, and the most subdivisions of a triangle's edge:
#: under a pixel apart, no pixel inside a triangle is missed; 99 % of the standard head's
#: triangle edges are under 3 px at 512², so 5 steps at most there.
_FRONT_SAMPLE_PX = 0.7
_FRONT_MAX_STEPS = 8

#: Triangles per block of :class:`HeadOccluder`'s front depth (about 10 MB of samples).
_FRONT_FACES = 20_000


class HeadOccluder:
    """The head's projection through a camera, to hide the hair behind it.

    Parameters
    ----------
    head : Head
    camera : AffineCamera
    shape : (int, int)
        ``(height, width)`` of the raster, in pixels of ``scale``-scaled image space.
    scale : float
        Raster pixels per image pixel.
    body : ndarray (H, W) of bool, optional
        The photo's body below the chin at full image size (:func:`body_mask`): the hair
        behind it is hidden too (:class:`BodyOccluder`, :attr:`body`).  Default: the
        head alone.

    Notes
    -----
    A hair point is hidden when it projects inside the head's silhouette and lies
    behind the head's front surface there (a 3 mm tolerance): the front surface's depth
    per pixel is the largest depth of the head's triangles drawn there.
    """

    def __init__(self, head, camera, shape, scale: float = 1.0, body=None):
        import cv2

        self.shape = (int(shape[0]), int(shape[1]))
        self.scale = float(scale)
        verts = np.asarray(head.vertices, np.float64)
        uv, depth = project_points(camera, verts)
        uv = uv * self.scale
        faces = np.asarray(head.faces, np.int64)
        # Silhouette from the (dense, ~2 mm) mesh vertices splatted and closed: much
        # faster than filling every triangle, and as exact at this scale.
        iu = np.clip(np.round(uv[:, 0]).astype(int), 0, self.shape[1] - 1)
        iv = np.clip(np.round(uv[:, 1]).astype(int), 0, self.shape[0] - 1)
        on = ((uv[:, 0] >= 0) & (uv[:, 0] <= self.shape[1] - 1) & (uv[:, 1] >= 0)
              & (uv[:, 1] <= self.shape[0] - 1))
        spacing = (float(np.median(row_norms(verts[faces[:, 0]] - verts[faces[:, 1]])))
                   * camera.decompose()[1] * self.scale)
        r = max(1, int(np.ceil(spacing)))
        splat = np.zeros(self.shape, np.uint8)
        splat[iv[on], iu[on]] = 1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        from scipy.ndimage import binary_fill_holes, grey_dilation

        self.mask = binary_fill_holes(cv2.morphologyEx(splat, cv2.MORPH_CLOSE, kernel) > 0)
        # The front depth from points spread over every triangle, finer than a pixel
        # apart: at 512² the vertices alone lie ~2 px apart, and a pixel no front vertex
        # lands on but a vertex of the back of the skull does took the back's depth (a
        # quarter of the head's pixels at 512²), so hair behind the head counted as in
        # front of the face there.  (Dilating the vertices' depths instead would give
        # the outline the depth of the surface a pixel further in: centimetres.)
        edge = row_norms(uv[faces[:, 1]] - uv[faces[:, 0]])
        steps = int(np.clip(np.ceil(np.percentile(edge, 99) / _FRONT_SAMPLE_PX), 1,
                            _FRONT_MAX_STEPS))
        a, b = np.meshgrid(np.arange(steps + 1), np.arange(steps + 1), indexing="ij")
        keep = (a + b) <= steps
        bary = np.stack([a[keep], b[keep], steps - a[keep] - b[keep]], 1) / steps
        h, w = self.shape

        def spread(values):
            # Broadcast sums, not a BLAS product: (F, 3) by (3, K) is many times
            # slower on some builds (see project_points).
            return (values[:, 0, None] * bary[:, 0] + values[:, 1, None] * bary[:, 1]
                    + values[:, 2, None] * bary[:, 2]).ravel()

        front = np.full(h * w, -np.inf)
        # Triangles under a sample spacing across (a coarse raster): the vertices are
        # samples enough.
        np.maximum.at(front, iv[on] * w + iu[on], depth[on])
        for s in range(0, len(faces) if steps > 1 else 0, _FRONT_FACES):
            tri = faces[s:s + _FRONT_FACES]
            su = np.rint(spread(uv[tri, 0])).astype(np.int64)
            sv = np.rint(spread(uv[tri, 1])).astype(np.int64)
            ok = (su >= 0) & (su < w) & (sv >= 0) & (sv < h)
            np.maximum.at(front, sv[ok] * w + su[ok], spread(depth[tri])[ok])
        front = front.reshape(h, w)
        for _ in range(r + 2):
            empty = ~np.isfinite(front)
            if not (empty & self.mask).any():
                break
            grown = grey_dilation(np.where(np.isfinite(front), front, -1e9), size=3)
            front = np.where(empty & (grown > -1e8), grown, front)
        self.front_depth = np.where(np.isfinite(front), front, -np.inf)
        #: The body's occluder on the same raster (None without a body).
        self.body = (None if body is None else
                     BodyOccluder(body, head, camera, self.shape, self.scale, self.mask))

    def hidden_by_head(self, uv_scaled: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Which points (raster coordinates, depths in metres) the head hides."""
        iu = np.clip(np.round(uv_scaled[:, 0]).astype(np.int64), 0, self.shape[1] - 1)
        iv = np.clip(np.round(uv_scaled[:, 1]).astype(np.int64), 0, self.shape[0] - 1)
        inside = ((uv_scaled[:, 0] >= 0) & (uv_scaled[:, 0] < self.shape[1])
                  & (uv_scaled[:, 1] >= 0) & (uv_scaled[:, 1] < self.shape[0]))
        return inside & self.mask[iv, iu] & (depth < self.front_depth[iv, iu] - 0.003)

    def hidden_by_body(self, uv_scaled: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Which points the body hides (none without a body)."""
        if self.body is None:
            return np.zeros(len(depth), bool)
        return self.body.hidden(uv_scaled, depth)

    def hidden(self, uv_scaled: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Which points (raster coordinates, depths in metres) the head or the body hides."""
        out = self.hidden_by_head(uv_scaled, depth)
        if self.body is not None:
            out |= self.body.hidden(uv_scaled, depth)
        return out


#: The least share of a raster pixel the body must cover to hide the hair behind it
#: (the full-size mask averaged down): the body's outline stays where the photo's is.
_BODY_COVER = 0.5
#: The person mask is closed by a disc of this share of the image's larger side, and
#: its holes without the hair filled, before it becomes the body, and the body is
#: opened by it at the end:
#: the selfie segmentation leaves holes in patterned clothes and a few rows short of a
#: letterbox bar (HairNet 2: a hole in the dress and 3-6 rows above the bar, where hair
#: behind the body showed as spill), and a rim of blended pixels round the hair is left
#: between the matte and a flat background (the synthetic renders).
_BODY_CLOSE_SHARE = 0.015
#: A background is flat when 90 % of its pixels lie within this many levels (every
#: channel) of its median colour; a body pixel of that colour is background the person
#: segmentation took for a body.  mediapipe draws shoulders below a rendered head's neck
#: over the synthetic sets' one-colour backgrounds (up to 50,000 px at 512², full
#: confidence below an afro); the real tuning photos' backgrounds spread 49-235 levels.
_FLAT_BACKGROUND_LEVELS = 6


def photo_body(image, region, camera, head, *, bars=None) -> np.ndarray:
    """The body a real portrait shows below the chin, as the fitted method reads it.

    :func:`body_mask` of the photo's person mask
    (:func:`~struct2hair.hair_region.person_mask`), its letterbox bars
    (:func:`~struct2hair.image_io.padding_bars`) unseen.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
    region : ndarray, shape (H, W)
        The hair region (left out of the body).
    camera : AffineCamera
        The portrait's camera (image size that of ``image``).
    head : Head
    bars : ndarray (H, W) of bool, optional
        ``padding_bars(image)`` when the caller has it already (the fitted method
        passes the bars it also treats as unseen); computed here by default.

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    from .hair_region import person_mask
    from .image_io import padding_bars

    if bars is None:
        bars = padding_bars(image)
    elif np.shape(bars) != np.shape(image)[:2]:
        raise InputError(f"bars of shape {np.shape(bars)} do not fit the image "
                         f"{np.shape(image)[:2]}")
    body = body_mask(person_mask(image), region, camera, head, unseen=bars, image=image)
    return body if _shows_shoulders(body, camera, head) else np.zeros_like(body)


#: The body occluder models the shoulders (:class:`BodyOccluder`): a body is taken only
#: where one of its rows spans at least this many eye spans (the head is about 1.7 wide,
#: the shoulders about 4.5), so a neck alone (the synthetic renders', or a portrait
#: cropped above the shoulders) hides nothing and leaves long hair to the head's
#: occluder, as before the body was read.
_SHOULDER_SPAN_OCULAR = 2.5


def _shows_shoulders(body: np.ndarray, camera, head) -> bool:
    """Whether a row of ``body`` spans :data:`_SHOULDER_SPAN_OCULAR` eye spans."""
    rows = body.any(axis=1)
    if not rows.any():
        return False
    from .landmarks import check_landmarks_uv

    _, ocular = check_landmarks_uv(camera.project(head.landmarks))
    first = body.argmax(axis=1)
    last = body.shape[1] - 1 - body[:, ::-1].argmax(axis=1)
    return float((last - first)[rows].max()) >= _SHOULDER_SPAN_OCULAR * ocular


def body_mask(person, region, camera, head, unseen=None, image=None) -> np.ndarray:
    """The person's body in a portrait: what hides hair that hangs behind the shoulders.

    The pixels of the person (``person`` at 0.5 or more) below the chin (landmark 8
    projected through ``camera``) that are not hair: the neck, the shoulders, the chest
    and the clothes.  Long hair that falls behind the shoulders ends, in the photo, where
    it goes behind them; a hairstyle that hangs down the back projects over these pixels,
    and is neither spill (the photo could not show it) nor a miss.  Only the depth test
    of :class:`BodyOccluder` tells hair behind the body from hair in front of the chest.

    Parameters
    ----------
    person : ndarray (H, W)
        The person mask (probability, bool, or 0/255; :func:`~struct2hair.hair_region.person_mask`).
    region : ndarray (H, W)
        The hair region (bool, alpha or uint8).
    camera : AffineCamera
        The portrait's camera (its image size must be the masks').
    head : Head
    unseen : ndarray (H, W), optional
        Pixels the photo does not show (letterbox bars, :func:`~struct2hair.image_io.padding_bars`):
        the person goes on under them, so the gaps towards them are closed; they are
        left out of the body.
    image : ndarray (H, W, 3) uint8, optional
        The portrait: over a flat background (:data:`_FLAT_BACKGROUND_LEVELS`) the
        body's pixels of the background's colour are left out.

    Returns
    -------
    ndarray (H, W) of bool

    Raises
    ------
    InputError
        If the masks' shapes differ or do not fit the camera, or the image is not
        uint8 RGB of their size.
    NoHairError
        If the region is empty.
    """
    from .masks import as_mask

    hair = _check_region(region, camera)
    if image is not None:
        img = np.asarray(image)
        if img.dtype != np.uint8 or img.shape != hair.shape + (3,):
            raise InputError(f"the image must be {hair.shape[1]}x{hair.shape[0]} RGB uint8 "
                             f"like the hair region, got shape {img.shape} {img.dtype}")
    p = np.asarray(person)
    if p.shape != hair.shape:
        raise InputError(f"the person mask is {p.shape[::-1]} px but the hair region is "
                         f"{hair.shape[::-1]}")
    import cv2
    from scipy.ndimage import binary_fill_holes

    p = (p >= 0.5) if p.dtype.kind == "f" else as_mask(p, hair.shape, what="the person mask")
    off = (np.zeros_like(p) if unseen is None
           else as_mask(unseen, hair.shape, what="the unseen mask"))
    r = max(1, int(round(_BODY_CLOSE_SHARE * max(p.shape))))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    # Padded so that the closing does not eat the person where it meets the frame.
    padded = cv2.copyMakeBorder((p | off).astype(np.uint8), r, r, r, r, cv2.BORDER_REPLICATE)
    solid = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, disc)[r:-r, r:-r] > 0
    # The holes of the person without the hair: a hole in the clothes is body, while the
    # background the hair encloses with the jaw, the neck and the shoulders is not (it
    # is open where the hair is).
    solid = binary_fill_holes(solid & ~hair) & ~off
    chin_row = float(camera.project(head.landmarks[8:9])[0, 1])
    below = np.arange(hair.shape[0])[:, None] > chin_row
    body = solid & below & ~hair
    if image is not None and body.any():
        outside = ~p & ~off & ~hair
        if outside.any():
            colour = np.median(img[outside], axis=0)
            spread = np.abs(img[outside].astype(np.int16) - colour).max(axis=1)
            if np.percentile(spread, 90) <= _FLAT_BACKGROUND_LEVELS:
                near = np.abs(img.astype(np.int16) - colour).max(axis=2)
                body &= near > _FLAT_BACKGROUND_LEVELS
    # Opened by the same disc: what is left between the matte's edge and the
    # background (a rim of blended pixels round the hair) is no body.
    return cv2.morphologyEx(body.astype(np.uint8), cv2.MORPH_OPEN, disc) > 0


class BodyOccluder:
    """The photo's body below the chin, hiding the hair that hangs behind it.

    The photo gives the body's outline (:func:`body_mask`), not its depth; the body is
    taken as the head frame's coronal plane (upright, facing the head's front) through
    the middle of the shoulders: the centre of the library's shoulder ellipsoid,
    :func:`~struct2hair.library.body_centre`, 9.5 cm behind the chin.  A hair point that
    projects onto the body is hidden when it lies behind that plane (its head-frame
    ``z`` is smaller): hair hanging down the back or behind the neck and the shoulders
    (the library's drapes behind the shoulders lie 5-12 cm behind it) is hidden, while
    hair falling in front of the shoulders over the chest (in front of the chest's
    surface, 11 cm in front of the plane) stays visible and must match the photo's
    region.  The plane is the body's, not the camera's: a camera looking down on the
    shoulders still sees the hair on their front half.

    Parameters
    ----------
    body : ndarray (H, W) of bool
        The body at full image size (:func:`body_mask`).
    head : Head
    camera : AffineCamera
    shape : (int, int)
        ``(height, width)`` of the raster.
    scale : float
        Raster pixels per image pixel.
    head_mask : ndarray of bool, shape ``shape``, optional
        The head's silhouette on the raster: left out of the body, since the head mesh
        (its neck included) hides what is behind it with its own depth.

    References
    ----------
    Hu et al. 2015 and Chai et al. 2016 compare a candidate's projection with the hair
    region where the hair is visible; the body's outline here follows Google (2021)'s
    person segmentation (:func:`~struct2hair.hair_region.person_mask`).
    """

    def __init__(self, body, head, camera, shape, scale: float = 1.0, head_mask=None):
        import cv2

        from .library import body_centre
        from .masks import as_mask

        self.shape = (int(shape[0]), int(shape[1]))
        if np.ndim(body) != 2:
            raise InputError(f"the body mask must be 2D, got shape {np.shape(body)}")
        full = as_mask(body, what="the body mask")
        size = getattr(camera, "image_size", None)
        if size is not None and tuple(size) != (full.shape[1], full.shape[0]):
            raise InputError(f"the camera is for a {size[0]}x{size[1]} image but the body "
                             f"mask is {full.shape[1]}x{full.shape[0]}")
        if full.shape == self.shape:
            small = full.copy()
        else:
            small = cv2.resize(full.astype(np.float32), self.shape[::-1],
                               interpolation=cv2.INTER_AREA) >= _BODY_COVER
        if head_mask is not None:
            small &= ~np.asarray(head_mask, bool)
        self.mask = small
        self.camera = camera
        self.scale = float(scale)
        #: Head-frame ``z`` (metres) of the body's plane.
        self.plane_z = float(body_centre(head)[2])
        lm = camera.project(head.landmarks) * self.scale
        #: The eye span (landmarks 36-45) on the raster, pixels.
        self.ocular = max(1e-6, float(np.linalg.norm(lm[36] - lm[45])))

    def hidden(self, uv_scaled: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Which points (raster coordinates, depths in metres) the body hides.

        A point beyond the frame counts as over the frame's nearest pixel: a body that
        reaches the frame's edge goes on beyond it (long hair hangs past the bottom)."""
        rows, cols = _raster_index(uv_scaled, self.shape)
        on = self.mask[rows, cols]
        out = np.zeros(len(depth), bool)
        if on.any():
            z = unproject_points(self.camera, uv_scaled[on] / self.scale, depth[on])[:, 2]
            out[on] = z < self.plane_z
        return out


def _segments_of(points: np.ndarray, offsets: np.ndarray | None):
    """Start and end indices of the segments of strands laid end to end."""
    n = len(points)
    start = np.arange(n - 1)
    if offsets is not None:
        last = np.zeros(n, bool)
        last[np.asarray(offsets[1:], np.int64) - 1] = True
        start = start[~last[:-1]]
    return start, start + 1


def hair_silhouette(strands, camera, shape, *, scale: float = 1.0, occluder=None,
                    radius_px: float | None = None, with_orientation: bool = False,
                    behind_body: bool = False):
    """The hair region a hairstyle covers in the image, seen through ``camera``.

    Strand segments are sampled densely (about every raster pixel), the samples the
    head hides are dropped (``occluder``), and the rest are splatted and closed by a
    disc of ``radius_px``, as :func:`struct2hair.eval_set.hair_region_mask` closes a
    strand render into the region a person would paint.

    Parameters
    ----------
    strands : Strands or ndarray (n_strands, n_points, 3)
        The hairstyle, head frame, metres.
    camera : AffineCamera
    shape : (int, int)
        ``(height, width)`` of the raster.
    scale : float
        Raster pixels per image pixel (``< 1`` for a fast low-resolution silhouette).
    occluder : HeadOccluder, optional
        Built for the same camera, shape and scale; without it nothing is hidden.
    radius_px : float, optional
        Closing radius in raster pixels (default 1.5 % of the raster's larger side).
    with_orientation : bool
        Also return the strand direction per pixel.
    behind_body : bool
        Also return where the samples the body hides (``occluder.hidden_by_body``, not
        the head) fall, closed alike: where the hairstyle goes on behind the body.

    Returns
    -------
    mask : ndarray of bool, shape ``shape``
    theta : ndarray of float, shape ``shape`` (only with ``with_orientation``)
        Undirected 2D direction in radians (NaN where no strand sample falls), the
        mean of the doubled angles of the samples in each pixel.
    behind : ndarray of bool, shape ``shape`` (only with ``behind_body``)
    """
    if isinstance(strands, Strands):
        pts = strands.points.astype(np.float64)
        offsets = strands.offsets
    else:
        arr = np.asarray(strands, np.float64)
        if arr.ndim != 3 or arr.shape[-1] != 3:
            raise InputError(f"strands must be a Strands or an (n, points, 3) array, got "
                             f"shape {arr.shape}")
        pts = arr.reshape(-1, 3)
        offsets = np.arange(0, arr.shape[0] + 1) * arr.shape[1]
    closed, theta, back = _silhouettes([(pts, offsets)], camera, shape, scale, occluder,
                                       radius_px, with_orientation, behind_body)[0]
    if not (with_orientation or behind_body):
        return closed
    return ((closed, theta) if with_orientation else (closed,)) \
        + ((back,) if behind_body else ())


#: Most strand points and raster pixels (hairstyles times the raster's pixels) that
#: :func:`_silhouettes` samples in one pass: 64 of the library's hairstyles (256 strands
#: of 24 points) at the ranking's sizes; fewer of larger hairstyles or on larger rasters.
#: The points bound the per-point arrays (projections, hidden tests), the pixels the
#: pass's masks and its flow sums (two float64 rasters per hairstyle).
_SILHOUETTE_BATCH_POINTS = 400_000
_SILHOUETTE_BATCH_PIXELS = 4_000_000


def _silhouettes(parts, camera, shape, scale, occluder, radius_px, with_orientation,
                 behind_body) -> list[tuple]:
    """:func:`hair_silhouette` of each ``(points (N, 3) float64, offsets or None)`` of
    ``parts``, as ``(mask, theta or None, behind or None)``: the same masks as one call
    per hairstyle, with the projection, the hidden test and the sampling done for many
    hairstyles at once (the ranking scores a few hundred small ones, where the calls'
    own overhead was most of the time)."""
    import cv2

    h, w = int(shape[0]), int(shape[1])
    r = radius_px if radius_px is not None else max(1.0, 0.015 * max(h, w))
    r = max(1, int(round(r)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    out: list[tuple | None] = [None] * len(parts)
    live = []
    for k, (pts, _) in enumerate(parts):
        if len(pts) < 2:
            out[k] = (np.zeros((h, w), bool),
                      np.full((h, w), np.nan) if with_orientation else None,
                      np.zeros((h, w), bool) if behind_body else None)
        else:
            live.append(k)
    batch, points = [], 0
    for pos, k in enumerate(live):
        batch.append(k)
        points += len(parts[k][0])
        if (pos + 1 == len(live) or points >= _SILHOUETTE_BATCH_POINTS
                or (len(batch) + 1) * h * w > _SILHOUETTE_BATCH_PIXELS):
            for j, sil in zip(batch, _silhouette_batch([parts[j] for j in batch], camera, h,
                                                       w, scale, occluder, kernel,
                                                       with_orientation, behind_body),
                              strict=True):
                out[j] = sil
            batch, points = [], 0
    return out


def _silhouette_batch(parts, camera, h, w, scale, occluder, kernel, with_orientation,
                      behind_body) -> list[tuple]:
    """:func:`_silhouettes` of a few dozen hairstyles of two points or more each."""
    import cv2

    sizes = np.array([len(p) for p, _ in parts])
    first = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    pts = np.concatenate([p for p, _ in parts]) if len(parts) > 1 else parts[0][0]
    uv, depth = project_points(camera, pts)
    uv *= scale
    if occluder is None:
        hidden, by_body = np.zeros(len(pts), bool), None
    else:
        by_head = occluder.hidden_by_head(uv, depth)
        body_hides = occluder.hidden_by_body(uv, depth)
        hidden = by_head | body_hides
        by_body = body_hides & ~by_head if behind_body else None
    # Segments of every hairstyle, laid end to end; each hairstyle's are contiguous.
    ends = [_segments_of(p, off) for p, off in parts]
    n_seg = np.array([len(a) for a, _ in ends])
    a = np.concatenate([e[0] + f for e, f in zip(ends, first, strict=True)])
    b = a + 1
    d = uv[b] - uv[a]
    seg = row_norms(d)
    seg_first = np.concatenate([[0], np.cumsum(n_seg)[:-1]])
    # Samples about every raster pixel: each hairstyle at the 95th percentile of its own
    # segments' lengths (up to 8 per segment), as one call for it would sample.
    if len(set(n_seg.tolist())) == 1 and n_seg[0] > 0:
        p95 = np.percentile(seg.reshape(len(parts), -1), 95, axis=1)
    else:
        p95 = np.array([np.percentile(seg[f:f + n], 95) if n else 0.0
                        for f, n in zip(seg_first, n_seg, strict=True)])
    if not np.isfinite(p95).all():
        raise InputError("strand points must be finite numbers")
    n_sub = np.clip(np.ceil(p95), 1, 8).astype(int)
    masks = np.zeros((len(parts), h, w), bool)
    backs = np.zeros((len(parts), h, w), bool) if by_body is not None else None
    thetas = np.full((len(parts), h, w), np.nan) if with_orientation else None
    uv32 = uv.astype(np.float32)
    if with_orientation:
        # Per segment, as the samples along it take it (doubled: an undirected angle).
        ang = 2.0 * np.arctan2(d[:, 1], d[:, 0])
        cos2, sin2 = np.cos(ang), np.sin(ang)
    else:
        cos2 = sin2 = np.zeros(0)
    near_body = by_body if by_body is not None else np.zeros(0, bool)
    for sub in np.unique(n_sub):
        group = np.flatnonzero(n_sub == sub)
        t = ((np.arange(sub) + 0.5) / sub).astype(np.float32)
        c = np.zeros(len(group) * h * w if with_orientation else 0)
        s = np.zeros_like(c)
        _raster_segment_samples(uv32, a, seg_first, n_seg, group, t, (1 - t), hidden,
                                near_body, cos2, sin2, masks,
                                backs if backs is not None else masks[:0], c, s)
        if with_orientation:
            th = np.full(len(group) * h * w, np.nan)
            hit = (c * c + s * s) > 1e-12
            th[hit] = (0.5 * np.arctan2(s[hit], c[hit])) % np.pi
            thetas[group] = th.reshape(len(group), h, w)
    out = []
    for k in range(len(parts)):
        closed = cv2.morphologyEx(masks[k].astype(np.uint8), cv2.MORPH_CLOSE, kernel) > 0
        back = None
        if behind_body:
            back = np.zeros((h, w), bool)
            if backs is not None and backs[k].any():
                back = cv2.morphologyEx(backs[k].astype(np.uint8), cv2.MORPH_CLOSE,
                                        kernel) > 0
        out.append((closed, None if thetas is None else thetas[k], back))
    return out


@numba.njit(cache=True)
def _raster_segment_samples(uv, a, seg_first, n_seg, group, t, one_minus_t, hidden,
                            near_body, cos2, sin2, masks, backs, c, s):  # pragma: no cover
    """Mark the raster pixels of ``len(t)`` samples along every segment ``(a, a + 1)``
    of the hairstyles ``group`` (:func:`_silhouette_batch`'s sampling).

    A sample at ``uv[a] (1 - t) + uv[a + 1] t`` (float32, as the arrays' own
    arithmetic) is hidden when the segment end it is nearer to is (the ``a + 1`` end
    at ``t = 0.5``); inside the raster, a visible sample sets ``masks[g]`` at its
    rounded pixel (half to even) and adds the segment's ``cos2``/``sin2`` to ``c``/``s``
    at that pixel of the ``gi``-th raster (``gi`` the hairstyle's position in ``group``,
    where ``masks`` and ``backs`` take the hairstyle ``g`` itself; summed in the
    samples' order, as ``np.bincount`` sums), when ``c`` is not empty; a sample whose
    nearer end ``near_body`` marks sets ``backs[g]``, when ``backs`` is not empty.
    No ``fastmath``: a fused multiply-add or a reordered sum would move samples by an
    ulp and the scores with them.
    """
    h, w = masks.shape[1], masks.shape[2]
    with_theta, with_back = c.shape[0] > 0, backs.shape[0] > 0
    for gi in range(group.shape[0]):
        g = group[gi]
        base = gi * h * w
        for si in range(seg_first[g], seg_first[g] + n_seg[g]):
            ia = a[si]
            ib = ia + 1
            for j in range(t.shape[0]):
                u = uv[ia, 0] * one_minus_t[j] + uv[ib, 0] * t[j]
                v = uv[ia, 1] * one_minus_t[j] + uv[ib, 1] * t[j]
                if not (u >= 0 and u <= w - 1 and v >= 0 and v <= h - 1):
                    continue
                near = ia if t[j] < 0.5 else ib
                iu = int(np.rint(u))
                iv = int(np.rint(v))
                if not hidden[near]:
                    masks[g, iv, iu] = True
                    if with_theta:
                        c[base + iv * w + iu] += cos2[si]
                        s[base + iv * w + iu] += sin2[si]
                if with_back and near_body[near]:
                    backs[g, iv, iu] = True


# ====================================================================== length class
def length_class(mask, landmarks_uv) -> int:
    """Where the hair region ends relative to the face: an index of :data:`LENGTH_CLASSES`.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
        Hair region.
    landmarks_uv : ndarray, shape (68, 2)
        The 68 facial landmarks in the same pixel frame (e.g. the head's landmarks
        projected through the fitted camera).

    Returns
    -------
    int
        0 above the middle of the ears (landmarks 1/15), 1 down to the ear lobes
        (landmarks 3/13), 2 to the jaw (landmarks 5/11), 3 to the chin (landmark 8) plus
        a quarter of the eye-to-chin height, 4 below that (shoulders and longer).

    Notes
    -----
    The lowest hair row is the lowest row at least 8 % as wide (and 2 pixels) as the
    widest hair row, so that a few stray pixels do not make a buzz cut "long"; image rows
    grow downwards.
    """
    m = np.asarray(mask, bool)
    lm = np.asarray(landmarks_uv, np.float64)
    if lm.shape != (68, 2):
        raise InputError(f"landmarks must be 68 points (68, 2), got {lm.shape}")
    if not m.any():
        return 0
    rows = m.sum(axis=1)
    enough = rows >= max(2.0, 0.08 * rows.max())
    lowest = float(np.flatnonzero(enough).max())
    eye = lm[36:48, 1].mean()
    chin = lm[8, 1]
    # Rows grow downwards: "ends above a level" is "lowest row < the level's row".
    thresholds = (lm[[1, 15], 1].mean(),    # the ears' middle
                  lm[[3, 13], 1].mean(),    # ear lobes / jaw corners
                  lm[[5, 11], 1].mean(),    # the jaw
                  chin + 0.25 * (chin - eye))
    return int(np.searchsorted(np.asarray(thresholds), lowest, side="right"))


# ====================================================================== ranking
@dataclass
class Candidate:
    """One ranked library hairstyle."""

    index: int
    family: str
    seed: int
    params: dict
    score: float
    boundary: float
    orientation_deg: float
    length_class: int
    #: Which side's long hair the variant sweeps behind the shoulders
    #: (:data:`TUCK_SIDES`, :func:`tuck_behind_shoulders`).
    tuck: str = "none"

    def to_dict(self) -> dict:
        return {"index": self.index, "family": self.family, "seed": self.seed,
                "score": round(self.score, 4), "boundary": round(self.boundary, 4),
                "orientation_deg": round(self.orientation_deg, 2),
                "length_class": LENGTH_CLASSES[self.length_class], "tuck": self.tuck}


#: Variants of a long hairstyle :func:`tuck_behind_shoulders` makes: as grown, the
#: hair of the person's right (head-frame ``x < 0``) or left side swept behind the
#: shoulders, or both sides'.
TUCK_SIDES = ("none", "right", "left", "both")
#: In front of the face the sweep starts at the chin and is whole this far below it
#: (metres on an average head), so the hair crosses the body's plane (and leaves the
#: photo's body's sight) half as far below the chin: on the tuning photos the shoulders'
#: outline meets the hair 0-5 cm below the chin, higher than the library's shoulder
#: ellipsoid (11 cm), and hair swept back only from the ellipsoid's top showed as a
#: stripe in front of the shoulders (HairNet 2).  Beside the face the sweep is longer
#: (:data:`_TUCK_ABOVE_CHIN_M`, :data:`_TUCK_LONGER_M`).
_TUCK_FULL_M = 0.06
#: Beside the face (farther from the middle than the jaw's half width plus 1.2 cm,
#: ``_Frame.face_half_width``) the sweep starts this far above the chin (metres on an
#: average head): there the hair hangs beside the jaw and the neck, where going back
#: changes neither the front view nor what the head hides.  With the 6 cm sweep alone,
#: hair hanging 5-11 cm in front of the plane went back 10-23 cm within 6 cm, a
#: near-horizontal shelf at shoulder height from the side (HairNet 1 and 2, HairStep
#: 5914).  In front of the face nothing moves above the chin: hair over the cheek cannot
#: go back into it.
_TUCK_ABOVE_CHIN_M = 0.04
#: Beside the face the sweep also ends this much lower than :data:`_TUCK_FULL_M` (metres
#: on an average head): with :data:`_TUCK_ABOVE_CHIN_M` it spans 14 cm and crosses the
#: plane 3 cm below the chin as before; its steepest segment on the library's long
#: families goes back 2.5-2.9 times its drop (5.0-6.3 with the 6 cm sweep).  Tried on
#: the tuning photos (above, longer): (0.02, 0.02) and (0.03, 0.03) steeper (up to 3.9
#: and 3.3); (0.02, 0.04) 3.3, a small step left at shoulder height on HairNet 2, IoU past
#: the body HairStep 5914 0.883 against 0.872 here, HairNet 2 0.798 against 0.800;
#: ending lower crosses the plane lower and leaves hair over the photo's body in sight
#: ((0.02, 0.06): HairNet 2 0.795, HairStep 5914 0.875).
_TUCK_LONGER_M = 0.04
#: Width (metres on an average head), inwards from ``_Frame.face_half_width``, over which
#: the sweep's ends move from in front of the face to beside it.
_TUCK_SIDE_BLEND_M = 0.02
#: Swept back, hair lies at most this far (metres on an average head) behind the
#: hairstyle's own back at that height (:func:`_rear_profile`): hair
#: hanging far in front of the chest, mirrored, fell 3-4 cm behind the curtain down the
#: back and stuck out from it at shoulder height (HairNet 2 and HairStep 5914 side views);
#: below the ellipsoid's top the shoulders push it out again where they are deeper.
_TUCK_BEHIND_BACK_M = 0.01
#: Moved points are kept this far outside the library's shoulder ellipsoid (metres on an
#: average head; the library's own margin, ``_push_out_of_body``), as the library keeps
#: its own hair: the blend of the hair as grown and its mirror image, and the bound
#: behind the back, are no drape over it.
_TUCK_BODY_MARGIN_M = 0.004


def tuck_behind_shoulders(strands, head, side: str = "both"):
    """The hairstyle with its long hair falling behind the shoulders instead of in front.

    The library grows long hair straight down from the sides of the head; it meets the
    shoulder ellipsoid in front of its ridge and slides down the chest
    (:mod:`struct2hair.library`), while on many photos the hair goes behind the
    shoulders and hangs down the back.  Here the points of the strands that hang on
    ``side`` (:func:`_hanging_side_x`: where the sweep reaches them, not where they are
    rooted, since a parting combs hair over to the other side) that hang in front of
    the body's middle plane (the coronal plane through
    :func:`~struct2hair.library.body_centre`) are mirrored behind it, by a smooth ramp
    from nothing at the chin to all of it :data:`_TUCK_FULL_M` below the chin (beside
    the face from :data:`_TUCK_ABOVE_CHIN_M` higher to :data:`_TUCK_LONGER_M` lower: a
    smoother way back, no shelf at shoulder height from the side), and at most
    :data:`_TUCK_BEHIND_BACK_M` behind the hairstyle's own hair down the back.  The
    ellipsoid is symmetric about that plane, so hair lying on the chest comes to lie on
    the back; the moved points are kept out of the head and the ellipsoid.

    Parameters
    ----------
    strands : Strands or ndarray (n_strands, n_points, 3)
        Head frame, metres, root first.
    head : Head
    side : str
        One of :data:`TUCK_SIDES` ("none" returns the strands unchanged).

    Returns
    -------
    Strands or ndarray
        Of the input's type; the roots and every point above the ramp unchanged, no
        moved point closer than 1 mm to the head nor than :data:`_TUCK_BODY_MARGIN_M`
        to the shoulder ellipsoid.

    Raises
    ------
    InputError
        For an unknown ``side``.

    References
    ----------
    Hu et al. 2015 combine and deform retrieved hairstyles to fit the photo; this is one
    such deformation, in 3D, for the part of the hair the photo cannot see.
    """
    from .library import _Frame, _push_out_of_body

    if side not in TUCK_SIDES:
        raise InputError(f"side must be one of {TUCK_SIDES}, got {side!r}")
    is_strands = isinstance(strands, Strands)
    if side == "none":
        return strands
    if is_strands:
        pts = strands.points.astype(np.float64, copy=True)
        owner = np.repeat(np.arange(len(strands)), strands.counts)
        is_root = np.zeros(len(pts), bool)
        is_root[strands.offsets[:-1]] = True
    else:
        arr = np.asarray(strands, np.float64)
        if arr.ndim != 3 or arr.shape[-1] != 3:
            raise InputError(f"strands must be a Strands or an (n, points, 3) array, got "
                             f"shape {arr.shape}")
        pts, owner, is_root = _flat_strands(arr)
        pts = pts.copy()
    frame = _Frame(head)
    centre_x = float(frame.centre[0])
    plane_z = float(frame.body_centre[2])
    ramp = _tuck_ramp(pts, frame)
    hang_x = _hanging_side_x(pts, owner, is_root, ramp)[owner]
    mine = {"right": hang_x < centre_x, "left": hang_x >= centre_x,
            "both": np.ones(len(pts), bool)}[side]
    move = mine & ~is_root & (ramp > 0) & (pts[:, 2] > plane_z)
    if move.any():
        rear = _rear_profile(pts, plane_z, frame.scale)
        pts[move, 2] -= 2.0 * ramp[move] * (pts[move, 2] - plane_z)
        pts[move, 2] = np.maximum(pts[move, 2], rear[move] - _TUCK_BEHIND_BACK_M * frame.scale)
        pts[move] = _push_out_of_body(head.push_outside(pts[move], margin=0.001), frame,
                                      _TUCK_BODY_MARGIN_M * frame.scale)
        pts[move] = head.push_outside(pts[move], margin=0.001)
    if is_strands:
        return Strands(pts.astype(strands.points.dtype), strands.offsets.copy())
    return pts.reshape(arr.shape).astype(np.asarray(strands).dtype)


#: Height band (metres on an average head) over which :func:`_rear_profile` takes the
#: hairstyle's rearmost hair: the curtain down the back, not the crown's bulge above it.
_REAR_BAND_M = 0.02


def _rear_profile(pts: np.ndarray, plane_z: float, scale: float) -> np.ndarray:
    """The hairstyle's back at each point's height: the rearmost head-frame ``z``
    (metres) of its hair behind the body's plane (``plane_z``) near that height
    (:data:`_REAR_BAND_M`); below the lowest such hair, its back at the
    lowest height it reaches; ``-inf`` (no bound) where no hair behind the plane is as
    high or higher.  The height band is a 2 cm bin and its two neighbours, so 2-4 cm
    either side of a point's height."""
    band = _REAR_BAND_M * scale
    y = pts[:, 1]
    k = np.floor((float(y.max()) - y) / band).astype(np.int64)
    n = int(k.max()) + 1
    rear = np.full(n + 2, np.inf)
    back = pts[:, 2] < plane_z
    np.minimum.at(rear, k[back] + 1, pts[back, 2])
    # Each bin with its neighbours: the band either side of a point's height.
    rear = np.minimum(np.minimum(rear[:-2], rear[1:-1]), rear[2:])
    # Down from the lowest hair behind the plane, its depth there.
    filled = np.isfinite(rear)
    last = np.maximum.accumulate(np.where(filled, np.arange(n), -1))
    # Above the highest hair behind the plane (or with none) nothing bounds the sweep.
    rear = np.where(last >= 0, rear[np.maximum(last, 0)], -np.inf)
    return rear[k]


def _flat_strands(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An (n_strands, n_points, 3) array's points (N, 3), each point's strand (N,) and
    whether it is a root (N,), as :class:`Strands` stores them."""
    n, m = points.shape[:2]
    is_root = np.zeros((n, m), bool)
    is_root[:, 0] = True
    return points.reshape(-1, 3), np.repeat(np.arange(n), m), is_root.reshape(-1)


def _hanging_side_x(pts: np.ndarray, owner: np.ndarray, is_root: np.ndarray,
                    ramp: np.ndarray) -> np.ndarray:
    """Per strand, the head-frame ``x`` (metres) of the side its hair hangs on: the mean
    ``x`` of its points the sweep reaches (``ramp > 0``, :func:`_tuck_ramp`), or of its
    root where it reaches none.  Hair combed over from a side parting hangs on the
    other side from its roots: the photo shows it, and sweeps it, where it hangs."""
    n = int(owner.max()) + 1 if len(owner) else 0
    reached = (ramp > 0).astype(np.float64)
    total = np.bincount(owner, weights=reached, minlength=n)
    mean_x = np.bincount(owner, weights=reached * pts[:, 0], minlength=n) / np.maximum(total,
                                                                                   1.0)
    root_x = np.zeros(n)
    root_x[owner[is_root]] = pts[is_root, 0]
    return np.where(total > 0, mean_x, root_x)


def _tuck_ramp(pts: np.ndarray, frame) -> np.ndarray:
    """Share (0-1) of each point's way to its mirror image behind the body's plane
    (:func:`tuck_behind_shoulders`): a smoothstep in height from the sweep's start to
    its end, the chin and :data:`_TUCK_FULL_M` below it in front of the face,
    :data:`_TUCK_ABOVE_CHIN_M` higher and :data:`_TUCK_LONGER_M` lower beside it."""
    from .library import _smoothstep

    s = frame.scale
    chin = float(frame.chin[1])
    beside = _smoothstep(1.0 + (np.abs(pts[:, 0] - frame.centre[0]) - frame.face_half_width)
                         / (_TUCK_SIDE_BLEND_M * s))
    start = chin + _TUCK_ABOVE_CHIN_M * s * beside
    full = chin - (_TUCK_FULL_M + _TUCK_LONGER_M * beside) * s
    return _smoothstep((start - pts[:, 1]) / np.maximum(start - full, 1e-6))


def _tucks(points: np.ndarray, head) -> tuple[str, ...]:
    """The :data:`TUCK_SIDES` variants of one library hairstyle (n_strands, n_points, 3)
    that differ from it: none for a hairstyle with no hair in front of the body's plane
    below the chin."""
    from .library import _Frame

    frame = _Frame(head)
    start = float(frame.chin[1])
    low = (points[:, 1:, 1] < start) & (points[:, 1:, 2] > frame.body_centre[2])
    # The side a strand hangs on, as tuck_behind_shoulders sweeps it.
    flat, owner, is_root = _flat_strands(points)
    right = _hanging_side_x(flat, owner, is_root, _tuck_ramp(flat, frame)) < frame.centre[0]
    sides = [s for s, has in (("right", low[right].any()), ("left", low[~right].any()))
             if has]
    return ("none",) + (tuple(sides) + ("both",) if len(sides) == 2 else tuple(sides))


def _boundary(mask: np.ndarray) -> np.ndarray:
    import cv2

    m = mask.astype(np.uint8)
    return (m - cv2.erode(m, np.ones((3, 3), np.uint8))) > 0


def _distance_to(mask_boundary: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.distanceTransform((~mask_boundary).astype(np.uint8), cv2.DIST_L2, 3)


def flow_support(region, margin_px: float) -> np.ndarray:
    """The pixels of ``region`` whose orientation reading is the strands', not the outline's.

    Parameters
    ----------
    region : ndarray (H, W)
        The hair region (bool, or alpha in [0, 1], or uint8: nonzero is hair).
    margin_px : float
        Pixels within this distance of the region's outline are left out; the margin is
        capped at half the region's deepest distance inside, so that a thin band of hair
        keeps its middle.  0 keeps the whole region.

    Returns
    -------
    ndarray (H, W) of bool

    Examples
    --------
    >>> disk = np.hypot(*np.mgrid[-20:21, -20:21]) <= 15
    >>> int(disk.sum()), int(flow_support(disk, 8.0).sum()) < int(disk.sum())
    (709, True)
    """
    import cv2

    hair = np.asarray(region) > 0
    if not (np.isfinite(margin_px) and margin_px >= 0):
        raise InputError(f"margin_px must be finite and >= 0, got {margin_px}")
    if margin_px == 0 or not hair.any():
        return hair
    # cv2 measures to the nearest zero pixel; the frame's edge is not an outline (hair
    # running off the frame has no edge there to read).
    inside = cv2.distanceTransform(hair.astype(np.uint8), cv2.DIST_L2, 3)
    return hair & (inside > min(float(margin_px), 0.5 * float(inside.max())))


def _downsampled_orientation(theta, confidence, region, shape, margin_px: float = 0.0):
    """The photo's orientation map at the raster size (doubled-angle averaging), read
    on :func:`flow_support` of ``region`` with ``margin_px``."""
    import cv2

    th = np.asarray(theta, np.float64)
    conf = np.ones_like(th) if confidence is None else np.asarray(confidence, np.float64)
    ok = np.isfinite(th) & flow_support(region, margin_px) & np.isfinite(conf)
    wgt = np.where(ok, np.clip(conf, 0, None) + 1e-6, 0.0)
    c = cv2.resize(np.where(ok, np.cos(2 * th), 0) * wgt, shape[::-1], interpolation=cv2.INTER_AREA)
    s = cv2.resize(np.where(ok, np.sin(2 * th), 0) * wgt, shape[::-1], interpolation=cv2.INTER_AREA)
    out = np.full(shape, np.nan)
    hit = (c * c + s * s) > 1e-12
    out[hit] = (0.5 * np.arctan2(s[hit], c[hit])) % np.pi
    return out


def curled_probability(incoherence: float,
                       ramp: tuple[float, float] = CURL_INCOHERENCE) -> float:
    """Probability that hair of this orientation incoherence is curled.

    Parameters
    ----------
    incoherence : float
        :func:`photo_curliness`'s measure; NaN (nothing measured) gives 0.
    ramp : (float, float)
        The incoherence at probability 0 and at 1, linear between
        (:data:`CURL_INCOHERENCE` below the nose, :data:`CURL_WHOLE_INCOHERENCE` over the
        whole region).

    Returns
    -------
    float
        0 to 1.
    """
    lo, hi = (float(x) for x in ramp)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise InputError(f"the curl ramp must be two finite numbers, the first smaller, "
                         f"got {ramp}")
    if not np.isfinite(incoherence):
        return 0.0
    return float(np.clip((incoherence - lo) / (hi - lo), 0.0, 1.0))


def photo_curliness(theta, region, landmarks_uv, confidence=None, *,
                    below_nose: bool = True) -> float:
    """Incoherence of the photo's hair orientation below the nose (by default), 0
    (straight) to 1.

    One minus the mean resultant length of the doubled orientation angle in a Gaussian
    window of :data:`CURL_WINDOW_OCULAR` eye spans, averaged over the hair pixels below
    the nose tip (iBUG landmark 30; with ``below_nose=False`` all of them) whose window
    lies mostly inside the hair.  Straight or wavy hair keeps one direction over a
    window of that size, curls turn through every direction within it.  By default the
    hair above the nose is left out: a crop's, a buzz cut's and a parting's flow changes
    direction there whatever the texture (read over the whole region, short hair needs
    the higher :data:`CURL_WHOLE_INCOHERENCE`).  With a confidence, each pixel's angle
    counts by its confidence, in the window and in the average over pixels, so that weak
    responses (noise, flyaways, the shading between strands) do not pass for curls.
    :data:`CURL_INCOHERENCE` was set on the unrefined orientation map
    (``orientation_map(..., refine_passes=0)``) at :data:`CURL_WAVELENGTH` with its
    confidence; the refined map reads curls as far more coherent, a finer one straight
    hair as less.

    Parameters
    ----------
    theta : ndarray (H, W)
        The photo's orientation map, radians, undirected; NaN where unknown.
    region : ndarray (H, W)
        The hair region (bool, 0/1, 0/255 or alpha).
    landmarks_uv : ndarray (68, 2)
        iBUG face landmarks in pixels (the camera's projection of the head's).
    confidence : ndarray (H, W), optional
        The map's confidence (any positive scale; NaN and negatives count as 0);
        default: every pixel alike.
    below_nose : bool, optional
        Only the hair below the nose (default); ``False``: the whole region, for short
        hair (read with :data:`CURL_WHOLE_INCOHERENCE`).

    Returns
    -------
    float
        The incoherence, or NaN where less hair than :data:`CURL_MIN_AREA_OCULAR2` eye
        spans squared lies below the nose (or in the region), or where the confidence
        there is all zero.

    References
    ----------
    Mardia and Jupp, *Directional Statistics* (2000), §2.3.1: the mean resultant length
    of axial data from the doubled angles.

    Examples
    --------
    >>> import numpy as np
    >>> lm = np.zeros((68, 2)); lm[36], lm[45], lm[30] = (20, 20), (80, 20), (50, 40)
    >>> region = np.ones((200, 100), bool)
    >>> round(photo_curliness(np.full((200, 100), 0.3), region, lm), 3)
    0.0
    """
    import cv2

    from .landmarks import check_landmarks_uv
    from .masks import as_mask

    th = np.asarray(theta, np.float64)
    if th.ndim != 2:
        raise InputError(f"theta must be an (H, W) orientation map, got shape {th.shape}")
    hair = as_mask(region, th.shape, what="the hair region")
    lm, ocular = check_landmarks_uv(landmarks_uv)
    ok = hair & np.isfinite(th)
    if confidence is None:
        conf = ok.astype(np.float64)
    else:
        conf = np.asarray(confidence, np.float64)
        if conf.shape != th.shape:
            raise InputError(f"confidence must have theta's shape {th.shape}, got "
                             f"{conf.shape}")
        conf = np.where(ok & np.isfinite(conf), np.maximum(conf, 0.0), 0.0)
    sigma = CURL_WINDOW_OCULAR * ocular

    def blur(x):
        return cv2.GaussianBlur(x, (0, 0), sigma)

    total = blur(ok.astype(np.float64))
    weight = blur(conf)
    cos = blur(np.where(ok, np.cos(2 * th), 0.0) * conf)
    sin = blur(np.where(ok, np.sin(2 * th), 0.0) * conf)
    # Pixels whose window lies mostly in the hair: the outline's half-empty windows
    # would count the region's edge as incoherence.
    inner = ok & (total > 0.8)
    if below_nose:
        inner[:max(0, int(np.ceil(lm[30, 1])))] = False
    if inner.sum() < CURL_MIN_AREA_OCULAR2 * ocular ** 2 or weight[inner].sum() <= 1e-12:
        return float("nan")
    # The confidence-weighted mean of the windows' resultant lengths: each window's
    # resultant |Σ c e^{2iθ}| / Σ c counts by its Σ c.
    resultant = np.hypot(cos[inner], sin[inner]).sum() / weight[inner].sum()
    return float(1.0 - resultant)


def is_curled(params: dict) -> bool:
    """Whether a library hairstyle's parameters grow curls (a curl radius), not straight
    or waved strands (:mod:`struct2hair.library`)."""
    return float(params.get("curl_radius", 0.0) or 0.0) > 0.0


def _check_region(region, camera) -> np.ndarray:
    from .masks import as_mask

    m = np.asarray(region)
    if m.ndim != 2:
        raise InputError(f"the hair region must be a 2D mask, got shape {m.shape}")
    # The one mask convention (a 0/1 uint8 mask is hair, not empty).
    m = as_mask(m, what="the hair region")
    if not m.any():
        from .errors import NoHairError

        raise NoHairError("the hair region is empty: there is no hair to match",
                          code="no_hair")
    size = getattr(camera, "image_size", None)
    if size is not None and tuple(size) != (m.shape[1], m.shape[0]):
        raise InputError(f"the camera is for a {size[0]}x{size[1]} image but the hair region "
                         f"is {m.shape[1]}x{m.shape[0]}")
    return m


def rank_hairstyles(library: RetrievalLibrary, head, camera, region, *, theta=None,
                    confidence=None, orientation_weight: float = ORIENTATION_WEIGHT,
                    work_side: int = _WORK_SIDE, length_tolerance: int = 1,
                    n_fine: int = 40, hidden_weight: float = 0.0,
                    hidden_layer_m: float = 0.0, unseen=None,
                    curl_weight: float = CURL_WEIGHT, body=None,
                    curl_probability: float | None = None,
                    flow_margin_px: float = 0.0) -> list[Candidate]:
    """Rank the library hairstyles by how well their projection matches the portrait.

    Parameters
    ----------
    library : RetrievalLibrary
        Built on ``head``.
    head : Head
    camera : AffineCamera
        The portrait's (fitted) camera.
    region : ndarray (H, W)
        The portrait's hair region (bool, or alpha in [0, 1], or uint8).
    theta, confidence : ndarray (H, W), optional
        The photo's orientation map (radians, undirected) and its confidence; without
        them only the silhouette counts.
    orientation_weight : float
        Weight of the mean orientation difference (in units of 90°) against the
        boundary distance (in eye spans).
    work_side : int
        Longer side of the raster the silhouettes are compared on, pixels.
    length_tolerance : int
        Candidates whose length class differs from the portrait's by more are left out
        (all are kept when none is within it).
    n_fine : int
        Candidates scored again at ``work_side`` with the flow term after a first pass
        on every one at half the size without it.
    hidden_weight : float
        Weight of a prior against hair the photo cannot confirm: the mean length per
        strand (in units of 10 cm) of the candidate's segments the head hides.  A front
        view cannot tell a buzz cut from a bun or a ponytail hidden behind the head;
        with this term the near-ties go to the shorter hairstyle.  With it on, the share
        of the visible crown the photo shows under hair that a candidate leaves bare is
        charged too (a whole bare crown as much as 10 cm of hidden hair), so that a
        shorter hidden back does not buy a receded hairline.  0 (default) is off.
    hidden_layer_m : float
        Hidden hair within this distance of the head surface (metres) is left out of
        the prior: the photo shows the hair standing this far off the skull at its
        outline (:func:`~struct2hair.scalp.assess_scalp`'s ``extent_m``), so a cut as
        thick behind the head as at its outline needs no more evidence, while a knot,
        a tail or long hair hanging behind the head lies beyond it.  0 (default):
        every hidden segment counts.
    unseen : ndarray (H, W), optional
        Pixels where something in front (a hat) hides whatever is behind it: the photo
        says neither hair nor background there, so outlines inside it (the candidate's)
        or along it (the region's, where the hair goes under the hat) are not compared.
    curl_weight : float
        Weight of the curl prior (:data:`CURL_WEIGHT`): with an orientation map (or a
        given ``curl_probability``), the probability that the photo's hair is curled
        (:func:`photo_curliness`, :func:`curled_probability`) is charged
        to every candidate that grows no curls (:func:`is_curled`), in both passes.  0 is
        off.
    curl_probability : float, optional
        The probability of curls, 0 to 1, when decided already
        (:func:`~struct2hair.fitted.fit_hairstyle` measures it on the unrefined
        orientation map that :data:`CURL_INCOHERENCE` was set on, and reads short hair
        over the whole region).  Default: :func:`curled_probability` of
        :func:`photo_curliness` measured here on ``theta`` and ``confidence``.
    body : ndarray (H, W) of bool, optional
        The photo's body below the chin (:func:`body_mask`): a candidate's hair behind
        it (:class:`BodyOccluder`: down the back, behind the neck and the shoulders)
        leaves the candidate's silhouette, so it is neither spill nor a miss, while its
        hair in front of the chest still has to match the region.  Only where the
        photo's hair goes behind the body somewhere (:func:`body_behind_hair`); otherwise,
        and by default, the head alone hides hair.
    flow_margin_px : float
        The photo's flow is compared only more than this many pixels (of the portrait)
        inside the region, and at most half the region's deepest distance inside it
        (:func:`flow_support`): where strands meet the outline at an angle (hair drawn
        back to a tie or a knot) an orientation filter within about two wavelengths of
        the outline reads the edge between hair and background, not the strands.  0
        (default): the whole region.

    Returns
    -------
    list of Candidate
        Best (lowest score) first; only the candidates that passed the length filter;
        the ``n_fine`` refined ones first (the best variant of each of ``n_fine``
        library hairstyles), then the rest in their coarse order.

    Raises
    ------
    NoHairError
        If the region is empty.
    InputError
        If the region does not fit the camera's image size, or the library was built on
        another head.
    """
    if library.meta.get("head") not in (None, _head_digest(head)):
        raise InputError("the retrieval library was built on another head; build one for "
                         "this head with build_retrieval_library(head)")
    if not (np.isfinite(hidden_weight) and hidden_weight >= 0
            and np.isfinite(hidden_layer_m) and hidden_layer_m >= 0):
        raise InputError(f"hidden_weight and hidden_layer_m must be finite and >= 0, got "
                         f"{hidden_weight} and {hidden_layer_m}")
    for name, value in (("orientation_weight", orientation_weight),
                        ("curl_weight", curl_weight), ("flow_margin_px", flow_margin_px)):
        if not (np.isfinite(value) and value >= 0):
            raise InputError(f"{name} must be finite and >= 0, got {value}")
    prior = (float(hidden_weight), float(hidden_layer_m))
    target = _check_region(region, camera)
    unseen = _check_unseen(unseen, target)
    photo = (theta, confidence)
    curl = None
    if curl_probability is not None:
        if not (np.isfinite(curl_probability) and 0.0 <= curl_probability <= 1.0):
            raise InputError(f"curl_probability must be between 0 and 1, got "
                             f"{curl_probability}")
        if curl_weight > 0:
            curl = (float(curl_probability), float(curl_weight))
    elif curl_weight > 0 and theta is not None:
        curliness = photo_curliness(theta, target, camera.project(head.landmarks),
                                    confidence)
        curl = (curled_probability(curliness), float(curl_weight))
    # Coarse to fine: every hairstyle's silhouette at a quarter of the work size, then
    # silhouette and flow at the work size for the best few dozen.
    body = body_behind_hair(target, body, head, camera, work_side)
    items = [(i, "none") for i in range(len(library))]
    if body is not None:
        # Where the photo's hair goes behind the body, long hair may fall behind the
        # shoulders as well as in front: each long hairstyle is ranked in its
        # swept-back variants too.
        items += [(i, t) for i in range(len(library))
                  for t in _tucks(library.points[i], head)[1:]]
    coarse = _score(library, items, head, camera, target, (None, None),
                    max(32, work_side // 2), orientation_weight, prior, unseen, curl, body)
    target_class = coarse.pop("target_class")
    classes = {(c.index, c.tuck): c.length_class for c in coarse["candidates"]}
    near = [c for c in coarse["candidates"]
            if abs(c.length_class - target_class) <= length_tolerance]
    chosen = sorted(near or coarse["candidates"], key=_rank_key)
    # The fine pass's slots go to different hairstyles: a hairstyle's swept-back
    # variants rank close together, so only its best one is refined.
    fine_ids, seen = [], set()
    for c in chosen:
        if len(fine_ids) >= max(1, int(n_fine)):
            break
        if c.index not in seen:
            seen.add(c.index)
            fine_ids.append((c.index, c.tuck))
    fine = _score(library, fine_ids, head, camera, target, photo, work_side,
                  orientation_weight, prior, unseen, curl, body,
                  float(flow_margin_px))["candidates"]
    for c in fine:  # the length class of the coarse pass decided the filter
        c.length_class = classes[(c.index, c.tuck)]
    refined = set(fine_ids)
    rest = [c for c in chosen if (c.index, c.tuck) not in refined]
    worst = max((c.score for c in fine), default=0.0)
    for c in rest:  # keep the order: unrefined ones rank after every refined one
        c.score = worst + c.score
    return sorted(fine, key=_rank_key) + rest


def _work_raster(target: np.ndarray, work_side: int):
    """The region on the ranking's raster: ``(small mask, shape, scale)``."""
    import cv2

    h, w = target.shape
    scale = float(work_side) / max(h, w)
    shape = (max(8, int(round(h * scale))), max(8, int(round(w * scale))))
    small = cv2.resize(target.astype(np.float32), shape[::-1], interpolation=cv2.INTER_AREA) > 0.5
    if not small.any():
        small = cv2.resize(target.astype(np.uint8), shape[::-1],
                           interpolation=cv2.INTER_NEAREST) > 0
    return small, shape, scale


def body_behind_hair(region, body, head, camera, work_side: int = _WORK_SIDE):
    """The photo's body as an occluder of hair, where the photo's hair goes behind it.

    Where the hair region meets the body nowhere (a bob above visible shoulders), the
    photo would show a reconstruction's hair over the body, so the head alone hides
    hair and hair hanging down the back is spill, as without a body; the ranking, the
    deformation and the clip all take that one decision from here.

    Parameters
    ----------
    region : ndarray (H, W)
        The hair region (bool, 0/1, 0/255 or alpha).
    body : ndarray (H, W) of bool or None
        The photo's body below the chin (:func:`body_mask`).
    head : Head
    camera : AffineCamera
    work_side : int
        Side of the raster the border is read on (pixels; the fine ranking pass's: on a
        quarter of it a bob's ends over the shoulders lie within a pixel or two of the
        shoulder line and the neck).

    Returns
    -------
    ndarray (H, W) of bool or None
        ``body`` without the region, or None where it is empty or the region's outline
        runs along it nowhere (:func:`_body_border`).

    Raises
    ------
    ImageError
        If ``body`` and ``region`` differ in size.
    """
    from .masks import as_mask

    target = as_mask(region, what="the hair region")
    body = _check_body(body, target)
    if body is None:
        return None
    small, shape, scale = _work_raster(target, work_side)
    occluder = HeadOccluder(head, camera, shape, scale, body=body)
    return body if _body_border(small, _boundary(small), occluder) is not None else None


def _rank_key(c: Candidate):
    """Best score first; a tie goes to the lower library index, then to the hairstyle as
    grown before its swept-back variants."""
    return (c.score, c.index, TUCK_SIDES.index(c.tuck))


def _hidden_length(points: np.ndarray, camera, occluder, head=None,
                   layer_m: float = 0.0) -> float:
    """Mean length per strand (metres) of the segments the head hides.

    With ``layer_m > 0`` (and ``head``), only the hidden segments both of whose ends lie
    farther than ``layer_m`` from the head surface count.
    """
    n_str, n_pts, _ = points.shape
    flat = points.reshape(-1, 3).astype(np.float64)
    uv, depth = project_points(camera, flat)
    # The head's, not the body's: hair behind the body is hair the photo shows going
    # behind it (the continuation term asks for it), not hair it cannot confirm.
    hidden = occluder.hidden_by_head(uv * occluder.scale, depth)
    if layer_m > 0:
        hidden &= head.signed_distance(flat) > layer_m
    hidden = hidden.reshape(n_str, n_pts)
    seg = row_norms(np.diff(points.astype(np.float64), axis=1))
    return float((seg * (hidden[:, 1:] & hidden[:, :-1])).sum() / max(n_str, 1))


def _check_body(body, target: np.ndarray) -> np.ndarray | None:
    """``body`` as a bool mask of the region's size, without the region; None if empty."""
    if body is None:
        return None
    from .masks import as_mask

    mask = as_mask(body, target.shape, what="the body mask") & ~target
    return mask if mask.any() else None


def _check_unseen(unseen, target: np.ndarray) -> np.ndarray | None:
    """``unseen`` as a bool mask of the region's size, without the region; None if empty."""
    if unseen is None:
        return None
    from .masks import as_mask

    mask = as_mask(unseen, target.shape, what="the unseen mask") & ~target
    return mask if mask.any() else None


def unseen_band(unseen: np.ndarray | None, shape, radius: int) -> np.ndarray | None:
    """``unseen`` resized to ``shape`` (rows, cols) and dilated by ``radius`` pixels.

    The outlines compared against a hair region skip this band: along a hat's edge the
    region's outline is where the hair goes under the hat, not where it ends.
    """
    import cv2

    if unseen is None:
        return None
    small = cv2.resize(unseen.astype(np.uint8), (int(shape[1]), int(shape[0])),
                       interpolation=cv2.INTER_NEAREST) > 0
    if radius > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2)
        small = cv2.dilate(small.astype(np.uint8), kernel) > 0
    return small


def _facing_root_uv(head, camera) -> np.ndarray:
    """Image positions (N, 2), full-size pixels, of the scalp roots that face the camera
    (the scalp pre-step's rule, :func:`struct2hair.scalp.assess_scalp`)."""
    from .scalp import _projected, _visible

    facing = _visible(camera, np.asarray(head.root_normals, np.float64))
    return _projected(camera, np.asarray(head.roots, np.float64)[facing])


def _raster_index(uv: np.ndarray, shape) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, cols)`` of positions ``uv`` (N, 2) on a raster of ``shape``, clipped to it."""
    cols = np.clip(np.round(uv[:, 0]).astype(np.int64), 0, shape[1] - 1)
    rows = np.clip(np.round(uv[:, 1]).astype(np.int64), 0, shape[0] - 1)
    return rows, cols


def _scalp_under(unseen: np.ndarray, head, camera, scale: float, shape):
    """Work-scale pixels ``(rows, cols)`` of the camera-facing scalp roots under ``unseen``
    (None when there are none)."""
    uv = _facing_root_uv(head, camera)
    h, w = unseen.shape
    iu, iv = np.round(uv[:, 0]).astype(np.int64), np.round(uv[:, 1]).astype(np.int64)
    inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
    uv = uv[inside][unseen[iv[inside], iu[inside]]]
    return _raster_index(uv * scale, shape) if len(uv) else None


def _visible_crown_pixels(head, camera, shape, scale):
    """``(rows, cols)`` on the raster of the scalp roots facing the camera above the
    forehead (the upper half of them in the image, as the scalp pre-step counts)."""
    uv = _facing_root_uv(head, camera) * scale
    return _raster_index(uv[uv[:, 1] <= np.median(uv[:, 1])], shape)


def _score(library, items, head, camera, target, photo, work_side, orientation_weight,
           prior=(0.0, 0.0), unseen=None, curl=None, body=None, flow_margin_px=0.0):
    """Score ``items``, ``(library index, tuck side)`` pairs (:data:`TUCK_SIDES`);
    ``prior`` is ``(hidden_weight, hidden_layer_m)``; ``unseen``, ``body`` and
    ``flow_margin_px`` as in :func:`rank_hairstyles`; ``curl`` is ``(probability the
    photo's hair is curled, weight)`` or None."""
    import cv2

    small, shape, scale = _work_raster(target, work_side)
    occluder = HeadOccluder(head, camera, shape, scale, body=body)
    lm = camera.project(head.landmarks) * scale
    ocular = max(1e-6, float(np.linalg.norm(lm[36] - lm[45])))
    skip = unseen_band(unseen, shape, 2)
    under_hat = None if unseen is None else _scalp_under(unseen, head, camera, scale, shape)
    target_edge = _boundary(small)
    if skip is not None:
        target_edge &= ~skip
    if not target_edge.any():
        raise NoHairError(f"the hair region has no outline at the {shape[1]}x{shape[0]} px "
                          "retrieval scale (too small to rank hairstyles against)")
    target_dist = _distance_to(target_edge)
    # Where the region's outline runs along the body, the hair goes behind the body:
    # there a candidate matches when its hair goes on behind the body, not when it ends.
    border = _body_border(small, target_edge, occluder)
    border_dist = (np.float32(np.inf) if border is None else _distance_to(border))
    theta, confidence = photo
    photo_theta = (None if theta is None else
                   _downsampled_orientation(theta, confidence, target, shape,
                                            flow_margin_px))
    crown = _visible_crown_pixels(head, camera, shape, scale) if prior[0] > 0 else None
    if crown is not None and not crown[0].size:
        crown = None  # no scalp root faces the camera: nothing to compare
    photo_crown = float(small[crown].mean()) if crown is not None else 0.0
    out = []
    item_points = [tuck_behind_shoulders(library.points[i], head, tuck) for i, tuck in items]
    silhouettes = _silhouettes(
        [(np.asarray(p, np.float64).reshape(-1, 3), np.arange(0, len(p) + 1) * np.shape(p)[1])
         for p in item_points], camera, shape, scale, occluder, None,
        photo_theta is not None, body is not None)
    for (i, tuck), points, (mask, th, behind) in zip(items, item_points, silhouettes,
                                                     strict=True):
        edge = _boundary(mask)
        if skip is not None:
            edge &= ~skip
        if not edge.any():
            bd = float(np.hypot(*shape))
        else:
            back = _distance_to(edge)
            if border is not None:
                back = np.where(border, _shortfall_behind(points, camera, occluder,
                                                          ocular), back)
            ahead = target_dist
            if body is not None:
                # Where the candidate's hair goes on behind the body, the photo's must
                # too: its outline there is matched with the region's outline where
                # the hair goes behind the body (capped as the shortfall is), not with
                # hair that ends over the clothes.
                goes_on = edge & (cv2.dilate(behind.astype(np.uint8),
                                             np.ones((3, 3), np.uint8)) > 0)
                if goes_on.any():
                    ahead = np.where(goes_on, np.minimum(border_dist, CONTINUE_OCULAR
                                                         * ocular), target_dist)
            bd = 0.5 * (float(ahead[edge].mean()) + float(back[target_edge].mean()))
        ang = 45.0  # no flow to compare: a neutral middle value
        if th is not None:
            both = np.isfinite(th) & np.isfinite(photo_theta) & small
            if both.any():
                d = np.abs(th[both] - photo_theta[both]) % np.pi
                ang = float(np.degrees(np.minimum(d, np.pi - d)).mean())
        e = library.entries[i]
        hidden = 0.0
        if prior[0] > 0:
            # A shorter hidden back must not buy a receded hairline: the share of the
            # visible crown the photo shows under hair that the candidate leaves bare
            # costs as much as that share of 10 cm of unseen hair.
            bare = (max(0.0, photo_crown - float(mask[crown].mean()))
                    if crown is not None else 0.0)
            hidden = prior[0] * (_hidden_length(points, camera, occluder, head,
                                                prior[1]) / 0.1 + bare)
        if under_hat is not None:
            hidden += UNSEEN_HAIR_WEIGHT * float(1.0 - mask[under_hat].mean())
        if curl is not None:
            curled, weight = curl
            hidden += 0.0 if is_curled(e["params"]) else weight * curled
        out.append(Candidate(int(i), e["family"], int(e["seed"]), dict(e["params"]),
                             bd / ocular + orientation_weight * ang / 90.0 + hidden,
                             bd / ocular, ang, length_class(mask, lm), tuck))
    return {"candidates": out, "target_class": length_class(small, lm)}


#: The region's outline runs along the body where it lies within this many raster
#: pixels of a body pixel (the two masks' outlines are drawn independently: the
#: segmentation's and the matte's edges leave a pixel or two between them).
_BODY_BORDER_PX = 2
#: Hair goes behind the body only along a stretch of the body's top at least this many
#: eye spans wide: the chin-length `side_part` of the tests rests on slivers 1-2 px wide
#: (0.05-0.1 eye spans) of the drawn neck beside the head mesh's; HairNet 2's long hair
#: meets its shoulders over 1.5 eye spans.  (Its shoulders rise to the chin's row, where
#: the body mask is cut: the cut cannot tell a neck from a shoulder.)
_BORDER_MIN_OCULAR = 0.25


def _body_border(region: np.ndarray, target_edge: np.ndarray,
                 occluder: HeadOccluder) -> np.ndarray | None:
    """The pixels of the region's outline where the hair goes behind the body (None
    without any).

    Hair that falls behind the shoulders ends, in the photo, on the body's upper edge:
    its outline lies just above a body pixel of its column (within
    :data:`_BODY_BORDER_PX`), no lower than the shoulder line beside it (that much
    again), along a stretch of it (:data:`_BORDER_MIN_OCULAR`).  The shoulder line in a
    column is the lower of the body's tops in the nearest columns either side where the
    body's top meets the background (the shoulder against the background, not hair or
    the head).  Hair that ends over the clothes (in
    front of the chest) ends below that line, and hair beside the neck meets the body
    sideways, not from above: neither counts.

    Parameters
    ----------
    region : ndarray of bool
        The hair region on the occluder's raster.
    target_edge : ndarray of bool
        Its outline (the pixels compared).
    occluder : HeadOccluder
        With the body (:class:`BodyOccluder`) on the same raster.
    """
    if occluder.body is None or not occluder.body.mask.any():
        return None
    body = occluder.body.mask
    h, w = body.shape
    k = _BODY_BORDER_PX + 1
    has = body.any(axis=0)
    top = np.where(has, body.argmax(axis=0), h)
    cols = np.flatnonzero(has & (top >= k))
    # Background above the body's top: neither hair nor head for k pixels.
    clear = np.ones(len(cols), bool)
    for d in range(1, k + 1):
        r = top[cols] - d
        clear &= ~region[r, cols] & ~occluder.mask[r, cols]
    open_cols = cols[clear]
    if not len(open_cols):
        return None
    idx = np.searchsorted(open_cols, np.arange(w))
    left = top[open_cols[np.clip(idx - 1, 0, len(open_cols) - 1)]]
    right = top[open_cols[np.clip(idx, 0, len(open_cols) - 1)]]
    line = np.where(idx == 0, right, np.where(idx == len(open_cols), left,
                                              np.maximum(left, right)))
    above = np.zeros_like(body)
    for d in range(1, _BODY_BORDER_PX + 1):
        above[:-d] |= body[d:]
    rows = np.arange(h)[:, None]
    border = target_edge & above & (rows <= line[None, :] + _BODY_BORDER_PX)
    if border.any():
        # Along a stretch of the shoulder, not on a sliver of the neck the segmentation
        # leaves between the head mesh's neck and a bob's ends.
        # Gaps of a tenth of an eye span (the outline of strands splatted at full size
        # rises off the shoulder between locks) do not break a stretch.
        import cv2
        from scipy.ndimage import find_objects, label

        gap = int(round(0.1 * occluder.body.ocular))
        joined = cv2.dilate(border.astype(np.uint8), np.ones((3, 2 * gap + 1), np.uint8)) > 0
        labels, _ = label(joined, structure=np.ones((3, 3), bool))
        labels = np.where(border, labels, 0)
        wide = _BORDER_MIN_OCULAR * occluder.body.ocular
        for k, sl in enumerate(find_objects(labels), start=1):
            if sl is not None and sl[1].stop - sl[1].start < wide:
                border[labels == k] = False
    return border if border.any() else None


#: Hair that goes behind the body where the region meets it hangs on behind it at least
#: this many eye spans (about 9 cm on an average head) below that point: over the top of
#: the shoulder and down behind it.  A candidate's shortfall from it (capped at it) is its
#: outline distance at those pixels of the region's outline.  Tuned on HairNet 2 by
#: ranking alone: with 0.25 and 0.5 eye spans the chin-length `side_part` hairstyles,
#: swept back a few centimetres, still won; with 1.0 `shoulder_length` wins, the long
#: families within 0.012 of it.
CONTINUE_OCULAR = 1.0
#: Columns either side (raster pixels) where the hair behind the body may hang.
_CONTINUE_COLUMNS = 2


def _shortfall_behind(points: np.ndarray, camera, occluder: HeadOccluder,
                      ocular: float) -> np.ndarray:
    """Per raster pixel, how far (pixels, downwards) the candidate's hair hidden by the
    body falls short of reaching :data:`CONTINUE_OCULAR` eye spans below it, in its
    column or :data:`_CONTINUE_COLUMNS` beside: at most that reach, where it has none
    (a hairstyle that ends at the body pays as much as one a reach too short)."""
    from scipy.ndimage import maximum_filter1d

    flat = np.asarray(points, np.float64).reshape(-1, 3)
    uv, depth = project_points(camera, flat)
    uv *= occluder.scale
    behind = occluder.hidden_by_body(uv, depth)
    h, w = occluder.shape
    lowest = np.full(w, -float(h))
    if behind.any():
        rows, cols = _raster_index(uv[behind], (h, w))
        np.maximum.at(lowest, cols, rows.astype(np.float64))
        lowest = maximum_filter1d(lowest, size=2 * _CONTINUE_COLUMNS + 1, mode="nearest")
    reach = CONTINUE_OCULAR * ocular
    # The photo cannot ask for hair below its frame.
    need = np.minimum(np.arange(h, dtype=np.float64) + reach, h - 1)[:, None]
    return np.clip(need - lowest[None, :], 0.0, reach).astype(np.float32)


def regenerate(candidate: Candidate, head, *, n_strands: int, n_points: int = 100) -> Strands:
    """Grow a ranked hairstyle again at ``n_strands`` strands of ``n_points`` points
    (its long hair swept behind the shoulders as ``candidate.tuck`` says).

    Raises
    ------
    Struct2HairError
        From :func:`~struct2hair.library.generate_hairstyle` (e.g. a family this version
        of the library no longer has).
    """
    from .library import generate_hairstyle

    try:
        strands, _ = generate_hairstyle(candidate.family, head, seed=candidate.seed,
                                        params=candidate.params, n_strands=int(n_strands),
                                        n_points=int(n_points))
    except Struct2HairError:
        raise
    return tuck_behind_shoulders(strands, head, candidate.tuck)
