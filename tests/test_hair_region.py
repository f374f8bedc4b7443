"""Hair region (thesis §4.1.1): KNN matting equivalence, automatic trimap, bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.linalg

from struct2hair.errors import ImageError, NoFaceError, NoHairError
from struct2hair.eval_set import draw_jacket
from struct2hair.hair_region import auto_trimap, hair_region, knn_matting_region
from struct2hair.image_io import TRIMAP_HAIR, TRIMAP_UNKNOWN


def iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a >= 0.5, b >= 0.5
    return float((a & b).sum() / max(1, (a | b).sum()))


@pytest.fixture(scope="module")
def small_astronaut(astronaut) -> np.ndarray:
    return cv2.resize(astronaut, (192, 192), interpolation=cv2.INTER_AREA)


@pytest.fixture(scope="module")
def astronaut_trimap(small_astronaut) -> np.ndarray:
    return auto_trimap(small_astronaut)


def test_auto_trimap_finds_hair_above_the_face(small_astronaut, astronaut_trimap):
    tri = astronaut_trimap
    assert set(np.unique(tri).tolist()) <= {0, 128, 255}
    hair = tri == TRIMAP_HAIR
    assert hair.sum() > 300
    # Rough expectation: her hair is a cap over the forehead, about rows 8-50 and
    # columns 60-115 of the 192-pixel image; the face (eyes ~ row 42) and the suit
    # are not hair.
    expected = np.zeros(tri.shape, bool)
    expected[5:55, 55:120] = True
    assert (hair & expected).sum() / hair.sum() > 0.9
    rows = np.flatnonzero(hair.any(axis=1))
    assert rows.max() < 60
    assert not hair[80:].any()
    # The unknown band surrounds the sure hair.
    band = tri == TRIMAP_UNKNOWN
    grown = cv2.dilate(hair.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert (grown & ~hair & band).sum() / max(1, (grown & ~hair).sum()) > 0.99


def test_automatic_region_covers_the_hair_of_a_rendered_portrait():
    """Recall as well as precision: on a rendered bob with a painted face (exact truth),
    the automatic region keeps to the hair *and* covers most of it, down to the ends."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.evaluation import mask_precision_recall
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth, render_strands

    head = standard_head()
    strands, _ = generate_hairstyle("bob", head, seed=7, n_strands=4000)
    camera = eval_camera(192)
    image = render_strands(strands, camera.P, 192, head=head, background=(200, 210, 220),
                           seed=7, face_features=True)
    truth = hair_region_mask(render_ground_truth(strands, camera.P, 192, head=head).mask)
    region = hair_region(image)
    precision, recall = mask_precision_recall(truth, region.mask)
    # Measured: precision 0.999, recall 0.93 (the sure hair alone: recall 0.44).
    assert precision > 0.95
    assert recall > 0.85
    rows = np.flatnonzero(truth.any(axis=1))
    lowest = region.mask[rows[-1] - 8:rows[-1] + 1].sum() / truth[rows[-1] - 8:rows[-1] + 1].sum()
    assert lowest > 0.5  # the ends of the bob, not only the cap over the forehead


def _full_knn_matting(image: np.ndarray, trimap: np.ndarray, *,
                      stiffness: float = 100.0) -> np.ndarray:
    """Whole-image KNN matting (Chen et al. 2012) in pymatting's formulation, solved tightly.

    The reference the boxed, band-limited, scaled solve must agree with: every pixel links
    to its k nearest pixels in each (r, g, b, w·x, w·y) space (pymatting 1.1.16's
    ``knn_laplacian``: k = 20, 10; w = 2.0, 0.1; binary kernel, links summed both ways,
    rows normalised, ``L = I − D⁻¹W``) and the known pixels are held by the soft
    constraint ``(L + λC) α = λ·fg`` of its ``make_linear_system`` (λ = 100).  Here the
    neighbours come from scikit-learn's k-d tree (the code under test uses SciPy's) and the
    system is solved to a relative residual of 1e-10.  Checked once against
    ``pymatting.estimate_alpha_knn`` on this test's astronaut: largest difference
    1.9e-4 over the unknown band, IoU 1.0.  pymatting itself is not imported: importing it
    compiles its numba kernels, a minute of CPU on every fresh install.
    """
    from sklearn.neighbors import NearestNeighbors

    h, w = trimap.shape
    n = h * w
    rgb = image.reshape(-1, 3).astype(np.float64) / 255.0
    x = np.tile(np.linspace(0, 1, w), h)
    y = np.repeat(np.linspace(0, 1, h), w)
    sources, targets = [], []
    for k, distance_weight in ((20, 2.0), (10, 0.1)):
        features = np.column_stack([rgb, distance_weight * x, distance_weight * y])
        tree = NearestNeighbors(n_neighbors=k, algorithm="kd_tree").fit(features)
        _, neighbours = tree.kneighbors(features)
        sources.append(np.repeat(np.arange(n), k))
        targets.append(neighbours.ravel())
    rows, cols = np.concatenate(sources + targets), np.concatenate(targets + sources)
    links = scipy.sparse.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
    degree = np.asarray(links.sum(axis=1)).ravel()
    laplacian = scipy.sparse.identity(n) - scipy.sparse.diags(1.0 / degree) @ links
    flat = trimap.ravel()
    known = (flat == TRIMAP_HAIR) | (flat == 0)
    system = (laplacian + stiffness * scipy.sparse.diags(known.astype(np.float64))).tocsr()
    rhs = stiffness * (flat == TRIMAP_HAIR).astype(np.float64)
    jacobi = scipy.sparse.diags(1.0 / system.diagonal())
    alpha, info = scipy.sparse.linalg.bicgstab(system, rhs, M=jacobi, rtol=1e-10,
                                               maxiter=20000)
    assert info == 0
    return np.clip(alpha, 0.0, 1.0).reshape(h, w)


def test_matting_matches_a_full_knn_matting_solve(small_astronaut, astronaut_trimap):
    img, tri = small_astronaut, astronaut_trimap
    full = _full_knn_matting(img, tri)
    boxed = knn_matting_region(img, tri)
    assert boxed.dtype == np.float32 and boxed.shape == tri.shape
    assert iou(boxed, full) > 0.95
    # The values too, not only the half-way contour (0.029 measured on the band).
    band = tri == TRIMAP_UNKNOWN
    assert np.abs(boxed - full)[band].mean() < 0.05
    # A box solved at ~0.6 scale and upsampled by the guided filter agrees too.
    rows = np.flatnonzero((tri == TRIMAP_UNKNOWN).any(axis=1))
    cols = np.flatnonzero((tri == TRIMAP_UNKNOWN).any(axis=0))
    box_area = (np.ptp(rows) + 1 + 16) * (np.ptp(cols) + 1 + 16)
    scaled = knn_matting_region(img, tri, max_solve_pixels=max(1024, int(0.4 * box_area)))
    assert iou(scaled, full) > 0.95
    # Known pixels keep their values exactly.
    assert np.all(boxed[tri == 255] == 1) and np.all(boxed[tri == 0] == 0)


def test_matting_follows_a_colour_edge():
    img = np.zeros((40, 40, 3), np.uint8)
    img[:, :23] = (30, 20, 10)  # dark "hair" on the left
    img[:, 23:] = (200, 210, 220)
    tri = np.full((40, 40), 128, np.uint8)
    tri[:, :5] = 255
    tri[:, 35:] = 0
    alpha = knn_matting_region(img, tri)
    assert np.all(alpha[:, :22] > 0.9) and np.all(alpha[:, 24:] < 0.1)


def test_no_face_raises_no_face():
    from skimage import data

    with pytest.raises(NoFaceError) as info:
        auto_trimap(cv2.resize(data.coffee(), (200, 150)))
    assert info.value.code == "no_face"
    with pytest.raises(NoFaceError):
        hair_region(np.full((64, 64, 3), 128, np.uint8))


