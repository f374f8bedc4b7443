"""Attachment of the sketch to the scalp, CHS matching with the index, depth transfer, HSD."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from struct2hair.camera import AffineCamera
from struct2hair.chs import CHSDatabase, hausdorff_gradient_distance, resample_for_distance
from struct2hair.errors import CHSError, InputError
from struct2hair.lifting import (
    CHSIndex,
    attach_strokes,
    build_hsd,
    choose_roots,
    match_strokes,
    polynomial_order,
    poor_matches,
    transfer_depth,
)
from struct2hair.strands import Strands

RADIUS = 0.1


def _sphere_head(n=600, seed=0):
    """Roots on the upper part of a 10 cm sphere (a stand-in scalp), normals outward."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(4 * n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v = v[v[:, 1] > -0.1][:n]
    return SimpleNamespace(roots=(RADIUS * v).astype(np.float32),
                           root_normals=v.astype(np.float32), name="sphere")


def _camera(yaw=0.3, pitch=0.1):
    R = np.diag([1.0, -1.0, -1.0]) @ Rotation.from_euler("yx", [yaw, pitch]).as_matrix()
    return AffineCamera.scaled_orthographic(R, 1200.0, [256.0, 256.0], image_size=(512, 512))


def _hanging_strand(root, normal, rng, n=24):
    """A strand leaving the scalp along its normal, then falling with a random sway/curl."""
    length = rng.uniform(0.08, 0.25)
    t = np.linspace(0.0, 1.0, n)[:, None]
    grow = root + normal * 0.03 * np.sin(np.pi / 2 * np.minimum(t * 4, 1))
    fall = np.c_[np.zeros(n), -length * t[:, 0] ** 1.5, np.zeros(n)]
    amp, freq, phase = rng.uniform(0, 0.015), rng.uniform(0.5, 3), rng.uniform(0, 6)
    sway = amp * np.c_[np.sin(2 * np.pi * freq * t[:, 0] + phase), np.zeros(n),
                       np.cos(2 * np.pi * freq * t[:, 0] + phase)]
    return grow + fall + sway * t


def _database(head, n=60, seed=1, length=32):
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(head.roots), n, replace=False)
    strands = [_hanging_strand(head.roots[i].astype(np.float64),
                               head.root_normals[i].astype(np.float64), rng) for i in pick]
    points = Strands.from_list(strands).resample(count=length).as_array()
    src = np.array([f"style_{i % 3}" for i in range(n)])
    lengths = Strands.from_array(points).lengths()
    return CHSDatabase(points=points, roots=points[:, 0], lengths=lengths,
                       region=np.arange(n), member_count=np.full(n, 10),
                       point_count=np.full(n, length), source=src,
                       sources=np.array(["style_0", "style_1", "style_2"]),
                       source_strands=np.full(3, 200), source_points=np.full(3, 200 * length))


@pytest.fixture(scope="module")
def head():
    return _sphere_head()


@pytest.fixture(scope="module")
def db(head):
    return _database(head)


def _polyline_distance(points, curve, samples=4000):
    """Distance from each point to a densely resampled curve."""
    dense = Strands.from_list([curve]).resample(count=samples).points.astype(np.float64)
    d = np.linalg.norm(points[:, None, :] - dense[None], axis=2)
    return d.min(axis=1)


# ---------------------------------------------------------------------- depth transfer
def test_depth_transfer_recovers_the_projected_centre(db):
    cam = _camera()
    for c in (0, 7, 33):
        centre = db.points[c].astype(np.float64)
        stroke = Strands.from_list([cam.project(centre)]).resample(step=1.5)[0]
        lifted = transfer_depth(stroke, centre, cam)
        assert np.allclose(cam.project(lifted), stroke, atol=1e-3)  # image position kept
        # Every lifted point lies on the centre (within 0.5 mm), root exactly.
        assert _polyline_distance(lifted, centre).max() < 5e-4
        assert np.allclose(lifted[0], centre[0], atol=1e-5)
        with_root = transfer_depth(stroke, centre, cam, root_3d=centre[0])
        assert np.array_equal(with_root[0], centre[0])
        assert np.abs(with_root - lifted).max() < 1e-4


