"""Blending (thesis §6.1, eq. 6.1) and editing (§6.2) of hairstyles through their HSDs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from struct2hair.applications import (
    blend_hsds,
    curl_strokes,
    cut_strokes,
    edit_hsd,
    extend_strokes,
    fringe_strokes,
)
from struct2hair.diffusion import DiffusionOptions, diffuse, fringe_mask
from struct2hair.errors import InputError
from struct2hair.hsd import HSD
from struct2hair.strands import Strands

N = 1000
OPTS = DiffusionOptions(n_strands=N, n_points=40)


@pytest.fixture(scope="module")
def short_hsd(diffusion_head, gravity_hsd_factory):
    return gravity_hsd_factory(diffusion_head, 25, seed=11, front_length=0.06,
                               back_length=0.10)


@pytest.fixture(scope="module")
def long_hsd(diffusion_head, gravity_hsd_factory):
    return gravity_hsd_factory(diffusion_head, 25, seed=12, front_length=0.25,
                               back_length=0.35)


@pytest.fixture(scope="module")
def short_diffused(short_hsd, diffusion_head):
    return diffuse(short_hsd, diffusion_head, OPTS)


def _mean_point_distance(a: Strands, b: Strands) -> float:
    """Mean distance between strands with the same root index, both at 32 points."""
    pa = a.resample(count=32).as_array()
    pb = b.resample(count=32).as_array()
    return float(np.linalg.norm(pa - pb, axis=-1).mean())


# ---------------------------------------------------------------------- blending
def test_blend_one_to_zero_gives_back_hairstyle_one(short_hsd, long_hsd, diffusion_head,
                                                    short_diffused, gravity_hsd_factory):
    blended_hsd, strands = blend_hsds([short_hsd, long_hsd], [1.0, 0.0], diffusion_head, OPTS)
    assert len(strands) == N
    np.testing.assert_array_equal(strands.roots, diffusion_head.roots)
    # the same strands as diffusing HSD one alone, up to the follicle resampling
    error = _mean_point_distance(strands, short_diffused.strands)
    assert error < 0.05 * short_diffused.strands.lengths().mean()
    np.testing.assert_allclose(strands.lengths().mean(),
                               short_diffused.strands.lengths().mean(), rtol=0.05)
    # an HSD weighted 0 has no influence at all
    other = gravity_hsd_factory(diffusion_head, 25, seed=99, back_length=0.5)
    _, strands_other = blend_hsds([short_hsd, other], [1.0, 0.0], diffusion_head, OPTS)
    assert strands_other == strands
    assert blended_hsd.meta["weights"] == [1.0, 0.0]


def test_blend_mixes_lengths_and_shapes(short_hsd, long_hsd, diffusion_head):
    _, short = blend_hsds([short_hsd, long_hsd], [1.0, 0.0], diffusion_head, OPTS)
    _, long_ = blend_hsds([short_hsd, long_hsd], [0.0, 1.0], diffusion_head, OPTS)
    mid_hsd, mid = blend_hsds([short_hsd, long_hsd], [0.5, 0.5], diffusion_head, OPTS)
    # follicles come from the roots of both HSDs
    assert len(mid_hsd) > max(len(short_hsd), len(long_hsd))
    lengths = mid.lengths()
    assert short.lengths().mean() < lengths.mean() < long_.lengths().mean()
    # eq. 6.1 mixes the lengths linearly: halfway on average
    halfway = 0.5 * (short.lengths().mean() + long_.lengths().mean())
    assert lengths.mean() == pytest.approx(halfway, rel=0.15)
    sd = diffusion_head.signed_distance(mid.points)
    assert sd.min() >= -1e-3
    # morphing is monotone: a 0.25 blend lies between pure one and the 0.5 blend
    _, quarter = blend_hsds([short_hsd, long_hsd], [0.75, 0.25], diffusion_head, OPTS)
    assert short.lengths().mean() < quarter.lengths().mean() < lengths.mean()


@pytest.mark.parametrize("weights, message", [
    ([0.5, 0.6], "sum to 1"), ([1.5, -0.5], "non-negative"), ([1.0], "one blend weight"),
    ([float("nan"), 1.0], "finite"), (["a", "b"], "numbers"),
])
def test_blend_weights_are_validated(short_hsd, long_hsd, diffusion_head, weights, message):
    with pytest.raises(InputError, match=message):
        blend_hsds([short_hsd, long_hsd], weights, diffusion_head, OPTS)


def test_blend_needs_an_hsd(diffusion_head):
    with pytest.raises(InputError, match="at least one"):
        blend_hsds([], [], diffusion_head, OPTS)


# ---------------------------------------------------------------------- editing
def test_cut_halves_strokes_exactly_and_strands_within_tolerance(short_hsd, diffusion_head,
                                                                 short_diffused):
    cut = edit_hsd(short_hsd, cut=0.5)
    np.testing.assert_allclose(cut.strokes.lengths(), 0.5 * short_hsd.strokes.lengths(),
                               rtol=1e-5)
    # the kept part is the root half of every stroke
    np.testing.assert_array_equal(cut.strokes.roots, short_hsd.strokes.roots)
    assert cut.meta["edits"] == [{"cut": 0.5}]
    strands = diffuse(cut, diffusion_head, OPTS).strands
    ratio = strands.lengths() / short_diffused.strands.lengths()
    np.testing.assert_allclose(ratio, 0.5, atol=0.01)


def test_cut_strokes_keeps_the_path():
    s = Strands.from_list([[[0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 2, 1]]])
    out = cut_strokes(s, 0.5)  # length 3 -> 1.5: up to the middle of the second segment
    np.testing.assert_allclose(out[0], [[0, 0, 0], [0, 1, 0], [0, 1, 0.5]])
    np.testing.assert_allclose(cut_strokes(s, 1.0)[0], s[0])
    with pytest.raises(InputError):
        cut_strokes(s, 0.0)


def test_extend_adds_the_fraction_and_falls(short_hsd, diffusion_head):
    ext = edit_hsd(short_hsd, extend=0.5, head=diffusion_head)
    np.testing.assert_allclose(ext.strokes.lengths(), 1.5 * short_hsd.strokes.lengths(),
                               rtol=1e-4)
    old_tips = short_hsd.strokes.tips
    assert np.all(ext.strokes.tips[:, 1] < old_tips[:, 1])  # gravity pulls the tips down
    assert diffusion_head.signed_distance(ext.strokes.points).min() >= -1e-3
    # the original part is kept unchanged
    n0 = short_hsd.strokes.counts
    np.testing.assert_allclose(ext.strokes[0][:n0[0]], short_hsd.strokes[0], atol=1e-7)


def test_curl_winds_around_the_path_and_keeps_length(short_hsd, diffusion_head):
    radius = 0.008
    curled = curl_strokes(short_hsd.strokes, radius)
    np.testing.assert_allclose(curled.lengths(), short_hsd.strokes.lengths(), rtol=1e-4)
    # every curled node lies within the radius of the old path, and most far from it
    old = short_hsd.strokes.resample(step=0.0005)
    tree = cKDTree(old.points)
    d, _ = tree.query(curled.points)
    assert d.max() <= radius * 1.15
    assert np.median(d) > 0.5 * radius
    # the span shrinks: the tip comes closer to the root (the fibre is wound up)
    span_old = np.linalg.norm(short_hsd.strokes.tips - short_hsd.strokes.roots, axis=1)
    span_new = np.linalg.norm(curled.tips - curled.roots, axis=1)
    assert np.mean(span_new) < np.mean(span_old)
    edited = edit_hsd(short_hsd, curl=radius, head=diffusion_head)
    assert diffusion_head.signed_distance(edited.strokes.points).min() >= -1e-3


def test_fringe_appends_front_strokes(long_hsd, diffusion_head):
    edited = edit_hsd(long_hsd, fringe=True, head=diffusion_head, seed=0)
    added = [p.get("source") == "edit:fringe" for p in edited.provenance]
    assert sum(added) >= 8
    fringe = edited.strokes.subset(np.flatnonzero(added))
    assert fringe_mask(fringe.roots, diffusion_head.roots, 0.2).all()
    brow_y = diffusion_head.landmarks[17:27, 1].mean()
    assert np.all(fringe.tips[:, 1] > brow_y)  # the fringe stops above the eyebrows
    assert np.all(fringe.tips[:, 2] > fringe.roots[:, 2])  # and falls in front
    assert diffusion_head.signed_distance(fringe.points).min() >= -1e-3
    assert edited.meta["fringe_ratio"] == 0.2
    # the old strokes rooted in the front are cut to the fringe's length
    old = edited.strokes.subset(np.flatnonzero(~np.array(added)))
    front = fringe_mask(old.roots, diffusion_head.roots, 0.2)
    assert np.all(old.lengths()[front] <= fringe.lengths().max() + 1e-6)
    # the re-diffused hairstyle has a short front
    res = diffuse(edited, diffusion_head, DiffusionOptions(
        n_strands=N, n_points=30, fringe_ratio=0.2, fringe_length=1.0))
    assert res.strands.lengths()[res.fringe].max() <= fringe.lengths().max() + 1e-4


def test_fringe_strokes_from_a_chs_database(diffusion_head, gravity_hsd_factory):
    from struct2hair import chs

    fringe_like = fringe_strokes(diffusion_head, count=10, seed=1).resample(count=16)
    back = gravity_hsd_factory(diffusion_head, 10, seed=3).strokes.resample(count=16)
    both = Strands.concat([fringe_like, back])
    db = chs.chs_of_hairstyle("mixed", both, k=14, m=20, n_points=16)
    strokes = fringe_strokes(diffusion_head, count=6, db=db, seed=0)
    assert len(strokes) == 6
    d, _ = cKDTree(np.asarray(db.points)[:, 0]).query(strokes.roots)
    np.testing.assert_allclose(d, 0.0, atol=1e-6)  # drawn from the database's centres
    assert fringe_mask(strokes.roots, diffusion_head.roots, 0.2).all()


def test_edit_is_validated(short_hsd, diffusion_head):
    with pytest.raises(InputError, match="no edit"):
        edit_hsd(short_hsd)
    with pytest.raises(InputError, match="cut"):
        edit_hsd(short_hsd, cut=1.5)
    with pytest.raises(InputError, match="curl"):
        edit_hsd(short_hsd, curl=-0.01)
    with pytest.raises(InputError, match="extend"):
        edit_hsd(short_hsd, extend=float("inf"))
    with pytest.raises(InputError, match="head"):
        edit_hsd(short_hsd, fringe=True)
    with pytest.raises(InputError, match="HSD"):
        edit_hsd("not an hsd", cut=0.5)


def test_extend_strokes_without_head_is_straight_then_down():
    s = Strands.from_list([[[0, 0, 0], [0.1, 0, 0]]])
    out = extend_strokes(s, 1.0, gravity=0.0)
    np.testing.assert_allclose(out.tips[0], [0.2, 0, 0], atol=1e-9)
    down = extend_strokes(s, 1.0, gravity=1.0)
    assert down.tips[0, 1] < -0.03
    np.testing.assert_allclose(down.lengths(), [0.2], rtol=1e-6)


# ---------------------------------------------------------------------- CLI
def _cli(argv):
    from struct2hair.cli import main

    return main(argv)


def test_cli_blend_and_edit_write_hsd_and_strands(tmp_path, short_hsd, long_hsd,
                                                  diffusion_head, capsys):
    from struct2hair.formats import read_strands
    from struct2hair.head import save_head

    head_dir = save_head(diffusion_head, tmp_path / "head")
    a = short_hsd.save(tmp_path / "a.hsd.json")
    b = long_hsd.save(tmp_path / "b.hsd.json")
    out = tmp_path / "mix.data"
    rc = _cli(["blend", str(a), str(b), "--weights", "0.3,0.7", "--out", str(out),
               "--strands", "1000", "--head", str(head_dir)])
    assert rc == 0, capsys.readouterr().err
    strands = read_strands(out)
    assert len(strands) == 1000
    mixed = HSD.load(tmp_path / "mix.data.hsd.json")
    assert mixed.meta["weights"] == [0.3, 0.7]

    out_hsd = tmp_path / "short.hsd.json"
    rc = _cli(["edit", str(a), "--cut", "0.5", "--out", str(out_hsd)])
    assert rc == 0, capsys.readouterr().err
    edited = HSD.load(out_hsd)
    np.testing.assert_allclose(edited.strokes.lengths(), 0.5 * short_hsd.strokes.lengths(),
                               rtol=1e-4)
    assert json.loads(out_hsd.read_text())["meta"]["edits"] == [{"cut": 0.5}]


def test_cli_reports_bad_input(tmp_path, short_hsd, capsys):
    a = short_hsd.save(tmp_path / "a.hsd.json")
    rc = _cli(["blend", str(a), str(a), "--weights", "0.3,0.3", "--out",
               str(tmp_path / "x.hsd.json")])
    assert rc == 2
    assert "sum to 1" in capsys.readouterr().err
    rc = _cli(["edit", str(a), "--out", str(tmp_path / "y.hsd.json")])
    assert rc == 2
    assert "no edit" in capsys.readouterr().err
    (tmp_path / "bad.hsd.json").write_text("{not json")
    rc = _cli(["edit", str(tmp_path / "bad.hsd.json"), "--cut", "0.5", "--out",
               str(tmp_path / "z.hsd.json")])
    assert rc == 2
    assert "invalid_file" in capsys.readouterr().err