def test_hair_region_paths(small_astronaut, astronaut_trimap):
    region = hair_region(small_astronaut, trimap=astronaut_trimap)
    assert region.source == "trimap" and region.mask.dtype == bool
    np.testing.assert_array_equal(region.mask, region.alpha >= 0.5)
    r0, c0, r1, c1 = region.bbox
    assert r1 < 70 and 50 < c0 < c1 < 125

    mask = region.alpha
    from_mask = hair_region(small_astronaut, mask=mask)
    assert from_mask.source == "mask"
    assert iou(from_mask.alpha, region.alpha) > 0.8


def test_bad_trimaps_and_images(small_astronaut):
    with pytest.raises(ImageError) as info:
        hair_region(small_astronaut, trimap=np.zeros((10, 10), np.uint8))
    assert "10x10" in info.value.message and "192x192" in info.value.message
    with pytest.raises(NoHairError):
        hair_region(small_astronaut, trimap=np.full((192, 192), 128, np.uint8))
    with pytest.raises(NoHairError):
        hair_region(small_astronaut, mask=np.zeros((192, 192), bool))
    with pytest.raises(ImageError):
        hair_region(small_astronaut[:, :, 0])
    with pytest.raises(ImageError):
        knn_matting_region(small_astronaut, np.zeros((192, 191), np.uint8))


