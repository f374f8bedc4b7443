"""Synthetic portraits with exact ground truth, and scoring of predictions against them.

``make_eval_set`` renders procedural library hairstyles that are *held out* of the CHS
database used for the evaluation (their sources use a seed range the default database
never uses, and :func:`check_held_out` verifies it), each as

``portrait.png``, ``trimap.png``, ``camera.json``, ``gt.data``, ``gt_orientation.npy``,
``gt_mask.png``, ``gt_landmarks.npy`` (the head's 68 landmarks projected, pixels) and
``meta.json``.  The portraits have painted facial features (``render_strands(...,
face_features=True)``) so that the pipeline can also find the face and estimate the camera
itself, as on a photo.

``score_files`` scores a predicted hairstyle against one of these (2D and 3D), and
``score_portrait_2d`` scores one on a real portrait (2D only) against a hair mask or trimap a
person made — its full hair region, sure hair plus the matted band — and, for HairSale, an
orientation field from another filter at another scale than the pipeline's.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ImageError, InputError, NoHairError
from .evaluation import hair_sale, mask_iou, mask_precision_recall, score_3d
from .formats.strokes import json_default
from .masks import as_mask
from .progress import Progress, as_progress, track_progress
from .strands import Strands

__all__ = [
    "EVAL_SEED_BASE",
    "EvalCase",
    "eval_camera",
    "make_eval_set",
    "load_eval_case",
    "trimap_from_mask",
    "hair_region_mask",
    "draw_jacket",
    "eval_case_plan",
    "check_held_out",
    "leave_family_out",
    "SIDE_VIEW_REACH_M",
    "side_view_camera",
    "score_files",
    "score_prediction",
    "PORTRAIT_ORIENTATION_REFERENCE",
    "portrait_reference_region",
    "score_portrait_2d",
    "strands_past_body",
]

#: Seeds of held-out hairstyles start here; the default CHS database uses small seeds.
EVAL_SEED_BASE = 900_000


@dataclass
class EvalCase:
    """One synthetic portrait with its ground truth."""

    directory: Path
    portrait: np.ndarray
    trimap: np.ndarray
    camera: object  # AffineCamera
    gt: Strands
    gt_orientation: np.ndarray
    gt_mask: np.ndarray
    meta: dict


def eval_camera(size: int, *, yaw_deg: float = 0.0, pitch_deg: float = 0.0,
                head_height_fraction: float = 0.55, centre=(0.0, 0.0, 0.0)):
    """A scaled-orthographic portrait camera looking at the head from the front.

    Parameters
    ----------
    size : int
        Square image size in pixels.
    yaw_deg, pitch_deg : float
        Head rotation (about +Y, then about +X), in degrees.
    head_height_fraction : float
        Image height taken by 0.3 m of the head frame (crown to chin is about 0.23 m).
    centre : (float, float, float)
        Head-frame point placed at the image centre, in metres.

    Returns
    -------
    AffineCamera
    """
    from .camera import AffineCamera

    yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
    ry = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    rx = np.array([[1, 0, 0], [0, np.cos(pitch), -np.sin(pitch)],
                   [0, np.sin(pitch), np.cos(pitch)]])
    rot = rx @ ry  # head frame -> camera frame (x right, y up, z toward the camera)
    scale = head_height_fraction * size / 0.3
    P = np.zeros((2, 4))
    P[0, :3] = scale * rot[0]
    P[1, :3] = -scale * rot[1]
    c = np.asarray(centre, np.float64)
    P[0, 3] = (size - 1) / 2 - P[0, :3] @ c
    P[1, 3] = (size - 1) / 2 - P[1, :3] @ c
    return AffineCamera(P, image_size=(size, size))


def hair_region_mask(strand_mask, *, radius: int | None = None) -> np.ndarray:
    """The hair *region* of a strand render: its strand pixels closed by a disc.

    A render of a few thousand strands leaves gaps between them that a photo of a full
    head of hair would not have; the region a person would paint as hair (and that
    matting recovers) is the closing of the strand pixels.  ``radius`` defaults to 1.5 %
    of the image's larger side.
    """
    import cv2

    m = as_mask(strand_mask, what="the strand mask").astype(np.uint8)
    r = int(radius if radius is not None else max(2, round(0.015 * max(m.shape))))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    return cv2.morphologyEx(m, cv2.MORPH_CLOSE, kernel) > 0


def draw_jacket(image, hair, landmarks, *, seed: int = 0, colour=(30, 30, 35),
                beard=(0.08, 0.35, 0.6)) -> tuple[np.ndarray, np.ndarray]:
    """Dress a rendered portrait: a dark jacket, an open shirt and stubble on the jaw.

    The hair region's tuning renders show a bare head; real portraits show clothes, and
    a jacket of the hair's colour beside the jaw is what the colour classification took
    for hair (docs/hair_region.md).  Drawn behind the hair (``hair`` pixels are kept):
    the jacket (``colour`` with fine isotropic noise, σ 6 grey levels blurred by 1.5 px:
    cloth, no strands) over the shoulders from just below the chin out to 1.6 face
    widths, its collar up beside the jaw to the height of jaw point 3; a light shirt
    (0.9 face widths wide under the chin, where the clothes are sampled); stubble along
    the jaw line.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        The render.
    hair : ndarray, shape (H, W), bool
        Its hair region (left untouched).
    landmarks : ndarray, shape (68, 2)
        iBUG points of the head in the image (pixels), e.g. ``camera.project(head.landmarks)``.
    seed : int, optional
        Seed of the cloth's noise and of the stubble's pixels.
    colour : sequence of 3 ints, optional
        The jacket's RGB.
    beard : (float, float, float), optional
        Stubble: width (face widths; from jaw point 2 to 14 under 0.1, else from the
        sideburns, points 1 to 15), the share of the skin's lightness kept, the share
        of the pixels darkened; width 0 for none.

    Returns
    -------
    dressed : ndarray, shape (H, W, 3), uint8
    jacket : ndarray, shape (H, W), bool
        The jacket's visible pixels (not the shirt, not the hair).

    Raises
    ------
    InputError
        If the shapes disagree, the image is not 8-bit, the landmarks are not finite or
        mirrored, or ``colour`` / ``beard`` are malformed.
    """
    import cv2

    img = np.asarray(image)
    hair = as_mask(hair, what="the hair mask")
    lm = np.asarray(landmarks, np.float64)
    if img.ndim != 3 or img.shape[2] != 3 or img.shape[:2] != hair.shape or lm.shape != (68, 2):
        raise InputError(f"draw_jacket needs an (H, W, 3) image, an (H, W) hair mask and (68, 2) "
                         f"landmarks; got {img.shape}, {hair.shape} and {lm.shape}")
    if img.dtype != np.uint8:
        raise InputError(f"draw_jacket needs an 8-bit render, got {img.dtype}")
    h, w = hair.shape
    fw, cx = lm[16, 0] - lm[0, 0], lm[27, 0]
    if not (np.isfinite(lm).all() and fw > 0):
        raise InputError("draw_jacket needs finite landmarks with the face's right side "
                         "(point 16) right of its left (point 0)")
    try:
        width, dark, share = (float(v) for v in beard)
        colour = tuple(int(v) for v in colour)
    except (TypeError, ValueError):
        raise InputError(f"beard must be three numbers and colour three ints, got {beard!r} "
                         f"and {colour!r}") from None
    if len(colour) != 3 or not (width >= 0 and 0 <= dark <= 1 and 0 <= share <= 1):
        raise InputError(f"colour must be an RGB triple and beard (width >= 0, two shares in "
                         f"[0, 1]); got {colour!r} and {beard!r}")
    top, collar = lm[8, 1] + 0.05 * fw, lm[3, 1]
    jacket = np.zeros((h, w), np.uint8)
    cv2.fillPoly(jacket, [np.array(
        [[cx - 0.35 * fw, top], [cx + 0.35 * fw, top], [lm[13, 0] + 0.05 * fw, collar],
         [lm[15, 0] + 0.35 * fw, collar], [cx + 1.4 * fw, top + 0.45 * fw], [cx + 1.6 * fw, h],
         [cx - 1.6 * fw, h], [cx - 1.4 * fw, top + 0.45 * fw], [lm[1, 0] - 0.35 * fw, collar],
         [lm[3, 0] - 0.05 * fw, collar]], np.int32)], 1)
    shirt = np.zeros((h, w), np.uint8)
    cv2.fillPoly(shirt, [np.array([[cx - 0.45 * fw, top], [cx + 0.45 * fw, top],
                                   [cx + 0.3 * fw, h], [cx - 0.3 * fw, h]], np.int32)], 1)
    rng = np.random.default_rng(seed)
    out = img.astype(np.uint8).copy()
    if width > 0:
        stubble = np.zeros((h, w), np.uint8)
        jaw = lm[2:15] if width < 0.1 else lm[1:16]
        cv2.polylines(stubble, [np.round(jaw).astype(np.int32)], False, 1,
                      max(1, int(width * fw)))
        stubble = (stubble > 0) & ~hair & (rng.random((h, w)) < share)
        out[stubble] = (dark * out[stubble] + 10).clip(0, 255).astype(np.uint8)
    noise = cv2.GaussianBlur(rng.normal(0, 6, (h, w)).astype(np.float32), (0, 0), 1.5)
    cloth = np.clip(np.asarray(colour, np.float32) + noise[..., None], 0, 255)
    jacket = (jacket > 0) & ~hair & ~(shirt > 0)
    out[jacket] = cloth[jacket].astype(np.uint8)
    out[(shirt > 0) & ~hair] = (235, 235, 230)
    return out, jacket


def _thin_piece_cores(mask: np.ndarray, sure: np.ndarray, band: int) -> np.ndarray:
    """The middle line (:func:`~struct2hair.hair_region._thin_core`, the rule the
    automatic region uses for hair thinner than its band) of every piece of ``mask``
    that the erosion left no sure hair in and that is at least as large as the band's
    square across (``(2 band)²`` pixels: smaller pieces are specks a person painting
    the trimap would leave unknown)."""
    import cv2

    from .hair_region import _thin_core

    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    lost = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= (2 * band) ** 2
            and not sure[labels == i].any()]
    if not lost:
        return np.zeros(mask.shape, bool)
    return _thin_core(np.isin(labels, lost), band)


def trimap_from_mask(mask, *, band: int = 6) -> np.ndarray:
    """A trimap (0 background, 128 unknown, 255 hair) from a binary mask.

    The unknown band is ``band`` pixels wide on both sides of the mask's border, as a user
    would paint it around wisps mixed with the background (thesis Fig. 4.2).  A piece of
    hair too thin to keep any sure hair inside that band (a horseshoe of stubble round a
    bald crown) keeps its middle line as sure hair, as the person painting it would mark
    it (:func:`_thin_piece_cores`); pieces smaller than ``(2 band)²`` pixels stay unknown.

    Examples
    --------
    >>> import numpy as np
    >>> stripe = np.zeros((64, 64), bool)
    >>> stripe[20:28, 4:60] = True        # 8 px thick: the 6 px erosion leaves nothing
    >>> tri = trimap_from_mask(stripe)
    >>> bool((tri == 255).any()), round(float((tri[stripe] == 255).mean()), 2)
    (True, 0.46)
    """
    import cv2

    m = as_mask(mask).astype(np.uint8)
    if band < 1:
        raise InputError(f"band must be at least 1 pixel, got {band}")
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band + 1, 2 * band + 1))
    sure = cv2.erode(m, kernel) > 0
    sure |= _thin_piece_cores(m, sure, band)
    maybe = cv2.dilate(m, kernel)
    trimap = np.zeros(m.shape, np.uint8)
    trimap[maybe > 0] = 128
    trimap[sure] = 255
    return trimap


def _save_png(path: Path, image: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(image).save(path)


def make_eval_set(out_dir, *, count: int, seed: int = 0, size: int = 512,
                  n_strands: int = 4000, head=None, families=None,
                  max_yaw_deg: float = 15.0, progress: Progress | bool | None = True,
                  face_features: bool = True) -> list[dict]:
    """Render held-out library hairstyles as portraits with exact ground truth.

    Parameters
    ----------
    out_dir : path
        Folder to create; one sub-folder per case (``case_000`` ...).
    count : int
        Number of cases (families cycle so every family appears).
    seed : int
        Seed of the set (hairstyle parameters and camera angles).
    size : int
        Portrait size in pixels (square).
    n_strands : int
        Strands of each ground-truth hairstyle.
    head : Head, optional
        Defaults to the standard head.
    families : sequence of str, optional
        Defaults to every family of the procedural library.
    max_yaw_deg : float
        Cameras turn the head by a uniformly random yaw in ±max_yaw_deg (pitch ±5°).
    progress : callable or bool
        ``progress("eval set", fraction)`` after each case (:mod:`struct2hair.progress`);
        ``True`` (default) for a tqdm bar, ``False`` for none.
    face_features : bool
        Paint eyes, brows, nose and lips on the head (see :func:`render_strands`), so
        that dlib finds the face; ``False`` renders the plain shaded head.

    Returns
    -------
    list of dict
        The ``meta.json`` of each case (also written as ``index.json``).
    """

    from .formats import write_data
    from .head import standard_head
    from .library import FAMILIES, generate_hairstyle
    from .render import render_ground_truth, render_strands

    if count < 1:
        raise InputError(f"count must be at least 1, got {count}")
    head = head or standard_head()
    families = tuple(families or FAMILIES)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    index = []
    plan = eval_case_plan(count, seed=seed, families=families)
    report = as_progress(progress, "eval set")
    for i in track_progress(range(count), report, "eval set", count):
        family, style_seed = plan[i]["family"], plan[i]["seed"]
        strands, params = generate_hairstyle(family, head, seed=style_seed, n_strands=n_strands)
        yaw = float(rng.uniform(-max_yaw_deg, max_yaw_deg))
        pitch = float(rng.uniform(-5.0, 5.0))
        camera = eval_camera(size, yaw_deg=yaw, pitch_deg=pitch)
        case = out / f"case_{i:03d}"
        case.mkdir(exist_ok=True)
        background = np.array(rng.integers(150, 235, 3), np.uint8)
        portrait = render_strands(strands, camera.P, size, head=head, background=background,
                                  seed=style_seed, face_features=face_features)
        gt = render_ground_truth(strands, camera.P, size, head=head)
        _save_png(case / "portrait.png", portrait)
        region = hair_region_mask(gt.mask)
        _save_png(case / "trimap.png", trimap_from_mask(region))
        _save_png(case / "gt_mask.png", (region * 255).astype(np.uint8))
        np.save(case / "gt_orientation.npy", gt.orientation.astype(np.float32))
        write_data(case / "gt.data", strands)
        np.save(case / "gt_landmarks.npy", camera.project(head.landmarks).astype(np.float32))
        (case / "camera.json").write_text(camera.to_json())
        meta = {"case": case.name, "family": family, "source": f"eval-{family}-{style_seed}",
                "seed": style_seed, "yaw_deg": yaw, "pitch_deg": pitch, "size": size,
                "n_strands": len(strands), "face_features": bool(face_features),
                "parameters": params}
        (case / "meta.json").write_text(json.dumps(meta, indent=1, default=json_default))
        index.append(meta)
    (out / "index.json").write_text(json.dumps(index, indent=1, default=json_default))
    return index


def load_eval_case(directory) -> EvalCase:
    """Load one case folder written by :func:`make_eval_set`."""
    from PIL import Image

    from .camera import AffineCamera
    from .formats import read_data

    d = Path(directory)
    missing = [n for n in ("portrait.png", "trimap.png", "camera.json", "gt.data",
                           "gt_orientation.npy", "meta.json") if not (d / n).exists()]
    if missing:
        raise InputError(f"{d} is not an evaluation case: missing {', '.join(missing)}")
    return EvalCase(
        directory=d,
        portrait=np.asarray(Image.open(d / "portrait.png").convert("RGB")),
        trimap=np.asarray(Image.open(d / "trimap.png").convert("L")),
        camera=AffineCamera.from_json((d / "camera.json").read_text()),
        gt=read_data(d / "gt.data"),
        gt_orientation=np.load(d / "gt_orientation.npy"),
        gt_mask=np.asarray(Image.open(d / "gt_mask.png").convert("L")) > 127
        if (d / "gt_mask.png").exists() else np.isfinite(np.load(d / "gt_orientation.npy")),
        meta=json.loads((d / "meta.json").read_text()),
    )


def eval_case_plan(count: int, *, seed: int = 0, families=None) -> list[dict]:
    """Family, hairstyle seed and parameters of each case :func:`make_eval_set` renders.

    Computed without growing or rendering anything, so a database can be checked against
    an evaluation set before the set exists (:func:`check_held_out`).

    Returns
    -------
    list of dict
        ``{"case", "family", "seed", "source", "parameters"}`` per case.
    """
    from .library import FAMILIES, sample_parameters

    if int(count) < 1:
        raise InputError(f"count must be at least 1, got {count}")
    families = tuple(families or FAMILIES)
    plan = []
    for i in range(int(count)):
        family = families[i % len(families)]
        style_seed = EVAL_SEED_BASE + int(seed) * 10_000 + i
        plan.append({"case": f"case_{i:03d}", "family": family, "seed": style_seed,
                     "source": f"eval-{family}-{style_seed}",
                     "parameters": {"family": family, "seed": style_seed,
                                    **sample_parameters(family, style_seed)}})
    return plan


def _case_identity(case) -> tuple[str | None, str | None, int | None, dict | None]:
    """(source name, family, seed, parameters) of an eval case, its meta, or a name."""
    if isinstance(case, str):
        return case, None, None, None
    meta = getattr(case, "meta", case)
    if not isinstance(meta, dict):
        raise InputError("check_held_out takes eval cases, their meta dicts or source names")
    params = meta.get("parameters")
    seed = meta.get("seed")
    return (meta.get("source"), meta.get("family"), None if seed is None else int(seed),
            dict(params) if isinstance(params, dict) else None)


def _same_parameters(a: dict, b: dict, rtol: float = 1e-9) -> bool:
    """Whether two hairstyle parameter dicts are equal (family and every shared number)."""
    a = {k: v for k, v in a.items() if k != "seed"}
    b = {k: v for k, v in b.items() if k != "seed"}
    if set(a) != set(b):
        return False
    for key, va in a.items():
        vb = b[key]
        if isinstance(va, (int, float)) and isinstance(vb, (int, float)):
            if not np.isclose(float(va), float(vb), rtol=rtol, atol=1e-12):
                return False
        elif va != vb:
            return False
    return True


def check_held_out(db, cases, *, allow_unknown: bool = False) -> None:
    """Raise :class:`InputError` if an evaluation hairstyle is in the CHS database.

    A database hairstyle leaks into the evaluation when it has the same source name, the
    same family **and** seed (the same strands), or the same family and parameters (the
    same hairstyle from another seed) as an evaluation case.  The database's
    ``meta["provenance"]`` (``{source: {family, seed, parameters}}``, recorded by
    :func:`~struct2hair.chs.build_chs_database` and
    :func:`~struct2hair.chs.default_chs_database`) is what makes the last two checkable.

    Parameters
    ----------
    db : CHSDatabase
    cases : iterable
        :class:`EvalCase` objects, their ``meta`` dicts (``family``, ``seed``,
        ``parameters``, ``source``), entries of :func:`eval_case_plan`, or plain source
        names (name check only).
    allow_unknown : bool
        Accept database sources without provenance (they can only be checked by name);
        by default they raise, since nothing says they are not the evaluation hairstyles.

    Raises
    ------
    InputError
        Naming the leaked (or unverifiable) sources.
    """
    sources = [str(s) for s in getattr(db, "sources", [])]
    provenance = (getattr(db, "meta", None) or {}).get("provenance") or {}
    identities = [_case_identity(c) for c in cases]
    names = {name for name, *_ in identities if name is not None}
    leaked = []
    for src in sources:
        if src in names:
            leaked.append(f"{src} (same name)")
            continue
        info = provenance.get(src)
        if not info:
            continue
        fam, seed = info.get("family"), info.get("seed")
        params = {"family": fam, **(info.get("parameters") or {})}
        for name, c_fam, c_seed, c_params in identities:
            if c_fam is None or c_fam != fam:
                continue
            if c_seed is not None and seed is not None and int(seed) == c_seed:
                leaked.append(f"{src} (family {fam}, seed {seed} = {name})")
                break
            if c_params is not None and _same_parameters(params, {"family": c_fam,
                                                                   **c_params}):
                leaked.append(f"{src} (same {fam} parameters as {name})")
                break
    if leaked:
        raise InputError(f"{len(leaked)} evaluation hairstyle(s) are in the CHS database: "
                         f"{'; '.join(leaked[:5])}")
    unknown = [s for s in sources if s not in provenance]
    if unknown and not allow_unknown:
        raise InputError(f"{len(unknown)} CHS database source(s) have no recorded provenance "
                         f"(family, seed, parameters), so the evaluation cannot be shown to be "
                         f"held out: {unknown[:5]}; pass allow_unknown=True to check names only")


def leave_family_out(db, family: str):
    """The database without the hairstyles of ``family`` (by ``meta["provenance"]``).

    The evaluation's *leave-one-family-out* run scores each case against this: the
    pipeline has then never seen a hairstyle of the kind it is asked to reconstruct.

    Raises
    ------
    InputError
        If the database has no provenance, or nothing would be left.
    """
    provenance = (getattr(db, "meta", None) or {}).get("provenance")
    if not provenance:
        raise InputError("the CHS database records no provenance; cannot tell families apart")
    keep = [s for s in db.sources.tolist()
            if (provenance.get(s) or {}).get("family") != family]
    if not keep:
        raise InputError(f"every hairstyle of the CHS database is of family {family!r}")
    return db.subset(sources=keep)


#: How far (metres) beyond the head the side view frames hair; a prediction reaching
#: further is clipped there (its spill inside the frame is still counted).
SIDE_VIEW_REACH_M = 0.35


def side_view_camera(head, size, *strand_sets) -> np.ndarray:
    """The side-view camera (looking along −X, from the head's +X side) both the truth
    and a prediction are rendered with for :func:`score_prediction`.

    It frames the head and every given strand set together (one camera for all, so the
    masks are comparable), with strand points more than :data:`SIDE_VIEW_REACH_M` beyond
    the head's bounds left out of the framing so that one stray strand cannot shrink the
    view to a few pixels.

    Returns
    -------
    ndarray (2, 4)
        Camera matrix of :func:`~struct2hair.render.standard_views`'s ``side`` view.
    """
    from .render import standard_views

    vertices = np.asarray(head.vertices, np.float64)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    pts = [vertices]
    for strands in strand_sets:
        if strands is not None and strands.n_points:
            p = np.asarray(strands.points, np.float64)
            pts.append(np.clip(p, lo - SIDE_VIEW_REACH_M, hi + SIDE_VIEW_REACH_M))
    pts = np.concatenate(pts)
    bounds = np.stack([pts.min(axis=0), pts.max(axis=0)])
    return standard_views(bounds, size, margin=0.04)["side"]


def _view_masks(strands: Strands, P, size, head):
    from .render import render_ground_truth

    if len(strands):
        got = render_ground_truth(strands, P, size, head=head)
        return got.mask, got.orientation
    h, w = (size, size) if np.isscalar(size) else tuple(size)
    return np.zeros((h, w), bool), np.full((h, w), np.nan, np.float32)


def score_prediction(gt: Strands, pred: Strands, camera, size, *, head=None,
                     max_points: int | None = 200_000, seed: int = 0,
                     chamfer: bool = True) -> dict:
    """2D (rendered with ``camera`` and from the side) and 3D scores of ``pred``.

    Parameters
    ----------
    gt, pred : Strands
        Reference and predicted hairstyles in the head frame, metres.
    camera : AffineCamera or ndarray (2, 4)
        The portrait's camera: the front view is rendered through it.
    size : int or (int, int)
        Image size of the portrait in pixels, ``size`` or ``(height, width)``; it must agree
        with ``camera.image_size`` (``(width, height)``) when the camera has one.  The side
        view is square with the larger side.
    head : Head, optional
        Occludes hair behind it in both views; defaults to the standard head.
    max_points, seed, chamfer
        As in :func:`~struct2hair.evaluation.score_3d`.

    Returns
    -------
    dict
        ``"2d"``: ``iou``, ``precision`` (1 − spill), ``recall`` (1 − holes) of the front
        hair regions (strand pixels closed, :func:`hair_region_mask`), ``hair_sale_deg``
        where both have a frontmost strand, and ``side_iou``, ``side_precision``,
        ``side_recall`` of the hair regions rendered from the side (yaw 90°,
        :func:`side_view_camera`).  ``"3d"``: :func:`~struct2hair.evaluation.score_3d`.

    Raises
    ------
    InputError
        If ``size`` is not a valid image size or disagrees with the camera's ``image_size``
        (the views would be rendered off-frame and scored without a word).
    """
    from .head import standard_head
    from .render import _parse_size, render_ground_truth

    height, width = _parse_size(size)
    image_size = getattr(camera, "image_size", None)
    if image_size is not None and (int(image_size[0]), int(image_size[1])) != (width, height):
        raise InputError(f"size {height}x{width} (height x width) disagrees with the camera's "
                         f"image_size {int(image_size[1])}x{int(image_size[0])}; score at the "
                         "portrait's size")
    head = head or standard_head()
    ref = render_ground_truth(gt, getattr(camera, "P", camera), size, head=head)
    mask_p, theta_p = _view_masks(pred, getattr(camera, "P", camera), size, head)
    # IoU on hair regions (strand pixels closed); HairSale where both have a strand.
    region_ref, region_pred = hair_region_mask(ref.mask), hair_region_mask(mask_p)
    precision, recall = mask_precision_recall(region_ref, region_pred)
    out = {"2d": {"iou": mask_iou(region_ref, region_pred), "precision": precision,
                  "recall": recall,
                  "hair_sale_deg": hair_sale(ref.orientation, theta_p, ref.mask, mask_p)}}
    side_size = int(max(size) if not np.isscalar(size) else size)
    side = side_view_camera(head, side_size, gt, pred)
    side_ref = hair_region_mask(_view_masks(gt, side, side_size, head)[0])
    side_pred = hair_region_mask(_view_masks(pred, side, side_size, head)[0])
    side_precision, side_recall = mask_precision_recall(side_ref, side_pred)
    out["2d"].update(side_iou=mask_iou(side_ref, side_pred), side_precision=side_precision,
                     side_recall=side_recall)
    out["3d"] = score_3d(gt, pred, max_points=max_points, seed=seed, chamfer=chamfer)
    return out


def score_files(gt_path, pred_path, camera_path, *, size=None, head=None) -> dict:
    """Score a predicted hair file against a ground-truth hair file under a camera."""
    from .camera import AffineCamera
    from .formats import read_strands

    camera = AffineCamera.from_json(Path(camera_path).read_text())
    if size is None:
        if camera.image_size is None:
            raise InputError("camera.json has no image_size; pass --size")
        size = (camera.image_size[1], camera.image_size[0])
    return score_prediction(read_strands(gt_path), read_strands(pred_path), camera, size,
                            head=head)


#: The orientation reference :func:`score_portrait_2d` uses when asked for HairSale on a
#: real portrait: another filter (steerable, not the pipeline's Gabor bank) at twice the
#: default scale, without the refinement the pipeline applies, so that HairSale does not
#: measure the pipeline against the field its own strokes were traced along.  It is
#: image-derived, not ground truth: on synthetic renders it lies some 25-35° from the
#: true strand directions (``benchmarks/results.py`` measures it), which is why the
#: benchmark does not report HairSale on real photos and the default is off.
PORTRAIT_ORIENTATION_REFERENCE = {"method": "steerable", "sigma": 3.0, "refine_passes": 0}


def _as_reference_array(reference, shape) -> np.ndarray:
    """An (H, W) uint8 0..255 array from a bool / 0-1 / 0-255 / float / image reference."""
    from .image_io import _array_to_uint8, _decode, _grey

    if isinstance(reference, np.ndarray):
        arr = reference
        if arr.ndim == 3:
            arr = _grey(_array_to_uint8(arr, "the reference"))
        if arr.dtype != bool and np.issubdtype(arr.dtype, np.integer) and arr.size \
                and arr.min() >= 0 and arr.max() <= 1:
            arr = arr.astype(bool)  # a 0/1 mask, not an almost-black image
        arr = _array_to_uint8(arr, "the reference")
    else:
        decoded, has_alpha = _decode(reference, 40_000_000)
        if has_alpha and decoded[..., 3].min() != decoded[..., 3].max():
            arr = decoded[..., 3]
        else:
            arr = _grey(decoded)
    if arr.shape != tuple(shape[:2]):
        raise ImageError(f"the reference is {arr.shape[1] if arr.ndim == 2 else arr.shape}"
                         f"x{arr.shape[0]} pixels but the portrait is {shape[1]}x{shape[0]}")
    return arr


def portrait_reference_region(portrait, reference, *, kind: str = "auto") -> np.ndarray:
    """The full hair region a reference marks on a portrait (what is scored against).

    Parameters
    ----------
    portrait : ndarray, shape (H, W, 3), uint8
    reference : ndarray, path or image
        A hair **mask** (bool, 0/1, 0/255, soft coverage, JPEG-compressed values like 250)
        or a **trimap** (0 background, 255 hair, anything else unknown; values within 16
        levels of 0 / 255 count as those, as :func:`~struct2hair.image_io.load_trimap`).
    kind : {"auto", "mask", "trimap"}
        ``"auto"`` takes a bool or two-level array as a mask and anything with an unknown
        band (more than 0.1 % of the pixels strictly between the two levels) as a trimap.

    Returns
    -------
    ndarray of bool, shape (H, W)
        For a mask, coverage ≥ 0.5.  For a trimap, the sure hair **plus** the unknown band
        where the KNN matte (:func:`~struct2hair.hair_region.knn_matting_region`) gives
        coverage ≥ 0.5 — the whole hair, not only its eroded core.

    Raises
    ------
    NoHairError
        If the reference marks no pixel as hair.
    ImageError
        If its size differs from the portrait's.
    InputError
        For an unknown ``kind``.
    """
    from .image_io import load_trimap

    image = np.asarray(portrait)
    if kind not in ("auto", "mask", "trimap"):
        raise InputError(f"kind must be 'auto', 'mask' or 'trimap', got {kind!r}")
    grey = _as_reference_array(reference, image.shape)
    if kind == "auto":
        between = (grey >= 16) & (grey <= 239)
        kind = "trimap" if between.mean() > 0.001 else "mask"
    if kind == "mask":
        region = grey >= 128
        if not region.any():
            raise NoHairError("the reference mask marks no pixel as hair")
        return region
    tri = load_trimap(grey, image.shape[:2])  # raises NoHairError without sure hair
    region = tri == 255
    band = tri == 128
    if band.any():
        from .hair_region import knn_matting_region

        alpha = knn_matting_region(image, tri)
        region |= band & (alpha >= 0.5)
    return region


def score_portrait_2d(portrait, reference, pred: Strands, camera, *, head=None,
                      kind: str = "auto", orientation: bool = False,
                      covered=None) -> dict:
    """2D scores of a reconstruction on a real portrait against an independent reference.

    Parameters
    ----------
    portrait : ndarray, shape (H, W, 3), uint8
    reference : mask or trimap
        The hair as a person marked it (see :func:`portrait_reference_region`); it must
        not be an output of the pipeline being scored.
    pred : Strands
        The reconstruction, head frame, metres (empty: a failure, IoU 0 / HairSale 90).
    camera : AffineCamera or ndarray (2, 4)
        The camera the reconstruction came with.
    head : Head, optional
        Occludes hair behind it; default the standard head.
    kind : {"auto", "mask", "trimap"}
        How to read ``reference``.
    orientation : bool
        Also compute HairSale against :data:`PORTRAIT_ORIENTATION_REFERENCE` (a steerable
        filter at σ = 3 px: a different filter at another scale than the pipeline's).  Off
        by default: that reference is itself far from the true directions (see there).
    covered : mask (H, W), optional
        Pixels where something in front of all hair covers it in the photo: the headwear
        the automatic hair region left out (``HairRegion.headwear``).  The render's hair
        there is hidden as the photo's is (a reconstruction grows hair under a hat, the
        photo shows the hat); reference hair there still counts, as a miss.

    Returns
    -------
    dict
        ``{"2d": {"iou", "precision", "recall", "hair_sale_deg" (when asked),
        "reference_pixels"}}``; the rendered hair region is the strand pixels closed
        (:func:`hair_region_mask`), as on the synthetic set.

    Raises
    ------
    NoHairError
        If the reference marks nothing as hair.
    ImageError
        If reference and portrait differ in size.
    """
    from .head import standard_head
    from .orientation import orientation_map

    head = head or standard_head()
    image = np.asarray(portrait)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ImageError(f"the portrait must be (H, W, 3) RGB, got shape {image.shape}")
    ref_mask = portrait_reference_region(image, reference, kind=kind)
    mask_p, theta_p = _view_masks(pred, getattr(camera, "P", camera), image.shape[:2], head)
    region_p = hair_region_mask(mask_p)
    if covered is not None:
        hidden = as_mask(covered, ref_mask.shape, what="the covered pixels")
        region_p &= ~hidden
        mask_p = mask_p & ~hidden
    precision, recall = mask_precision_recall(ref_mask, region_p)
    out = {"iou": mask_iou(ref_mask, region_p), "precision": precision, "recall": recall,
           "reference_pixels": int(ref_mask.sum())}
    if orientation:
        field = orientation_map(image, ref_mask, **PORTRAIT_ORIENTATION_REFERENCE)
        out["hair_sale_deg"] = hair_sale(field.theta, theta_p, ref_mask, mask_p)
    return {"2d": out}


def strands_past_body(strands: Strands, camera, body, head) -> Strands:
    """The strands as the camera sees them past a portrait's body, for a render to compare
    with the photo's hair mask.

    The renderer draws the head alone; hair a reconstruction grows down the back, behind
    the shoulders, would show in it as spill over the photo's clothes although the photo
    cannot show it.  Every run of points the body hides (through the depth test of
    :class:`~struct2hair.retrieval.BodyOccluder`: only hair behind the shoulders' plane)
    is taken out; hair in front of the chest stays and is scored.

    Parameters
    ----------
    strands : Strands
        The reconstruction, head frame, metres.
    camera : AffineCamera
        Its camera.
    body : ndarray, shape (H, W), bool
        The body below the chin (:func:`~struct2hair.retrieval.photo_body`), at the camera's
        image size.
    head : Head

    Returns
    -------
    Strands
        The visible runs of at least two points; ``strands`` itself where ``body`` is
        empty.
    """
    from .retrieval import HeadOccluder, project_points

    body = as_mask(body, what="the body mask")
    if not body.any() or len(strands) == 0:
        return strands
    occluder = HeadOccluder(head, camera, body.shape, 1.0, body=body)
    uv, depth = project_points(camera, strands.points)
    idx = np.flatnonzero(~occluder.hidden_by_body(uv, depth))
    if idx.size < 2:
        return Strands(strands.points[:0], np.zeros(1, np.int64))
    owner = np.repeat(np.arange(len(strands)), strands.counts)[idx]
    new = np.ones(idx.size, bool)
    new[1:] = (np.diff(idx) > 1) | (owner[1:] != owner[:-1])
    starts = np.flatnonzero(new)
    runs = Strands(strands.points[idx], np.append(starts, idx.size))
    return runs.subset(np.flatnonzero(runs.counts >= 2))
