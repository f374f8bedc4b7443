"""Long hair past the neck cut: the fitted method's strands bend smoothly there."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair.errors import InputError
from struct2hair.fitted import KINK_DEG, relax_kinks
from struct2hair.library import generate_hairstyle
from struct2hair.strands import Strands


def _turns(strands: Strands):
    """Turn (degrees) at every interior point, and the points' heights (metres)."""
    pts = strands.points.astype(np.float64).reshape(len(strands), -1, 3)
    t = np.diff(pts, axis=1)
    t /= np.linalg.norm(t, axis=2, keepdims=True)
    cos = np.clip(np.einsum("nkd,nkd->nk", t[:, 1:], t[:, :-1]), -1.0, 1.0)
    return np.degrees(np.arccos(cos)), pts[:, 1:-1, 1]


@pytest.fixture(scope="module")
def long_hair(diffusion_head):
    return generate_hairstyle("long_straight", diffusion_head, seed=7, n_strands=300)[0]


def test_relax_kinks_spreads_the_bend_at_the_neck_cut(long_hair, diffusion_head):
    """The library's long hair turns by tens of degrees within one segment where it
    meets the shoulders at the neck cut; relaxed, no segment below the chin turns more
    than the kink threshold, while the strands keep their roots, their tips, everything
    away from the bend, nearly all their length and their place outside the head."""
    chin = diffusion_head.landmarks[8, 1]
    before, y = _turns(long_hair)
    low = y < chin
    # The defect is there to be fixed: sharp bends, all near the neck cut (y ≈ -0.23 m).
    assert before[low].max() > 40.0
    sharp = before > KINK_DEG
    assert np.all(np.abs(y[sharp & low] + 0.24) < 0.05)
    relaxed = relax_kinks(long_hair, diffusion_head)
    after, _ = _turns(relaxed)
    assert after[low].max() <= KINK_DEG
    assert np.array_equal(relaxed.counts, long_hair.counts)
    shorter = long_hair.lengths() - relaxed.lengths()
    assert shorter.min() > -1e-6 and shorter.max() < 0.01
    np.testing.assert_array_equal(relaxed.roots, long_hair.roots)
    np.testing.assert_allclose(relaxed.tips, long_hair.tips, atol=1e-6)
    # Only the points round the bend move, and by millimetres.
    moved = np.linalg.norm(relaxed.points - long_hair.points, axis=1)
    assert np.all(moved[long_hair.points[:, 1] > -0.17] < 1e-6)
    assert np.mean(moved > 1e-6) < 0.2 and moved.max() < 0.015
    sd = diffusion_head.signed_distance(relaxed.points)
    body = np.ones(len(sd), bool)
    body[relaxed.offsets[:-1]] = False
    assert sd[body].min() > 0.0009


def test_relax_kinks_keeps_waves_and_curls(diffusion_head):
    """Waves and curls turn at every segment: they are the hairstyle, not kinks, and
    away from the neck cut they stay as they were."""
    for family in ("long_wavy", "tight_curls"):
        hair = generate_hairstyle(family, diffusion_head, seed=3, n_strands=200)[0]
        relaxed = relax_kinks(hair, diffusion_head)
        before, y = _turns(hair)
        after, _ = _turns(relaxed)
        away = np.abs(y + 0.24) > 0.06
        # The waves' turns away from the bend are unchanged.
        np.testing.assert_allclose(after[away].mean(), before[away].mean(), rtol=0.03)
        assert before[away].mean() > 4.0


def test_relax_kinks_refuses_mixed_point_counts(diffusion_head):
    mixed = Strands.from_list([np.zeros((5, 3)), np.zeros((6, 3))])
    with pytest.raises(InputError, match="one point count"):
        relax_kinks(mixed, diffusion_head)


def _strand_turns(strands: Strands):
    """Turn (degrees) at every interior point of strands of any point counts, and the
    points' heights (metres)."""
    turns, heights = [], []
    for i in range(len(strands)):
        p = strands.points[strands.offsets[i]:strands.offsets[i + 1]].astype(np.float64)
        if len(p) < 3:
            continue
        t = np.diff(p, axis=0)
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
        turns.append(np.degrees(np.arccos(np.clip(np.sum(t[1:] * t[:-1], axis=1), -1, 1))))
        heights.append(p[1:-1, 1])
    return np.concatenate(turns), np.concatenate(heights)


def test_fitted_long_hair_falls_smoothly_past_the_neck(diffusion_head):
    """A long straight hairstyle fitted to its own render: below the chin no strand
    bends sharply (the prior's shoulder kinks are relaxed), and seen from the side the
    hair between the ear lobes and 5 cm below the neck cut has no horizontal gap (every
    image row of that band is covered across the hair's width)."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.fitted import fit_hairstyle
    from struct2hair.render import render_ground_truth, standard_views
    from struct2hair.retrieval import build_retrieval_library

    lib = build_retrieval_library(diffusion_head, count=4, n_strands=150, n_points=16,
                                  families=("long_straight", "bob"), progress=False)
    truth = generate_hairstyle("long_straight", diffusion_head, seed=900_321,
                               n_strands=800)[0]
    camera = eval_camera(256, yaw_deg=5.0)
    gt = render_ground_truth(truth, camera.P, 256, head=diffusion_head)
    region = hair_region_mask(gt.mask)
    result = fit_hairstyle(region, camera, diffusion_head, lib, theta=gt.orientation,
                           n_strands=1500, n_guides=300, seed=2)
    assert result.candidates[0]["family"] == "long_straight"
    strands = result.strands
    chin = diffusion_head.landmarks[8, 1]
    turn, y = _strand_turns(strands)
    low = y < chin
    assert low.sum() > 10_000          # long hair: much of it hangs below the chin
    # Bends over 25° between two segments: the prior's kinks at the neck cut made about
    # one in a hundred of the turns below the chin; what is left (under one in a
    # thousand) is the clip's doing (points snapped back onto the region).
    assert np.mean(turn[low] > 25.0) < 0.001
    # The prior itself had the kinks at the neck cut (so the check above can fail).
    raw = fit_hairstyle(region, camera, diffusion_head, lib, theta=gt.orientation,
                        n_strands=1500, n_guides=300, seed=2, relax=False)
    raw_turn, raw_y = _strand_turns(raw.strands)
    assert np.mean(raw_turn[raw_y < chin] > 25.0) > 0.005
    # Side view: no gap band from the ear lobes down to 5 cm below the neck cut.
    view = standard_views(np.vstack([diffusion_head.vertices, strands.points]), 300)["side"]
    mask = render_ground_truth(strands, view, 300, head=diffusion_head).mask
    lobe = diffusion_head.landmarks[[3, 13], 1].mean()
    neck_cut = diffusion_head.vertices[:, 1].min()
    rows = np.round(view[1, 1] * np.array([lobe, neck_cut - 0.05]) + view[1, 3]).astype(int)
    covered = []
    for r in range(rows.min(), rows.max() + 1):
        cols = np.flatnonzero(mask[r])
        assert cols.size, f"side view row {r} has no hair"
        covered.append(mask[r, cols[0]:cols[-1] + 1].mean())
    # A gap band empties rows or a share of their width; strand density alone varies
    # the covered share by a few per cent (one row of 82 at 0.89 with the stratified
    # retrieval library's long hairstyles, 0.90-1.0 elsewhere).
    assert min(covered) > 0.85
