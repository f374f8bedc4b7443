"""The ragged strand store: construction, geometry, resampling, selection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from struct2hair.errors import InputError
from struct2hair.strands import Strands


def _circle(n=100, radius=0.1, turns=0.75):
    a = np.linspace(0, 2 * np.pi * turns, n)
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)], axis=1)


def _mixed():
    return Strands.from_list([[[0, 0, 0], [0, 1, 0]], [[1, 0, 0], [1, 0, 2], [1, 0, 3]],
                              [[5, 5, 5]]])


def test_construction_and_views():
    s = _mixed()
    assert (len(s), s.n_points, s.dim) == (3, 6, 3)
    assert s.points.dtype == np.float32 and s.offsets.dtype == np.int64
    assert s.counts.tolist() == [2, 3, 1]
    assert s.roots.tolist() == [[0, 0, 0], [1, 0, 0], [5, 5, 5]]
    assert s.tips.tolist() == [[0, 1, 0], [1, 0, 3], [5, 5, 5]]
    assert s.strand_index().tolist() == [0, 0, 1, 1, 1, 2]
    assert s[1].tolist() == [[1, 0, 0], [1, 0, 2], [1, 0, 3]]
    assert s[-1].tolist() == [[5, 5, 5]]
    with pytest.raises(IndexError):
        s[3]
    assert [a.shape[0] for a in s] == [2, 3, 1]
    assert [a.tolist() for a in s.to_list()] == [a.tolist() for a in s]
    assert Strands.from_list(s.to_list()) == s
    assert s.copy() == s and s.copy() is not s
    assert repr(s) == "Strands(n_strands=3, n_points=6, dim=3)"


def test_from_array_as_array_round_trip(rng):
    dense = rng.normal(size=(4, 7, 3)).astype(np.float32)
    s = Strands.from_array(dense)
    assert s.counts.tolist() == [7] * 4
    assert np.array_equal(s.as_array(), dense)
    with pytest.raises(InputError, match="equal point counts"):
        _mixed().as_array()
    with pytest.raises(InputError, match=r"\(S, L, D\)"):
        Strands.from_array(np.zeros((3, 3)))
    assert Strands.from_array(np.zeros((0, 5, 2))).n_strands == 0


def test_empty_and_2d():
    e = Strands.empty()
    assert (e.n_strands, e.n_points, e.dim) == (0, 0, 3)
    assert e.lengths().size == 0 and e.resample(count=5).n_strands == 0
    assert e.tangents().shape == (0, 3)
    assert Strands.from_list([]).n_strands == 0
    flat = Strands.from_list([[[0, 0], [3, 4]]])
    assert flat.dim == 2 and flat.lengths().tolist() == [5.0]


@pytest.mark.parametrize("points, offsets, needle", [
    (np.zeros((3, 4)), [0, 3], "shape"),
    (np.zeros(3), [0, 3], "shape"),
    (np.zeros((3, 3)), [[0, 3]], "1-D"),
    (np.zeros((3, 3)), [], "1-D"),
    (np.zeros((3, 3)), [1, 3], "start at 0"),
    (np.zeros((3, 3)), [0, 2], "end at the point count"),
    (np.zeros((3, 3)), [0, 2, 2, 3], "at least one point"),
    (np.zeros((3, 3)), [0, 2, 1, 3], "at least one point"),
    (np.array([[0, 0, 0], [np.nan, 0, 0]]), [0, 2], "NaN"),
    (np.array([[0, 0, 0], [np.inf, 0, 0]]), [0, 2], "infinite"),
])
def test_rejects_bad_arrays(points, offsets, needle):
    with pytest.raises(InputError, match=needle):
        Strands(points, offsets)


def test_lengths_and_cumulative_lengths():
    s = _mixed()
    assert s.lengths().tolist() == [1.0, 3.0, 0.0]
    assert s.cumulative_lengths().tolist() == [0, 1, 0, 2, 3, 0]
    assert s.segment_lengths().tolist() == [1, 0, 2, 1, 0, 0]
    circle = Strands.from_list([_circle(2000, 0.1, 1.0)])
    assert circle.lengths()[0] == pytest.approx(2 * np.pi * 0.1, rel=1e-5)


def test_tangents():
    s = _mixed()
    t = s.tangents()
    assert t.dtype == np.float32
    assert t[:2].tolist() == [[0, 1, 0], [0, 1, 0]]
    assert np.allclose(t[2:5], [[0, 0, 1]] * 3)
    assert t[5].tolist() == [0, 0, 0]  # one-point strand
    pts = _circle(200)
    tc = Strands.from_list([pts]).tangents().astype(np.float64)
    assert np.allclose(np.linalg.norm(tc, axis=1), 1.0, atol=1e-6)
    # Perpendicular to the radius (central differences inside; one-sided at the ends).
    assert np.abs((tc * pts).sum(axis=1))[1:-1].max() < 1e-6
    dup = Strands.from_list([[[0, 0, 0], [0, 0, 0]]])
    assert dup.tangents().tolist() == [[0, 0, 0], [0, 0, 0]]


def test_resample_by_count_equal_spacing_endpoints_kept():
    line = Strands.from_list([[[0, 0, 0], [0.3, 0, 0], [1, 0, 0]], _circle(100)])
    out = line.resample(count=11)
    assert out.counts.tolist() == [11, 11]
    assert np.allclose(out[0][:, 0], np.linspace(0, 1, 11), atol=1e-6)
    assert np.allclose(out.roots, line.roots) and np.allclose(out.tips, line.tips, atol=1e-6)
    steps = np.linalg.norm(np.diff(out[1].astype(np.float64), axis=0), axis=1)
    assert steps.std() / steps.mean() < 1e-3


def test_resample_circle_stays_on_circle():
    coarse = Strands.from_list([_circle(24, 0.1)])
    fine = coarse.resample(count=500)
    error = np.abs(np.linalg.norm(fine.points.astype(np.float64), axis=1) - 0.1)
    # Catmull-Rom through 24 points on 3/4 of a circle: radial error far below the chord
    # sag (the error of straight segments) inside; the end segments, whose tangent is the
    # one-sided chord, are less accurate but still better than straight.
    sag = 0.1 * (1 - np.cos(np.pi * 1.5 / 23 / 2))
    interior = slice(500 // 23 + 1, -(500 // 23) - 1)
    assert error[interior].max() < 0.02 * sag
    assert error.max() < sag


def test_resample_by_step():
    s = Strands.from_list([[[0, 0, 0], [1.05, 0, 0]], [[0, 0, 0], [0, 0.05, 0]], _circle(300)])
    out = s.resample(step=0.1)
    assert out.counts[:2].tolist() == [11, 1]  # the short strand keeps only its root
    assert np.allclose(np.diff(out[0][:, 0]), 0.1, atol=1e-6)
    assert out.counts[2] == int(np.floor(s.lengths()[2] / 0.1)) + 1
    steps = np.linalg.norm(np.diff(out[2].astype(np.float64), axis=0), axis=1)
    # Consecutive points are 0.1 apart along the arc: a chord of 2 r sin(0.5) on r = 0.1.
    assert np.allclose(steps, 2 * 0.1 * np.sin(0.5), rtol=2e-3)
    assert np.allclose(out.roots, s.roots)


def test_resample_one_point_and_rejections():
    s = Strands.from_list([[[1, 2, 3]]])
    assert s.resample(count=4).points.tolist() == [[1, 2, 3]] * 4
    assert s.resample(step=0.5) == s
    with pytest.raises(InputError, match="exactly one"):
        s.resample()
    with pytest.raises(InputError, match="exactly one"):
        s.resample(count=3, step=0.1)
    with pytest.raises(InputError, match="at least 1"):
        s.resample(count=0)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="positive"):
            s.resample(step=bad)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(1, 12), min_size=1, max_size=8), st.integers(1, 20),
       st.integers(0, 2**16))
def test_resample_count_property(counts, count, seed):
    rng = np.random.default_rng(seed)
    s = Strands.from_list([np.cumsum(rng.normal(size=(c, 3)), axis=0) for c in counts])
    out = s.resample(count=count)
    assert out.counts.tolist() == [count] * len(counts)
    assert np.allclose(out.roots, s.roots, atol=1e-5)
    multi = s.counts > 1
    if count > 1:
        assert np.allclose(out.tips[multi], s.tips[multi], atol=1e-4)


def test_subset_and_concat():
    s = _mixed()
    assert s.subset([2, 0]).counts.tolist() == [1, 2]
    assert s.subset([2, 0])[0].tolist() == [[5, 5, 5]]
    assert s.subset(np.array([True, False, True])) == s.subset([0, 2])
    assert s[1:] == s.subset([1, 2])
    assert s.subset([]).n_strands == 0
    assert s.subset(np.int64(1)).counts.tolist() == [3]
    joined = Strands.concat([s, Strands.empty(), s.subset([1])])
    assert joined.counts.tolist() == [2, 3, 1, 3]
    assert joined.subset([0, 1, 2]) == s
    assert Strands.concat([]).n_strands == 0
    with pytest.raises(InputError, match="dimensions"):
        Strands.concat([s, Strands.from_list([[[0, 0]]])])


def test_with_points_and_equality():
    s = _mixed()
    moved = s.with_points(s.points + 1)
    assert moved.counts.tolist() == s.counts.tolist() and not moved == s
    assert moved.allclose(s.with_points(s.points + 1.0000001))
    assert not moved.allclose(s)
    with pytest.raises(InputError):
        s.with_points(s.points[:-1])
    assert s != "not strands"


def test_from_list_rejects_points_of_another_dimension():
    with pytest.raises(InputError):
        Strands.from_list([np.zeros((2, 3))], dim=2)


def test_from_list_mixed_dimensions_is_input_error():
    with pytest.raises(InputError):
        Strands.from_list([np.zeros((2, 3)), np.zeros((2, 2))])
