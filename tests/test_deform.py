"""Deformation of a hairstyle to a hair region, and the fitted reconstruction."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from struct2hair.deform import boundary_correspondences, deform_strands, fit_warp
from struct2hair.errors import InputError
from struct2hair.eval_set import eval_camera, hair_region_mask
from struct2hair.evaluation import mask_iou
from struct2hair.library import generate_hairstyle
from struct2hair.render import render_ground_truth
from struct2hair.retrieval import build_retrieval_library, hair_silhouette
from struct2hair.strands import Strands


def _disc(shape, centre, radius):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    return (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 <= radius ** 2


def test_correspondences_of_concentric_discs_are_radial():
    src, dst = boundary_correspondences(_disc((100, 100), (50, 50), 20),
                                        _disc((100, 100), (50, 50), 30), n_points=60)
    assert len(src) >= 100
    r_src = np.linalg.norm(src - 50, axis=1)
    r_dst = np.linalg.norm(dst - 50, axis=1)
    assert np.allclose(r_src, 20, atol=1.5) and np.allclose(r_dst, 30, atol=1.5)
    # Each pair points outwards along the radius.
    radial = (src - 50) / r_src[:, None]
    assert np.all(np.einsum("nd,nd->n", dst - src, radial) > 8)


def test_correspondences_do_not_cross_a_band():
    """A point on the inner side of a ring is not pulled to its outer side."""
    ring = _disc((120, 120), (60, 60), 40) & ~_disc((120, 120), (60, 60), 30)
    wider = _disc((120, 120), (60, 60), 44) & ~_disc((120, 120), (60, 60), 26)
    # RETR_EXTERNAL: only the outer boundaries take part; they move 4 px outwards.
    src, dst = boundary_correspondences(ring, wider)
    shift = np.linalg.norm(dst - src, axis=1)
    assert shift.max() < 7


def test_warp_field_is_bounded_and_vanishes_far_away():
    src = np.array([[50.0, 50.0], [52.0, 50.0], [50.0, 52.0]])
    warp = fit_warp(src, src + [5.0, 0.0], (200, 200), sigma=10.0, grid_step=4.0)
    d = warp(np.array([[51.0, 51.0], [190.0, 190.0]]))
    assert 0 < d[0, 0] <= 5.0 + 1e-9 and abs(d[0, 1]) < 1e-6
    assert np.abs(d[1]).max() < 1e-3
    with pytest.raises(InputError):
        fit_warp(src, src[:2], (10, 10))


@pytest.fixture(scope="module")
def bob(diffusion_head):
    return generate_hairstyle("bob", diffusion_head, seed=11, n_strands=400, n_points=40)[0]


def test_deformation_maps_a_silhouette_onto_a_wider_target(bob, diffusion_head):
    """The target is the same hairstyle made 15 % wider about the head's axis: the
    deformed silhouette must cover it far better than the original does."""
    head = diffusion_head
    camera = eval_camera(256, yaw_deg=5.0)
    centre = np.asarray(head.roots, np.float64).mean(axis=0)
    wide = bob.points.astype(np.float64).copy()
    wide[:, 0] = centre[0] + 1.15 * (wide[:, 0] - centre[0])
    wide = Strands(head.push_outside(wide, margin=0.0).astype(np.float32), bob.offsets)
    target = hair_region_mask(render_ground_truth(wide, camera.P, 256, head=head).mask)
    before = hair_region_mask(render_ground_truth(bob, camera.P, 256, head=head).mask)
    out, info = deform_strands(bob, camera, target, head)
    after = hair_region_mask(render_ground_truth(out, camera.P, 256, head=head).mask)
    assert mask_iou(before, target) < 0.85
    assert mask_iou(after, target) >= 0.9
    assert info["iou_after"] > info["iou_before"]
    # Roots exactly kept, the same point counts, nothing inside the head.
    assert np.array_equal(out.roots, bob.roots) and np.array_equal(out.counts, bob.counts)
    body = np.ones(len(out.points), bool)
    body[out.offsets[:-1]] = False
    assert head.signed_distance(out.points[body]).min() > 0.0009


def test_deformation_to_its_own_silhouette_barely_moves(bob, diffusion_head):
    camera = eval_camera(256)
    own = hair_region_mask(render_ground_truth(bob, camera.P, 256, head=diffusion_head).mask)
    _, info = deform_strands(bob, camera, own, diffusion_head)
    assert info["mean_shift_px"] < 2.0 and info["iou_after"] >= info["iou_before"] - 0.02


# ---------------------------------------------------------------------- fitted
@pytest.fixture(scope="module")
def fitted_case(diffusion_head):
    from struct2hair.fitted import fit_hairstyle

    lib = build_retrieval_library(diffusion_head, count=8, n_strands=150, n_points=16,
                                  families=("buzz", "bob", "long_straight", "side_part"),
                                  progress=False)
    truth = generate_hairstyle("bob", diffusion_head, seed=900_123, n_strands=800)[0]
    camera = eval_camera(256, yaw_deg=-8.0)
    gt = render_ground_truth(truth, camera.P, 256, head=diffusion_head)
    region = hair_region_mask(gt.mask)
    result = fit_hairstyle(region, camera, diffusion_head, lib, theta=gt.orientation,
                           n_strands=1000, n_guides=300, seed=4)
    return result, region, camera


def test_fitted_output_stays_outside_the_head_and_inside_the_region(fitted_case,
                                                                   diffusion_head):
    from struct2hair.fitted import default_band_px

    result, region, camera = fitted_case
    strands = result.strands
    # The strands asked for: those the clip drops are grown again where the hair is.
    assert len(strands) == 1000
    assert result.meta["clip"]["refilled"] == result.meta["clip"]["dropped"]
    assert result.candidates[0]["family"] == "bob"
    sd = diffusion_head.signed_distance(strands.points)
    body = np.ones(len(sd), bool)
    body[strands.offsets[:-1]] = False
    assert sd[body].min() > 0.0009 and sd.min() > -1e-3
    # Every point the head does not hide projects into the region dilated by the band
    # (checked with the evaluation renderer's strand mask, 1 px of strand width more).
    band = default_band_px(region.shape) + 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band + 1, 2 * band + 1))
    allowed = cv2.dilate(region.astype(np.uint8), kernel) > 0
    shown = render_ground_truth(strands, camera.P, 256, head=diffusion_head).mask
    assert np.count_nonzero(shown & ~allowed) <= 0.002 * np.count_nonzero(shown)
    assert mask_iou(hair_region_mask(shown), region) > 0.85


def test_fitted_refills_the_strands_a_receding_hairline_drops(fitted_case, diffusion_head):
    """With the top of the hair region erased (a receding hairline seen from the front)
    the roots there show over bare skin and their strands are dropped; the result still
    has the strands asked for, all grown where the region shows hair."""
    from struct2hair.fitted import clip_to_region, fit_hairstyle

    _, region, camera = fitted_case
    rows = np.flatnonzero(region.any(axis=1))
    receding = region.copy()
    receding[:rows[0] + (rows[-1] - rows[0]) // 4] = False
    lib = build_retrieval_library(diffusion_head, count=4, n_strands=150, n_points=16,
                                  families=("bob", "side_part"), progress=False)
    result = fit_hairstyle(receding, camera, diffusion_head, lib, n_strands=600,
                           n_guides=200, seed=2)
    clip = result.meta["clip"]
    assert clip["dropped"] > 30
    assert len(result.strands) == 600 and clip["refilled"] == clip["dropped"]
    # Clipping the result again changes nothing: every added strand obeys the region.
    again, report = clip_to_region(result.strands, camera, receding, diffusion_head)
    assert report["dropped"] == 0 and report["cut"] == 0
    # No two strands share a root: the new roots lie between the head's own.
    roots = np.round(result.strands.roots.astype(np.float64), 6)
    assert len(np.unique(roots, axis=0)) == 600


def test_hair_under_a_hat_is_kept_and_fitted_from_the_prior(fitted_case, diffusion_head):
    """A hat over the top of the hair (``unseen``): the photo shows neither hair nor
    background there, so the clip keeps what grows under it and the fitted hairstyle
    covers the crown, where with the hat taken for background the crown is bald."""
    from struct2hair.fitted import clip_to_region, fit_hairstyle

    result, region, camera = fitted_case
    rows = np.flatnonzero(region.any(axis=1))
    hat = np.zeros_like(region)
    hat[:rows[0] + (rows[-1] - rows[0]) // 3] = True
    visible = region & ~hat
    full, _ = clip_to_region(result.strands, camera, region, diffusion_head)
    as_background, report = clip_to_region(result.strands, camera, visible, diffusion_head)
    under_hat, hat_report = clip_to_region(result.strands, camera, visible, diffusion_head,
                                           unseen=hat)
    assert report["dropped"] > 100
    assert hat_report["dropped"] <= 0.01 * len(result.strands)
    assert abs(under_hat.lengths().sum() - full.lengths().sum()) < 0.02 * full.lengths().sum()
    lib = build_retrieval_library(diffusion_head, count=6, n_strands=150, n_points=16,
                                  families=("bob", "bald_sides", "side_part"), progress=False)
    fits = {name: fit_hairstyle(visible, camera, diffusion_head, lib, n_strands=600,
                                n_guides=200, seed=3, unseen=unseen)
            for name, unseen in (("background", None), ("hat", hat))}
    crown = {name: hair_region_mask(render_ground_truth(fit.strands, camera.P, 256,
                                                        head=diffusion_head).mask)
             for name, fit in fits.items()}
    assert (crown["hat"] & hat & region).sum() > 0.8 * (hat & region).sum()
    assert (crown["background"] & hat & region).sum() < 0.3 * (hat & region).sum()
    assert fits["hat"].candidates[0]["family"] != "bald_sides"


def test_clip_cuts_a_planted_stray(diffusion_head):
    from struct2hair.fitted import clip_to_region

    camera = eval_camera(200)
    i = int(np.argmax(diffusion_head.roots[:, 2]))  # the most frontal root: it shows
    root = diffusion_head.roots[i].astype(np.float64)
    up = np.asarray(diffusion_head.root_normals[i], np.float64)
    up /= np.linalg.norm(up)
    # A strand 5 cm out along the scalp normal, then 10 cm sideways: over the background.
    path = np.vstack([root + 0.002 * k * up for k in range(25)]
                     + [root + 0.05 * up + [0.004 * k, 0, 0] for k in range(1, 26)])
    strands = Strands.from_list([path])
    region = np.zeros((200, 200), bool)
    uv = camera.project(path[:5])
    region[int(uv[:, 1].min()) - 3:int(uv[:, 1].max()) + 4,
           int(uv[:, 0].min()) - 3:int(uv[:, 0].max()) + 4] = True
    out, report = clip_to_region(strands, camera, region, diffusion_head, band_px=0,
                                 snap_px=0)
    assert report == {"cut": 1, "dropped": 0, "snapped": 0, "hanging": 0, "band_px": 0}
    # Cut where it leaves the box, before the sideways part: a prefix of the path.
    n = int(out.counts[0])
    assert 5 <= n < 25 and np.allclose(out.points, path[:n])
    u, v = np.round(camera.project(path[:n + 1])).astype(int).T
    assert region[v[:n], u[:n]].all() and not region[v[n], u[n]]
    # A stray whose root shows outside the region is dropped.
    out, report = clip_to_region(strands, camera, np.roll(region, 60, axis=1),
                                 diffusion_head, band_px=0)
    assert len(out) == 0 and report["dropped"] == 1


def test_clip_moves_a_small_stray_back_and_keeps_the_strand_long(diffusion_head):
    """A strand that shows a few pixels over the outline half-way down is moved back onto
    the region there and keeps its length; with snapping off it ends at the stray."""
    from struct2hair.fitted import clip_to_region

    camera = eval_camera(200)
    i = int(np.argmax(diffusion_head.roots[:, 2]))
    root = diffusion_head.roots[i].astype(np.float64)
    up = np.asarray(diffusion_head.root_normals[i], np.float64)
    up /= np.linalg.norm(up)
    # 5 cm out along the normal, then 8 cm down in front of the face.
    path = np.vstack([root + 0.002 * k * up for k in range(25)]
                     + [root + 0.05 * up - [0, 0.004 * k, 0] for k in range(1, 21)])
    uv = camera.project(path)
    region = np.zeros((200, 200), bool)
    for (u, v) in np.round(uv).astype(int):
        region[v - 2:v + 3, u - 2:u + 3] = True
    stray = path.copy()
    stray[35] += [0.006, 0, 0]  # a few pixels sideways, off the region
    su = np.round(camera.project(stray[35:36])[0]).astype(int)
    assert not region[su[1], su[0]]
    strands = Strands.from_list([stray])
    cut, report = clip_to_region(strands, camera, region, diffusion_head, band_px=0,
                                 snap_px=0)
    assert int(cut.counts[0]) == 35 and report["cut"] == 1
    kept, report = clip_to_region(strands, camera, region, diffusion_head, band_px=0,
                                  snap_px=8)
    assert int(kept.counts[0]) == len(stray) and report["cut"] == 0
    assert report["snapped"] == 1
    u, v = np.round(camera.project(kept.points)).astype(int).T
    assert region[v, u].all()
    np.testing.assert_allclose(kept.points[:35], stray[:35])


def test_clip_cuts_hidden_hair_hanging_below_the_photos_hair(diffusion_head):
    """A strand hanging straight down behind the neck, hidden from the camera all the
    way, is cut below the lowest hair the region shows beside the head (hair ending at
    the chin), and kept whole when the region shows hair beside the neck down past its
    tip (long hair over the shoulders)."""
    from struct2hair.fitted import clip_to_region, hanging_limit_rows
    from struct2hair.retrieval import HeadOccluder

    camera = eval_camera(200)
    head = diffusion_head
    back = head.roots[:, 2] < np.percentile(head.roots[:, 2], 5)
    i = int(np.flatnonzero(back)[np.argmin(head.roots[back, 1])])  # the lowest nape root
    root = head.roots[i].astype(np.float64)
    # 2 cm back from the nape, then 20 cm straight down behind the neck.
    path = np.vstack([root + [0, 0, -0.002 * k] for k in range(10)]
                     + [root + [0, -0.005 * k, -0.02] for k in range(1, 41)])
    occluder = HeadOccluder(head, camera, (200, 200))
    uv = camera.project(path)
    assert occluder.hidden(uv, camera.depth(path)).all()  # the photo never sees it
    # Short hair: the hair around the crown reaches down to the chin's row (below the
    # nape roots), nothing lower anywhere.
    chin_row = int(np.ceil(camera.project(np.vstack([head.roots, head.landmarks[8:9]]))[:, 1]
                           .max()))
    assert chin_row == int(np.ceil(camera.project(head.landmarks[8:9])[0, 1]))
    short = occluder.mask.copy()
    short[chin_row + 1:] = False
    short &= ~cv2.erode(occluder.mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert hanging_limit_rows(short, occluder.mask, camera, head).max() == chin_row
    strands = Strands.from_list([path])
    out, report = clip_to_region(strands, camera, short, head, band_px=0)
    n = int(out.counts[0])
    assert report["cut"] == 1 and report["hanging"] == np.count_nonzero(uv[:, 1] > chin_row + 0.5)
    np.testing.assert_allclose(out.points, path[:n].astype(np.float32))
    assert uv[n - 1, 1] <= chin_row + 0.5 < uv[n, 1]
    # Long hair: the region also shows hair beside the neck down to the frame's bottom
    # within half a head's width of the strand, so nothing hangs.
    long = short.copy()
    u0 = int(round(uv[0, 0]))
    long[chin_row:, u0 - 40:u0 - 25] = True
    out, report = clip_to_region(strands, camera, long, head, band_px=0)
    assert report["hanging"] == 0 and report["cut"] == 0
    np.testing.assert_allclose(out.points, path.astype(np.float32))


def test_silhouette_of_an_array_and_of_strands_agree(bob):
    camera = eval_camera(128)
    arr = bob.points.reshape(len(bob), -1, 3)
    assert np.array_equal(hair_silhouette(arr, camera, (128, 128)),
                          hair_silhouette(bob, camera, (128, 128)))
    with pytest.raises(InputError):
        hair_silhouette(arr[:, :, :2], camera, (128, 128))


def _clip_reference(strands, camera, region, head, band):
    """clip_to_region strand by strand, as its docstring states it."""
    from struct2hair.fitted import hanging_limit_rows
    from struct2hair.retrieval import HeadOccluder

    allowed = cv2.dilate(region.astype(np.uint8), cv2.getStructuringElement(
        cv2.MORPH_ELLIPSE, (2 * band + 1, 2 * band + 1))) > 0
    occluder = HeadOccluder(head, camera, region.shape, 1.0)
    limit = hanging_limit_rows(allowed, occluder.mask, camera, head)
    kept = []
    for s in strands:
        s = np.asarray(s, np.float64)
        uv = camera.project(s)
        hidden = occluder.hidden(uv, s @ np.asarray(camera.view_direction, np.float64))
        iu, iv = np.round(uv).astype(int).T
        inside = (iu >= 0) & (iu < region.shape[1]) & (iv >= 0) & (iv < region.shape[0])
        shows_bg = ~hidden & inside & ~allowed[np.clip(iv, 0, region.shape[0] - 1),
                                               np.clip(iu, 0, region.shape[1] - 1)]
        # Hidden points lower than the hair beside them (hanging_limit_rows) end it too.
        hangs = hidden & inside & (iv > limit[np.clip(iu, 0, region.shape[1] - 1)] + band)
        shows_bg |= hangs
        n = int(np.argmax(shows_bg)) if shows_bg.any() else len(s)
        if n >= 2:
            kept.append(s[:n])
    return kept


def test_clip_and_densify_blocks_change_nothing(diffusion_head, monkeypatch):
    """The block sizes of clip_to_region, densify_from_guides and push_outside are
    speed settings only: tiny blocks give the same strands, bit for bit, and the clip
    keeps the same prefix of every strand as a strand-by-strand reference."""
    import struct2hair.fitted as fitted
    import struct2hair.head as head_mod
    from struct2hair.fitted import clip_to_region, densify_from_guides

    camera = eval_camera(160)
    guides, _ = generate_hairstyle("bob", diffusion_head, seed=3, n_strands=60, n_points=30)
    roots = diffusion_head.roots[::3]
    dense = densify_from_guides(guides, diffusion_head, roots)
    # Strands of several lengths, so that cuts fall at different places.
    pts = dense.points.reshape(len(dense), -1, 3)
    strands = Strands.from_list([p[:8 + (i % 23)] for i, p in enumerate(pts)])
    region = np.zeros((160, 160), bool)
    region[30:95, 40:125] = True
    # Without snapping the clip is a pure cut: the reference's prefixes.
    cut, cut_report = clip_to_region(strands, camera, region, diffusion_head, band_px=2,
                                     snap_px=0)
    reference = _clip_reference(strands, camera, region, diffusion_head, 2)
    assert 0 < cut_report["cut"] and cut_report["dropped"] + len(cut) == len(strands)
    assert len(cut) == len(reference)
    assert all(np.array_equal(a, b.astype(np.float32)) for a, b in zip(cut, reference,
                                                                      strict=True))
    # With the default snap, the blocks must not change which points move either.
    out, report = clip_to_region(strands, camera, region, diffusion_head, band_px=2)
    assert report["snapped"] > 0
    monkeypatch.setattr(fitted, "_CLIP_POINTS", 7)
    monkeypatch.setattr(fitted, "_DENSIFY_POINTS", 100)
    monkeypatch.setattr(head_mod, "_PUSH_BLOCK", 5)
    out_small, report_small = clip_to_region(strands, camera, region, diffusion_head,
                                             band_px=2)
    assert report_small == report
    assert np.array_equal(out_small.points, out.points)
    assert np.array_equal(out_small.offsets, out.offsets)
    dense_small = densify_from_guides(guides, diffusion_head, roots)
    assert np.array_equal(dense_small.points, dense.points)


def test_densify_does_not_blend_guides_across_a_parting(diffusion_head):
    """Two guides rooted 8 mm apart on the crown, combed to opposite sides (a parting),
    and a third beside the first combed its way: a strand rooted between the parted
    pair follows its nearest guide's side, where the plain blend of the two sides would
    leave the root straight up; between the two guides of one side it is still their
    blend."""
    from struct2hair.fitted import _same_side, densify_from_guides

    top = diffusion_head.roots[np.argmax(diffusion_head.roots[:, 1])]
    t = np.linspace(0.0, 1.0, 100)[:, None]
    guides = []
    for shift, side in ((-0.004, -1.0), (0.004, 1.0), (-0.012, -1.0)):
        pts = top + np.array([shift, 0.0, 0.0]) + t * np.array([side * 0.12, 0.03, 0.0])
        guides.append(pts)
    guides = Strands.from_array(np.array(guides, np.float32))
    root = top + np.array([-0.001, 0.0, 0.0])  # nearer the first guide
    strand = densify_from_guides(guides, diffusion_head, root[None], k=3).points
    leave = strand[10] - strand[0]
    assert leave[0] < -0.95 * np.linalg.norm(leave)  # combed to the first guide's side
    # Between the two guides of the left side the strand is their blend: its tip lies
    # between theirs.
    between = top + np.array([-0.008, 0.0, 0.0])
    tip = densify_from_guides(guides, diffusion_head, between[None], k=3).points[-1]
    assert guides.points[299, 0] < tip[0] < guides.points[99, 0]
    # The rule itself: the nearest guide's side keeps weight, the other side none.
    offsets = guides.points.reshape(3, 100, 3) - guides.points.reshape(3, 100, 3)[:, :1]
    assert _same_side(offsets, np.array([[0, 1, 2], [1, 0, 2]])).tolist() == [
        [1.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
