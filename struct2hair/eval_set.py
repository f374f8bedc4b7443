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
``score_portrait_2d`` scores one on a real portrait (2D only: the trimap's hair region and
the Gabor orientation field are the reference).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .evaluation import hair_sale, mask_iou, score_3d
from .masks import as_mask
from .strands import Strands

__all__ = [
    "EVAL_SEED_BASE",
    "EvalCase",
    "eval_camera",
    "make_eval_set",
    "load_eval_case",
    "trimap_from_mask",
    "hair_region_mask",
    "check_held_out",
    "score_files",
    "score_prediction",
    "score_portrait_2d",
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


def trimap_from_mask(mask, *, band: int = 6) -> np.ndarray:
    """A trimap (0 background, 128 unknown, 255 hair) from a binary mask.

    The unknown band is ``band`` pixels wide on both sides of the mask's border, as a user
    would paint it around wisps mixed with the background (thesis Fig. 4.2).
    """
    import cv2

    m = as_mask(mask).astype(np.uint8)
    if band < 1:
        raise InputError(f"band must be at least 1 pixel, got {band}")
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band + 1, 2 * band + 1))
    sure = cv2.erode(m, kernel)
    maybe = cv2.dilate(m, kernel)
    trimap = np.zeros(m.shape, np.uint8)
    trimap[maybe > 0] = 128
    trimap[sure > 0] = 255
    return trimap


def _save_png(path: Path, image: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(image).save(path)


def make_eval_set(out_dir, *, count: int, seed: int = 0, size: int = 512,
                  n_strands: int = 4000, head=None, families=None,
                  max_yaw_deg: float = 15.0, progress: bool = True,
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
    progress : bool
        Show a progress bar.
    face_features : bool
        Paint eyes, brows, nose and lips on the head (see :func:`render_strands`), so
        that dlib finds the face; ``False`` renders the plain shaded head.

    Returns
    -------
    list of dict
        The ``meta.json`` of each case (also written as ``index.json``).
    """
    from tqdm import tqdm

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
    for i in tqdm(range(count), desc="eval set", disable=not progress):
        family = families[i % len(families)]
        style_seed = EVAL_SEED_BASE + seed * 10_000 + i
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
        (case / "meta.json").write_text(json.dumps(meta, indent=1, default=_json_default))
        index.append(meta)
    (out / "index.json").write_text(json.dumps(index, indent=1, default=_json_default))
    return index


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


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


def check_held_out(db, sources) -> None:
    """Raise :class:`InputError` if any evaluation source is in the CHS database."""
    present = set(map(str, getattr(db, "sources", [])))
    leaked = sorted(set(sources) & present)
    if leaked:
        raise InputError(f"evaluation hairstyles are in the CHS database: {leaked[:5]}")


def score_prediction(gt: Strands, pred: Strands, camera, size, *, head=None,
                     max_points: int | None = 200_000, seed: int = 0) -> dict:
    """2D (rendered with ``camera``) and 3D scores of ``pred`` against ``gt``."""
    from .head import standard_head
    from .render import render_ground_truth

    head = head or standard_head()
    ref = render_ground_truth(gt, getattr(camera, "P", camera), size, head=head)
    if len(pred):
        got = render_ground_truth(pred, getattr(camera, "P", camera), size, head=head)
        mask_p, theta_p = got.mask, got.orientation
    else:
        mask_p = np.zeros_like(ref.mask)
        theta_p = np.full(ref.mask.shape, np.nan, np.float32)
    # IoU on hair regions (strand pixels closed); HairSale where both have a strand.
    out = {"2d": {"iou": mask_iou(hair_region_mask(ref.mask), hair_region_mask(mask_p)),
                  "hair_sale_deg": hair_sale(ref.orientation, theta_p, ref.mask, mask_p)}}
    out["3d"] = score_3d(gt, pred, max_points=max_points, seed=seed)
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


def score_portrait_2d(portrait, trimap, pred: Strands, camera, *, head=None) -> dict:
    """2D scores on a real portrait: the trimap's hair (255, plus the unknown band when it
    was matted into hair) and the Gabor orientation field are the reference."""
    from .head import standard_head
    from .orientation import orientation_map
    from .render import render_ground_truth

    head = head or standard_head()
    image = np.asarray(portrait)
    tri = np.asarray(trimap)
    if tri.shape != image.shape[:2]:
        raise InputError(f"trimap {tri.shape} and portrait {image.shape[:2]} differ in size")
    ref_mask = tri == 255
    field = orientation_map(image, ref_mask)
    got = render_ground_truth(pred, getattr(camera, "P", camera), image.shape[:2], head=head)
    return {"2d": {"iou": mask_iou(ref_mask, hair_region_mask(got.mask)),
                   "hair_sale_deg": hair_sale(field.theta, got.orientation, ref_mask, got.mask)}}
