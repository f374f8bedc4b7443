"""The procedural hairstyle library: every family on the standard head."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from struct2hair.errors import InputError
from struct2hair.head import standard_head
from struct2hair.library import (
    FAMILIES,
    build_library,
    generate_hairstyle,
    sample_parameters,
    stratified_parameters,
)

N_STRANDS = 160
#: Families whose hair grows on part of the scalp only (a receded or bald top).
PARTIAL_SCALP = ("bald_sides", "receding")


@pytest.fixture(scope="module")
def head():
    return standard_head(n_roots=1000)


@pytest.fixture(scope="module")
def styles(head):
    """Every family at two seeds, grown once for the whole module."""
    return {(family, seed): generate_hairstyle(family, head, seed=seed, n_strands=N_STRANDS)
            for family in FAMILIES for seed in (3, 4)}


def test_at_least_ten_families():
    assert len(FAMILIES) >= 10 and len(set(FAMILIES)) == len(FAMILIES)
    # The families real photos show that the first library lacked (issue 10).
    assert set(FAMILIES) >= {"afro", "shaved", "bald_sides", "receding", "ponytail", "bun",
                             "very_long"}


@pytest.mark.parametrize("family", FAMILIES)
def test_family_strands_are_valid(family, head, styles):
    strands, params = styles[family, 3]
    assert params["family"] == family and params["seed"] == 3
    json.dumps(params)  # serialisable
    assert len(strands) == N_STRANDS
    assert np.all(strands.counts == 100)
    if family in PARTIAL_SCALP:
        # Roots are exactly head roots, distinct, from part of the scalp.
        match = cKDTree(head.roots).query(strands.roots)
        assert match[0].max() == 0.0 and len(set(match[1])) == N_STRANDS
    else:
        # Roots are exactly head roots, an evenly spread subset of them.
        idx = np.sort(head.spread_root_indices(N_STRANDS))
        np.testing.assert_array_equal(strands.roots, head.roots[idx])
    # No point inside the head.
    assert head.signed_distance(strands.points).min() >= -0.001
    # Lengths in the USC-HairSalon range, 5 mm to 70 cm (very long hair: 90 cm).
    lengths = strands.lengths()
    assert lengths.min() > 0.005
    assert lengths.max() < (0.9 if family == "very_long" else 0.7)


@pytest.mark.parametrize("family", FAMILIES)
def test_family_is_deterministic_and_seeded(family, head, styles):
    strands, params = styles[family, 3]
    again, params_again = generate_hairstyle(family, head, seed=3, n_strands=N_STRANDS)
    assert again == strands and params_again == params
    other, _ = styles[family, 4]
    assert not np.allclose(other.points, strands.points, atol=1e-4)


@pytest.mark.parametrize("family", FAMILIES)
def test_neighbouring_strands_are_similar(family, styles):
    strands, _ = styles[family, 3]
    pts = strands.as_array().astype(np.float64)
    roots = pts[:, 0]
    _, nearest = cKDTree(roots).query(roots, k=2)
    # Mean distance between corresponding points of a strand and its neighbour...
    neighbour = np.linalg.norm(pts - pts[nearest[:, 1]], axis=2).mean()
    shuffled = np.random.default_rng(0).permutation(len(pts))
    random_pairs = np.linalg.norm(pts - pts[shuffled], axis=2).mean()
    assert neighbour < 0.35 * random_pairs


def test_lengths_match_family(styles):
    def median_length(family):
        return np.median(styles[family, 3][0].lengths())

    assert median_length("buzz") < 0.04
    assert 0.03 < median_length("short_straight") < 0.12
    assert median_length("long_straight") > 0.3
    assert median_length("long_wavy") > 0.3
    order = ["buzz", "short_straight", "bob", "long_straight"]
    assert [median_length(f) for f in order] == sorted(median_length(f) for f in order)


def test_long_hair_falls_and_drapes(head, styles):
    strands, _ = styles["long_straight", 3]
    tips = strands.tips
    chin_y = head.landmarks[8, 1]
    assert np.median(tips[:, 1]) < chin_y - 0.05       # gravity
    # Hair is beside the face, not over it: no point in front of the eyes and nose.
    pts = strands.points
    face = (np.abs(pts[:, 0]) < 0.03) & (pts[:, 1] < 0.02) & (pts[:, 1] > chin_y) & (
        pts[:, 2] > 0.06)
    assert not face.any()


def test_wavy_and_curly_are_not_straight(styles):
    def straightness(family):  # chord / arc length of the strands
        s = styles[family, 3][0]
        return np.median(np.linalg.norm(s.tips - s.roots, axis=1) / s.lengths())

    assert straightness("curly") < straightness("long_wavy") < straightness("long_straight")
    assert straightness("tight_curls") < 0.6


def test_fringe_covers_forehead_above_brows(head, styles):
    strands, params = styles["fringe", 3]
    brow_y = head.landmarks[17:27, 1].mean()
    tips = strands.tips
    forehead = (tips[:, 2] > 0.06) & (np.abs(tips[:, 0]) < 0.04)
    assert forehead.sum() >= 0.1 * len(strands) * params["fringe"]
    assert np.all(tips[forehead, 1] > brow_y - 0.005)
    assert np.median(tips[forehead, 1]) < brow_y + 0.04


@pytest.fixture(scope="module")
def dense_styles(head):
    """Every family with all 1000 roots of the test head: the jumps these tests guard
    against hit ~0.5 % of the strands, too few to show in 160."""
    return {family: generate_hairstyle(family, head, seed=3, n_strands=1000)[0]
            for family in FAMILIES}


@pytest.mark.parametrize("family", FAMILIES)
def test_strands_have_no_jumps(family, dense_styles):
    """No segment is much longer than its strand's nominal step (length / segments).

    Clumping used to blend strands through the neck or over the face, and the last push
    out of the head and face then split them to both sides: straight segments of up to
    17 cm across the face (``curly``, ``asymmetric``).  The root may be 1 mm farther
    from the next point (the push-out margin)."""
    strands = dense_styles[family]
    points = strands.points.reshape(len(strands), -1, 3).astype(np.float64)
    segments = np.linalg.norm(np.diff(points, axis=1), axis=2)
    nominal = segments.mean(axis=1, keepdims=True)
    excess = segments - (3.0 * nominal + 0.0015)
    assert excess.max() <= 0, (f"{np.mean(excess.max(axis=1) > 0):.2%} of the strands "
                               f"jump, up to {1000 * segments.max():.0f} mm")


@pytest.mark.parametrize("family", FAMILIES)
def test_no_hair_before_the_face_below_the_brows(family, head, dense_styles):
    """No strand, segments included (sampled every 1/8), crosses the box before the eyes,
    nose and mouth: from the chin up to the brows, within the outer eye corners (+5 mm),
    in front of the jaw's ends.  Fringe strands are cut above the brows, so this holds
    for every family."""
    lm = head.landmarks
    strands = dense_styles[family]
    points = strands.points.reshape(len(strands), -1, 3).astype(np.float64)
    w = np.linspace(0.0, 1.0, 9)[:, None]
    samples = (points[:, :-1, None] * (1 - w) + points[:, 1:, None] * w).reshape(-1, 3)
    before_face = ((samples[:, 1] < lm[17:27, 1].min()) & (samples[:, 1] > lm[8, 1])
                   & (np.abs(samples[:, 0]) < np.abs(lm[[36, 45], 0]).max() + 0.005)
                   & (samples[:, 2] > lm[[0, 16], 2].max()))
    assert not before_face.any(), f"{before_face.sum()} samples before the face"


def test_parting_flips_direction(head):
    strands, params = generate_hairstyle("side_part", head, seed=5, n_strands=400,
                                         params={"parting_x": 0.03})
    roots, tips = strands.roots, strands.tips
    top = roots[:, 1] > 0.07
    left = top & (roots[:, 0] > 0.045)
    right = top & (roots[:, 0] < 0.015)
    assert np.mean(tips[left, 0] > roots[left, 0]) > 0.9
    assert np.mean(tips[right, 0] < roots[right, 0]) > 0.9


def test_ponytail_gathers_behind_head(head, styles):
    strands, _ = styles["tied_back", 3]
    tips = strands.tips
    assert np.median(tips[:, 2]) < -0.08
    assert np.std(tips[:, 0]) < 0.03  # gathered: a narrow tail


def test_params_override_and_validation(head):
    strands, params = generate_hairstyle("bob", head, seed=1, n_strands=50,
                                         params={"length": 0.05, "cut_height": -1.0})
    assert params["length"] == 0.05
    assert strands.lengths().max() < 0.08
    for bad in ({"length": -1}, {"nonsense": 1}, {"wave_amplitude": float("nan")},
                {"length": "long"}):
        with pytest.raises(InputError):
            generate_hairstyle("bob", head, seed=1, n_strands=50, params=bad)
    with pytest.raises(InputError, match="family"):
        generate_hairstyle("mohawk", head, seed=1)
    with pytest.raises(InputError):
        generate_hairstyle("bob", head, seed=1, n_strands=0)
    with pytest.raises(InputError):
        generate_hairstyle("bob", head, seed=1, n_strands=len(head.roots) + 1)
    with pytest.raises(InputError):
        generate_hairstyle("bob", object(), seed=1)
    with pytest.raises(InputError):
        sample_parameters("nope", 0)


@pytest.mark.parametrize("family", ["bun", "long_wavy", "shaved"])
def test_stratified_parameters_put_one_set_in_every_stratum_of_every_range(family):
    """A Latin hypercube: for every parameter the family draws from a range, the 12
    sets fall one in each twelfth of that range (independent draws leave some twelfths
    empty), and every set is a valid hairstyle of the family."""
    from struct2hair.library import _family_draws

    sets = stratified_parameters(family, 12, seed=31)
    # The draws every family makes, then the family's own (which may redraw them).
    ranges = {"length_variation": [0.04, 0.12], "clump": [0.2, 0.5]}
    ranges.update({name: spec for name, spec in _family_draws()[family].items()
                   if isinstance(spec, list)})
    assert len(ranges) >= 4
    for name, (lo, hi) in ranges.items():
        strata = sorted(int(12 * (p[name] - lo) / (hi - lo)) for p in sets)
        assert strata == list(range(12)), name
    assert stratified_parameters(family, 12, seed=31) == sets  # deterministic
    assert stratified_parameters(family, 12, seed=32) != sets
    free = [sample_parameters(family, 31 + j) for j in range(12)]
    assert any(sorted(int(12 * (p[n] - lo) / (hi - lo)) for p in free) != list(range(12))
               for n, (lo, hi) in ranges.items())


def test_sample_parameters_takes_quantiles_in_draw_order():
    """The quantiles place the uniform draws in their ranges in the order they are made
    (the two every family makes, then the family's table's); past them the seed's
    generator draws; without them nothing changes."""
    from struct2hair.library import _family_draws

    lo, hi = _family_draws()["side_part"]["length"]
    p = sample_parameters("side_part", 4, quantiles=[0.0, 0.999999, 0.5])
    assert p["length_variation"] == pytest.approx(0.04)
    assert p["clump"] == pytest.approx(0.5, abs=1e-5)
    assert p["length"] == pytest.approx((lo + hi) / 2)
    assert sample_parameters("side_part", 4, quantiles=[0.0, 0.999999, 0.5]) == p
    plain = sample_parameters("side_part", 4)
    assert plain == sample_parameters("side_part", np.random.default_rng(4))
    assert plain["length"] != p["length"]
    with pytest.raises(InputError, match="count"):
        stratified_parameters("bun", 0, seed=1)
    with pytest.raises(InputError, match="family"):
        stratified_parameters("mohawk", 3, seed=1)


def test_small_hairstyles_cover_the_scalp(head):
    strands, _ = generate_hairstyle("buzz", head, seed=0, n_strands=60, n_points=12)
    assert np.all(strands.counts == 12)
    gap = cKDTree(strands.roots).query(head.roots)[0]
    spacing = cKDTree(strands.roots).query(strands.roots, k=2)[0][:, 1].mean()
    assert gap.max() < 1.5 * spacing


def test_build_library_writes_data_and_index(head, tmp_path):
    from struct2hair.formats import read_data

    index = build_library(tmp_path / "lib", count=3, seed=9, n_strands=40, head=head,
                          progress=False)
    assert [e["family"] for e in index] == list(FAMILIES[:3])
    on_disk = json.loads((tmp_path / "lib" / "index.json").read_text())
    assert [e["id"] for e in on_disk] == [e["id"] for e in index]
    for entry in on_disk:
        assert set(entry) >= {"id", "family", "seed", "parameters", "n_strands", "file"}
        strands = read_data(tmp_path / "lib" / entry["file"])
        expected, _ = generate_hairstyle(entry["family"], head, seed=entry["seed"],
                                         n_strands=40)
        assert strands.allclose(expected) and entry["n_strands"] == 40
    with pytest.raises(InputError):
        build_library(tmp_path / "x", count=0, seed=0)


def test_cli_head_and_library_build(tmp_path, head):
    from struct2hair.cli import main

    assert main(["head", "--out", str(tmp_path / "head"), "--roots", "1000"]) == 0
    roots = np.load(tmp_path / "head" / "roots.npy")
    assert roots.shape == (1000, 3) and roots.dtype == np.float32
    assert np.load(tmp_path / "head" / "root_normals.npy").shape == (1000, 3)
    assert np.load(tmp_path / "head" / "landmarks.npy").shape == (68, 3)
    ids = np.load(tmp_path / "head" / "landmark_ids.npy")
    assert ids.shape == (68,) and ids.max() < len(head.vertices)
    assert (tmp_path / "head" / "head.obj").stat().st_size > 1000

    code = main(["library", "build", "--out", str(tmp_path / "lib"), "--count", "2",
                 "--seed", "1", "--strands", "30"])
    assert code == 0
    index = json.loads((tmp_path / "lib" / "index.json").read_text())
    assert [e["family"] for e in index] == list(FAMILIES[:2])
    assert all((tmp_path / "lib" / e["file"]).stat().st_size > 30 * 100 * 12 for e in index)
    assert main(["library", "build", "--out", str(tmp_path / "bad"), "--count", "0"]) == 2
    assert main(["head", "--out", str(tmp_path / "bad"), "--roots", "-3"]) == 2


# ----------------------------------------------------------------- the families of issue 10
def test_afro_family_runs_from_short_afros_to_big_ones():
    """Library version 4: the afro's ball starts at 11 cm (a short afro), not 17 cm."""
    balls = [p["puff_radius"] for p in stratified_parameters("afro", 12, seed=0)]
    assert 0.11 <= min(balls) < 0.13 and 0.2 < max(balls) <= 0.22