def test_depth_transfer_maps_relative_arc_length(db):
    """A stroke twice as long in the image gets the same depth profile, stretched."""
    cam = AffineCamera([[1000, 0, 0, 0], [0, -1000, 0, 0]])
    centre = np.c_[np.zeros(40), -np.linspace(0, 0.1, 40), 0.05 * np.sin(np.linspace(0, 3, 40))]
    stroke = np.c_[np.full(81, 50.0), np.linspace(0, 200, 81)]
    lifted = transfer_depth(stroke, centre, cam)
    expected = 0.05 * np.sin(3 * np.linspace(0, 1, 81))
    assert np.abs(lifted[:, 2] - expected).max() < 1e-4
    assert np.allclose(lifted[:, :2], np.c_[np.full(81, 0.05), -stroke[:, 1] / 1000])


def test_depth_transfer_shifts_to_the_root_depth():
    cam = AffineCamera([[1000, 0, 0, 0], [0, -1000, 0, 0]])
    centre = np.c_[np.zeros(10), -np.linspace(0, 0.1, 10), np.linspace(0.05, 0.08, 10)]
    stroke = cam.project(centre)
    root = np.array([0.0, 0.0, 0.02])
    lifted = transfer_depth(stroke, centre, cam, root_3d=root)
    assert np.array_equal(lifted[0], root)
    assert np.allclose(lifted[:, 2], centre[:, 2] - 0.03, atol=1e-9)


# ---------------------------------------------------------------------- matching
def test_index_matches_brute_force_and_finds_the_source_centre(head, db):
    cam = _camera()
    rng = np.random.default_rng(3)
    index = CHSIndex(db, cam)
    truth = rng.choice(len(db), 12, replace=False)
    strokes = Strands.from_list(
        [cam.project(db.points[c]) + rng.normal(scale=0.7, size=(db.n_points, 2))
         for c in truth])
    fast = match_strokes(strokes, index, k_candidates=8)
    brute = match_strokes(strokes, index, k_candidates=len(db))
    assert [m.centre for m in fast] == [m.centre for m in brute]
    assert [m.centre for m in fast] == truth.tolist()
    assert all(m.candidates == 8 for m in fast) and brute[0].candidates == len(db)
    # The brute-force scan really is the argmin of eq. 3.3 over every projected centre.
    sampled = strokes.resample(step=index.step)
    for i in (0, 5):
        d = [hausdorff_gradient_distance(sampled[i], index.projected[j]) for j in range(len(db))]
        assert brute[i].centre == int(np.argmin(d))
        assert np.isclose(brute[i].distance, min(d))
    assert fast[0].source == db.source[truth[0]]


def test_index_on_random_strokes_agrees_with_brute_force(head, db):
    """Strokes not derived from any centre: the index still finds the exhaustive optimum."""
    cam = _camera(yaw=-0.2)
    rng = np.random.default_rng(11)
    others = _database(head, n=20, seed=99)
    strokes = Strands.from_list([cam.project(p) + rng.normal(scale=1.0, size=(32, 2))
                                 for p in others.points])
    index = CHSIndex(db, cam)
    fast = match_strokes(strokes, index, k_candidates=24)
    brute = match_strokes(strokes, index, k_candidates=len(db))
    agree = np.mean([f.centre == b.centre for f, b in zip(fast, brute, strict=True)])
    assert agree >= 0.9
    assert all(f.distance >= b.distance - 1e-9 for f, b in zip(fast, brute, strict=True))


def test_index_step_and_resampling(db):
    cam = _camera()
    index = CHSIndex(db, cam)
    expected, step = resample_for_distance(
        Strands.from_array(cam.project(db.points.reshape(-1, 3)).reshape(len(db), -1, 2)))
    assert step == index.step
    assert index.projected.allclose(expected, atol=1e-3)


# ---------------------------------------------------------------------- attachment
def _segment_angles(stroke):
    d = np.diff(stroke, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(d[1:] * d[:-1], axis=1), -1, 1)))


def _arc(centre, radius, a0, a1, n=40):
    a = np.linspace(a0, a1, n)
    return np.c_[centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)]


