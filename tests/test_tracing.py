"""Strand tracing (Alg. 4.1), connection (eq. 4.16) and root-to-tip orientation."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from struct2hair.errors import InputError, Struct2HairError
from struct2hair.strands import Strands
from struct2hair.tracing import (
    connect_strands,
    orient_root_to_tip,
    seed_points,
    trace_strands,
    upper_centroid,
)

# Parallel sine curves v = AMP·sin(2πu / WAVE) + c: every c is a flow line.
AMP, WAVE, PERIOD = 10.0, 100.0, 8.0
H, W = 140, 180


def _sine_offset(points: np.ndarray) -> np.ndarray:
    """The c of the sine curve through each (u, v) point."""
    return points[:, 1] - AMP * np.sin(2 * np.pi * points[:, 0] / WAVE)


def _sine_field(noise_deg: float = 0.0, seed: int = 0):
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    slope = AMP * 2 * np.pi / WAVE * np.cos(2 * np.pi * uu / WAVE)
    theta = np.arctan2(slope, 1.0)
    if noise_deg:
        theta += np.deg2rad(noise_deg) * np.random.default_rng(seed).standard_normal(theta.shape)
    theta = np.mod(theta, np.pi).astype(np.float32)
    mask = np.zeros((H, W), bool)
    mask[15:125, 15:165] = True
    theta[~mask] = np.nan
    return SimpleNamespace(theta=theta, confidence=mask.astype(np.float32)), mask


def _sine_image() -> np.ndarray:
    """Dark/light stripes along the sine curves, (H, W, 3) uint8."""
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    c = _sine_offset(np.stack([uu.ravel(), vv.ravel()], 1)).reshape(H, W)
    gray = 127.5 + 100 * np.cos(2 * np.pi * c / PERIOD)
    return np.repeat(gray[..., None], 3, axis=2).astype(np.uint8)


def _check_sine_trace(strands: Strands, mask: np.ndarray, tol: float) -> None:
    from scipy.spatial import cKDTree

    assert strands.dim == 2 and len(strands) > 10
    # every traced strand stays on one sine curve: the vertical distance to the curve of
    # offset c = midrange of the strand's offsets bounds the Hausdorff distance to it
    hausdorff = np.array([np.ptp(_sine_offset(p)) / 2 for p in strands])
    assert hausdorff.max() < tol, hausdorff.max()
    # the curves are covered: every hair pixel lies near a traced strand
    vv, uu = np.nonzero(mask)
    dist, _ = cKDTree(strands.points).query(np.stack([uu, vv], 1))
    assert np.mean(dist <= 3.0) > 0.97
    # strands run through the whole region, not in short pieces: most of the traced
    # length is in strands spanning more than 60 % of the region's width
    lengths = strands.lengths()
    assert lengths[lengths > 0.6 * 150].sum() > 0.7 * lengths.sum()


def test_trace_analytic_sine_field_follows_curves():
    field, mask = _sine_field()
    strands = trace_strands(field, mask, seed_spacing=5, step=1.0)
    _check_sine_trace(strands, mask, tol=1.0)
    # step is respected and strands stay inside the hair
    seg = np.linalg.norm(np.diff(strands[0], axis=0), axis=1)
    assert np.allclose(seg, 1.0, atol=1e-3)
    pix = np.rint(strands.points).astype(int)
    assert mask[pix[:, 1], pix[:, 0]].all()


def test_trace_noisy_field_still_follows_curves():
    field, mask = _sine_field(noise_deg=6.0, seed=3)
    _check_sine_trace(trace_strands(field, mask), mask, tol=2.0)


def test_trace_sine_image_through_orientation_map():
    from struct2hair import orientation

    image = _sine_image()
    _, mask = _sine_field()
    # λ pinned near the stripes' period across the curves (8·cos 32° ≈ 6.8 to 8 px)
    field = orientation.orientation_map(image, mask, wavelength=6.0)
    strands = trace_strands(field, mask)
    _check_sine_trace(strands, mask, tol=2.0)


def test_trace_in_small_batches_skips_covered_seeds(monkeypatch):
    import struct2hair.tracing as tracing

    field, mask = _sine_field()
    whole = trace_strands(field, mask)
    monkeypatch.setattr(tracing, "_BATCH_SEEDS", 64)
    batched = trace_strands(field, mask)
    _check_sine_trace(batched, mask, tol=1.0)
    assert abs(len(batched) - len(whole)) <= 0.25 * len(whole)


def test_orientation_is_undirected_mod_pi():
    """θ and θ + π (stored as θ in [0, π)) trace the same curves; wrap at 0 ≡ π works."""
    theta = np.full((60, 80), np.float32(np.pi - 1e-3))  # almost horizontal, near the wrap
    theta[:, ::2] = 1e-3  # alternate columns just above 0: the average must stay horizontal
    field = SimpleNamespace(theta=theta, confidence=np.ones_like(theta))
    strands = trace_strands(field, seed_spacing=10)
    assert len(strands) == 6
    assert max(np.ptp(p[:, 1]) for p in strands) < 0.5
    assert np.all(strands.lengths() > 70)


def test_tracing_stops_after_safe_points_in_low_confidence():
    theta = np.zeros((40, 200), np.float32)
    conf = np.ones_like(theta)
    conf[:, 100:] = 0.0  # no confidence on the right half, where the field turns vertical
    theta[:, 100:] = np.pi / 2
    field = SimpleNamespace(theta=theta, confidence=conf)
    strands = trace_strands(field, seed_spacing=10, safe_points=5, c_low=0.5)
    horizontal = [p for p in strands if np.ptp(p[:, 0]) > np.ptp(p[:, 1])]
    assert len(horizontal) == 4
    for p in horizontal:
        # 5 uncertain steps straight on, then the trace stops and the extrapolated run
        # (never confirmed by the field) is cut: the strand ends at the border, unbent
        assert p[:, 0].min() <= 0.5 and 99.0 <= p[:, 0].max() <= 101.0
        assert np.ptp(p[:, 1]) < 1e-3


def test_uncertain_tracer_recovers_when_the_field_agrees():
    """Alg. 4.1 line 12: C > c_low *or* a bend below θ_max ends the uncertain state."""
    theta = np.zeros((40, 200), np.float32)
    conf = np.ones_like(theta)
    conf[:, 100:] = 0.0  # low confidence, but the field keeps the same direction
    field = SimpleNamespace(theta=theta, confidence=conf)
    strands = trace_strands(field, seed_spacing=10, safe_points=5, c_low=0.5)
    assert len(strands) == 4
    assert np.all(strands.lengths() > 195)


def test_sharp_reversal_stops_a_strand():
    theta = np.zeros((40, 120), np.float32)
    theta[:, 60:] = np.pi / 2  # confident 90° turn: a parting
    field = SimpleNamespace(theta=theta, confidence=np.ones_like(theta))
    strands = trace_strands(field, seed_spacing=10, min_length=5)
    horizontal = [p for p in strands if np.ptp(p[:, 0]) > np.ptp(p[:, 1])]
    assert horizontal
    for p in horizontal:  # none crosses the parting and bends down
        assert np.ptp(p[:, 1]) < 1.0


def test_seed_points_grid_and_confidence_order():
    valid = np.ones((20, 20), bool)
    conf = np.zeros((20, 20), np.float32)
    conf[12, 17] = 5.0
    seeds = seed_points(valid, 5, confidence=conf)
    assert seeds.shape == (16, 2)
    assert seeds[0].tolist() == [17.0, 12.0]
    only = seed_points(valid, 5, confidence=conf, min_confidence=1.0)
    assert only.tolist() == [[17.0, 12.0]]


def test_trace_empty_and_bad_inputs():
    theta = np.full((30, 30), np.nan, np.float32)
    field = SimpleNamespace(theta=theta, confidence=np.zeros_like(theta))
    assert len(trace_strands(field)) == 0
    good = SimpleNamespace(theta=np.zeros((30, 30), np.float32),
                           confidence=np.ones((30, 30), np.float32))
    with pytest.raises(InputError, match="does not match"):
        trace_strands(good, np.ones((10, 10), bool))
    with pytest.raises(InputError, match="theta"):
        trace_strands(np.zeros((30, 30)))
    with pytest.raises(InputError, match="step"):
        trace_strands(good, step=0)
    with pytest.raises(InputError, match="theta_max"):
        trace_strands(good, theta_max=4.0)
    with pytest.raises(Struct2HairError):
        trace_strands(good, safe_points=0)
    with pytest.raises(InputError, match="max_length"):
        trace_strands(good, max_length=1e9)


# ---------------------------------------------------------------------------- connection
def _sine_curve(u0: float, u1: float, c: float = 60.0) -> np.ndarray:
    u = np.arange(u0, u1, 1.0)
    return np.stack([u, AMP * np.sin(2 * np.pi * u / WAVE) + c], 1)


def test_connection_rejoins_a_cut_curve_even_reversed():
    whole = _sine_curve(0, 150)
    first, second = whole[:70], whole[75:]  # a 5 px gap
    for b in (second, second[::-1]):
        joined = connect_strands(Strands.from_list([first, b]), epsilon=8.0)
        assert len(joined) == 1
        pts = joined[0]
        assert pts.shape[0] == first.shape[0] + second.shape[0]
        assert np.allclose(np.sort(pts[:, 0]), np.sort(np.r_[first[:, 0], second[:, 0]]))
        assert np.all(np.abs(np.diff(pts[:, 0])) <= 6.0)  # no jump back across the curve


def test_connection_chains_three_pieces_in_any_direction():
    whole = _sine_curve(0, 150)
    parts = [whole[:40][::-1], whole[44:90], whole[94:][::-1]]
    joined = connect_strands(Strands.from_list(parts[::-1]), epsilon=8.0)
    assert len(joined) == 1
    u = joined[0][:, 0]
    assert np.all(np.diff(u) > 0) or np.all(np.diff(u) < 0)


@settings(max_examples=25, deadline=None)
@given(cuts=st.lists(st.integers(20, 130), min_size=1, max_size=4, unique=True),
       gap=st.integers(2, 6), flips=st.lists(st.booleans(), min_size=5, max_size=5),
       order_seed=st.integers(0, 1000))
def test_connection_rejoins_any_cut_of_a_curve(cuts, gap, flips, order_seed):
    whole = _sine_curve(0, 150)
    bounds = sorted(cuts)
    if np.any(np.diff(bounds) <= gap + 8):
        return  # pieces too short to carry a tangent
    starts = [0] + [b + gap for b in bounds]
    ends = bounds + [len(whole)]
    pieces = [whole[a:b][::-1] if f else whole[a:b]
              for a, b, f in zip(starts, ends, flips, strict=False)]
    order = np.random.default_rng(order_seed).permutation(len(pieces))
    # gaps of up to 7 samples along a slope of up to 0.63 are at most 8.3 px long
    joined = connect_strands(Strands.from_list([pieces[i] for i in order]), epsilon=10.0)
    assert len(joined) == 1
    u = joined[0][:, 0]
    assert u.size == sum(p.shape[0] for p in pieces)
    assert np.all(np.diff(u) > 0) or np.all(np.diff(u) < 0)


def test_connection_refuses_crossing_far_and_side_by_side_segments():
    a = _sine_curve(0, 60, c=0.0) * [1, 0] + [0, 50]  # horizontal, tail at (59, 50)
    vertical = np.stack([np.full(40, 62.0), np.arange(51, 91.0)], 1)  # crossing at 90°
    assert len(connect_strands(Strands.from_list([a, vertical]), epsilon=8.0)) == 2
    far = a + [80, 0]  # same line, 21 px gap
    assert len(connect_strands(Strands.from_list([a, far]), epsilon=8.0)) == 2
    beside = a + [62, 4]  # continues the direction but 4 px to the side
    beside[:, 0] -= 60
    assert len(connect_strands(Strands.from_list([a, beside]), epsilon=8.0)) == 2
    # the same pair within the gate joins
    ahead = a + [63, 0]
    assert len(connect_strands(Strands.from_list([a, ahead]), epsilon=8.0)) == 1


def test_connection_never_closes_a_cycle():
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    circle = np.stack([50 + 30 * np.cos(t), 50 + 30 * np.sin(t)], 1)
    halves = [circle[3:97], circle[103:197]]  # both gaps are joinable
    joined = connect_strands(Strands.from_list(halves), epsilon=8.0)
    assert len(joined) == 1
    assert joined[0].shape[0] == 94 + 94


def test_connection_field_gate_and_input_errors():
    a = np.stack([np.arange(0, 20.0), np.full(20, 5.0)], 1)
    b = a + [24, 0]
    theta = np.zeros((10, 50), np.float32)
    theta[:, 20:24] = np.nan  # a gap outside the hair
    field = SimpleNamespace(theta=theta, confidence=np.ones_like(theta))
    assert len(connect_strands(Strands.from_list([a, b]), field, epsilon=8.0)) == 2
    assert len(connect_strands(Strands.from_list([a, b]), epsilon=8.0)) == 1
    with pytest.raises(InputError):
        connect_strands(Strands.from_list([a, b]), epsilon=-1)
    with pytest.raises(InputError):
        connect_strands(Strands.from_list([np.c_[a, a[:, :1]]]))


# ---------------------------------------------------------------------------- root to tip
def test_root_to_tip_nearest_end_to_scalp_centre():
    hanging = np.stack([np.full(30, 20.0), np.arange(80, 50, -1.0)], 1)  # listed tip first
    parting = np.stack([np.arange(52, 90.0), np.full(38, 20.0)], 1)  # from centre outward
    left = parting[::-1] * [-1, 1] + [100, 0]  # toward the centre: reversed needed
    strands = Strands.from_list([hanging, parting, left])
    out = orient_root_to_tip(strands, scalp_center_uv=(50, 15))
    assert out[0][0].tolist() == [20.0, 51.0]
    assert out[1][0].tolist() == parting[0].tolist()
    assert out[2][0].tolist() == left[-1].tolist()
    assert np.array_equal(np.sort(out.points, axis=0), np.sort(strands.points, axis=0))


def test_root_to_tip_tie_falls_downward_and_mask_default():
    vertical = np.stack([np.full(21, 50.0), np.arange(60, 39, -1.0)], 1)
    out = orient_root_to_tip(Strands.from_list([vertical]), scalp_center_uv=(80, 50))
    assert out[0][0, 1] == 40.0  # equidistant ends: the upper one is the root
    mask = np.zeros((100, 100), bool)
    mask[10:90, 20:80] = True
    centre = upper_centroid(mask)
    assert 45 < centre[0] < 55 and centre[1] < 30
    out = orient_root_to_tip(Strands.from_list([vertical[::-1] + [0, 30]]), mask=mask)
    assert out[0][0, 1] == 70.0
    with pytest.raises(InputError):
        orient_root_to_tip(Strands.from_list([vertical]), scalp_center_uv=(1, 2, 3))


def test_compiled_tracer_matches_the_numpy_lockstep_reference():
    """The numba kernel follows the same Algorithm 4.1 rules as the array version."""
    import math

    import struct2hair.tracing as tracing

    field, mask = _sine_field(noise_deg=3.0, seed=1)
    field.confidence[:, 60:75] = 0.3  # an uncertain band: safe points and recovery
    theta, conf, valid = tracing._field_arrays(field, mask)
    _, params = trace_strands(field, mask, return_parameters=True)
    seeds = seed_points(valid, params.seed_spacing, confidence=conf)
    table = tracing._sampling_stack(theta, conf, valid)
    sample = tracing._bilinear(table, theta.shape, seeds[:, 0], seeds[:, 1])
    d0 = np.stack(tracing._directions_from_doubled(sample[:, 0], sample[:, 1]), axis=1)
    tracers, dirs = np.concatenate([seeds, seeds]), np.concatenate([d0, -d0])
    steps, tracer, pts, ref_counts = tracing._trace_lockstep(table, theta.shape, tracers,
                                                             dirs, params)
    max_steps = int(np.ceil(params.max_length / params.step))
    out = np.empty((len(tracers), max_steps, 2), np.float32)
    counts = tracing._trace_kernel(table, H, W, tracers, dirs, params.step, params.c_low,
                                   math.cos(params.theta_max), math.cos(params.max_turn),
                                   params.safe_points, max_steps, out)
    # float32 vs float64 sampling may move a stop by a step on a rare tracer
    same = counts == ref_counts
    assert same.mean() > 0.95 and np.abs(counts - ref_counts).max() <= 3
    assert ref_counts.sum() > 20 * len(tracers)  # real traces, not stubs
    keep = (steps <= np.minimum(counts, ref_counts)[tracer])
    fast_pts = out[tracer[keep], steps[keep] - 1]
    assert np.abs(fast_pts - pts[keep]).max() < 0.05
    # and the compiled de-duplication keeps exactly what the Python loop keeps
    raw = tracing._assemble_bidirectional(seeds.astype(np.float32), steps, tracer, pts,
                                          ref_counts)
    kept_ref = tracing._greedy_deduplicate(raw, np.zeros(theta.shape, bool), params)
    kept = tracing._deduplicate_compiled(raw, np.zeros(theta.shape, bool), params)
    assert len(kept) > 10
    assert np.array_equal(kept.offsets, kept_ref.offsets)
    assert np.array_equal(kept.points, kept_ref.points)


def test_tracing_is_deterministic():
    field, mask = _sine_field(noise_deg=6.0, seed=2)
    a, b = trace_strands(field, mask), trace_strands(field, mask)
    assert np.array_equal(a.offsets, b.offsets) and np.array_equal(a.points, b.points)