@pytest.mark.parametrize("puff, least_off, most_off, least_width",
                         [(0.22, 0.12, 0.2, 0.4), (0.11, 0.025, 0.08, 0.2)])
def test_afro_is_a_rounded_volume_of_coils(head, puff, least_off, most_off, least_width):
    """The family's biggest ball and its smallest (a short afro)."""
    strands, _ = generate_hairstyle("afro", head, seed=3, n_strands=N_STRANDS,
                                    params={"puff_radius": puff})
    tips = strands.tips.astype(np.float64)
    # Tips stand off the scalp by about the ball's radius less the head's (3-18 cm)...
    out = head.signed_distance(tips)
    assert out.mean() >= least_off and np.percentile(out, 95) <= most_off
    assert np.ptp(tips[:, 0]) > least_width                # wider than the head
    above = tips[tips[:, 1] > 0.05]
    centre = np.array([0.0, 0.04, -0.037])
    spread = np.linalg.norm(above - centre, axis=1)
    assert spread.std() < 0.15 * spread.mean()             # a ball, not a brush
    # ...and the strands are tight coils, not straight spikes.
    chord = np.linalg.norm(strands.tips - strands.roots, axis=1)
    assert np.median(chord / strands.lengths()) < 0.65


def test_shaved_is_uniformly_under_15_mm(head, styles):
    for seed in (3, 4):
        strands, _ = styles["shaved", seed]
        lengths = strands.lengths()
        assert lengths.max() <= 0.015 and lengths.min() >= 0.005
        assert lengths.std() < 0.15 * lengths.mean()       # uniform, clipper cut
        assert head.signed_distance(strands.points).max() <= 0.015


