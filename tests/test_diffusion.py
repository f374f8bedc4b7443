"""Full-head diffusion (thesis §5.3, Alg. 5.1, eq. 5.5-5.8) and ground-truth regrowth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from struct2hair.diffusion import (
    DiffusionOptions,
    diffuse,
    diffuse_hairstyle,
    direction_neighbour_count,
    fringe_mask,
    multiquadric,
    rbf_lengths,
    regrow_from_chs,
)
from struct2hair.errors import InputError, Struct2HairError
from struct2hair.hsd import HSD
from struct2hair.strands import Strands

N = 1000


@pytest.fixture(scope="module")
def hsd(diffusion_head, gravity_hsd_factory):
    return gravity_hsd_factory(diffusion_head, 30, seed=1)


@pytest.fixture(scope="module")
def result(hsd, diffusion_head):
    return diffuse(hsd, diffusion_head, DiffusionOptions(n_strands=N, patch_size=10))


def _neighbour_bounds(queries, centre_roots, centre_lengths, k):
    _, nb = cKDTree(centre_roots).query(queries, k=k)
    vals = centre_lengths[nb]
    return vals.min(axis=1), vals.max(axis=1)


# ---------------------------------------------------------------------- geometry
def test_every_strand_grows_from_a_head_root_and_stays_outside(result, diffusion_head):
    strands = result.strands
    assert len(strands) == N
    assert np.all(strands.counts == 100)
    # strand i grows from head root i: every head root gets exactly one strand
    np.testing.assert_array_equal(strands.roots, diffusion_head.roots)
    sd = diffusion_head.signed_distance(strands.points)
    assert sd.min() >= -1e-3
    # the strands do leave the scalp: tips are well away from it on average
    assert np.median(diffusion_head.signed_distance(strands.tips)) > 0.01


def test_lengths_lie_between_neighbouring_centres(result, hsd):
    k = DiffusionOptions().n_neighbours
    lo, hi = _neighbour_bounds(result.roots, hsd.strokes.roots, hsd.strokes.lengths(), k)
    lengths = result.strands.lengths()
    assert np.all(lengths >= lo - 1e-5) and np.all(lengths <= hi + 1e-5)
    # the strand is integrated to exactly its interpolated length
    np.testing.assert_allclose(lengths, result.target_lengths, rtol=1e-4)
    # and the lengths vary: short front (fringe-like) strokes, long back ones
    front = result.roots[:, 2] > 0.06
    assert lengths[front].mean() < 0.6 * lengths[result.roots[:, 2] < -0.03].mean()


def test_rounds_grow_patches_that_expand(result):
    grown = result.rounds_grown
    assert sum(grown) == N
    assert grown[1] > grown[0]  # a round grows more than the one before while X lasts
    assert np.all(np.isin(result.round_index, np.arange(len(grown))))
    # first round: each of the 30 strokes claims its 10 nearest roots (some shared)
    assert grown[0] <= 30 * 10


def test_smaller_patches_take_more_rounds(hsd, diffusion_head):
    rounds = [diffuse(hsd, diffusion_head, DiffusionOptions(n_strands=N, patch_size=m,
                                                            n_points=12)).n_rounds
              for m in (5, 50)]
    assert rounds[0] > rounds[1]


def test_strands_follow_their_neighbouring_strokes(result, hsd):
    """Strands rooted next to a stroke run parallel to it (eq. 5.8)."""
    strokes = hsd.strokes.resample(count=100).as_array()
    dist, nearest = cKDTree(hsd.strokes.roots).query(result.roots)
    close = dist < 0.006
    assert close.sum() >= 10
    grown = result.strands.as_array()[close]
    ref = strokes[nearest[close]]
    # compare shapes relative to the roots, over the shorter of the two lengths
    t_grown = np.diff(grown, axis=1)
    t_ref = np.diff(ref, axis=1)
    cos = np.sum(t_grown * t_ref, axis=-1) / (
        np.linalg.norm(t_grown, axis=-1) * np.linalg.norm(t_ref, axis=-1))
    assert np.median(cos) > 0.95


def test_deterministic_for_a_seed(hsd, diffusion_head):
    opts = DiffusionOptions(n_strands=1500, seed=3, n_points=20)
    a = diffuse_hairstyle(hsd, diffusion_head, opts)
    b = diffuse_hairstyle(hsd, diffusion_head, opts)
    assert a == b


def test_more_strands_than_head_roots_sample_the_scalp(hsd, diffusion_head):
    opts = DiffusionOptions(n_strands=1500, n_points=10)
    strands = diffuse_hairstyle(hsd, diffusion_head, opts)
    assert len(strands) == 1500
    np.testing.assert_array_equal(strands.roots[:N], diffusion_head.roots)
    assert np.abs(diffusion_head.signed_distance(strands.roots[N:])).max() < 1.5e-3
    # the extra roots fill the scalp: each is near an existing root
    d, _ = cKDTree(diffusion_head.roots).query(strands.roots[N:])
    assert d.max() < 0.02


def test_step_resamples_the_output(hsd, diffusion_head):
    strands = diffuse_hairstyle(hsd, diffusion_head,
                                DiffusionOptions(n_strands=N, n_points=30, step=0.01))
    seg = np.linalg.norm(np.diff(strands[0], axis=0), axis=1)
    np.testing.assert_allclose(seg, 0.01, rtol=0.05)


def test_progress_reports_growing_fractions(hsd, diffusion_head):
    seen = []
    diffuse(hsd, diffusion_head, DiffusionOptions(n_strands=N, n_points=5),
            progress=lambda stage, fraction: seen.append((stage, fraction)))
    fractions = [fraction for _, fraction in seen]
    assert {stage for stage, _ in seen} == {"diffusion"}
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(1.0)
    assert len(seen) >= 2


# ---------------------------------------------------------------------- fringe
def test_fringe_lengths_follow_only_fringe_centres(hsd, diffusion_head):
    opts = DiffusionOptions(n_strands=N, fringe_ratio=0.2, fringe_length=0.5, n_points=20)
    res = diffuse(hsd, diffusion_head, opts)
    assert res.fringe.mean() == pytest.approx(0.2, abs=0.01)
    centre_roots = hsd.strokes.roots
    centre_lengths = hsd.strokes.lengths()
    centre_front = fringe_mask(centre_roots, diffusion_head.roots, 0.2)
    assert 0 < centre_front.sum() < len(hsd)
    k = min(opts.n_neighbours, centre_front.sum())
    front_nb = res.length_neighbours[res.fringe]
    assert np.all(front_nb[:, :k] >= 0) and np.all(front_nb[:, k:] == -1)  # -1: padding
    np.testing.assert_array_equal(centre_front[front_nb[:, :k]], True)
    np.testing.assert_array_equal(centre_front[res.length_neighbours[~res.fringe]], False)
    lo, hi = _neighbour_bounds(res.roots[res.fringe], centre_roots[centre_front],
                               centre_lengths[centre_front], k)
    fringe_len = res.strands.lengths()[res.fringe] / 0.5
    assert np.all(fringe_len >= lo - 1e-4) and np.all(fringe_len <= hi + 1e-4)
    lo, hi = _neighbour_bounds(res.roots[~res.fringe], centre_roots[~centre_front],
                               centre_lengths[~centre_front], opts.n_neighbours)
    back = res.strands.lengths()[~res.fringe]
    assert np.all(back >= lo - 1e-4) and np.all(back <= hi + 1e-4)


@pytest.mark.parametrize("ratio, proportion", [(0.0, 0.5), (0.2, 0.0)])
def test_no_fringe_handling_when_either_parameter_is_zero(hsd, diffusion_head, ratio,
                                                          proportion):
    base = diffuse(hsd, diffusion_head, DiffusionOptions(n_strands=N, n_points=8))
    res = diffuse(hsd, diffusion_head, DiffusionOptions(
        n_strands=N, n_points=8, fringe_ratio=ratio, fringe_length=proportion))
    assert not res.fringe.any()
    assert res.strands == base.strands


# ---------------------------------------------------------------------- RBF
def test_multiquadric_sign_and_shape():
    # β = 0.5: ⌈β⌉ = 1, so φ = -(r² + c²)^0.5; β = 1.5: ⌈β⌉ = 2, positive
    np.testing.assert_allclose(multiquadric([0.0, 3.0], 0.5, 4.0), [-4.0, -5.0])
    np.testing.assert_allclose(multiquadric([3.0], 1.5, 4.0), [125.0])


def test_rbf_interpolates_centres_and_smooth_fields(rng):
    centres = rng.uniform(-0.1, 0.1, size=(60, 3))
    def field(p):
        return 0.3 + 0.8 * p[:, 0] - 0.5 * p[:, 2]

    values, _ = rbf_lengths(centres, centres, field(centres), n_neighbours=8)
    np.testing.assert_allclose(values, field(centres), atol=1e-8)
    queries = rng.uniform(-0.07, 0.07, size=(200, 3))
    interp, nb = rbf_lengths(queries, centres, field(centres), n_neighbours=6)
    assert nb.shape == (200, 6)
    nearest, _ = rbf_lengths(queries, centres, field(centres), n_neighbours=1)
    error = np.abs(interp - field(queries)).mean()
    assert error < 0.012  # the field spans 0.3 +- 0.13
    assert error < 0.7 * np.abs(nearest - field(queries)).mean()


def test_rbf_survives_duplicate_centres():
    centres = np.array([[0.0, 0, 0], [0.0, 0, 0], [0.05, 0, 0], [0.0, 0.05, 0]])
    lengths, _ = rbf_lengths([[0.01, 0.01, 0]], centres, [0.2, 0.2, 0.3, 0.4],
                             n_neighbours=4)
    assert np.isfinite(lengths).all() and 0.2 <= lengths[0] <= 0.4


def test_direction_neighbour_count_schedule():
    counts = [direction_neighbour_count(i) for i in range(8)]
    assert counts[0] == 2 and counts == sorted(counts)
    assert counts[-1] == 16  # capped
    assert direction_neighbour_count(1, u0=1.5, growth=1.5, cap=50) == 3


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs", [
    {"n_strands": 999}, {"n_strands": 100_001}, {"n_strands": 2.5}, {"patch_size": 0},
    {"rbf_beta": 1.0}, {"rbf_beta": -0.5}, {"rbf_c": -1.0}, {"fringe_ratio": 1.0},
    {"fringe_length": 1.5}, {"n_points": 1}, {"step": 0.0}, {"step": float("nan")},
    {"n_neighbours": 0}, {"seed": -1}, {"margin": 1.0},
    {"length_coverage": -1.0}, {"face_keepout": 1},
    {"n_strands": 100_000, "n_points": 1000},
])
def test_options_out_of_range_are_rejected(kwargs):
    with pytest.raises(InputError) as info:
        DiffusionOptions(**kwargs)
    assert next(iter(kwargs)) in str(info.value)


def test_unusable_hsd_and_head_are_rejected(diffusion_head, hsd):
    opts = DiffusionOptions(n_strands=N)
    with pytest.raises(InputError, match="no strokes"):
        diffuse(HSD(Strands.empty(3)), diffusion_head, opts)
    flat = HSD(Strands.from_list([[[0, 0.1, 0], [0, 0.1, 0]]]))
    with pytest.raises(InputError, match="positive length"):
        diffuse(flat, diffusion_head, opts)
    with pytest.raises(InputError, match="Head"):
        diffuse(hsd, object(), opts)
    with pytest.raises(InputError, match="DiffusionOptions"):
        diffuse(hsd, diffusion_head, {"n_strands": N})


# ---------------------------------------------------------------------- §5.4.2 regrowth
def _matched_distance(original: Strands, regrown: Strands, count: int = 32) -> np.ndarray:
    """Per original strand: mean distance to the regrown strand with the nearest root,
    both resampled to ``count`` points (in metres)."""
    _, match = cKDTree(regrown.roots).query(original.roots)
    a = original.resample(count=count).as_array()
    b = regrown.resample(count=count).as_array()[match]
    return np.linalg.norm(a - b, axis=-1).mean(axis=1)


def test_regrowth_from_chs_is_close_to_the_library_hairstyle(diffusion_head):
    from struct2hair import library
    from struct2hair.chs import chs_of_hairstyle

    original, _ = library.generate_hairstyle("short_straight", diffusion_head, seed=0,
                                             n_strands=N)
    db = chs_of_hairstyle("short_straight_0", original, k=30, m=60, seed=0, n_points=40)
    regrown = regrow_from_chs(db, "short_straight_0", diffusion_head)
    assert len(regrown) == N
    np.testing.assert_array_equal(regrown.roots, diffusion_head.roots)
    error = _matched_distance(original, regrown)
    mean_length = original.lengths().mean()
    assert error.mean() < 0.12 * mean_length  # measured: 7 % (5.6 mm of 79 mm)
    with pytest.raises(Struct2HairError):
        regrow_from_chs(db, "no_such_style", diffusion_head)


# ---------------------------------------------------------------------- compiled kernel
def test_compiled_push_matches_the_heads_push_outside(diffusion_head, rng):
    from struct2hair.diffusion import _push_point

    grid = diffusion_head.sdf_grid
    # points inside, on and just outside the head, and beyond the SDF grid
    base = diffusion_head.roots[rng.choice(N, 200)].astype(np.float64)
    points = base + rng.normal(scale=0.01, size=base.shape)
    points = np.concatenate([points, [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    expected = diffusion_head.push_outside(points, margin=0.002)
    got = points.copy()
    for p in got:
        _push_point(p, grid.table, np.asarray(grid.origin, np.float64), float(grid.cell),
                    0.002, 6)
    np.testing.assert_allclose(got, expected, atol=1e-6)


# ---------------------------------------------------------------------- face keep-out
def test_face_keepout_covers_the_face_and_nothing_else(diffusion_head):
    from struct2hair.diffusion import FaceKeepout

    keepout = FaceKeepout.from_landmarks(diffusion_head.landmarks)
    lm = diffusion_head.landmarks
    forward = keepout.frame[3]
    # in front of the eyes, nose and mouth: inside
    assert keepout.contains(lm[[30, 36, 45, 51, 57]] + 0.01 * forward).all()
    # the scalp, the ears' front (jaw ends), below the chin, behind the face: outside
    assert not keepout.contains(diffusion_head.roots).any()
    assert not keepout.contains(lm[[0, 16]] - 0.005 * forward).any()
    assert not keepout.contains(lm[[8]] - 0.02 * keepout.frame[2]).any()
    assert not keepout.contains(lm[[30]] - 0.2 * forward).any()
    pen = keepout.penetration(lm[[30]] + 0.01 * forward)
    assert 0.03 < pen[0] < 0.07  # half the face's width at nose height
    with pytest.raises(InputError):
        FaceKeepout.from_landmarks(np.zeros((68, 3)))


@pytest.fixture(scope="module")
def covering_hsd(diffusion_head, gravity_hsd_factory):
    """Long strokes all over the head, the front ones falling across the face."""
    return gravity_hsd_factory(diffusion_head, 30, seed=2, front_length=0.25,
                               back_length=0.25)


def test_strands_fall_beside_the_face_not_across_it(covering_hsd, diffusion_head):
    from struct2hair.diffusion import FaceKeepout

    keepout = FaceKeepout.from_landmarks(diffusion_head.landmarks)
    opts = dict(n_strands=N, patch_size=10)
    crossing = {}
    for on in (False, True):
        res = diffuse(covering_hsd, diffusion_head, DiffusionOptions(**opts, face_keepout=on))
        depth = np.maximum.reduceat(keepout.penetration(res.strands.points),
                                    res.strands.offsets[:-1])
        crossing[on] = depth
        # the keep-out moves nodes sideways but keeps lengths and the head clearance
        np.testing.assert_allclose(res.strands.lengths(), res.target_lengths, rtol=1e-4)
        assert diffusion_head.signed_distance(res.strands.points).min() >= -1e-3
    assert (crossing[False] > 0.01).mean() > 0.01      # the case arises without it
    assert (crossing[True] > 0.005).sum() == 0         # and is gone with it
    # fringe strands are exempt: with a fringe region they may hang over the face
    res = diffuse(covering_hsd, diffusion_head,
                  DiffusionOptions(**opts, fringe_ratio=0.2, fringe_length=1.0))
    depth = np.maximum.reduceat(keepout.penetration(res.strands.points),
                                res.strands.offsets[:-1])
    assert depth[~res.fringe].max() < 0.005


# ---------------------------------------------------------------------- uncovered roots
def test_roots_far_from_every_stroke_relax_to_the_typical_length(diffusion_head):
    # a sketch of the visible (front) hair only: short strokes, plus long ones at the
    # sides next to the uncovered back
    rng = np.random.default_rng(4)
    front = np.flatnonzero(diffusion_head.roots[:, 2] > 0.02)
    idx = rng.choice(front, 30, replace=False)
    roots = diffusion_head.roots[idx].astype(np.float64)
    side = np.argsort(roots[:, 2])[:4]
    lengths = np.full(30, 0.05)
    lengths[side] = 0.4
    t = np.linspace(0, 1, 20)[None, :, None]
    normals = diffusion_head.root_normals[idx].astype(np.float64)[:, None]
    strokes = roots[:, None] + t * lengths[:, None, None] * normals
    hsd = HSD(Strands.from_array(strokes))
    opts = dict(n_strands=N, n_points=20)
    plain = diffuse(hsd, diffusion_head, DiffusionOptions(**opts, length_coverage=0.0))
    relaxed = diffuse(hsd, diffusion_head, DiffusionOptions(**opts))
    back = plain.roots[:, 2] < -0.06
    assert np.median(plain.target_lengths[back]) > 0.2           # copied from the sides
    assert np.median(relaxed.target_lengths[back]) < 0.1         # ~ the strokes' median
    # where the strokes cover the scalp nothing changes
    near = cKDTree(roots).query(plain.roots)[0] < 0.01
    np.testing.assert_allclose(relaxed.target_lengths[near], plain.target_lengths[near])
