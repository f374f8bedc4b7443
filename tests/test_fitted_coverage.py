"""Where the fitted method grows hair that the photo cannot see: only where the
retrieved hairstyles have some."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree


@pytest.fixture(scope="module")
def horseshoe(diffusion_head):
    """A bald-crowned horseshoe of the library, its render's hair region and camera."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.render import render_ground_truth
    from struct2hair.retrieval import build_retrieval_library

    library = build_retrieval_library(diffusion_head, count=1, n_strands=300, n_points=16,
                                      families=("bald_sides",), progress=False)
    camera = eval_camera(192)
    region = hair_region_mask(render_ground_truth(library.strands(0), camera.P, 192,
                                                  head=diffusion_head).mask)
    return library, camera, region


def _hidden_bare_roots(result_roots, library_roots, head, camera):
    """Result roots facing away from the camera more than 3 cm from every root the
    library hairstyle grows from (its bald scalp, where the photo cannot see)."""
    from struct2hair.render import view_direction

    normals = np.asarray(head.root_normals, np.float64)
    nearest = cKDTree(np.asarray(head.roots, np.float64)).query(result_roots)[1]
    hidden = normals[nearest] @ view_direction(camera) <= 0.2
    far = cKDTree(library_roots).query(result_roots)[0] > 0.03
    return int(np.count_nonzero(hidden & far))


def test_a_horseshoe_keeps_its_hidden_crown_bare(horseshoe, diffusion_head, monkeypatch):
    """bald_sides seen from the front: the clip drops the hair the photo shows bare on
    the crown, but the back of the crown is hidden.  Grown from the nearest guides, its
    roots got the horseshoe's hair (a tuft from the side); with the prior's coverage
    they stay bare, and the strands asked for grow on the horseshoe instead."""
    import struct2hair.fitted as fitted
    import struct2hair.retrieval as retrieval
    from struct2hair.retrieval import Candidate

    library, camera, region = horseshoe
    e = library.entries[0]
    monkeypatch.setattr(retrieval, "rank_hairstyles", lambda *a, **k: [
        Candidate(0, e["family"], e["seed"], e["params"], 0.1, 0.1, 10.0, 2)])
    lib_roots = library.points[0][:, 0].astype(np.float64)
    counts = []
    for reach in (fitted.COVER_REACH, np.inf):
        monkeypatch.setattr(fitted, "COVER_REACH", reach)
        result = fitted.fit_hairstyle(region, camera, diffusion_head, library,
                                      n_strands=600, n_guides=300)
        roots = result.strands.points[result.strands.offsets[:-1]].astype(np.float64)
        counts.append((_hidden_bare_roots(roots, lib_roots, diffusion_head, camera),
                       len(result.strands)))
    (bare, n_bare), (grown, _) = counts
    # Without the rule the hidden bald scalp grows hair (about 170 of 600 strands);
    # with it none of it does, and the result still has the strands asked for.
    assert grown > 60
    assert bare == 0
    assert n_bare >= 0.95 * 600


def test_coverage_is_each_winners_own(diffusion_head):
    """Two winners spread their guides over much the same roots (they can coincide):
    the reach is measured on each winner's own spacing, so a root halfway between two
    guides of one winner is covered although the union's spacing is nearly zero; a
    hidden root far from every guide is not, a root facing the camera always is."""
    from struct2hair.eval_set import eval_camera
    from struct2hair.fitted import _prior_covers
    from struct2hair.head import farthest_point_order
    from struct2hair.render import view_direction

    head = diffusion_head
    camera = eval_camera(192)
    roots = np.asarray(head.roots, np.float64)
    normals = np.asarray(head.root_normals, np.float64)
    facing = normals @ view_direction(camera)
    back = roots[facing < -0.5]
    guides = back[farthest_point_order(back, len(back) // 7)]
    covers = _prior_covers([guides, guides.copy()], head, camera)
    assert covers(back).mean() > 0.99
    # Far from every guide: the hidden back when the guides are all on the front.
    front = roots[facing > 0.5]
    only_front = _prior_covers([front[farthest_point_order(front, len(front) // 7)]],
                               head, camera)
    assert not only_front(back).any()
    assert only_front(front).all()


def test_each_root_grows_from_a_winner_that_may_grow_it():
    """Blended winners: a root goes to one of the winners that may grow it, in
    proportion to their weights, never to one without hair there; where every winner
    may, the draw is ``rng.choice``'s own, so whole-scalp hairstyles keep their
    results bit for bit."""
    from struct2hair.fitted import _owners

    weights = np.array([0.5, 0.3, 0.2])
    may = np.ones((4000, 3), bool)
    may[::3, 0] = False          # the first winner (a horseshoe) has no hair here
    may[1::3, 1:] = False        # only the first one has
    owner = _owners(may, weights, np.random.default_rng(7))
    assert may[np.arange(len(may)), owner].all()
    assert (owner[1::3] == 0).all()
    # Rows where the first may not: the others in proportion 0.3 : 0.2.
    share = np.bincount(owner[::3], minlength=3) / len(owner[::3])
    assert share[0] == 0.0 and abs(share[1] - 0.6) < 0.05
    full = np.ones((500, 3), bool)
    assert np.array_equal(_owners(full, weights, np.random.default_rng(11)),
                          np.random.default_rng(11).choice(3, size=500, p=weights))