def test_bald_sides_is_a_horseshoe(head, styles):
    strands, _ = styles["bald_sides", 3]
    roots = strands.roots
    top_y = head.roots[:, 1].max()
    # No root above a crown line 4 cm below the top of the head, none at the front...
    assert roots[:, 1].max() < top_y - 0.04
    assert not np.any(roots[:, 2] > 0.03)
    # ...but hair all round the sides and the back.
    assert np.sum(roots[:, 0] > 0.06) > 10 and np.sum(roots[:, 0] < -0.06) > 10
    assert np.sum(roots[:, 2] < -0.08) > 20
    assert np.median(strands.lengths()) < 0.04


def test_receding_hairline_is_farther_back_at_the_temples(head, styles):
    strands, params = styles["receding", 3]

    def front(points, lo, hi):  # how far forward the hairline comes, between |x| lo and hi
        near = (np.abs(points[:, 0]) >= lo) & (np.abs(points[:, 0]) < hi) & (
            points[:, 1] > 0.03)
        return points[near, 2].max()

    middle = front(head.roots, 0.0, 0.015) - front(strands.roots, 0.0, 0.015)
    temples = front(head.roots, 0.03, 0.045) - front(strands.roots, 0.03, 0.045)
    assert middle >= 0.5 * params["recession"] > 0
    assert temples > middle + 0.01                         # the "M" of a receding hairline
    assert np.sum(strands.roots[:, 2] < -0.08) > 20        # full at the back


