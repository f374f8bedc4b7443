"""Strands bent onto the photo's orientation map: visible segments turn to the flow,
roots, depths, hidden hair and the region's outline stay."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair.camera import AffineCamera
from struct2hair.errors import InputError
from struct2hair.flow_align import align_to_flow
from struct2hair.strands import Strands

SIZE = 256
FLOW = np.radians(20.0)   # the photo's flow: 20° below +u (v points down)


@pytest.fixture(scope="module")
def camera():
    return AffineCamera([[1000, 0, 0, 128], [0, -1000, 0, 128]], image_size=(SIZE, SIZE))


def _line(x0, x1, y, z, n=61):
    """A straight strand from x0 to x1 (metres) at height y, depth z: 1 px a point."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.hstack([x0 + t * (x1 - x0), np.full((n, 1), y), np.full((n, 1), z)])


def _field(confidence=1.0):
    return (np.full((SIZE, SIZE), FLOW), np.full((SIZE, SIZE), float(confidence)))


def _angles_deg(points, camera):
    seg = np.diff(camera.project(points), axis=0)
    return np.degrees(np.arctan2(seg[:, 1], seg[:, 0]))


def test_a_visible_strand_turns_to_the_confident_flow(diffusion_head, camera):
    # A horizontal strand well in front of the head, over a region much larger than it.
    strand = _line(-0.09, -0.03, 0.0, 0.5)
    region = np.zeros((SIZE, SIZE), bool)
    region[10:-10, 10:-10] = True
    theta, conf = _field()
    out, report = align_to_flow(Strands.from_list([strand]), camera, diffusion_head, theta,
                                conf, region)
    got = out.points.astype(np.float64)
    assert report["strands"] == 1 and report["aligned"] == len(strand) - 1
    np.testing.assert_allclose(got[0], strand[0], atol=1e-6)          # the root stays
    np.testing.assert_allclose(camera.depth(got), camera.depth(strand), atol=1e-6)
    before, after = _angles_deg(strand, camera), _angles_deg(got, camera)
    assert np.abs(before).max() < 1e-6
    # Every segment turns most of the way to 20° (the anchors hold it a little back).
    assert np.all(after > 15.0) and np.all(after < 21.0)
    seg = np.diff(camera.project(got), axis=0)
    np.testing.assert_allclose(np.linalg.norm(seg, axis=1), 1.0, atol=0.05)


def test_without_confident_flow_nothing_moves(diffusion_head, camera):
    strands = Strands.from_list([_line(-0.09, -0.03, 0.0, 0.5), _line(0.05, 0.1, -0.05, 0.5)])
    region = np.ones((SIZE, SIZE), bool)
    theta, conf = _field(confidence=0.0)
    out, report = align_to_flow(strands, camera, diffusion_head, theta, conf, region)
    assert out == strands and report["strands"] == 0
    # Nor where the flow crosses the strands at more than MAX_TURN_DEG (70° here).
    theta = np.full((SIZE, SIZE), np.radians(70.0))
    out, report = align_to_flow(strands, camera, diffusion_head, theta, np.ones_like(theta),
                                region)
    assert out == strands and report["aligned"] == 0
    # Nor off the hair region.
    out, report = align_to_flow(strands, camera, diffusion_head, *_field(),
                                np.zeros((SIZE, SIZE), bool))
    assert out == strands


def test_hair_behind_the_head_is_not_bent(diffusion_head, camera):
    behind = _line(-0.01, 0.01, 0.0, -0.5)   # projects onto the middle of the face
    front = _line(-0.09, -0.03, 0.0, 0.5)
    strands = Strands.from_list([behind, front])
    out, report = align_to_flow(strands, camera, diffusion_head, *_field(),
                                np.ones((SIZE, SIZE), bool))
    assert report["strands"] == 1
    np.testing.assert_array_equal(out[0], strands[0])
    assert not np.allclose(out[1], strands[1])


