"""Hair over the temples: the fitted method roots strands on the temples' skin where the
photo shows hair that the scalp's strands leave bare (sideburns, an afro's sides)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

SIZE = 192


@pytest.fixture(scope="module")
def crop(diffusion_head, one_style_render):
    """A short straight library hairstyle, its render's hair region and camera, and the
    same region with hair over both temples (the head's temple skin the camera sees)."""
    import cv2

    from struct2hair.fitted import _scalp_reach, _temple_zone
    from struct2hair.retrieval import HeadOccluder, project_points

    head = diffusion_head
    library, camera, region = one_style_render(head, "short_straight", SIZE,
                                               n_strands=300, n_points=16)
    verts = np.asarray(head.vertices, np.float64)
    tree = cKDTree(np.asarray(head.roots, np.float64))
    skin = tree.query(verts)[0] > _scalp_reach(tree)
    occluder = HeadOccluder(head, camera, (SIZE, SIZE))
    uv, depth = project_points(camera, verts[skin & _temple_zone(head, verts)])
    iu, iv = np.round(uv).astype(int).T
    seen = ~occluder.hidden_by_head(uv, depth)
    temples = np.zeros((SIZE, SIZE), np.uint8)
    temples[iv[seen], iu[seen]] = 1
    temples = (cv2.dilate(temples, np.ones((3, 3), np.uint8)) > 0) & occluder.mask & ~region
    return library, camera, region, temples


def _fit(crop, head, region, temples: bool):
    from struct2hair.fitted import fit_hairstyle

    library, camera = crop[0], crop[1]
    # The bare bands' copies (on by default) would copy temple strands too: the temple
    # step is looked at alone.
    return fit_hairstyle(region, camera, head, library, n_strands=600, n_guides=300,
                         temples=temples, bare=False)


def _shown(strands, camera, head):
    from struct2hair.retrieval import HeadOccluder, hair_silhouette

    return hair_silhouette(strands, camera, (SIZE, SIZE),
                           occluder=HeadOccluder(head, camera, (SIZE, SIZE)))


def test_temple_zone_is_beside_the_eyes_above_the_ear_lobes(diffusion_head):
    from struct2hair.fitted import _temple_zone

    head = diffusion_head
    lm = np.asarray(head.landmarks, np.float64)
    verts = np.asarray(head.vertices, np.float64)
    zone = _temple_zone(head, verts)
    assert zone.any()
    inner = verts[zone]
    assert np.all(np.abs(inner[:, 0]) > min(abs(lm[36, 0]), abs(lm[45, 0])))
    assert np.all(inner[:, 1] > max(lm[2, 1], lm[14, 1]))
    # Both sides, and none of the face between the eyes, the cheeks below the lobes or
    # the back of the head.
    assert (inner[:, 0] > 0).any() and (inner[:, 0] < 0).any()
    assert not _temple_zone(head, lm[[27, 30, 33, 8]]).any()
    assert not _temple_zone(head, np.array([[0.07, lm[36, 1], lm[0, 2] - 0.05]])).any()


def test_hair_over_the_temples_grows_there_and_only_where_the_photo_shows_it(
        crop, diffusion_head):
    """Without the step the temple band the region shows stays bare (the scalp's
    strands lie behind the temple's skin); with it the band is mostly covered, the
    strand count is the same, the new roots lie on the temples' skin, and no new
    strand shows over the background.  On the crop's own region (no hair over the
    temples) the step adds next to nothing."""
    head = diffusion_head
    library, camera, region, temples = crop
    assert temples.sum() > 100
    wider = region | temples
    without = _fit(crop, head, wider, temples=False)
    with_temples = _fit(crop, head, wider, temples=True)
    covered = [float(_shown(r.strands, camera, head)[temples].mean())
               for r in (without, with_temples)]
    assert covered[0] < 0.25
    assert covered[1] > 0.6
    added = with_temples.meta["clip"]["temples"]
    assert added > 10
    assert len(with_temples.strands) == len(without.strands)
    from struct2hair.fitted import _scalp_reach
    roots = with_temples.strands.roots.astype(np.float64)
    tree = cKDTree(np.asarray(head.roots, np.float64))
    off_scalp = tree.query(roots)[0] > _scalp_reach(tree)
    assert int(off_scalp.sum()) == added
    from struct2hair.fitted import _temple_floor, _temple_zone
    assert _temple_zone(head, roots[off_scalp]).all()
    # Hair on the temples, not a beard: the new strands end at the ear lobes' height.
    new = with_temples.strands.subset(np.flatnonzero(off_scalp))
    assert new.points[:, 1].min() >= _temple_floor(head) - 0.002
    # Nothing new over the background: the result's visible hair stays in the region
    # dilated by the clip's band.
    import cv2

    from struct2hair.fitted import default_band_px
    band = default_band_px((SIZE, SIZE))
    allowed = cv2.dilate(wider.astype(np.uint8),
                         np.ones((2 * band + 3, 2 * band + 3), np.uint8)) > 0
    spill = _shown(with_temples.strands, camera, head) & ~allowed
    assert spill.sum() <= 0.01 * wider.sum()
    # The crop's own region: its temples show no hair, so hardly any strand is added.
    own = _fit(crop, head, region, temples=True)
    assert own.meta["clip"]["temples"] <= 0.02 * len(own.strands)
    assert without.meta["clip"]["temples"] == 0