def test_half_scale_matting_matches_a_full_solve(astronaut):
    # The default (box solved at <= 256 px) solves a 512-pixel portrait's hair box at
    # about half scale; the same ratio here, on a smaller image.
    img = cv2.resize(astronaut, (384, 384), interpolation=cv2.INTER_AREA)
    tri = auto_trimap(img)
    rows = np.flatnonzero((tri == TRIMAP_UNKNOWN).any(axis=1))
    cols = np.flatnonzero((tri == TRIMAP_UNKNOWN).any(axis=0))
    long_side = max(np.ptp(rows), np.ptp(cols)) + 1 + 2 * 12  # + the default margin
    half = knn_matting_region(img, tri, max_solve_side=int(long_side // 2))
    full = knn_matting_region(img, tri, max_solve_side=None)
    assert iou(half, full) > 0.95
    assert np.abs(half - full).mean() < 0.02


def test_mediapipe_graphs_are_built_once_and_shared_by_threads(small_astronaut,
                                                               astronaut_trimap):
    from concurrent.futures import ThreadPoolExecutor

    from struct2hair import hair_region as hr

    graph, _ = hr._GRAPHS.get("face_mesh")
    with ThreadPoolExecutor(2) as pool:
        trimaps = list(pool.map(lambda _: auto_trimap(small_astronaut), range(2)))
    assert hr._GRAPHS.get("face_mesh")[0] is graph
    for tri in trimaps:
        np.testing.assert_array_equal(tri, astronaut_trimap)
    # In a forked child (another pid) the graphs are built afresh.
    hr._GRAPHS._pid = -1
    assert hr._GRAPHS.get("face_mesh")[0] is not graph
    np.testing.assert_array_equal(auto_trimap(small_astronaut), astronaut_trimap)


def test_volume_scale_widens_the_ellipse_only_for_hair_that_fills_its_rim():
    from struct2hair.hair_region import _VOLUME_MAX_SCALE, _outside_head, _volume_scale

    vv, uu = np.mgrid[-300:301, -300:301] / 100.0
    rel_up, rel_side = -vv, uu  # face heights and widths = 100 px, centre in the middle
    # An afro: hair out to 1.8 times the ellipse all round above the face's middle.
    afro = ~_outside_head(rel_up, rel_side, 1.8)
    face_area = 100.0 * 100.0
    scale = _volume_scale(afro, rel_up, rel_side, face_area)
    assert 1.5 < scale <= _VOLUME_MAX_SCALE
    # Ordinary hair ends inside the ellipse; a head behind fills one side of its rim.
    inside = ~_outside_head(rel_up, rel_side, 0.8)
    assert _volume_scale(inside, rel_up, rel_side, face_area) == 1.0
    behind = inside | (~_outside_head(rel_up, rel_side, 1.8) & (rel_side > 0.6))
    assert _volume_scale(behind, rel_up, rel_side, face_area) == 1.0
    # A picture cut off just above the face's middle shows a sliver of the rim, full of
    # hair: the rim beyond the picture is no evidence of volume.
    cut = slice(280, None)  # rows from 0.2 face heights above the middle down
    assert _volume_scale(afro[cut], rel_up[cut], rel_side[cut], face_area) == 1.0


def test_side_widening_follows_hair_past_the_ellipse_on_its_own_side():
    from struct2hair.hair_region import (
        _VOLUME_STEP,
        _outside_head,
        _side_rim_area,
        _side_widening,
    )

    vv, uu = np.mgrid[-300:301, -400:401] / 100.0
    rel_up, rel_side = -vv, uu  # face heights and widths = 100 px, centre in the middle
    face_area = 100.0 * 100.0
    inside = ~_outside_head(rel_up, rel_side, 0.8)
    assert _side_widening(inside, rel_up, rel_side, face_area, 1.0) == (1.0, 1.0)
    # Curls beside the face on the right, out to 1.2 times the ellipse there: widened
    # by two steps (1.32, whose rim is still full), not the third (1.52, empty).
    mop = inside | (~_outside_head(rel_up, rel_side, 1.0, (1.0, 1.2)) & (rel_side > 0))
    left, right = _side_widening(mop, rel_up, rel_side, face_area, 1.0)
    assert left == 1.0 and right == pytest.approx(_VOLUME_STEP ** 2)
    # Never past the widest ellipse, counting the global scale (1.5 * 1.32 <= 2).
    wide = np.ones_like(inside)
    assert _side_widening(wide, rel_up, rel_side, face_area, 1.5) == pytest.approx(
        (_VOLUME_STEP ** 2, _VOLUME_STEP ** 2))
    # A head behind above the face, however far it reaches, widens neither side.
    behind = inside | (~_outside_head(rel_up, rel_side, 1.8) & (rel_up > 0.6))
    assert _side_widening(behind, rel_up, rel_side, face_area, 1.0) == (1.0, 1.0)
    # The same curls with the picture cut off beside the face: the rim beyond it counts
    # as no hair, so a sliver of hair at the picture's edge widens nothing.
    edge = slice(None, 525)  # columns up to 1.25 face widths right of the middle
    assert _side_widening(mop[:, edge], rel_up[:, edge], rel_side[:, edge], face_area,
                          1.0)[1] == 1.0
    # The rim's area against the rim's pixels counted on a grid 1000 to a face unit.
    fv, fu = np.mgrid[-500:501, 0:1500] / 1000.0
    rim = ~_outside_head(fv, fu, 1.0) & _outside_head(fv, fu, 0.9) & (np.abs(fv) < 0.5)
    assert _side_rim_area(1.0, 1.0) == pytest.approx(rim.sum() / 1e6, rel=0.01)


def test_an_afro_is_found_past_the_ellipse_around_the_face(monkeypatch):
    """The ellipse that keeps a person behind out cut the volume of an afro: the tune
    set's afros (master seed 1) kept 76 % of their hair, 98 % with the rim rule.  A big
    afro (an 18 cm ball: a short one stays inside the ellipse)."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth, render_strands

    head, size = standard_head(), 384
    camera = eval_camera(size)
    strands, _ = generate_hairstyle("afro", head, seed=7, n_strands=3000,
                                    params={"puff_radius": 0.18})
    image = render_strands(strands, camera.P, size, head=head, seed=2, face_features=True,
                           background=np.array([200, 205, 215], np.uint8))
    truth = hair_region_mask(render_ground_truth(strands, camera.P, size, head=head).mask)
    region = hair_region(image)
    assert (region.mask & truth).sum() > 0.93 * truth.sum()
    assert iou(region.mask, truth) > 0.9
    # Without the rule (the ellipse kept at its size) the volume is cut.
    import struct2hair.hair_region as hair_region_module

    monkeypatch.setattr(hair_region_module, "_VOLUME_RIM_SHARE", 2.0)  # never filled
    cut = hair_region(image)
    assert (cut.mask & truth).sum() < 0.9 * truth.sum()


def test_hanging_hair_keeps_long_hair_and_drops_what_only_touches_it():
    from struct2hair.hair_region import _hanging_hair

    hair = np.zeros((60, 40), bool)
    hair[:20, 5:35] = True  # above the chin
    hair[20:55, 5:10] = True  # a lock hanging straight down
    hair[40:55, 10:38] = True  # dark clothes touching the lock's lower end
    below = np.zeros_like(hair)
    below[20:] = True
    out = _hanging_hair(hair, below, drift=1)
    assert out[:20].sum() == hair[:20].sum()
    assert out[20:55, 5:10].all()
    # Drift of one pixel per row: the clothes' far side is not reached.
    assert not out[40:55, 30:38].any()


def test_main_person_and_fringe_keep_only_what_joins_the_face():
    from struct2hair.hair_region import _fringe_from_hairline, _main_person

    oval = np.zeros((50, 60), bool)
    oval[15:40, 20:40] = True
    person = np.zeros_like(oval)
    person[10:50, 15:45] = True  # the portrait's subject, around the face
    person[0:8, 50:60] = True  # someone behind, apart from the face
    main = _main_person(person, oval)
    assert main[10:50, 15:45].all() and not main[0:8, 50:60].any()

    hair = np.zeros_like(oval)
    hair[5:15, 15:45] = True  # above the forehead
    hair[15:20, 25:35] = True  # a fringe falling from it
    hair[24:26, 22:28] = True  # an eyebrow, apart from the hairline
    upper = np.zeros_like(oval)
    upper[:20] = True
    kept = _fringe_from_hairline(hair, oval, upper)
    assert kept[15:20, 25:35].all() and kept[5:15].sum() == hair[5:15].sum()
    assert not kept[24:26, 22:28].any()



def _stripes(shape, wavelength: float, contrast: float, angle_deg: float = 60.0) -> np.ndarray:
    """Grey strands: a sinusoid of ``wavelength`` px across ``angle_deg``, RGB uint8."""
    v, u = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    a = np.deg2rad(angle_deg)
    grey = 120 + contrast * np.sin(2 * np.pi * (u * np.cos(a) + v * np.sin(a)) / wavelength)
    return np.repeat(grey[..., None], 3, axis=2).clip(0, 255).astype(np.uint8)


def test_strands_over_the_face_are_told_from_smooth_skin_by_their_texture():
    from struct2hair.hair_region import _strands_over_face

    img = np.full((120, 160, 3), 190, np.uint8)  # smooth skin
    img[:40] = _stripes((40, 160), 8.0, 40.0)  # the hair above the face: the seeds
    img[40:80, :80] = _stripes((40, 80), 8.0, 36.0, 100.0)  # a fringe: fainter, other angle
    noise = np.random.default_rng(0).normal(0, 2, (40, 80, 3))
    img[40:80, 80:] = (img[40:80, 80:] + noise).clip(0, 255).astype(np.uint8)
    seeds = np.zeros(img.shape[:2], bool)
    seeds[5:35, 10:150] = True
    zone = np.zeros_like(seeds)
    zone[45:75, 10:150] = True  # fringe on the left, skin (with sensor noise) on the right
    found = _strands_over_face(img, zone, seeds)
    assert found[50:75, 15:65].mean() > 0.9
    assert found[45:75, 90:150].mean() < 0.02
    assert not found[~zone].any()
    # Seeds without strand texture give no reference: nothing is called strands.
    flat = img.copy()
    flat[:40] = 60
    assert not _strands_over_face(flat, zone, seeds).any()


def test_eye_sockets_cover_brow_to_eye_not_the_cheek():
    from struct2hair.hair_region import _IBUG_BROW_LINES, _IBUG_EYES, _eye_sockets, _Face
    from struct2hair.landmarks import MESH_TO_IBUG

    points = np.zeros((468, 2))
    ibug = np.zeros((68, 2))
    for brow, eye, centre in zip(_IBUG_BROW_LINES, _IBUG_EYES, (60.0, 140.0), strict=True):
        ibug[list(brow)] = np.c_[np.linspace(centre - 25, centre + 25, 5), np.full(5, 70.0)]
        ibug[list(eye)] = np.c_[centre + 15 * np.cos(np.linspace(0, 2 * np.pi, 6, False)),
                                100 + 5 * np.sin(np.linspace(0, 2 * np.pi, 6, False))]
    points[list(MESH_TO_IBUG)] = ibug
    face = _Face(oval=np.zeros((36, 2)), top=np.array([100.0, 20.0]),
                 chin=np.array([100.0, 220.0]), cheeks=np.zeros((1, 2)), points=points)
    sockets = _eye_sockets(face, (240, 200), face.height)
    assert sockets[85, 60] and sockets[85, 140]  # between each brow and its eye
    assert not sockets[150, 60] and not sockets[40, 100]  # the cheek, the forehead


# --------------------------------------------------------------------------- headwear
@pytest.fixture(scope="module")
def synthetic_bob():
    """A rendered portrait (painted face, brown bob) at 384 px, and its hair region."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth, render_strands

    head, size = standard_head(), 384
    camera = eval_camera(size)
    strands, _ = generate_hairstyle("bob", head, seed=5, n_strands=3000)
    image = render_strands(strands, camera.P, size, head=head,
                           background=np.array([190, 200, 210], np.uint8), seed=1,
                           face_features=True)
    gt = hair_region_mask(render_ground_truth(strands, camera.P, size, head=head).mask)
    return image, gt, camera.project(head.landmarks)


def _draw_hat(image, gt, landmarks, seed=0, felt_rgb=(150, 40, 45), band_rgb=None):
    """A felt hat (crown and brim, red unless ``felt_rgb`` says otherwise, with fine
    isotropic noise) over the top of the hair; with ``band_rgb`` a band of that colour
    round the crown just above the brim, parting the two.  Returns the picture, the hat's
    mask and the band's."""
    brow, chin = landmarks[17:27, 1].mean(), landmarks[8, 1]
    fh, cx = chin - brow, landmarks[27, 0]
    top = np.flatnonzero(gt.any(axis=1))[0]
    line = int(brow - 0.45 * fh)
    hat = np.zeros(gt.shape, np.uint8)
    cv2.ellipse(hat, (int(cx), line), (int(0.75 * fh), int(line - top + 8)), 0, 180, 360, 1, -1)
    cv2.ellipse(hat, (int(cx), line), (int(1.05 * fh), int(0.12 * fh)), 0, 0, 360, 1, -1)
    hat = hat.astype(bool)
    noise = cv2.GaussianBlur(np.random.default_rng(seed).normal(0, 12, gt.shape).astype(
        np.float32), (0, 0), 2)
    felt = np.clip(np.array(felt_rgb, np.float32) + noise[..., None], 0, 255)
    out = image.copy()
    out[hat] = felt[hat].astype(np.uint8)
    if band_rgb is None:
        return out, hat
    rows = np.arange(gt.shape[0])[:, None]
    band = hat & (rows >= line - 0.22 * fh) & (rows < line - 0.12 * fh)
    out[band] = np.clip(np.array(band_rgb, np.float32) + noise[band][:, None], 0, 255
                        ).astype(np.uint8)
    return out, hat, band


def test_a_hat_over_the_hair_is_not_hair(synthetic_bob):
    image, gt, landmarks = synthetic_bob
    with_hat, hat = _draw_hat(image, gt, landmarks)
    region = hair_region(with_hat)
    assert (region.mask & hat).sum() < 0.02 * hat.sum()
    assert region.headwear is not None and (region.headwear & hat).sum() > 0.8 * hat.sum()
    assert any(w.startswith("headwear_excluded") for w in region.warnings)
    # The hair the hat leaves visible is still found.
    visible = gt & ~hat
    assert (region.mask & visible).sum() / (region.mask | visible).sum() > 0.7
    # The colour classification alone (the code before) took the hat for hair.
    assert (hair_region(with_hat, refine=False).mask & hat).sum() > 0.5 * hat.sum()


def test_a_hat_band_of_the_hairs_colour_does_not_part_the_brim_from_the_hat(synthetic_bob):
    """A band of the hair's colour round a hat is the hat's too (the regression check:
    before the band rule 1 % of it was headwear), and the brim under it stays hat.  In
    this drawing the crown's seeds reach below the band, so the brim was joined before
    too; the next test parts a brim from the seeds."""
    image, gt, landmarks = synthetic_bob
    hair_rgb = np.median(image[gt], axis=0)
    with_hat, hat, band = _draw_hat(image, gt, landmarks, band_rgb=hair_rgb)
    brim = hat & ~band & (np.arange(gt.shape[0])[:, None] > np.flatnonzero(band.any(1))[-1])
    region = hair_region(with_hat)
    assert (region.mask & hat).sum() < 0.02 * hat.sum()
    assert (region.headwear & brim).sum() > 0.9 * brim.sum()
    assert (region.headwear & band).sum() > 0.8 * band.sum()
    visible = gt & ~hat
    assert (region.mask & visible).sum() / (region.mask | visible).sum() > 0.7


def test_the_whole_hat_joins_pieces_a_band_apart():
    """A fedora's dark band parts its brim from its crown (celeb1k_28438 under
    ../shared): the brim, apart from the crown's seeds, was left among the hair and
    grown into by the graph cut.  Pieces of the hat's colour within _HAT_BAND face
    heights of the crown's hat, and the band between them, are the hat; a piece
    farther off is not."""
    from struct2hair.hair_region import _HAT_BAND, _whole_hat

    face_height = 100.0
    worn = np.zeros((200, 300), bool)
    worn[20:60, 100:200] = True  # the crown
    gap = int(0.6 * _HAT_BAND * face_height)
    worn[60 + gap:60 + gap + 12, 40:260] = True  # the brim, under the band
    worn[150:170, 10:40] = True  # something of the hat's colour far below
    anchor = np.zeros_like(worn)
    anchor[25:35, 130:170] = True  # the crown's seeds
    hat = _whole_hat(worn, anchor, face_height)
    assert hat[61 + gap:59 + gap + 12, 42:258].all()  # the brim
    assert hat[60:60 + gap, 110:190].all()  # the band
    assert not hat[150:170, 10:40].any()
    assert not hat[:15].any() and not hat[90:140].any()
    # Without the band's reach, the brim is lost (the rule before).
    from struct2hair.hair_region import _clean_hair_mask

    assert not _clean_hair_mask(worn, anchor, face_height)[60 + gap + 2:60 + gap + 10].any()


def test_no_hat_no_headwear(synthetic_bob):
    image, gt, _ = synthetic_bob
    region = hair_region(image)
    assert not region.headwear.any() and not region.warnings
    assert (region.mask & gt).sum() / (region.mask | gt).sum() > 0.8


def test_excluded_headwear_is_drawn_in_its_own_colour(synthetic_bob):
    from struct2hair.sketch import EXCLUDED_COLOR, draw_strands
    from struct2hair.strands import Strands

    image, gt, landmarks = synthetic_bob
    with_hat, hat = _draw_hat(image, gt, landmarks)
    empty = Strands.from_array(np.zeros((0, 2, 2)))
    picture = draw_strands(with_hat, empty, excluded=hat)
    assert (picture[hat] == np.array(EXCLUDED_COLOR, np.uint8)).all(axis=1).mean() > 0.3
    assert not (picture[~hat] == np.array(EXCLUDED_COLOR, np.uint8)).all(axis=1).any()


# --------------------------------------------------------------------------- refinement
def _render(family: str, colour: str, yaw: float, background) -> tuple:
    """A rendered portrait of a library hairstyle at 384 px and its hair truth."""
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle

    strands, _ = generate_hairstyle(family, standard_head(), seed=5, n_strands=3000)
    return _render_strands(strands, colour, yaw, background)


def _render_strands(strands, colour="#5c3d26", yaw=0.0, background=(190, 200, 210)) -> tuple:
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.head import standard_head
    from struct2hair.render import render_ground_truth, render_strands

    head, size = standard_head(), 384
    camera = eval_camera(size, yaw_deg=yaw)
    image = render_strands(strands, camera.P, size, head=head, seed=3, face_features=True,
                           background=np.array(background, np.uint8), hair_color=colour)
    truth = hair_region_mask(render_ground_truth(strands, camera.P, size, head=head).mask)
    return image, truth


def test_a_receding_hairline_leaves_the_scalp_out():
    """The crown's seeds fall on bare scalp: the bare-scalp test compares with the hair
    seeds least like skin, so the scalp is not hair (the colour labels alone: IoU 0.53)."""
    image, truth = _render("receding", "#b3b3b3", 0.0, (190, 200, 210))
    assert iou(hair_region(image).mask, truth) > 0.85  # measured 0.94
    assert iou(hair_region(image, refine=False).mask, truth) < 0.7


def test_long_hair_over_the_chest_is_not_taken_for_clothes():
    """The clothes are sampled below the chin, where long hair hangs: hair-like samples
    are left out of the clothes model (before: the lower half was lost, IoU 0.46)."""
    image, truth = _render("long_wavy", "#5c3d26", -25.0, (230, 225, 215))
    assert iou(hair_region(image).mask, truth) > 0.75  # measured 0.83
    assert iou(hair_region(image, refine=False).mask, truth) < 0.6


def test_short_red_hair_is_not_headwear():
    """Short hair shows ears and skin among the temples' seeds; the crown is compared with
    the temples' hair least like skin, so red hair is not taken for a hat."""
    image, truth = _render("short_straight", "#99331a", 0.0, (190, 200, 210))
    region = hair_region(image)
    assert not region.warnings
    assert iou(region.mask, truth) > 0.85  # measured 0.95


def test_a_sleek_cap_with_skin_between_its_temple_strands_is_not_headwear():
    """Hair combed sleek to a ponytail leaves the temples a few strands over skin, so the
    temples' seeds have nearly the skin's colour and differ from the dense crown by more
    than a hat's colour step (47.9 here, over _HEADWEAR_DE): the whole crown was taken for
    a hat and the portrait for ``no_hair``.  Temples on the way from the skin's colour to
    the crown's leave the decision to the texture, which shows strands."""
    image, truth, _ = _sleek_ponytail()
    region = hair_region(image)
    assert not region.headwear.any()
    assert iou(region.mask, truth) > 0.75  # measured 0.84


def test_a_hat_over_a_sleek_cap_is_still_headwear(monkeypatch):
    """Temples thinned over skin send a large colour step to the texture tests; a dark
    brown felt hat drawn over the same sleek cap (its colour, too, on the way from the
    skin's to the hair's) has no strand texture there and is still headwear: it hides
    the whole cap, so the portrait is ``no_hair`` naming the headwear."""
    import struct2hair.hair_region as hair_region_module

    image, truth, landmarks = _sleek_ponytail()
    with_hat, hat = _draw_hat(image, truth, landmarks, felt_rgb=(60, 40, 30))
    answers = []
    real = hair_region_module._thinned_over_skin

    def recorded(*colours):
        answers.append(real(*colours))
        return answers[-1]

    # The premise: the colour step alone would have made the crown a hat, and the
    # temples' colour sends it to the texture tests instead.
    monkeypatch.setattr(hair_region_module, "_thinned_over_skin", recorded)
    with pytest.raises(NoHairError) as info:
        hair_region(with_hat)
    assert answers == [True]
    assert info.value.details["headwear_px"] > 0.8 * hat.sum()


def _sleek_ponytail():
    """One case of the tuning set (master seed 1, case_016), rendered as make_eval_set
    does: a ponytail combed sleek, its temples a few strands over skin (512 px)."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth, render_strands

    head = standard_head()
    strands, _ = generate_hairstyle("ponytail", head, seed=910016, n_strands=6000)
    camera = eval_camera(512, yaw_deg=10.656809228612104, pitch_deg=3.6128349617766844)
    image = render_strands(strands, camera.P, 512, head=head, seed=910016, face_features=True,
                           background=np.array([221, 224, 176], np.uint8))
    truth = hair_region_mask(render_ground_truth(strands, camera.P, 512, head=head).mask)
    return image, truth, camera.project(head.landmarks)


def test_temples_thinned_over_skin_lie_between_the_skin_and_the_crown():
    from struct2hair.hair_region import _thinned_over_skin

    skin, crown = np.array([70.0, 15.0, 20.0]), np.array([25.0, 8.0, 12.0])
    assert _thinned_over_skin(skin + 0.3 * (crown - skin), crown, skin)
    assert _thinned_over_skin(skin + np.array([0.5, 1.0, -1.0]), crown, skin)  # skin alone
    # Temples of another colour (bluish grey against a brown crown): off the line.
    assert not _thinned_over_skin(np.array([60.0, -10.0, -25.0]), crown, skin)
    # Darker than the crown itself is not the crown's hair thinned over skin.
    assert not _thinned_over_skin(skin + 1.6 * (crown - skin), crown, skin)
    assert not _thinned_over_skin(skin, skin, skin)


def test_thin_locks_keep_a_core_of_sure_hair():
    from struct2hair.hair_region import _thin_core

    hair = np.zeros((80, 80), bool)
    hair[10:70, 10:16] = True  # a lock 6 px wide
    hair[10:70, 40:75] = True  # a wide mass
    core = _thin_core(hair, band_px=8)
    assert core[20:60, 12:14].all()  # the lock's middle line
    assert not core[:, :10].any() and not core[:, 16:40].any()
    assert not core[30:50, 50:65].any()  # deep inside the mass the erosion already is sure


def test_hair_hidden_under_a_cap_is_no_hair_naming_the_headwear(grace_hopper_path):
    """grace_hopper: the whole cap is headwear (its navy felt wins the clothes model, the
    embroidery the hat's), and what is left beside it is too thin a band for sure hair:
    ``no_hair`` naming the headwear (which the pipeline keeps as ``no_hair``), not the
    plain "too thin" of a bald head."""
    from struct2hair.image_io import load_portrait

    with pytest.raises(NoHairError, match="excluded as headwear") as info:
        hair_region(load_portrait(grace_hopper_path))
    assert info.value.details["headwear_px"] > 10_000


@pytest.mark.parametrize("colour", ["#5c3d26", "#b3b3b3", "#d8b070"])
def test_a_bald_heads_thin_horseshoe_is_hair(colour, monkeypatch):
    """A bald head's horseshoe seen from the front is a few pixels wide above the ears,
    so no sure hair survived the trimap's erosion and the automatic region was
    ``no_hair`` (so the pipeline's empty ``bald`` hairstyle) on every one of these
    renders; its thin core, where it is not the face's skin in shade, is sure hair now
    (brown, grey and blond: measured IoU 0.61, 0.68, 0.75)."""
    from struct2hair import hair_region as module

    image, truth = _render("bald_sides", colour, 10.0, (190, 200, 210))
    region = hair_region(image)
    assert iou(region.mask, truth) > 0.5
    assert (region.mask & ~truth).sum() < 0.3 * region.mask.sum()
    with monkeypatch.context() as patch:  # without the thin core: the old no_hair
        patch.setattr(module, "_THIN_HAIR_MIN_PX", np.inf)
        with pytest.raises(NoHairError, match="too thin"):
            hair_region(image)


def test_skin_in_shade_is_not_thin_hair(monkeypatch):
    """The chromaticity test is what keeps a shaved head bald: its shaded side, which the
    colour classification takes for a strip of hair beside the ear, has the face's
    chromaticity; with the test off (a threshold of 0) it would be hair."""
    from struct2hair import hair_region as module
    from struct2hair.strands import Strands

    image, _ = _render_strands(Strands.empty(3))
    ok, jpeg = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 75])
    noisy = np.clip(image + np.random.default_rng(0).normal(0, 4, image.shape), 0, 255)
    for photo in (image, noisy.astype(np.uint8), cv2.imdecode(jpeg, 1)[..., ::-1].copy()):
        with pytest.raises(NoHairError, match="too thin|skin in shade"):  # noise, JPEG too
            hair_region(photo)
    with monkeypatch.context() as patch:
        patch.setattr(module, "_THIN_HAIR_CHROMA", 0.0)
        assert hair_region(image).mask.sum() > 100


def test_a_bald_heads_thin_horseshoe_is_reconstructed_not_an_empty_hairstyle():
    """The pipeline on that render (automatic region and camera): a horseshoe from the
    sides and back, the crown bare (measured: front IoU 0.52, the highest root 4 cm
    below the scalp's top), not the empty hairstyle of a bald head."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.head import standard_head
    from struct2hair.pipeline import Pipeline
    from struct2hair.render import render_ground_truth

    image, truth = _render("bald_sides", "#5c3d26", 10.0, (190, 200, 210))
    head = standard_head()
    result = Pipeline(head=head, options={"method": "fitted", "n_strands": 3000}).run(image)
    assert len(result.strands) == 3000
    shown = hair_region_mask(render_ground_truth(result.strands, eval_camera(384, yaw_deg=10.0).P,
                                                 384, head=head).mask)
    assert iou(shown, truth) > 0.4
    assert result.strands.roots[:, 1].max() < head.roots[:, 1].max() - 0.025


@pytest.mark.parametrize("background", [(40, 40, 45), (230, 220, 200)])
def test_a_bald_heads_shaded_side_is_not_hair(background):
    """On a dark or a cream background the shaded side of a bald head is thick enough
    for sure hair, and the pipeline grew a retrieved hairstyle there (3,000 strands);
    it is the face's skin in shade (under 10 % of it unlike the face's chromaticity), so
    no hair, and the pipeline's empty ``bald`` hairstyle."""
    from struct2hair.pipeline import Pipeline
    from struct2hair.strands import Strands

    image, _ = _render_strands(Strands.empty(3), background=background)
    with pytest.raises(NoHairError, match="skin in shade") as info:
        hair_region(image)
    assert info.value.details["shaded_skin_px"] > 500
    result = Pipeline(options={"method": "fitted", "n_strands": 2000}).run(image)
    assert len(result.strands) == 0
    assert any(w.startswith("bald:") for w in result.warnings)


def test_a_skin_coloured_crown_is_not_headwear():
    """A shaved head lit from above: the crown differs from the shaded temples like a hat
    would, but it has the colour of the face's skin, so it is bare scalp, not headwear
    (no hair: plain ``no_hair``, which the pipeline turns into ``bald``)."""
    from struct2hair.strands import Strands

    image, _ = _render_strands(Strands.empty(3))
    with pytest.raises(NoHairError) as info:
        hair_region(image)
    assert not info.value.details.get("headwear_px")


def _painted_ears(image, truth) -> tuple:
    """Two ear ellipses just outside jaw points 1 and 15 of the rendered head (from the
    brows to below the nose), less the hair truth, and the colour of the face's skin
    at a cheek beside them: ``(ears mask, skin RGB)``."""
    from struct2hair.eval_set import eval_camera
    from struct2hair.head import standard_head

    size = image.shape[0]
    lm = eval_camera(size).project(standard_head().landmarks)
    brow, nose = lm[17:27, 1].mean(), lm[33, 1]
    ears = np.zeros(truth.shape, np.uint8)
    for j, sgn in ((1, -1), (15, 1)):
        centre = (int(lm[j, 0] + sgn * 0.02 * size), int((brow + nose) / 2 + 0.01 * size))
        cv2.ellipse(ears, centre, (int(0.035 * size), int(0.6 * (nose - brow))), 0, 0, 360, 1,
                    -1)
    r, c = int(lm[29, 1]), int(lm[2, 0])
    skin = np.median(image[r - 3:r + 3, c + 15:c + 25].reshape(-1, 3), axis=0)
    return ears.astype(bool) & ~truth, skin


def test_skin_coloured_ears_beside_the_face_are_not_hair():
    """Short hair leaves the ears visible beside the face, among the temples' hair seeds,
    so the hair model learns their colour: in the ear zones (outside the jaw line, from
    the brows to the nose base) what is more skin-like than the hair sampled away from
    the ears, and joined to the face, is not hair (the code before kept 452 px of the
    left ear as hair)."""
    image, truth = _render("short_straight", "#5c3d26", 0.0, (190, 200, 210))
    ears, skin = _painted_ears(image, truth)
    # The face's skin (a cheek), shaded as an ear beside the head is.
    with_ears = image.copy()
    with_ears[ears] = np.clip(0.7 * skin + np.array([12, -4, -4]), 0, 255).astype(np.uint8)
    region = hair_region(with_ears)
    assert (region.mask & ears).sum() < 0.02 * ears.sum()  # measured 0 of 2,400
    assert iou(region.mask, truth) > 0.9  # measured 0.95 (before: 0.88)


def test_shaded_folded_ears_beside_near_black_hair_are_not_hair(monkeypatch):
    """An ear in shade, with folds, beside near-black hair: neither as smooth as the
    cheeks nor well explained by the face's skin model, so the likelihood test keeps it
    as hair; it still lies nearer the face's colour than the hair's, in chromaticity and
    in full CIELAB alike, so it is not hair.  Without that second test 59 % of the ears
    stay (measured 1,406 of 2,400 px; with it 0).  (Beside grey or mid-brown hair the
    same ears were measured to stay under both tests, 1,663 and 1,930 px: in shade
    their lightness is the hair's; a limit, not asserted.)"""
    from struct2hair import hair_region as region_module

    image, truth = _render("short_straight", "#1c1410", 0.0, (30, 40, 60))
    ears, skin = _painted_ears(image, truth)
    size = image.shape[0]
    # Folds: the ear's lightness swings between 45 % and 95 % of the cheek's in ridges
    # 3 px apart, reddened as ears are.
    rows, _ = np.mgrid[0:size, 0:size]
    shade = 0.7 + 0.25 * np.sin(rows * 2 * np.pi / 6.0)
    with_ears = image.astype(np.float64)
    with_ears[ears] = shade[ears, None] * (skin + np.array([16.0, -6.0, -8.0]))
    with_ears = np.clip(with_ears, 0, 255).astype(np.uint8)
    kept = (hair_region(with_ears).mask & ears).sum()
    monkeypatch.setattr(region_module, "_nearer_skin_at_any_lightness",
                        lambda lab, region, *args: np.zeros(region.shape, bool))
    kept_before = (hair_region(with_ears).mask & ears).sum()
    assert kept < 0.05 * ears.sum(), (kept, kept_before, ears.sum())
    assert kept_before > 0.2 * ears.sum(), (kept, kept_before, ears.sum())


def test_nearer_skin_at_any_lightness_known_answers():
    """The ear test's colour rule on flat patches: a shaded reddish ear beside black hair
    and an ear beside grey hair of its own lightness are skin-like; the black hair, the
    grey hair and a dark-brown pixel whose chromaticity alone is nearer the skin (but
    whose lightness is the hair's) are not; beside hair of the skin's own chromaticity
    the lightness decides alone, and says nothing where the two are nearly as light."""
    from struct2hair.hair_region import _nearer_skin_at_any_lightness

    face = np.array([146.0, 145.0, 140.0])
    patches = {"ear_in_shade": (120, 157, 144), "black_hair": (5, 130, 129),
               "grey_ear": (133, 147, 148), "grey_hair": (133, 128, 128),
               "dark_brown": (30, 140, 138)}
    lab = np.zeros((30, 5 * 30, 3), np.uint8)
    for i, value in enumerate(patches.values()):
        lab[:, 30 * i:30 * (i + 1)] = value
    everywhere = np.ones(lab.shape[:2], bool)

    def skin_like(hair):
        out = _nearer_skin_at_any_lightness(lab, everywhere, face, np.array(hair, float),
                                            20.0)
        return {name: bool(out[:, 30 * i + 15].all()) for i, name in enumerate(patches)}

    beside_black = skin_like(patches["black_hair"])
    assert beside_black["ear_in_shade"] and not beside_black["black_hair"]
    assert not beside_black["dark_brown"]  # chroma alone: 5.4 from the skin's, 13.5 the hair's
    beside_grey = skin_like(patches["grey_hair"])
    assert beside_grey["grey_ear"] and not beside_grey["grey_hair"]
    # Hair of the face's hue, 100 units darker: what lies nearer the face's lightness
    # (the shaded ear at 120, the grey patches at 133) is skin-like, the black hair and
    # the dark brown (30) are not.
    same_chroma = _nearer_skin_at_any_lightness(lab, everywhere, face, face - [100, 0, 0],
                                                20.0)
    by_patch = {name: bool(same_chroma[:, 30 * i + 15].all()) for i, name in enumerate(patches)}
    assert by_patch == {"ear_in_shade": True, "black_hair": False, "grey_ear": True,
                        "grey_hair": True, "dark_brown": False}
    # Only 20 units darker (light brown curls beside the face): nothing to tell them by.
    nearly_as_light = _nearer_skin_at_any_lightness(lab, everywhere, face,
                                                    face - [20, 0, 0], 20.0)
    assert not nearly_as_light.any()


def test_a_shaded_ear_beside_brown_hair_of_the_skins_hue_is_not_hair(monkeypatch):
    """The renderer's brown hair has the face's own chromaticity (a*, b* within 1 unit),
    only darker, so the ear rule's chromaticity test cannot compare them; a shaved head
    turned 10° leaves its far ear in shade, which the hair model took for hair.  The
    lightness alone tells it (on the tune set's 512² renders skin 167-171, hair 46-85,
    the ear about 130 in 8-bit L): with that fallback off, 228 px of this ear stayed
    hair (measured; 34 with it)."""
    from struct2hair import hair_region as region_module

    image, truth = _render("shaved", "#5c3d26", -10.0, (190, 200, 210))
    region = hair_region(image)
    spill, missed = (region.mask & ~truth).sum(), (truth & ~region.mask).sum()
    monkeypatch.setattr(region_module, "_EAR_MIN_LIGHTNESS_GAP", np.inf)
    before = hair_region(image)
    spill_before = (before.mask & ~truth).sum()
    missed_before = (truth & ~before.mask).sum()
    assert spill < 0.02 * truth.sum(), (spill, spill_before)  # measured 34 of 3,980
    assert spill_before > 4 * spill, (spill, spill_before)  # measured 228
    assert missed <= missed_before + 0.01 * truth.sum(), (missed, missed_before)  # 231, 213


def test_a_hat_on_a_head_without_visible_hair_is_no_hair_naming_the_headwear(synthetic_bob):
    """A felt hat over a head that shows no hair: the hat is not hair, and the error says
    the hair is hidden under headwear (``headwear_px``), so that the pipeline keeps it as
    ``no_hair`` instead of calling the head bald."""
    from struct2hair.strands import Strands

    _, gt, landmarks = synthetic_bob
    bald, _ = _render_strands(Strands.empty(3))
    with_hat, hat = _draw_hat(bald, gt, landmarks)
    with pytest.raises(NoHairError, match="excluded as headwear") as info:
        hair_region(with_hat)
    assert info.value.details["headwear_px"] > 0.5 * hat.sum()


def test_a_person_the_segmentation_loses_is_found_before_a_plain_backdrop(synthetic_bob,
                                                                          monkeypatch):
    """When the person segmentation comes back without the face (mediapipe's selfie model
    did so on a rendered head before a pink backdrop of about its skin's colour, and on
    one with a hat drawn on), the person is what is unlike a plain backdrop: the hair is
    found as well as with the segmentation.  Before a backdrop of many colours there is
    nothing to fall back on: the error says the person was lost, and the pipeline keeps
    it as ``no_hair`` instead of reconstructing a bald head.  The fallback is named in
    the region's warnings (``person_from_backdrop``)."""
    from struct2hair import hair_region as module
    from struct2hair.pipeline import Pipeline

    image, truth, _ = synthetic_bob
    normal = hair_region(image)
    assert not any(w.startswith("person_from_backdrop") for w in normal.warnings)
    monkeypatch.setattr(module, "person_mask",
                        lambda img: np.zeros(img.shape[:2], np.float32))
    fallback = hair_region(image)
    assert iou(fallback.mask, truth) > 0.9 and iou(fallback.mask, normal.mask) > 0.95
    assert [w for w in fallback.warnings if w.startswith("person_from_backdrop")]

    # The same portrait before a backdrop of random colours (the person left as it was).
    busy = image.copy()
    backdrop = np.all(image == np.array([190, 200, 210], np.uint8), axis=2)
    assert backdrop.mean() > 0.5
    noise = np.random.default_rng(0).integers(0, 256, image.shape, dtype=np.uint8)
    busy[backdrop] = noise[backdrop]
    with pytest.raises(NoHairError, match="could not be told from the background") as info:
        hair_region(busy)
    assert info.value.details == {"person_lost": True}
    with pytest.raises(NoHairError, match="could not be told from the background"):
        Pipeline(options={"n_strands": 1000, "method": "fitted"}).run(busy)


def test_a_plain_backdrop_is_told_from_the_person_and_a_busy_one_is_not():
    """Known answers of the fallback's backdrop rule: a flat backdrop with a disc of
    another colour (and a hole of the backdrop's colour inside it) gives the disc, hole
    filled; a backdrop whose border spreads over many colours gives nothing."""
    from struct2hair.hair_region import _unlike_plain_backdrop

    img = np.full((100, 100, 3), (200, 170, 170), np.uint8)
    yy, xx = np.mgrid[:100, :100]
    disc = (yy - 50) ** 2 + (xx - 50) ** 2 < 30 ** 2
    img[disc] = (210, 180, 150)                      # skin, ~14 Lab units away
    img[(yy - 50) ** 2 + (xx - 50) ** 2 < 5 ** 2] = (200, 170, 170)
    person = _unlike_plain_backdrop(img)
    np.testing.assert_array_equal(person, disc)
    img[:10] = np.random.default_rng(1).integers(0, 256, (10, 100, 3), dtype=np.uint8)
    assert _unlike_plain_backdrop(img) is None


def _paint_lock_beside_the_eye(image, truth):
    """A lock of the render's own hair falling from the hairline past the outer corner of
    the left eye (in the picture) to the nose base's height: (portrait, lock mask, the
    other eye's box)."""
    from struct2hair.eval_set import eval_camera
    from struct2hair.head import standard_head

    size = image.shape[0]
    lm = eval_camera(size).project(standard_head().landmarks)
    x = lm[36, 0] - 0.025 * size  # beside the eye's outer corner
    top, bottom = (x + 0.03 * size, lm[19, 1] - 0.12 * size), (x, lm[33, 1])
    lock = np.zeros(truth.shape, np.uint8)
    cv2.line(lock, tuple(int(v) for v in top), tuple(int(v) for v in bottom), 1,
             int(0.035 * size))
    lock = lock.astype(bool) & ~truth
    # Strand texture and colour from the bob's side hair on the same row, moved across.
    painted = image.copy()
    for r in np.flatnonzero(lock.any(axis=1)):
        side = np.flatnonzero(truth[r, : truth.shape[1] // 2])
        cols = np.flatnonzero(lock[r])
        assert side.size >= 4, "the lock's rows must have side hair to copy"
        painted[r, cols] = image[r, side[(cols - cols[0]) % side.size]]
    other = lm[42:48]
    box = (slice(int(other[:, 1].min()) - 2, int(other[:, 1].max()) + 3),
           slice(int(other[:, 0].min()) - 2, int(other[:, 0].max()) + 3))
    return painted, lock, box


def test_a_lock_over_the_face_is_hair():
    """Hair falling from the hairline over the temple and the cheek, inside the face oval
    below the forehead: where its colour alone says hair (by 2 nats) and it is joined to
    the hairline it is hair (the code before looked for a fringe only above the eyes, and
    the graph cut's "inner face" label removed what the colour had found there)."""
    image, truth = _render("bob", "#5c3d26", 0.0, (190, 200, 210))
    painted, lock, other_eye = _paint_lock_beside_the_eye(image, truth)
    region = hair_region(painted)
    lower = lock & (np.arange(lock.shape[0])[:, None] > np.median(np.nonzero(lock)[0]))
    assert (region.mask & lower).sum() > 0.8 * lower.sum()  # measured 1.0 (before: 0.006)
    assert not region.mask[other_eye].any()  # the uncovered eye stays skin
    assert iou(region.mask, truth | lock) > 0.9  # measured 0.94 (before: 0.87)


def test_the_light_ends_of_hair_against_a_dark_background_are_kept():
    """Blonde hair against a dark background: its lowest ends mix with the background, and
    the graph cut took them for it.  What the colour alone calls hair by 2 nats beside
    the face, with the strand texture bare skin lacks, the cut now keeps."""
    image, truth = _render("short_straight", "#d9b373", 20.0, (40, 45, 50))
    mask = hair_region(image).mask
    rows = np.flatnonzero(truth.any(axis=1))
    ends = truth.copy()
    ends[: rows[-1] - int(0.15 * (rows[-1] - rows[0]))] = False
    assert (mask & ends).sum() > 0.3 * ends.sum()  # measured 0.45 (before: 0.05)
    assert (mask & truth).sum() > 0.97 * mask.sum()  # not bought with background: 0.99


# --------------------------------------------------------------------------- clothes below the jaw
def test_a_dark_jacket_beside_long_dark_hair_is_not_hair(monkeypatch):
    """Long dark hair over a jacket of the same colour: the colour model calls the jacket
    hair and the hanging-hair growth carries it down to the frame's bottom (11,133 of its
    11,655 px before).  Below the jaw, hair-coloured areas without the strands' coherent
    orientation are clothes; the long hair over the shoulders stays."""
    from struct2hair import hair_region as hr
    from struct2hair.eval_set import eval_camera
    from struct2hair.head import standard_head

    image, truth = _render("long_wavy", "#2a1c14", 0.0, (190, 200, 210))
    lm = eval_camera(image.shape[0]).project(standard_head().landmarks)
    dressed, jacket = draw_jacket(image, truth, lm)
    mask = hair_region(dressed).mask
    assert (mask & jacket).sum() < 0.4 * jacket.sum()  # measured 0.26 (3,037 px)
    assert iou(mask, truth) > 0.72  # measured 0.77 (before: 0.61)
    below_chin = truth.copy()
    below_chin[: int(lm[8, 1])] = False
    assert (mask & below_chin).sum() > 0.85 * below_chin.sum()  # the hair on the shoulders
    # Without a jacket nothing changes.
    assert iou(hair_region(image).mask, truth) > 0.85  # measured 0.864, as before
    # With the texture test switched off, the jacket is hair (the code before).
    monkeypatch.setattr(hr, "_untextured_below_jaw",
                        lambda img, hair, *a, **k: np.zeros(hair.shape, bool))
    assert (hair_region(dressed).mask & jacket).sum() > 0.8 * jacket.sum()


def test_a_dark_jacket_beside_a_bearded_jaw_is_not_hair(monkeypatch):
    """Short dark hair, a full dark beard up to the sideburns and a dark jacket's collar up
    beside it: the colour model took the beard's edge and the collar for hair (the
    collar band, 2,461 px of the jacket); now no jacket pixel is hair."""
    from struct2hair import hair_region as hr
    from struct2hair.eval_set import eval_camera
    from struct2hair.head import standard_head

    image, truth = _render("short_straight", "#2a1c14", 0.0, (190, 200, 210))
    lm = eval_camera(image.shape[0]).project(standard_head().landmarks)
    dressed, jacket = draw_jacket(image, truth, lm, beard=(0.15, 0.2, 0.8))
    mask = hair_region(dressed).mask
    assert (mask & jacket).sum() < 0.01 * jacket.sum()  # measured 0
    assert iou(mask, truth) > 0.55  # measured 0.62 (the beard is still hair)
    monkeypatch.setattr(hr, "_untextured_below_jaw",
                        lambda img, hair, *a, **k: np.zeros(hair.shape, bool))
    assert (hair_region(dressed).mask & jacket).sum() > 0.05 * jacket.sum()  # 2,461 px


def test_strand_texture_tells_hair_from_cloth():
    from struct2hair.hair_region import _coherence, _untextured_below_jaw

    rng = np.random.default_rng(0)
    h, w = 200, 160
    img = np.full((h, w, 3), 40, np.uint8)
    # Strands: thin vertical lines of varying lightness, 3 px apart, everywhere ...
    for c in range(0, w, 3):
        img[:, c] = 40 + rng.integers(10, 40)
    cloth = cv2.GaussianBlur(rng.normal(0, 6, (h, w)).astype(np.float32), (0, 0), 1.5)
    # ... but in the lower right quarter: cloth of the same mean colour, fine noise.
    img[100:, 80:] = np.clip(40 + cloth[100:, 80:, None], 0, 255).astype(np.uint8)
    coherence = _coherence(img)
    assert np.median(coherence[20:80, 20:60]) > 2 * np.median(coherence[120:, 100:])
    hair = np.ones((h, w), bool)
    seeds = np.zeros((h, w), bool)
    seeds[:60] = True
    zone = np.zeros((h, w), bool)
    zone[100:] = True
    cloth_found = _untextured_below_jaw(img, hair, seeds, zone, face_height=120.0)
    assert cloth_found[110:, 95:].mean() > 0.9  # the cloth, less a rim beside the strands
    assert not cloth_found[:, :70].any()  # the strands below the jaw stay hair
    assert not cloth_found[:100].any()  # nothing above the zone


def test_draw_jacket_keeps_the_hair_and_checks_its_input():
    from struct2hair.errors import InputError
    from struct2hair.eval_set import draw_jacket, eval_camera
    from struct2hair.head import standard_head

    image, truth = _render("short_straight", "#2a1c14", 0.0, (190, 200, 210))
    lm = eval_camera(image.shape[0]).project(standard_head().landmarks)
    dressed, jacket = draw_jacket(image, truth, lm, seed=1)
    assert (dressed[truth] == image[truth]).all() and not (jacket & truth).any()
    assert jacket[-1].sum() > 0.5 * image.shape[1]  # the shoulders reach the frame's bottom
    assert (draw_jacket(image, truth, lm, seed=1)[0] == dressed).all()  # seeded
    with pytest.raises(InputError):
        draw_jacket(image, truth, lm[:10])


# --------------------------------------------------------------------------- a head behind
def _head_behind(image, truth, behind, behind_truth, background, scale=0.9, offset=(-80, 140),
                 blur_px=3.0):
    """``behind`` (a render on the plain ``background``) shrunk by ``scale``, blurred as out
    of focus by ``blur_px`` and put behind the person of ``image`` with its top-left corner
    at ``offset`` (rows, columns; may be negative): (picture, its visible hair)."""
    size = image.shape[0]
    person = np.abs(image.astype(int) - background).sum(axis=-1) > 12
    n = int(round(size * scale))
    shrink = cv2.resize(behind, (n, n), interpolation=cv2.INTER_AREA)
    shrink = cv2.GaussianBlur(shrink, (0, 0), blur_px)
    fg = cv2.resize((np.abs(behind.astype(int) - background).sum(axis=-1) > 12).astype(
        np.uint8), (n, n), interpolation=cv2.INTER_NEAREST) > 0
    hair = cv2.resize(behind_truth.astype(np.uint8), (n, n), interpolation=cv2.INTER_NEAREST) > 0
    canvas = np.empty_like(image)
    canvas[:] = background
    hair_at = np.zeros(truth.shape, bool)
    r, c = offset
    sr, sc, dr, dc = max(0, -r), max(0, -c), max(0, r), max(0, c)
    hh, ww = min(n - sr, size - dr), min(n - sc, size - dc)
    sub = fg[sr:sr + hh, sc:sc + ww]
    canvas[dr:dr + hh, dc:dc + ww][sub] = shrink[sr:sr + hh, sc:sc + ww][sub]
    hair_at[dr:dr + hh, dc:dc + ww] = hair[sr:sr + hh, sc:sc + ww]
    return np.where(person[..., None], image, canvas), hair_at & ~person


def test_the_hair_of_a_head_behind_is_not_hair(monkeypatch):
    """A second person behind, out of focus, beside the crown (hairstep 0d28...): the
    person mask merges the two and the colour model, with the prior beside the face,
    takes the other head's hair for the person's.  Far from the chosen head's skull,
    large areas as smooth as the face's skin (and much smoother than the person's own
    hair) are not hair: the sharp head's hair stays."""
    from struct2hair import hair_region as hr

    background = np.array((190, 200, 210), np.uint8)
    image, truth = _render("bob", "#5c3d26", 0.0, background)
    behind, behind_truth = _render("bob", "#5c3d26", 20.0, background)
    scene, other_hair = _head_behind(image, truth, behind, behind_truth, background)
    assert other_hair.sum() > 5000  # the other head's hair shows (10,310 px)
    mask = hair_region(scene).mask
    assert (mask & other_hair).sum() < 0.2 * other_hair.sum()  # measured 0.157
    assert iou(mask, truth) > 0.8  # measured 0.84
    # With the rule switched off (the code before) the other head's hair is taken.
    monkeypatch.setattr(hr, "_FAR_HEAD", np.inf)
    before = hair_region(scene).mask
    assert (before & other_hair).sum() > 0.25 * other_hair.sum()  # measured 0.285 (2,942 px)
    assert iou(before, truth) < iou(mask, truth)  # 0.76


def test_hair_ends_with_strands_below_the_jaw_are_kept(monkeypatch):
    """Light (grey) long hair over a dark background, the head turned: the graph cut, whose
    background mixture holds the face, took part of the ends below the jaw for the
    background.  The colour labels' hair there with the strands' coherent texture, away
    from the jaw line, is now sure hair for the cut."""
    from struct2hair import hair_region as hr
    from struct2hair.eval_set import eval_camera
    from struct2hair.head import standard_head

    image, truth = _render("long_wavy", "#b3b3b3", 20.0, (40, 45, 50))
    chin = int(eval_camera(image.shape[0], yaw_deg=20.0).project(standard_head().landmarks)[8, 1])
    below = truth.copy()
    below[:chin] = False
    mask = hair_region(image).mask
    kept = (mask & below).sum() / below.sum()
    assert kept > 0.77  # measured 0.781
    assert (mask & ~truth).sum() < 0.03 * mask.sum()  # not bought with background: 379 px
    monkeypatch.setattr(hr, "_SURE_STRANDS", np.inf)  # the rule off: the code before
    before = hair_region(image).mask
    assert (before & below).sum() / below.sum() < kept - 0.02  # measured 0.753
    assert iou(before, truth) < iou(mask, truth)  # 0.855 < 0.870


def test_a_bald_crown_above_a_horseshoe_of_hair_is_not_hair(monkeypatch):
    """A bald crown with a thin horseshoe of hair at the sides (the library's bald_sides):
    the crown's hair seeds fall on the bare scalp, the hair model learns its colour and
    the bare-forehead test kept it as hair.  The skin followed from the forehead without
    crossing an edge (``_bare_crown``) is not hair: the crown leaves the mask and the
    band of hair above the ear stays."""
    from struct2hair import hair_region as hr

    image, truth = _render("bald_sides", "#5c3d26", 20.0, (230, 225, 215))
    crown = np.zeros_like(truth)
    crown[:np.flatnonzero(truth.any(axis=1))[0]] = True  # above the horseshoe's top: bare
    mask = hair_region(image).mask
    assert (mask & crown).sum() < 300  # measured 0 (451 with the fill kept off the
    # stubble by a skin-likeness floor at the 25th percentile instead of the smoothness)
    assert iou(mask, truth) > 0.4  # measured 0.578 (0.289 with that floor)
    monkeypatch.setattr(hr, "_CROWN_STEP", np.nan)  # the rule off: the code before
    before = hair_region(image).mask
    assert (before & crown).sum() > 1000  # measured 1,668 px of bare crown
    assert iou(before, truth) < 0.2  # measured 0.106
