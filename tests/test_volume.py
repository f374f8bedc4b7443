"""Hair volumes: construction, image constraints and growth along the field."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair.camera import AffineCamera
from struct2hair.errors import InputError
from struct2hair.strands import Strands
from struct2hair.volume import (
    HairVolume,
    carve_to_region,
    constrain_orientation,
    extrude_to_region,
    grow_strands,
    head_occlusion,
    volume_from_strands,
)

VS = 0.005


def _frontal_camera(size=256, scale=1000.0):
    return AffineCamera([[scale, 0, 0, size / 2], [0, -scale, 0, size / 2 + 62]],
                        image_size=(size, size))


def _box_volume(lo, hi, direction, head=None, vs=VS):
    """A volume whose occupied voxels are those with centres in the box [lo, hi)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    origin = lo - 4 * vs
    shape = tuple(int(n) for n in np.ceil((hi - lo) / vs).astype(int) + 8)
    idx = np.indices(shape).reshape(3, -1).T
    centres = origin + vs * (idx + 0.5)
    occ = np.all((centres >= lo) & (centres < hi), axis=1).reshape(shape)
    if head is not None:
        occ &= (head.signed_distance(centres) > -0.5 * vs).reshape(shape)
    ori = np.zeros(shape + (3,), np.float32)
    ori[occ] = np.asarray(direction, np.float32) / np.linalg.norm(direction)
    return HairVolume(origin, vs, occ, ori)


@pytest.fixture(scope="module")
def head(diffusion_head):
    return diffusion_head


@pytest.fixture(scope="module")
def top_roots(head):
    """Indices of the roots on the crown (normal nearly +Y)."""
    return np.flatnonzero(head.root_normals[:, 1] > 0.9)


def test_volume_basics():
    occ = np.zeros((4, 5, 6), bool)
    occ[1, 2, 3] = True
    ori = np.zeros((4, 5, 6, 3), np.float32)
    ori[1, 2, 3] = (0, 0, 1)
    vol = HairVolume([0.1, 0.2, 0.3], 0.01, occ, ori)
    centre = vol.centres()
    assert np.allclose(centre, [[0.115, 0.225, 0.335]])
    assert vol.index(centre).tolist() == [[1, 2, 3]]
    assert vol.contains(centre + [0.004, -0.004, 0.004]).tolist() == [True]
    assert vol.contains(centre + [0.006, 0, 0]).tolist() == [False]
    # at the centre the field is exact; half a voxel away it is still the unit direction
    assert np.allclose(vol.sample_orientation(centre + [0.005, 0, 0]), [[0, 0, 1]])
    assert np.allclose(vol.sample_orientation([[0.5, 0.5, 0.5]]), 0)
    with pytest.raises(InputError, match="orientation must have shape"):
        HairVolume([0, 0, 0], 0.01, occ, ori[:-1])
    with pytest.raises(InputError, match="voxel_size"):
        HairVolume([0, 0, 0], -1, occ, ori)


def test_volume_from_strands_holds_strands_outside_the_head(head):
    roots, normals = head.roots[:300].astype(float), head.root_normals[:300].astype(float)
    t = np.linspace(0, 0.06, 25)[None, :, None]
    strands = Strands.from_array(roots[:, None] + t * normals[:, None])
    vol = volume_from_strands(strands, head, voxel_size=VS)
    # every strand point beyond the scalp voxel lies in the volume
    assert vol.contains(strands.as_array()[:, 3:].reshape(-1, 3)).all()
    centres = vol.centres()
    assert head.signed_distance(centres).min() >= -0.5 * VS - 1e-9
    # orientation = root-to-tip tangent (the root normal) where the strands pass
    mid = strands.as_array()[:, 12]
    got = vol.sample_orientation(mid)
    assert np.median(np.sum(got * normals, axis=1)) > 0.95
    # every occupied voxel has a unit direction
    o = vol.orientation[vol.occupancy]
    assert np.allclose(np.linalg.norm(o, axis=1), 1, atol=1e-4)
    with pytest.raises(InputError):
        volume_from_strands(Strands.from_list([[[0, 0], [1, 1]]]), head)


def test_growth_stops_at_the_volume_wall(head, top_roots):
    wall = 0.16
    vol = _box_volume([-0.12, -0.05, -0.12], [0.12, wall, 0.12], [0, 1, 0], head)
    strands = grow_strands(vol, head, top_roots, n_points=40)
    assert len(strands) == top_roots.size
    tips = strands.tips
    # each strand runs up until the occupied voxels end: within one voxel of the wall
    assert np.all(tips[:, 1] <= wall + 1e-6)
    assert np.all(tips[:, 1] >= wall - VS - 1e-6)
    assert np.allclose(strands.roots, head.roots[top_roots], atol=1e-6)


