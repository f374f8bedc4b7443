"""Deformation of a 3D hairstyle so that its projection fills a portrait's hair region.

A retrieved prior (:mod:`struct2hair.retrieval`) has about the right shape but not the
photo's exact silhouette.  As in Hu et al. (2015, §5) and AutoHair (Chai et al. 2016,
§6), the prior is warped in the image plane:

1. the prior's visible silhouette (:func:`~struct2hair.retrieval.hair_silhouette`, the
   head hiding what is behind it) and the hair region are compared along their
   boundaries: every sample of either boundary is paired with the nearest point of the
   other (:func:`boundary_correspondences`), and a few face landmarks are pinned;
2. a smooth 2D displacement field is fitted to the pairs (:func:`fit_warp`: Gaussian
   kernel regression by default, which cannot overshoot between the conflicting pairs
   that nearest-point matching makes; a thin-plate spline with
   :class:`scipy.interpolate.RBFInterpolator` as an option), evaluated on a coarse grid
   (:class:`ImageWarp`) so that a million strand points are warped by bilinear lookup;
3. every strand point moves by the field in the image plane with its depth kept
   (:meth:`~struct2hair.camera.AffineCamera.unproject`), weighted from 0 at the root to
   1 a few centimetres along the strand so that roots stay on the scalp; points pushed
   into the head are moved back out (:meth:`~struct2hair.head.Head.push_outside`).

The three steps repeat a few times with a narrower kernel (a non-rigid ICP), since the
nearest-point pairs are only right once the silhouettes are close.

References
----------
L. Hu, C. Ma, L. Luo, H. Li, *Single-view hair modeling using a hairstyle database*,
ACM TOG 34(4), 2015.  M. Chai et al., *AutoHair*, ACM TOG 35(4), 2016.
F. L. Bookstein, *Principal warps: thin-plate splines and the decomposition of
deformations*, IEEE PAMI 11(6), 1989.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .strands import Strands

__all__ = ["ImageWarp", "boundary_correspondences", "fit_warp", "deform_strands",
           "deform_each", "PINNED_LANDMARKS"]

#: Face landmarks whose image position the warp keeps (jaw line and nose): the face is
#: not hair, so the field must not drag hair across it.
PINNED_LANDMARKS = tuple(range(0, 17)) + tuple(range(27, 36))


@dataclass
class ImageWarp:
    """A smooth 2D displacement field sampled on a regular grid of the image.

    Attributes
    ----------
    displacement : ndarray, shape (gh, gw, 2)
        Displacement ``(du, dv)`` in pixels at grid node ``(i, j)``, which lies at
        pixel ``(j * step, i * step)``.
    step : float
        Grid spacing in pixels.
    """

    displacement: np.ndarray
    step: float

    def __call__(self, uv) -> np.ndarray:
        """Displacement at image positions ``uv`` (N, 2), pixels (bilinear; the border
        value beyond the grid)."""
        from scipy.ndimage import map_coordinates

        uv = np.asarray(uv, np.float64)
        coords = [uv[:, 1] / self.step, uv[:, 0] / self.step]
        return np.stack([map_coordinates(self.displacement[..., k], coords, order=1,
                                         mode="nearest") for k in range(2)], axis=1)


def _contours(mask: np.ndarray, min_area: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Outer boundary curves ``(points (n, 2), unit normals (n, 2))`` of a mask.

    OpenCV orients every outer contour the same way round, so rotating the (smoothed)
    tangent by a quarter turn gives a normal on the same side for all of them.
    """
    import cv2

    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    out = []
    for c in contours:
        if cv2.contourArea(c) < min_area or len(c) < 8:
            continue
        p = c[:, 0, :].astype(np.float64)
        k = min(4, len(p) // 4)
        tangent = np.roll(p, -k, axis=0) - np.roll(p, k, axis=0)
        normal = np.column_stack([tangent[:, 1], -tangent[:, 0]])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
        out.append((p, normal))
    return out


def _resample_closed(curves, n: int):
    """``n`` points (and normals) spread over closed curves by arc length."""
    lengths = [float(np.linalg.norm(np.diff(np.vstack([c, c[:1]]), axis=0), axis=1).sum())
               for c, _ in curves]
    total = sum(lengths)
    pts, nrm = [], []
    for (c, normal), length in zip(curves, lengths, strict=True):
        k = max(3, int(round(n * length / max(total, 1e-9))))
        idx = np.linspace(0, len(c), k, endpoint=False).astype(np.int64)
        pts.append(c[idx])
        nrm.append(normal[idx])
    return np.vstack(pts), np.vstack(nrm)


def _pair(samples, normals, points, point_normals, min_cos: float, k: int = 16):
    """For each sample, the nearest boundary point whose normal agrees (or none)."""
    from scipy.spatial import cKDTree

    k = min(k, len(points))
    _, idx = cKDTree(points).query(samples, k=k)
    idx = idx.reshape(len(samples), k)
    agree = np.einsum("nkd,nd->nk", point_normals[idx], normals) >= min_cos
    first = np.argmax(agree, axis=1)
    ok = agree[np.arange(len(samples)), first]
    return ok, idx[np.arange(len(samples)), first]


def boundary_correspondences(source_mask, target_mask, *, n_points: int = 160,
                             min_area: float = 4.0, min_cos: float = 0.3
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of points that take the source silhouette's boundary onto the target's.

    Both outer boundaries are sampled by arc length (``n_points`` each, shared among
    their components by length); each source sample is paired with the nearest target
    boundary pixel whose outward normal agrees with its own (cosine at least
    ``min_cos``: a point on the inner side of a hair band is not pulled across the band
    to its outer side), and each target sample likewise with a source boundary pixel,
    so that parts of the target the source does not reach pull it there.

    Parameters
    ----------
    source_mask, target_mask : ndarray of bool, shape (H, W)
    n_points : int
        Samples per boundary.
    min_area : float
        Components smaller than this (pixels) are ignored.
    min_cos : float
        Least cosine between the normals of two paired boundary points.

    Returns
    -------
    source, target : ndarray, shape (M, 2)
        Matching ``(x, y)`` pixel positions, ``M <= 2 n_points`` about; empty when
        either mask has no component.
    """
    src = np.asarray(source_mask, bool)
    dst = np.asarray(target_mask, bool)
    if src.shape != dst.shape or src.ndim != 2:
        raise InputError(f"masks must be 2D and of one shape, got {src.shape} and {dst.shape}")
    sc = _contours(src, min_area)
    tc = _contours(dst, min_area)
    if not sc or not tc:
        return np.zeros((0, 2)), np.zeros((0, 2))
    s_all, s_nrm = np.vstack([c for c, _ in sc]), np.vstack([m for _, m in sc])
    t_all, t_nrm = np.vstack([c for c, _ in tc]), np.vstack([m for _, m in tc])
    s_samples, s_snrm = _resample_closed(sc, n_points)
    t_samples, t_snrm = _resample_closed(tc, n_points)
    ok_s, to_target = _pair(s_samples, s_snrm, t_all, t_nrm, min_cos)
    ok_t, to_source = _pair(t_samples, t_snrm, s_all, s_nrm, min_cos)
    return (np.vstack([s_samples[ok_s], s_all[to_source[ok_t]]]),
            np.vstack([t_all[to_target[ok_s]], t_samples[ok_t]]))


def fit_warp(source, target, shape, *, sigma: float = 20.0, grid_step: float = 8.0,
             max_shift: float | None = None, kernel: str = "gaussian",
             smoothing: float = 1e-2) -> ImageWarp:
    """A smooth displacement field taking ``source`` points towards ``target``.

    Parameters
    ----------
    source, target : ndarray, shape (M, 2)
        Matching pixel positions (``M >= 3``).
    shape : (int, int)
        ``(height, width)`` of the image the field covers.
    sigma : float
        ``"gaussian"``: width of the Gaussian kernel, pixels.  The field is the
        Gaussian-weighted mean of the pairs' displacements (Nadaraya-Watson
        regression), shrunk towards zero where the pairs are far (a pseudo-pair of
        weight ``exp(-2)`` with no displacement), so it never overshoots the pairs and
        vanishes away from them.
    grid_step : float
        Spacing of the grid the field is sampled on, pixels.
    max_shift : float, optional
        Displacements longer than this (pixels) are shortened to it.
    kernel : {"gaussian", "thin_plate_spline"}
        ``"thin_plate_spline"`` fits :class:`scipy.interpolate.RBFInterpolator`
        (coordinates in units of the image's larger side, ``smoothing`` its
        regularisation) instead: exact at the pairs but it can overshoot between
        conflicting ones.

    Returns
    -------
    ImageWarp
    """
    src = np.asarray(source, np.float64)
    dst = np.asarray(target, np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 2:
        raise InputError(f"source and target must be matching (M, 2) arrays, got "
                         f"{src.shape} and {dst.shape}")
    if kernel not in ("gaussian", "thin_plate_spline"):
        raise InputError(f"kernel must be 'gaussian' or 'thin_plate_spline', got {kernel!r}")
    h, w = int(shape[0]), int(shape[1])
    gh, gw = int(np.ceil((h - 1) / grid_step)) + 1, int(np.ceil((w - 1) / grid_step)) + 1
    if len(src) < 3:
        return ImageWarp(np.zeros((gh, gw, 2)), float(grid_step))
    gy, gx = np.mgrid[0:gh, 0:gw].astype(np.float64) * grid_step
    nodes = np.column_stack([gx.ravel(), gy.ravel()])
    delta = dst - src
    if kernel == "gaussian":
        # Per axis: the same numbers as summing the squared (nodes, pairs, 2) differences,
        # without that array and its reduction over a length-2 axis (4x faster).
        dx = nodes[:, 0, None] - src[None, :, 0]
        dy = nodes[:, 1, None] - src[None, :, 1]
        d2 = dx * dx + dy * dy
        wgt = np.exp(-0.5 * d2 / float(sigma) ** 2)
        disp = (wgt @ delta) / (wgt.sum(axis=1, keepdims=True) + np.exp(-2.0))
    else:
        from scipy.interpolate import RBFInterpolator

        side = float(max(h, w))
        _, first = np.unique(np.round(src, 3), axis=0, return_index=True)
        rbf = RBFInterpolator(src[first] / side, delta[first], kernel="thin_plate_spline",
                              smoothing=float(smoothing), degree=1)
        disp = rbf(nodes / side)
    disp = disp.reshape(gh, gw, 2)
    if max_shift is not None:
        norm = np.linalg.norm(disp, axis=2, keepdims=True)
        disp *= np.minimum(1.0, float(max_shift) / np.maximum(norm, 1e-9))
    return ImageWarp(disp, float(grid_step))


def _arc_weights(strands: Strands, ramp: float) -> np.ndarray:
    """0 at every root, rising smoothly to 1 at ``ramp`` metres along the strand."""
    seg = np.linalg.norm(np.diff(strands.points.astype(np.float64), axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    start = np.repeat(arc[strands.offsets[:-1]], strands.counts)
    x = np.clip((arc - start) / max(ramp, 1e-9), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def deform_strands(strands: Strands, camera, region, head, *, iterations: int = 3,
                   work_side: int = 256, root_ramp: float = 0.03,
                   sigma_eyes=(0.6, 0.4, 0.25), n_points: int = 160,
                   max_shift_eyes: float = 1.5, unseen=None, body=None) -> tuple[Strands, dict]:
    """Warp ``strands`` so that their projection through ``camera`` fills ``region``.

    Parameters
    ----------
    strands : Strands
        The prior hairstyle, head frame, metres, root first.
    camera : AffineCamera
        The portrait's camera.
    region : ndarray (H, W)
        The hair region (bool; or alpha / uint8, thresholded at one half).
    head : Head
        Occludes the hair behind it, pins the face, and is never penetrated.
    iterations : int
        Rounds of correspondences and warp (non-rigid ICP).
    work_side : int
        Longer side of the raster the silhouettes are compared on, pixels.
    root_ramp : float
        Metres along a strand over which the warp's weight rises from 0 (root) to 1.
    sigma_eyes : float or sequence of float
        Width of the warp's Gaussian kernel per round, in eye spans (the last value
        repeats).
    n_points : int
        Boundary samples per silhouette and round.
    max_shift_eyes : float
        Largest displacement of one round, in eye spans (outer eye corners).
    unseen : ndarray (H, W), optional
        Pixels a hat hides (:func:`~struct2hair.retrieval.rank_hairstyles`): outline
        points inside it or along it take no part in the correspondences, and the
        silhouette IoUs of ``info`` leave it out.
    body : ndarray (H, W) of bool, optional
        The photo's body below the chin (:func:`~struct2hair.retrieval.body_mask`): the
        hair behind it leaves the silhouette the warp matches to the region
        (:class:`~struct2hair.retrieval.BodyOccluder`), so hair hanging down the back is
        not pulled onto the hair beside the face.

    Returns
    -------
    strands : Strands
        The deformed hairstyle: same strands and point counts, roots unchanged, no
        point but the roots closer than 1 mm to the head.
    info : dict
        ``iou_before``, ``iou_after`` (silhouette vs region at the work size) and
        ``mean_shift_px`` (mean image displacement of the points, full-size pixels).

    References
    ----------
    Hu et al. 2015, §5 (silhouette-driven deformation of the retrieved hairstyle).
    """
    parts, infos = deform_each([strands], camera, region, head, iterations=iterations,
                               work_side=work_side, root_ramp=root_ramp,
                               sigma_eyes=sigma_eyes, n_points=n_points,
                               max_shift_eyes=max_shift_eyes, unseen=unseen, body=body)
    return parts[0], infos[0]


def deform_each(hairstyles, camera, region, head, *, iterations: int = 3,
                work_side: int = 256, root_ramp: float = 0.03, sigma_eyes=(0.6, 0.4, 0.25),
                n_points: int = 160, max_shift_eyes: float = 1.5, unseen=None,
                body=None) -> tuple[list, list]:
    """:func:`deform_strands` for several hairstyles, each warped onto ``region`` on its
    own, with the region's raster and the head's occluder built once for all of them.

    Parameters
    ----------
    hairstyles : sequence of Strands
        Head frame, metres, root first.
    camera, region, head, iterations, work_side, root_ramp, sigma_eyes, n_points, \