def test_points_at_the_regions_outline_are_held(diffusion_head, camera):
    strand = _line(-0.11, -0.05, 0.0, 0.5)           # u from 18 to 78 px, v = 128 px
    tip_u = int(round(camera.project(strand[-1:])[0, 0]))
    wide = np.zeros((SIZE, SIZE), bool)
    wide[5:-5, 5:-5] = True
    tight = wide.copy()
    tight[:, tip_u + 1:] = False                     # the outline at the strand's tip
    theta, conf = _field()
    strands = Strands.from_list([strand])

    def tip_move(region):
        out, _ = align_to_flow(strands, camera, diffusion_head, theta, conf, region)
        return np.linalg.norm(camera.project(out.points[-1:].astype(np.float64))
                              - camera.project(strand[-1:]))

    free, held = tip_move(wide), tip_move(tight)
    assert free > 10.0          # a 60 px strand turned by ~20° moves its tip ~20 px
    assert held < 2.0


def test_strands_of_different_lengths_keep_their_counts(diffusion_head, camera):
    strands = Strands.from_list([_line(-0.09, -0.03, 0.10, 0.5, n=61),
                                 _line(0.02, 0.05, 0.05, 0.5, n=7),
                                 _line(0.0, 0.01, 0.0, 0.5, n=2)])
    out, _ = align_to_flow(strands, camera, diffusion_head, *_field(),
                           np.ones((SIZE, SIZE), bool))
    np.testing.assert_array_equal(out.counts, strands.counts)
    np.testing.assert_allclose(out.roots, strands.roots, atol=1e-7)


@pytest.mark.parametrize("kwargs, message", [
    ({"theta": np.zeros((SIZE, SIZE - 1))}, "one shape"),
    ({"region": np.ones((8, 8), bool)}, "orientation map"),
    ({"reach_px": 0.0}, "positive"),
    ({"max_turn_deg": 120.0}, "max_turn_deg"),
])
def test_bad_input_is_refused_clearly(diffusion_head, camera, kwargs, message):
    theta, conf = _field()
    args = {"theta": theta, "confidence": conf, "region": np.ones((SIZE, SIZE), bool)}
    args.update({k: v for k, v in kwargs.items() if k in args})
    options = {k: v for k, v in kwargs.items() if k not in args}
    with pytest.raises(InputError, match=message):
        align_to_flow(Strands.from_list([_line(-0.1, -0.05, 0.1, 0.5)]), camera,
                      diffusion_head, args["theta"], args["confidence"], args["region"],
                      **options)


def test_fit_hairstyle_bends_its_strands_towards_the_photos_flow_only_when_asked(
        diffusion_head):
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.evaluation import hair_sale
    from struct2hair.fitted import fit_hairstyle
    from struct2hair.render import render_ground_truth
    from struct2hair.retrieval import build_retrieval_library

    head, size = diffusion_head, 192
    library = build_retrieval_library(head, count=1, n_strands=300, n_points=16,
                                      families=("short_straight",), progress=False)
    camera = eval_camera(size)
    shown = render_ground_truth(library.strands(0), camera.P, size, head=head)
    region = hair_region_mask(shown.mask)
    # The "photo" combs the same crop 12° further round than the library's strands.
    theta = np.where(shown.mask, shown.orientation + np.radians(12.0), np.nan)
    confidence = np.where(shown.mask, 1.0, 0.0)

    def fit(flow_align):
        return fit_hairstyle(region, camera, head, library, theta=theta,
                             confidence=confidence, n_strands=600, n_guides=300,
                             flow_align=flow_align)

    plain, bent = fit(False), fit(True)
    assert "flow_align" not in plain.meta["clip"]
    assert bent.meta["clip"]["flow_align"]["strands"] > 0.25 * len(bent.strands)  # the seen

    def flow_error(strands):
        r = render_ground_truth(strands, camera.P, size, head=head)
        return hair_sale(theta, r.orientation, shown.mask, r.mask)

    before, after = flow_error(plain.strands), flow_error(bent.strands)
    # A thin crop is held near its outline (EDGE_PX), so it turns part of the way:
    # 14.2 -> 13.1° here.
    assert after < before - 0.75
    np.testing.assert_allclose(bent.strands.roots, plain.strands.roots, atol=1e-7)