def test_attachment_starts_at_a_projected_root_and_is_smooth(head):
    cam = _camera(yaw=0.0, pitch=0.0)
    strokes = Strands.from_list([
        np.c_[np.full(30, 200.0), np.linspace(180, 400, 30)],      # straight, falling
        _arc((300, 300), 60, -1.2, 1.5),                              # bent
        np.c_[230 + 20 * np.cos(np.linspace(0, 6, 80)) + np.linspace(0, 40, 80),
              200 + np.linspace(0, 150, 80) + 20 * np.sin(np.linspace(0, 6, 80))],  # curly
    ])
    roots = choose_roots(strokes, cam, head)
    attached = attach_strokes(strokes, cam, head, root_index=roots)
    projected = cam.project(head.roots[roots])
    assert np.allclose(attached.roots, projected, atol=1e-3)
    for i, (stroke, original) in enumerate(zip(attached, strokes, strict=True)):
        seg = np.linalg.norm(np.diff(stroke, axis=0), axis=1)
        assert np.allclose(seg[:-1], 2.0, rtol=0.05)                # equal arc length
        assert _segment_angles(stroke).max() < 25.0, i              # no kink anywhere
        # The attached stroke still follows the sketch stroke (within a few pixels).
        assert _polyline_distance(original.astype(np.float64), stroke).max() < 4.0, i


def test_polynomial_order_follows_curvature():
    t = np.linspace(0, 1, 50)
    assert polynomial_order(np.c_[100 * t, 3 * t]) == 2
    assert polynomial_order(_arc((0, 0), 50, 0, 2.0)) == 3
    assert polynomial_order(_arc((0, 0), 50, 0, 3.5)) == 4
    assert polynomial_order(_arc((0, 0), 20, 0, 12.0, n=200)) == 5


def test_roots_are_chosen_on_the_camera_side(head):
    cam = _camera(yaw=0.4, pitch=0.0)
    facing = head.root_normals @ cam.view_direction
    uv = cam.project(head.roots)
    # Strokes starting over the projected scalp, falling down.
    starts = uv[np.argsort(-facing)[:10]]
    strokes = Strands.from_list([s + np.c_[np.zeros(20), np.linspace(0, 80, 20)]
                                 for s in starts])
    chosen = choose_roots(strokes, cam, head)
    assert np.all(facing[chosen] >= -0.2)
    assert np.all(np.linalg.norm(uv[chosen] - starts, axis=1) < 15.0)


# ---------------------------------------------------------------------- HSD
def test_build_hsd_keeps_image_positions_and_exact_roots(head, db):
    cam = _camera()
    rng = np.random.default_rng(5)
    picks = rng.choice(len(db), 6, replace=False)
    strokes = Strands.from_list([cam.project(db.points[c][3:]) for c in picks])
    hsd = build_hsd(strokes, db, cam, head, k_candidates=8)
    assert len(hsd) == 6 and hsd.strokes.dim == 3
    roots = np.array([p["root"] for p in hsd.provenance])
    assert np.array_equal(hsd.strokes.roots, head.roots[roots])
    attached = attach_strokes(strokes, cam, head, root_index=roots)
    for lifted, flat in zip(hsd.strokes, attached, strict=True):
        assert np.allclose(cam.project(lifted), flat, atol=0.05)
    for p in hsd.provenance:
        assert set(p) >= {"source", "centre", "distance", "root", "order"}
        assert p["source"] == db.source[p["centre"]] and p["distance"] >= 0
    assert hsd.meta["camera"]["P"] == cam.P.tolist()
    # Each stroke takes the depth profile of the centre it was matched to (relative to its
    # root, which sits on the scalp): measured at most 0.12 mm off on average here.
    depth = cam.view_direction
    for lifted, p in zip(hsd.strokes, hsd.provenance, strict=True):
        lifted = np.asarray(lifted, np.float64)
        centre = np.asarray(db.points[p["centre"]], np.float64)
        expected = np.interp(_relative_arc(cam.project(lifted)),
                             _relative_arc(cam.project(centre)), centre @ depth)
        error_mm = np.abs((lifted - lifted[0]) @ depth - (expected - centre[0] @ depth)) * 1000
        assert error_mm.mean() < 1.0, p
    # End to end, the roots are chosen from the image alone, and on this sphere a stroke
    # that starts 3 points down its strand is often attached to another root (median
    # 24 mm away), which rules the true centre out by root depth: the match rate is only
    # about 2/3 here.  The next test isolates matching and depth transfer.
    assert np.mean([p["centre"] == c for p, c in zip(hsd.provenance, picks, strict=True)]) >= 0.5