def test_growth_length_comes_from_the_volume(head, top_roots):
    short = _box_volume([-0.12, -0.05, -0.12], [0.12, 0.13, 0.12], [0, 1, 0], head)
    tall = _box_volume([-0.12, -0.05, -0.12], [0.12, 0.2, 0.12], [0, 1, 0], head)
    a = grow_strands(short, head, top_roots).lengths()
    b = grow_strands(tall, head, top_roots).lengths()
    assert np.all(b - a > 0.07 - VS)


def test_growth_follows_a_constant_field(head):
    """Roots away from the head, a constant oblique field: straight strands along it."""
    d = np.array([1.0, -0.5, 0.2]) / np.linalg.norm([1.0, -0.5, 0.2])
    vol = _box_volume([0.2, -0.2, -0.1], [0.4, 0.2, 0.1], d)
    roots = np.array([[0.21, 0.05, 0.0], [0.22, 0.1, -0.05], [0.21, 0.0, 0.05]])
    strands = grow_strands(vol, head, roots, n_points=30)
    for s in strands:
        steps = np.diff(s, axis=0)
        unit = steps / np.linalg.norm(steps, axis=1, keepdims=True)
        assert np.all(unit @ d > np.cos(np.radians(1.0)))
        assert s[-1, 0] > 0.4 - VS - 1e-6  # ran to the far wall (x = 0.4)


def test_growth_follows_a_circular_field(head):
    """Circles about an axis: the strand stays on its circle (radius 5 cm)."""
    centre = np.array([0.0, 0.0, 0.5])
    vs = 0.004
    origin = centre - [0.1, 0.1, 0.03]
    shape = (50, 50, 15)
    idx = np.indices(shape).reshape(3, -1).T
    c = origin + vs * (idx + 0.5)
    rel = c - centre
    r = np.hypot(rel[:, 0], rel[:, 1])
    occ = ((r > 0.02) & (r < 0.09)).reshape(shape)
    tangent = np.stack([-rel[:, 1], rel[:, 0], np.zeros_like(r)], axis=1)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    ori = np.where(occ.reshape(-1, 1), tangent, 0).reshape(shape + (3,)).astype(np.float32)
    vol = HairVolume(origin, vs, occ, ori)
    roots = centre + np.array([[0.05, 0.0, 0.0], [0.0, 0.06, 0.005]])
    strands = grow_strands(vol, head, roots, n_points=200, max_length=0.25,
                           max_turn_deg=30)
    for s, r0 in zip(strands, (0.05, 0.06), strict=True):
        rel = s - centre
        radius = np.hypot(rel[:, 0], rel[:, 1])
        assert np.abs(radius - r0).max() < 0.002
        assert np.ptp(rel[:, 2]) < 1e-4
        angle = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
        assert angle[-1] - angle[0] > 0.2 / r0 * 0.95  # went (counter-clockwise) round
    assert np.all(strands.lengths() > 0.24)


def test_growth_never_enters_the_head(head, top_roots):
    """A field pointing straight down into the head: strands slide over the scalp."""
    vol = _box_volume([-0.15, -0.25, -0.15], [0.15, 0.2, 0.15], [0.05, -1, 0.1])
    strands = grow_strands(vol, head, top_roots[::4], n_points=60, max_length=0.15)
    body = np.ones(strands.n_points, bool)
    body[strands.offsets[:-1]] = False
    assert head.signed_distance(strands.points[body]).min() >= 0
    assert head.signed_distance(strands.roots).min() > -1e-4    # roots on the scalp
    assert np.median(strands.lengths()) > 0.03


def test_growth_sharp_turn_stops(head):
    """The field reverses across a plane: growth stops there instead of folding back."""
    vol = _box_volume([0.2, -0.1, -0.1], [0.5, 0.1, 0.1], [1, 0, 0])
    centres = vol.centres(np.argwhere(vol.occupancy))
    far = centres[:, 0] > 0.3
    idx = np.argwhere(vol.occupancy)[far]
    vol.orientation[idx[:, 0], idx[:, 1], idx[:, 2]] = (-1, 0, 0)
    s = grow_strands(vol, head, [[0.21, 0.0, 0.0]], n_points=20)
    assert s.points[:, 0].max() < 0.3 + VS


def test_growth_validates_input(head):
    vol = _box_volume([0.2, -0.1, -0.1], [0.3, 0.1, 0.1], [1, 0, 0])
    with pytest.raises(InputError, match="root indices"):
        grow_strands(vol, head, np.array([0, len(head.roots)]))
    with pytest.raises(InputError, match="max_turn_deg"):
        grow_strands(vol, head, [[0.21, 0, 0]], max_turn_deg=0)
    with pytest.raises(InputError, match="HairVolume"):
        grow_strands("volume", head, [[0.21, 0, 0]])
    assert len(grow_strands(vol, head, np.zeros((0, 3)))) == 0