# ---------------------------------------------------------------- comb_to_flow
def _buzz(head, length=0.02, n_points=20, turn_deg=0.0):
    """Straight strands of ``length`` from the head's camera-facing roots, combed up
    along the scalp and turned by ``turn_deg`` about each root's normal."""
    from struct2hair.flow_align import _turned

    roots = np.asarray(head.roots, np.float64)
    normals = np.asarray(head.root_normals, np.float64)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    front = (normals[:, 2] > 0.5) & (roots[:, 1] > np.median(roots[:, 1]))
    roots, normals = roots[front], normals[front]
    up = np.array([0.0, 1.0, 0.0]) - normals[:, 1:2] * normals
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    t = np.linspace(0.0, length, n_points)[None, :, None]
    offsets = _turned(t * up[:, None, :], normals, np.radians(turn_deg))
    return Strands.from_array(roots[:, None] + offsets + 0.001 * normals[:, None])


def _flow_of(strands, camera, size, head):
    from struct2hair.eval_set import hair_region_mask
    from struct2hair.render import render_ground_truth

    shown = render_ground_truth(strands, camera.P, size, head=head)
    return shown, hair_region_mask(shown.mask)


def test_comb_turns_a_buzz_cut_to_the_photos_combing(diffusion_head):
    from struct2hair.eval_set import eval_camera
    from struct2hair.evaluation import hair_sale
    from struct2hair.flow_align import comb_to_flow

    head, size = diffusion_head, 256
    camera = eval_camera(size)
    photo, region = _flow_of(_buzz(head, turn_deg=20.0), camera, size, head)
    theta = np.where(photo.mask, photo.orientation, np.nan)
    confidence = photo.mask.astype(float)
    strands = _buzz(head)
    out, report = comb_to_flow(strands, camera, head, theta, confidence, region)
    assert report["combed"] > 0.8 * len(strands)
    assert abs(report["mean_turn_deg"] - 20.0) <= 5.0
    np.testing.assert_allclose(out.roots, strands.roots, atol=1e-7)
    np.testing.assert_allclose(out.lengths(), strands.lengths(), rtol=0.02)
    before, _ = _flow_of(strands, camera, size, head)
    after, _ = _flow_of(out, camera, size, head)
    err_before = hair_sale(theta, before.orientation, photo.mask, before.mask)
    err_after = hair_sale(theta, after.orientation, photo.mask, after.mask)
    assert err_before > 12.0 and err_after < 0.5 * err_before


def test_comb_leaves_other_lengths_and_unconfident_flow_alone(diffusion_head):
    from struct2hair.eval_set import eval_camera
    from struct2hair.flow_align import comb_to_flow

    head, size = diffusion_head, 256
    camera = eval_camera(size)
    photo, region = _flow_of(_buzz(head, turn_deg=20.0), camera, size, head)
    theta = np.where(photo.mask, photo.orientation, np.nan)
    # Stubble (8 mm) and a crop (8 cm) are not a buzz cut's length.
    for length in (0.008, 0.08):
        strands = _buzz(head, length=length)
        out, report = comb_to_flow(strands, camera, head, theta, photo.mask * 1.0, region)
        assert out == strands and report["combed"] == 0
    strands = _buzz(head)
    out, report = comb_to_flow(strands, camera, head, theta, np.zeros_like(theta), region)
    assert out == strands and report["combed"] == 0
    with pytest.raises(InputError, match="angles"):
        comb_to_flow(strands, camera, head, theta, photo.mask * 1.0, region,
                     angles=(-10.0, 10.0))
    with pytest.raises(InputError, match="orientation map"):
        comb_to_flow(strands, camera, head, theta, photo.mask * 1.0, region[:-1])
