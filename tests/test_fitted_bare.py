"""Bare bands beside the hair: the fitted method copies the nearest visible strands out
over hair the photo shows off the head that the deformed strands leave bare (a winner
thinner than the photo's hair, locks beside the neck), and leaves the outline's
slivers alone."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

SIZE = 192


@pytest.fixture(scope="module")
def bob(diffusion_head, one_style_render):
    """A bob library hairstyle, its camera and render's hair region, and a band of
    hair beside its left side off the head, 7 px wide (the reach and the least width
    at this size lie at 7.7 and 3.8 px)."""
    import cv2

    from struct2hair.retrieval import HeadOccluder

    head = diffusion_head
    library, camera, region = one_style_render(head, "bob", SIZE, n_strands=400,
                                               n_points=24)
    occluder = HeadOccluder(head, camera, (SIZE, SIZE))

    def band(width):
        grown = cv2.dilate(region.astype(np.uint8), np.ones((2 * width + 1,) * 2,
                                                            np.uint8)) > 0
        left = np.arange(SIZE)[None, :] < SIZE // 2
        rows = np.arange(SIZE)[:, None] > SIZE * 0.35
        return grown & ~region & ~occluder.mask & left & rows

    return library, camera, region, band


def _fill(bob, head, region):
    """The library hairstyle as it is (no deformation) and after :func:`_fill_bare`
    against ``region``."""
    from struct2hair.fitted import _clip, _clip_frame, _fill_bare

    library, camera = bob[0], bob[1]
    frame = _clip_frame(camera, region, head, None, None, None)
    strands, _ = _clip(library.strands(0), frame)
    return strands, _fill_bare(strands, region, frame, head, seed=0)


def _shown(strands, camera, head):
    from struct2hair.retrieval import HeadOccluder, hair_silhouette

    return hair_silhouette(strands, camera, (SIZE, SIZE),
                           occluder=HeadOccluder(head, camera, (SIZE, SIZE)))


def test_a_bare_band_beside_the_hair_is_covered_by_copies_rooted_on_the_scalp(
        bob, diffusion_head):
    """The undeformed hairstyle leaves the band bare; after the step it is mostly covered,
    the strand count is the same, every root is still one of the scalp's, no strand
    jumps, and nothing new shows over the background."""
    import cv2

    from struct2hair.fitted import default_band_px

    head = diffusion_head
    library, camera, region, band = bob
    side = band(7)
    assert side.sum() > 150
    wider = region | side
    before, (after, added) = _fill(bob, head, wider)
    covered = [float(_shown(r, camera, head)[side].mean()) for r in (before, after)]
    assert covered[0] < 0.2
    assert covered[1] > 0.6
    assert added > 10
    assert len(after) == len(before)
    roots = after.roots.astype(np.float64)
    assert cKDTree(np.asarray(head.roots, np.float64)).query(roots)[0].max() < 0.003
    # Bent, not torn: no segment longer than the longest the strands had before.
    longest = [r.segment_lengths().max() for r in (before, after)]
    assert longest[1] <= 1.5 * longest[0] + 0.001
    band_px = default_band_px((SIZE, SIZE))
    allowed = cv2.dilate(wider.astype(np.uint8),
                         np.ones((2 * band_px + 3, 2 * band_px + 3), np.uint8)) > 0
    spill = _shown(after, camera, head) & ~allowed
    assert spill.sum() <= 0.01 * wider.sum()


def test_the_outlines_slivers_and_a_region_the_strands_fill_are_left_alone(
        bob, diffusion_head):
    """A band 2 px wide (narrower than the least width) and the hairstyle's own region
    get next to no copies: filling the outline's slivers is spill."""
    head = diffusion_head
    library, camera, region, band = bob
    for reg in (region, region | band(2)):
        before, (after, added) = _fill(bob, head, reg)
        assert added <= 0.02 * len(before)