def _relative_arc(uv: np.ndarray) -> np.ndarray:
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(uv, axis=0), axis=1))]
    return s / s[-1]


def test_matching_and_depth_transfer_with_the_true_roots(head, db):
    """Strokes cut from known centres, attached at those centres' roots: the matcher
    must find the centres and the lifted strokes must take their depth."""
    cam = _camera()
    picks = np.random.default_rng(5).choice(len(db), 12, replace=False)
    centres = np.asarray(db.points, np.float64)[picks]
    strokes = Strands.from_list([cam.project(c[3:]) for c in centres])
    roots = np.argmin(np.linalg.norm(head.roots[None] - centres[:, None, 0], axis=2), axis=1)
    assert np.linalg.norm(head.roots[roots] - centres[:, 0], axis=1).max() < 1e-6
    attached = attach_strokes(strokes, cam, head, root_index=roots)
    depth = cam.view_direction
    matches = match_strokes(attached, CHSIndex(db, cam), k_candidates=len(db),
                            root_depths=head.roots[roots] @ depth)
    assert np.mean([m.centre == c for m, c in zip(matches, picks, strict=True)]) >= 11 / 12
    for stroke, match, root in zip(attached, matches, roots, strict=True):
        centre = np.asarray(db.points[match.centre], np.float64)
        lifted = transfer_depth(stroke, centre, cam, root_3d=head.roots[root])
        assert np.allclose(cam.project(lifted), stroke, atol=0.05)  # image position kept
        # Depth along the view at the same relative arc length (in the image) as on the
        # matched centre: within a millimetre on average, 3 mm everywhere.
        expected = np.interp(_relative_arc(stroke), _relative_arc(cam.project(centre)),
                             centre @ depth)
        error_mm = np.abs(lifted @ depth - expected) * 1000
        assert error_mm.mean() < 1.0 and error_mm.max() < 3.0


def test_bad_inputs(head, db):
    cam = _camera()
    with pytest.raises(InputError, match="no stroke"):
        build_hsd(Strands.empty(2), db, cam, head)
    with pytest.raises(InputError, match="2D"):
        attach_strokes(Strands.from_list([[[0, 0, 0], [1, 1, 1]]]), cam, head)
    with pytest.raises(CHSError):
        CHSIndex(CHSDatabase.empty(), cam)
    with pytest.raises(InputError, match="roots"):
        choose_roots(Strands.from_list([[[0, 0], [1, 1]]]), cam, SimpleNamespace(roots=None))
    with pytest.raises(InputError, match="k_candidates"):
        match_strokes(Strands.from_list([[[0, 0], [1, 1]]]), CHSIndex(db, cam), 0)
    with pytest.raises(InputError, match="NaN"):
        transfer_depth(np.array([[0, np.nan]]), db.points[0], cam)


def test_tiny_strokes_attach_and_lift(head, db):
    """One- and two-point strokes still get a root and a smooth connector."""
    cam = _camera(yaw=0.0, pitch=0.0)
    strokes = Strands.from_list([[[256.0, 150.0]], [[230.0, 160.0], [228.0, 190.0]]])
    attached = attach_strokes(strokes, cam, head)
    assert all(len(s) >= 2 for s in attached)
    hsd = build_hsd(strokes, db, cam, head)
    assert len(hsd) == 2 and np.isfinite(hsd.strokes.points).all()