def test_carve_removes_background_and_keeps_hidden_hair(head):
    cam = _frontal_camera()
    vol = _box_volume([-0.12, -0.05, -0.14], [0.12, 0.16, 0.14], [0, -1, 0], head)
    mask = np.zeros((256, 256), bool)
    mask[:, 80:176] = True           # hair only in the middle columns (|x| < 4.8 cm)
    carved = carve_to_region(vol, cam, mask, band_px=0)
    c = carved.centres()
    assert np.all(np.abs(c[:, 0]) < 0.049)
    assert carved.n_occupied < vol.n_occupied
    # with the head, voxels behind it (hidden from the camera) stay even off the mask
    mask2 = np.zeros((256, 256), bool)
    kept = carve_to_region(vol, cam, mask2, head=head, band_px=0)
    kc = kept.centres()
    assert kept.n_occupied > 0
    assert np.all(head_occlusion(head, cam, kc))
    assert kc[:, 2].min() < -0.1                       # the back of the head stays
    assert not np.any(kc[:, 2] > 0.12)                 # nothing in front of the face


def test_extrude_fills_the_region(head):
    cam = _frontal_camera()
    vol = _box_volume([-0.1, 0.02, -0.08], [0.0, 0.14, 0.1], [0, -1, 0], head)
    mask = np.zeros((256, 256), bool)
    uv = cam.project(vol.centres())
    mask[int(uv[:, 1].min()):int(uv[:, 1].max()), int(uv[:, 0].min()):200] = True
    out = extrude_to_region(vol, cam, mask, head)
    assert out.n_occupied > vol.n_occupied
    new_c = out.centres()
    new_c = new_c[~vol.contains(new_c)]
    assert cam.project(new_c)[:, 0].max() > 190      # reaches the right part of the region
    assert head.signed_distance(new_c).min() > 0     # added hair lies outside the head
    # the photo shows it, so it lies in front of the head, not hidden behind it (up to
    # voxels at the head's silhouette, tested per image cell of one voxel's footprint)
    assert head_occlusion(head, cam, new_c).mean() < 0.03
    assert np.allclose(np.linalg.norm(out.orientation[out.occupancy], axis=1), 1, atol=1e-4)
    assert out.contains(vol.centres()).all()           # nothing lost


def test_constrain_orientation_follows_the_image_and_keeps_the_sign(head):
    cam = _frontal_camera()
    start = np.array([1.0, -1.0, 0.0]) / np.sqrt(2)
    vol = _box_volume([-0.05, -0.05, 0.14], [0.05, 0.05, 0.24], start)
    theta = np.full((256, 256), np.pi / 2, np.float32)   # vertical on screen
    conf = np.ones((256, 256), np.float32)
    mask = np.ones((256, 256), bool)
    out = constrain_orientation(vol, cam, theta, conf, mask, iterations=4)
    idx = np.argwhere(out.occupancy)
    depth = out.centres(idx) @ cam.view_direction
    front = idx[depth > depth.max() - 0.01]
    o = out.orientation[front[:, 0], front[:, 1], front[:, 2]]
    # v points down on screen = -Y in the head frame; the sign agrees with the start
    assert np.median(o @ [0, -1, 0]) > np.cos(np.radians(15))
    assert np.allclose(np.linalg.norm(out.orientation[out.occupancy], axis=1), 1, atol=1e-4)
    # zero confidence: nothing changes beyond smoothing of an already constant field
    same = constrain_orientation(vol, cam, theta, np.zeros_like(conf), mask)
    assert np.allclose(same.orientation[same.occupancy], start, atol=1e-5)
    # unknown orientation (NaN theta or confidence, as an OrientationField has off the
    # hair) leaves the field as it was
    unknown = constrain_orientation(vol, cam, np.full_like(theta, np.nan),
                                    np.full_like(conf, np.nan), mask)
    assert np.allclose(unknown.orientation[unknown.occupancy], start, atol=1e-5)
    with pytest.raises(InputError, match="same"):
        constrain_orientation(vol, cam, theta[:10], conf, mask)


def test_constrain_orientation_strokes(head):
    cam = _frontal_camera()
    vol = _box_volume([-0.05, -0.05, 0.14], [0.05, 0.05, 0.24], [0, -1, 0])
    # along a row of voxel centres
    stroke = Strands.from_list([np.linspace([-0.0475, 0.0025, 0.1925],
                                            [0.0475, 0.0025, 0.1925], 20)])
    mask = np.zeros((256, 256), bool)
    out = constrain_orientation(vol, cam, np.zeros((256, 256)), np.zeros((256, 256)), mask,
                                strokes=stroke, iterations=2)
    got = out.sample_orientation(stroke.points[3:-3])
    assert np.all(got @ [1, 0, 0] > 0.9)