max_shift_eyes, unseen, body
        As in :func:`deform_strands`.

    Returns
    -------
    strands : list of Strands
    infos : list of dict
        One per hairstyle, in order, as :func:`deform_strands` returns them.
    """
    hairstyles = list(hairstyles)
    if not all(isinstance(s, Strands) and s.dim == 3 for s in hairstyles):
        raise InputError("strands must be 3D Strands")
    frame = _DeformFrame.build(camera, region, head, work_side=work_side, unseen=unseen,
                               body=body)
    out = [_deform_one(strands, frame, camera, head, iterations=iterations,
                       root_ramp=root_ramp, sigma_eyes=sigma_eyes, n_points=n_points,
                       max_shift_eyes=max_shift_eyes) for strands in hairstyles]
    return [o[0] for o in out], [o[1] for o in out]


@dataclass
class _DeformFrame:
    """What :func:`deform_strands` derives from the portrait alone: the region at the
    work size (``small``), the outline under a hat it skips, the head's occluder there,
    the pinned landmarks and the eye span (image pixels)."""

    scale: float
    shape: tuple
    small: np.ndarray
    skip: np.ndarray | None
    occluder: object
    pins: np.ndarray
    eye_span: float

    @classmethod
    def build(cls, camera, region, head, *, work_side: int = 256, unseen=None, body=None):
        import cv2

        from .retrieval import (
            HeadOccluder,
            _check_body,
            _check_region,
            _check_unseen,
            project_points,
            unseen_band,
        )

        target = _check_region(region, camera)
        h, w = target.shape
        scale = float(work_side) / max(h, w)
        shape = (max(8, int(round(h * scale))), max(8, int(round(w * scale))))
        small = cv2.resize(target.astype(np.float32), shape[::-1],
                           interpolation=cv2.INTER_AREA) > 0.5
        skip = unseen_band(_check_unseen(unseen, target), shape, 2)
        occluder = HeadOccluder(head, camera, shape, scale, body=_check_body(body, target))
        lm = project_points(camera, head.landmarks)[0]
        return cls(scale, shape, small, skip, occluder, lm[list(PINNED_LANDMARKS)] * scale,
                   float(np.linalg.norm(lm[36] - lm[45])))

    def silhouette_iou(self, sil: np.ndarray) -> float:
        from .evaluation import mask_iou

        if self.skip is None:
            return mask_iou(sil, self.small)
        return mask_iou(sil & ~self.skip, self.small & ~self.skip)


def _deform_one(strands: Strands, frame: _DeformFrame, camera, head, *,
                iterations: int = 3, root_ramp: float = 0.03, sigma_eyes=(0.6, 0.4, 0.25),
                n_points: int = 160, max_shift_eyes: float = 1.5) -> tuple[Strands, dict]:
    """One hairstyle (checked by the caller) warped onto the frame's region
    (:func:`deform_strands`)."""
    from .retrieval import hair_silhouette, project_points, unproject_points

    scale, shape, skip, occluder = frame.scale, frame.shape, frame.skip, frame.occluder
    silhouette_iou, small, eye_span = frame.silhouette_iou, frame.small, frame.eye_span
    pins = frame.pins
    steps = list(np.atleast_1d(np.asarray(sigma_eyes, np.float64)))
    pts = strands.points.astype(np.float64)
    original_uv, depth = project_points(camera, pts)
    weight = _arc_weights(strands, root_ramp)
    uv = original_uv.copy()
    # The silhouette of ~1,500 evenly spread strands is the whole one's (closed).
    every = max(1, len(strands) // 1500)
    sample = np.concatenate([np.arange(strands.offsets[i], strands.offsets[i + 1])
                             for i in range(0, len(strands), every)])
    sample_offsets = np.concatenate([[0], np.cumsum(strands.counts[::every])])
    current = Strands(strands.points[sample], sample_offsets)
    iou_before = iou = None
    for k in range(max(0, int(iterations))):
        sil = hair_silhouette(current, camera, shape, scale=scale, occluder=occluder)
        iou = silhouette_iou(sil)
        if iou_before is None:
            iou_before = iou
        src, dst = boundary_correspondences(sil, small, n_points=n_points)
        if skip is not None and len(src):
            # Under a hat the photo shows no outline to pull the hair to.
            keep = ~(_on(skip, src) | _on(skip, dst))
            src, dst = src[keep], dst[keep]
        if len(src) < 3:
            break
        src = np.vstack([src, pins])
        dst = np.vstack([dst, pins])
        warp = fit_warp(src, dst, shape, sigma=steps[min(k, len(steps) - 1)] * eye_span * scale,
                        grid_step=max(2.0, shape[1] / 40), max_shift=max_shift_eyes
                        * eye_span * scale)
        uv = uv + weight[:, None] * warp(uv * scale) / scale
        current = Strands(unproject_points(camera, uv[sample], depth[sample]).astype(np.float32),
                          sample_offsets)
    out = unproject_points(camera, uv, depth)
    out[strands.offsets[:-1]] = pts[strands.offsets[:-1]]
    body = np.ones(len(out), bool)
    body[strands.offsets[:-1]] = False
    out[body] = head.push_outside(out[body], margin=0.001)
    result = Strands(out.astype(np.float32), strands.offsets.copy())
    final = hair_silhouette(Strands(result.points[sample], sample_offsets), camera, shape,
                            scale=scale, occluder=occluder)
    info = {"iou_before": float(iou_before if iou_before is not None
                                else silhouette_iou(final)),
            "iou_after": float(silhouette_iou(final)),
            "mean_shift_px": float(np.linalg.norm(project_points(camera, out)[0] - original_uv,
                                                  axis=1).mean())}
    return result, info


def _on(mask: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Whether each ``(u, v)`` pixel position (N, 2) falls on ``mask`` (clipped to it)."""
    iu = np.clip(np.round(uv[:, 0]).astype(np.int64), 0, mask.shape[1] - 1)
    iv = np.clip(np.round(uv[:, 1]).astype(np.int64), 0, mask.shape[0] - 1)
    return mask[iv, iu]