# ---------------------------------------------------------------------- bad-match guards
def test_lifted_length_is_bounded_by_the_centres_foreshortening():
    """Eq. 5.4 squeezes a long centre's depth range onto a short stroke (L2 >> L1); the
    bound keeps the stroke no more foreshortened than the centre, keeping its shape."""
    cam = AffineCamera([[1000, 0, 0, 0], [0, -1000, 0, 0]])
    t = np.linspace(0, 1, 40)
    # 0.1 m down in the image while swinging 0.06 m in depth: ratio 3D / in-plane > 1.
    centre = np.c_[np.zeros(40), -0.1 * t, 0.03 * np.sin(2 * np.pi * t)]
    rho = np.linalg.norm(np.diff(centre, axis=0), axis=1).sum() / 0.1
    stroke = np.c_[np.full(21, 50.0), np.linspace(0, 20, 21)]  # 2 cm: L2 / L1 = 5
    free = transfer_depth(stroke, centre, cam, limit_length=False)
    bounded = transfer_depth(stroke, centre, cam)

    def length(p):
        return np.linalg.norm(np.diff(p, axis=0), axis=1).sum()

    assert length(free) > 2.5 * 0.02 * rho  # the unbounded transfer blows the length up
    assert length(bounded) <= 0.02 * rho * 1.021
    assert length(bounded) >= 0.02 * rho * 0.99  # the bound is met, not undershot
    assert np.allclose(bounded[:, :2], free[:, :2])  # image position untouched
    # Same depth shape, smaller amplitude: the offsets from the root are proportional.
    alpha = (bounded[-5, 2] - bounded[0, 2]) / (free[-5, 2] - free[0, 2])
    assert 0 < alpha < 1
    assert np.allclose(bounded[:, 2] - bounded[0, 2], alpha * (free[:, 2] - free[0, 2]),
                       atol=1e-9)


def test_poor_matches_relative_floor_and_majority():
    d = np.array([10, 12, 9, 11, 13, 10, 60, 300.0])
    scale = 1000.0  # px per metre: the 5 cm floor is 50 px
    assert np.flatnonzero(poor_matches(d, scale)).tolist() == [6, 7]
    # 60 px is 5.5x the median but within a 10 cm floor: kept.
    assert np.flatnonzero(poor_matches(d, scale, match_floor_m=0.1)).tolist() == [7]
    # A tighter ratio finds more; min_kept caps the share dropped, the worst first.
    few = poor_matches(d, 100.0, max_match_ratio=1.01, min_kept=0.5)
    assert np.flatnonzero(few).tolist() == [1, 4, 6, 7]
    assert poor_matches(d, 100.0, max_match_ratio=1.01).sum() == 2  # default: 3/4 kept
    assert np.flatnonzero(poor_matches(d, scale, min_kept=0.8)).tolist() == [7]
    assert not poor_matches(np.full(5, 400.0), scale).any()  # uniform: nothing stands out
    with pytest.raises(InputError):
        poor_matches(d, scale, max_match_ratio=1.0)
    with pytest.raises(InputError):
        poor_matches([1.0, np.nan], scale)


def test_build_hsd_drops_a_stroke_with_no_counterpart(head, db):
    cam = _camera()
    rng = np.random.default_rng(5)
    picks = rng.choice(len(db), 8, replace=False)
    strokes = [cam.project(db.points[c][3:]) for c in picks]
    # A trace looping four times around the side of the head: no hanging centre
    # resembles it, and its 2D length alone is over a metre at the head.
    a = np.linspace(0, 8 * np.pi, 400)
    loop = np.c_[300 + 60 * np.cos(a) + 0.2 * a, 200 + 60 * np.sin(a)]
    sketch = Strands.from_list(strokes[:4] + [loop] + strokes[4:])
    hsd = build_hsd(sketch, db, cam, head, k_candidates=16)
    assert len(hsd) == 8
    assert [p["stroke"] for p in hsd.provenance] == [0, 1, 2, 3, 5, 6, 7, 8]
    (dropped,) = hsd.meta["dropped_strokes"]
    assert dropped["stroke"] == 4 and dropped["distance"] > dropped["limit_px"]
    assert max(p["distance"] for p in hsd.provenance) <= dropped["limit_px"]
    kept_all = build_hsd(sketch, db, cam, head, k_candidates=16, max_match_ratio=None)
    assert len(kept_all) == 9 and kept_all.meta["dropped_strokes"] == []
    assert kept_all.strokes.lengths().max() > 1.0 > hsd.strokes.lengths().max()