def test_ponytail_tips_converge_behind_and_below(head, styles):
    strands, params = styles["ponytail", 3]
    tips = strands.tips
    back_z = head.roots[:, 2].min()
    assert np.median(tips[:, 2]) < back_z                  # behind the head
    assert np.median(tips[:, 1]) < head.landmarks[8, 1]    # hanging below the chin
    assert np.std(tips[:, 0]) < 0.03 and np.std(tips[:, 2]) < 0.04   # one tail


def test_bun_is_a_knot_at_the_back(head, styles):
    strands, params = styles["bun", 3]
    tips = strands.tips.astype(np.float64)
    back_z = head.roots[:, 2].min()
    knot = np.median(tips, axis=0)
    assert knot[2] < back_z and knot[1] > head.landmarks[8, 1] + 0.05   # not hanging
    # Every tip lies within the knot's ball (radius bun_radius round its centre).
    assert np.percentile(np.linalg.norm(tips - knot, axis=1), 95) < 2.5 * params["bun_radius"]
    # The strands wind round: their last part turns more than a full circle.
    pts = strands.points.reshape(len(strands), -1, 3).astype(np.float64)
    tangent = np.diff(pts[:, -40:], axis=1)
    turn = np.arccos(np.clip(np.einsum("ijk,ijk->ij", tangent[:, 1:], tangent[:, :-1])
                             / np.linalg.norm(tangent[:, 1:], axis=2)
                             / np.linalg.norm(tangent[:, :-1], axis=2), -1, 1)).sum(axis=1)
    assert np.median(turn) > 2 * np.pi * 0.7


def test_very_long_falls_below_the_shoulders_outside_the_body(head, styles):
    from struct2hair.library import _Frame

    strands, params = styles["very_long", 3]
    assert np.median(strands.lengths()) >= 0.45
    frame = _Frame(head)
    shoulder_top = frame.body_centre[1] + frame.body_radii[1]
    assert np.median(strands.tips[:, 1]) < shoulder_top - 0.1
    # No point inside a shoulder-and-torso proxy: the shoulder ellipsoid, and below its
    # equator a vertical elliptic cylinder (1 mm tolerance).
    p = strands.points.astype(np.float64)
    q = (p - frame.body_centre) / frame.body_radii
    q[:, 1] = np.maximum(q[:, 1], 0.0)
    assert np.linalg.norm(q, axis=1).min() > 1.0 - 0.001 / frame.body_radii.max()
