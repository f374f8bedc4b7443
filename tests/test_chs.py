"""The critical hair shape database: maximin design, strand distance, clustering, storage."""

from __future__ import annotations

import struct
from itertools import combinations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from struct2hair import chs
from struct2hair.chs import (
    GRADIENT_FLOOR,
    CHSDatabase,
    assign_regions,
    build_chs_database,
    chs_of_hairstyle,
    cluster_strands,
    hausdorff_gradient_distance,
    kmeans_plusplus,
    maximin_design,
    morris_mitchell_phi,
    nearest_strand,
    pairwise_strand_distance,
    resample_for_distance,
)
from struct2hair.errors import CHSError, InputError
from struct2hair.strands import Strands


# ---------------------------------------------------------------------- synthetic hair
def _scalp_roots(n, rng, radius=0.09):
    """Roots on the upper half of a head-sized sphere, metres."""
    u = rng.normal(size=(n, 3))
    u[:, 1] = np.abs(u[:, 1]) + 0.2
    return radius * u / np.linalg.norm(u, axis=1, keepdims=True)


def _wisps(n_per, rng, dim=3, n_groups=3, spread=0.004):
    """Well separated wisps: each a bundle of nearly parallel strands of its own shape."""
    strands, truth = [], []
    t = np.linspace(0.0, 1.0, 25)[:, None]
    for g in range(n_groups):
        base_root = np.zeros(dim)
        base_root[0] = 0.1 * g
        direction = np.zeros(dim)
        direction[1] = -1.0
        length = 0.08 + 0.06 * g
        bend = np.zeros(dim)
        bend[0] = 0.02 * np.sin(np.pi * g / 2)
        for _ in range(n_per):
            root = base_root + rng.normal(0, spread, dim)
            pts = root + length * t * direction + bend * np.sin(3 * np.pi * t)
            strands.append(pts * (100.0 if dim == 2 else 1.0))  # 2D: pixels
            truth.append(g)
    return Strands.from_list(strands), np.array(truth)


def _hairstyle(n, rng):
    """A small full-scalp hairstyle: strands hang from the roots with varied length/curl."""
    roots = _scalp_roots(n, rng)
    t = np.linspace(0, 1, 30)[:, None]
    out = []
    for r in roots:
        length = 0.1 + 0.15 * (r[2] < 0)  # longer at the back
        down = np.array([0.3 * r[0] / 0.09, -1.0, 0.3 * r[2] / 0.09])
        down /= np.linalg.norm(down)
        curl = 0.01 * np.sin(8 * np.pi * t) * np.array([1.0, 0.0, 0.0]) * (r[0] > 0)
        out.append(r + length * t * down + curl)
    return Strands.from_list(out)


# ---------------------------------------------------------------------- maximin design
def test_morris_mitchell_phi_counts_distinct_distances():
    square = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    b = 3.0
    expected = (4 * 1.0 ** -b + 2 * np.sqrt(2) ** -b) ** (1 / b)  # J = 4 sides, 2 diagonals
    assert morris_mitchell_phi(square, b=b) == pytest.approx(expected)


def test_phi_is_safe_at_metre_scale():
    rng = np.random.default_rng(0)
    pts = rng.uniform(size=(60, 3))
    phi = morris_mitchell_phi(pts, b=50)
    small = morris_mitchell_phi(pts * 1e-3, b=50)  # d^-50 ~ 1e150 for millimetres
    assert np.isfinite(phi) and np.isfinite(small)
    assert small == pytest.approx(phi * 1e3, rel=1e-9)
    assert morris_mitchell_phi(np.vstack([pts, pts[:1]])) == np.inf


def test_maximin_design_beats_random_subsets():
    rng = np.random.default_rng(1)
    roots = _scalp_roots(2000, rng)
    idx, phi = maximin_design(roots, m=40, seed=0)
    assert idx.shape == (40,) and len(np.unique(idx)) == 40
    assert phi == pytest.approx(morris_mitchell_phi(roots[idx]), rel=1e-9)
    random_phis = [morris_mitchell_phi(roots[rng.choice(2000, 40, replace=False)])
                   for _ in range(20)]
    assert phi < 0.5 * min(random_phis)


def test_maximin_swaps_never_worsen_and_seed_repeats():
    rng = np.random.default_rng(2)
    pts = rng.uniform(size=(400, 2))
    _, phi_fps = maximin_design(pts, m=25, seed=3, max_swaps=0)
    idx_a, phi_a = maximin_design(pts, m=25, seed=3)
    idx_b, phi_b = maximin_design(pts, m=25, seed=3)
    assert phi_a <= phi_fps
    assert np.array_equal(idx_a, idx_b) and phi_a == phi_b


@pytest.mark.parametrize("m", [1, 0, 501])
def test_maximin_rejects_bad_sizes(m):
    with pytest.raises(InputError, match="between 2"):
        maximin_design(np.zeros((500, 3)) + np.arange(500)[:, None], m=m)


def test_maximin_refuses_designs_too_big_for_memory():
    pts = np.random.default_rng(0).uniform(size=(3000, 3))
    with pytest.raises(InputError, match="at most 2000"):
        maximin_design(pts, m=2500)


def test_regions_partition_roots_by_nearest_representative():
    rng = np.random.default_rng(3)
    roots = _scalp_roots(1500, rng)
    idx, _ = maximin_design(roots, m=30, seed=0)
    labels = assign_regions(roots, roots[idx])
    assert labels.shape == (1500,) and labels.min() >= 0 and labels.max() < 30
    assert np.array_equal(labels[idx], np.arange(30))  # each representative in its own region
    brute = np.argmin(np.linalg.norm(roots[:, None] - roots[idx][None], axis=2), axis=1)
    assert np.array_equal(labels, brute)
    assert len(np.unique(labels)) == 30  # every region is non-empty


# ---------------------------------------------------------------------- strand distance
def _line(n=20, step=0.01, dim=3, offset=0.0):
    pts = np.zeros((n, dim))
    pts[:, 1] = -step * np.arange(n)
    pts[:, 0] = offset
    return pts


def test_distance_zero_on_itself_and_symmetric():
    rng = np.random.default_rng(4)
    a = np.cumsum(rng.normal(0, 0.01, (15, 3)), axis=0)
    b = np.cumsum(rng.normal(0, 0.01, (9, 3)), axis=0)
    assert hausdorff_gradient_distance(a, a) == 0.0
    assert hausdorff_gradient_distance(a, b) == pytest.approx(hausdorff_gradient_distance(b, a))


def test_distance_grows_with_shift_and_bend():
    a = _line()
    shifts = [hausdorff_gradient_distance(a, _line(offset=o)) for o in (0.001, 0.005, 0.02)]
    assert shifts[0] == pytest.approx(0.001) and shifts[0] < shifts[1] < shifts[2]
    bends = []
    for amp in (0.002, 0.01, 0.03):
        b = a.copy()
        b[:, 2] = amp * np.linspace(0, 1, len(b)) ** 2
        bends.append(hausdorff_gradient_distance(a, b))
    assert 0 < bends[0] < bends[1] < bends[2]
    # the gradient term: a bent strand is farther than its Hausdorff distance alone
    assert bends[2] > 0.03


def test_opposed_and_perpendicular_tangents_use_the_floor():
    a = _line()
    opposed = a[::-1] + [0.003, 0, 0]  # same points, reversed: g = -1
    d_h = 0.003
    assert hausdorff_gradient_distance(a, opposed) == pytest.approx(d_h / GRADIENT_FLOOR)
    perp = np.zeros_like(a)
    perp[:, 0] = 0.01 * np.arange(len(a))  # g = 0: far but finite
    d = hausdorff_gradient_distance(a, perp)
    assert np.isfinite(d) and d > 10 * np.max(np.linalg.norm(a - perp, axis=1)) * 0.9
    # ordering by d_H is kept among floored pairs
    far = a[::-1] + [0.006, 0, 0]
    assert hausdorff_gradient_distance(a, far) > hausdorff_gradient_distance(a, opposed)


def test_single_point_strands_have_no_gradient_term():
    a = np.array([[0.0, 0.0, 0.0]])
    b = np.array([[0.0, 0.003, 0.004]])
    assert hausdorff_gradient_distance(a, b) == pytest.approx(0.005)


@pytest.mark.parametrize("dim", [2, 3])
def test_batched_distance_matches_scalar(dim):
    rng = np.random.default_rng(5 + dim)
    raw = Strands.from_list([np.cumsum(rng.normal(0, 1.0, (rng.integers(2, 30), dim)), axis=0)
                             for _ in range(12)])
    strands, _ = resample_for_distance(raw, step=0.7)
    other = strands.subset(np.arange(3, 10))
    batched = pairwise_strand_distance(strands, other)
    assert batched.shape == (12, 7)
    scalar = np.array([[hausdorff_gradient_distance(a, b) for b in other] for a in strands])
    # float32 kernel against the float64 reference
    np.testing.assert_allclose(batched, scalar, rtol=1e-5, atol=1e-7)
    index, dist = nearest_strand(strands, other)
    np.testing.assert_allclose(dist, batched.min(axis=1), rtol=1e-9)
    assert np.all(batched[np.arange(12), index] <= batched.min(axis=1) * (1 + 1e-9))


def test_resample_for_distance_uses_one_step():
    s = Strands.from_list([_line(5, 0.05), _line(40, 0.01)])
    out, step = resample_for_distance(s, step=0.008)
    seg = np.linalg.norm(np.diff(out[1], axis=0), axis=1)
    assert step == 0.008 and np.allclose(seg, 0.008, rtol=1e-3)
    assert out.counts.tolist() == [26, 49]  # 0.2 m and 0.39 m at 8 mm
    # the longest strand is capped at MAX_DISTANCE_POINTS by a coarser common step
    out, step = resample_for_distance(s, step=1e-5)
    assert out.counts.max() <= chs.MAX_DISTANCE_POINTS and step > 1e-5


def test_distance_rejects_bad_input():
    with pytest.raises(InputError, match="dimensions"):
        hausdorff_gradient_distance(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(InputError, match="NaN"):
        hausdorff_gradient_distance([[0, 0, np.nan]], [[0, 0, 0]])
    s2 = Strands.from_list([[[0, 0], [1, 1]]])
    s3 = Strands.from_list([[[0, 0, 0], [1, 1, 1]]])
    with pytest.raises(InputError, match="dimensions"):
        pairwise_strand_distance(s2, s3)


# ---------------------------------------------------------------------- k-means++ / k-means
def test_kmeanspp_draws_distinct_centres_from_candidates():
    rng = np.random.default_rng(6)
    strands, truth = _wisps(15, rng)
    candidates = np.arange(0, len(strands), 3)
    centres = kmeans_plusplus(strands, 3, candidates=candidates, seed=0)
    assert len(np.unique(centres)) == 3 and np.isin(centres, candidates).all()
    assert sorted(truth[centres].tolist()) == [0, 1, 2]  # d^2 weighting spreads them
    assert np.array_equal(centres, kmeans_plusplus(strands, 3, candidates=candidates, seed=0))
    with pytest.raises(InputError, match="candidate"):
        kmeans_plusplus(strands, 20, candidates=candidates, seed=0)


@pytest.mark.parametrize("dim", [3, 2])
def test_clustering_recovers_separated_wisps(dim):
    rng = np.random.default_rng(7)
    strands, truth = _wisps(20, rng, dim=dim)
    res = cluster_strands(strands, 3, seed=1)
    assert res.converged
    # purity 1: every cluster holds a single wisp, and all of it
    for c in range(3):
        assert len(np.unique(truth[res.labels == c])) == 1
    assert sorted(res.member_count.tolist()) == [20, 20, 20]
    assert np.array_equal(res.labels[res.centre_index], np.arange(3))
    assert res.centres.dim == dim and len(res.centres) == 3
    # medoids are real strands of the input
    for c, i in enumerate(res.centre_index):
        assert np.array_equal(res.centres[c], strands[i])


def test_clustering_is_repeatable_and_assigns_to_nearest_centre():
    rng = np.random.default_rng(8)
    strands = _hairstyle(400, rng)
    idx, _ = maximin_design(strands.roots, m=40, seed=0)
    a = cluster_strands(strands, 12, candidates=idx, seed=5)
    b = cluster_strands(strands, 12, candidates=idx, seed=5)
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.centre_index, b.centre_index)
    assert a.member_count.sum() == 400 and a.member_count.min() >= 1
    assert a.stop_reason in ("converged", "cycle", "max_iter")
    # whatever stopped it, every strand ends assigned to its nearest final centre
    sampled, _ = resample_for_distance(strands)
    d = pairwise_strand_distance(sampled, sampled.subset(a.centre_index))
    np.testing.assert_allclose(d[np.arange(400), a.labels], d.min(axis=1), rtol=1e-6)
    np.testing.assert_allclose(a.distance, d.min(axis=1), rtol=1e-6)


def test_clustering_lowers_cost_against_the_seeding():
    rng = np.random.default_rng(9)
    strands = _hairstyle(300, rng)
    seeded = cluster_strands(strands, 10, seed=2, max_iter=1)
    full = cluster_strands(strands, 10, seed=2, max_iter=30)
    assert full.distance.sum() <= seeded.distance.sum()


def test_duplicate_strands_leave_no_cluster_empty():
    one = _line(10)
    strands = Strands.from_list([one] * 6 + [one + [0.2, 0, 0]] * 6)
    res = cluster_strands(strands, 3, seed=0)
    assert res.member_count.min() >= 1 and res.member_count.sum() == 12


# ---------------------------------------------------------------------- the database
@pytest.fixture(scope="module")
def small_db():
    rng = np.random.default_rng(10)
    items = [(f"style_{i}", _hairstyle(250, rng)) for i in range(3)]
    return build_chs_database(items, k=8, m=20, seed=0, progress=False)


def test_build_from_strands(small_db):
    db = small_db
    assert len(db) == 24 and db.points.shape == (24, 32, 3)
    assert db.sources.tolist() == ["style_0", "style_1", "style_2"]
    assert all((db.source == s).sum() == 8 for s in db.sources)
    assert db.member_count[db.source == "style_0"].sum() == 250
    np.testing.assert_allclose(db.points[:, 0], db.roots, atol=1e-6)
    assert np.all(db.region >= 0) and np.all(db.region < 20)
    assert np.all(db.lengths > 0.09) and np.all(db.point_count == 30)
    seg = np.linalg.norm(np.diff(db.points, axis=1), axis=2).sum(axis=1)
    # 32 points by count: curls lose a little length, straight strands none
    np.testing.assert_allclose(seg, db.lengths, rtol=0.05)
    straight = db.lengths < 0.101
    np.testing.assert_allclose(seg[straight], db.lengths[straight], rtol=1e-3)
    assert set(db.meta["phi_b"]) == set(db.sources.tolist())
    report = db.size_report()
    assert report["raw_bytes"] == 3 * (4 + 250 * (4 + 12 * 30))
    assert report["ratio"] > 1


def test_save_load_round_trip(tmp_path, small_db):
    path = small_db.save(tmp_path / "chs.npz")
    back = CHSDatabase.load(path)
    assert back.version == small_db.version
    for name in ("points", "roots", "lengths", "region", "member_count", "point_count",
                 "source", "sources", "source_strands", "source_points"):
        assert np.array_equal(getattr(back, name), getattr(small_db, name)), name
    assert back.meta["k"] == 8
    with np.load(path, allow_pickle=False) as data:  # loadable without pickle
        assert data["source"].dtype.kind == "U"


def test_load_rejects_malformed_files(tmp_path, small_db):
    with pytest.raises(FileNotFoundError):
        CHSDatabase.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file at all")
    with pytest.raises(CHSError):
        CHSDatabase.load(bad)
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(CHSError, match="missing"):
        CHSDatabase.load(tmp_path / "other.npz")
    raw = small_db.save(tmp_path / "ok.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CHSError):
        CHSDatabase.load(tmp_path / "cut.npz")


def test_version_is_a_content_hash(small_db):
    same = small_db.subset(np.arange(len(small_db)))
    assert same.version == small_db.version
    moved = small_db.subset(np.arange(len(small_db)))
    moved.points[0, 0, 0] += 1e-3
    moved._version = None
    assert moved.version != small_db.version


def test_append_remove_subset(small_db):
    without = small_db.remove_source("style_1")
    assert len(without) == 16 and "style_1" not in without.sources
    only = small_db.subset(sources=["style_1"])
    back = without.append(only)
    assert len(back) == 24 and sorted(back.sources.tolist()) == sorted(small_db.sources)
    assert sorted(back.version) and len(back.subset(back.source == "style_1")) == 8
    with pytest.raises(CHSError, match="already"):
        small_db.append(only)
    with pytest.raises(CHSError, match="not in"):
        small_db.remove_source("nope")
    assert len(CHSDatabase.empty().append(only)) == 8


def _write_data(path, strands):
    parts = [struct.pack("<i", len(strands))]
    for s in strands:
        s = np.asarray(s, "<f4").reshape(-1, 3)
        parts.append(struct.pack("<i", len(s)) + s.tobytes())
    path.write_bytes(b"".join(parts))


def test_build_from_data_folder(tmp_path):
    rng = np.random.default_rng(11)
    for i in range(2):
        hair = _hairstyle(120, rng).to_list()
        hair.insert(5, np.zeros((1, 3)))  # a bald root: one vertex, skipped
        _write_data(tmp_path / f"h{i}.data", hair)
    _write_data(tmp_path / "bald.data", [np.zeros((1, 3))] * 4)
    db = build_chs_database(tmp_path, k=6, m=12, seed=0, progress=False)
    assert db.sources.tolist() == ["h0", "h1"] and db.meta["skipped"] == ["bald"]
    assert len(db) == 12 and db.source_strands.tolist() == [121, 121]
    assert db.member_count[db.source == "h0"].sum() == 120  # the bald root is not clustered
    raw = sum((tmp_path / f"h{i}.data").stat().st_size for i in range(2))
    assert db.size_report()["raw_bytes"] == raw


def test_build_is_independent_of_order_and_jobs():
    rng = np.random.default_rng(12)
    items = [(f"s{i}", _hairstyle(80, rng)) for i in range(2)]
    a = build_chs_database(items, k=4, m=10, seed=3, progress=False)
    b = build_chs_database(items[::-1], k=4, m=10, seed=3, progress=False, jobs=2)
    for src in ("s0", "s1"):
        assert np.array_equal(a.points[a.source == src], b.points[b.source == src])


def test_build_validates_options():
    rng = np.random.default_rng(13)
    items = [("s", _hairstyle(30, rng))]
    with pytest.raises(InputError, match="k <= m"):
        build_chs_database(items, k=20, m=10, progress=False)
    with pytest.raises(InputError, match="unique"):
        build_chs_database(items * 2, k=2, m=4, progress=False)
    with pytest.raises(InputError, match="does not exist"):
        build_chs_database("/nonexistent/folder", progress=False)
    with pytest.raises(CHSError, match="no strand"):
        chs_of_hairstyle("x", Strands.from_list([[[0, 0, 0]]]))
    with pytest.raises(InputError, match="not Strands"):
        build_chs_database([("gen", lambda: np.zeros((3, 3)))], k=2, m=4, progress=False)


def test_build_accepts_hairstyle_generators():
    rng = np.random.default_rng(17)
    hair = _hairstyle(50, rng)
    direct = build_chs_database([("s", hair)], k=3, m=6, seed=1, progress=False)
    lazy = build_chs_database([("s", lambda: hair)], k=3, m=6, seed=1, progress=False)
    assert lazy.version == direct.version


def test_small_hairstyle_shrinks_k_and_m():
    rng = np.random.default_rng(14)
    db = chs_of_hairstyle("tiny", _hairstyle(6, rng), k=50, m=100)
    assert len(db) == 6 and db.member_count.tolist() == [1] * 6


def test_pairwise_guards_against_huge_requests():
    s = Strands.from_array(np.zeros((8000, 2, 2)) + np.arange(2)[None, :, None])
    with pytest.raises(InputError, match="exceed"):
        pairwise_strand_distance(s, s)


def test_any_pair_order_gives_the_same_distance():
    rng = np.random.default_rng(15)
    raw = Strands.from_list([np.cumsum(rng.normal(0, 0.01, (10, 3)), axis=0) for _ in range(5)])
    s, _ = resample_for_distance(raw)
    d = pairwise_strand_distance(s, s)
    for i, j in combinations(range(5), 2):
        assert d[i, j] == pytest.approx(d[j, i], rel=1e-9)
    assert np.allclose(np.diag(d), 0.0)


def test_cli_build_info_and_hsd(tmp_path, capsys):
    import json

    from struct2hair.cli import main

    rng = np.random.default_rng(16)
    lib = tmp_path / "lib"
    lib.mkdir()
    for i in range(2):
        _write_data(lib / f"h{i}.data", _hairstyle(60, rng).to_list())
    out = tmp_path / "chs.npz"
    assert main(["chs", "build", "--library", str(lib), "--out", str(out),
                 "--k", "4", "--m", "8"]) == 0
    db = CHSDatabase.load(out)
    assert len(db) == 8 and db.sources.tolist() == ["h0", "h1"]
    capsys.readouterr()
    assert main(["chs", "info", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["centres"] == 8 and info["version"] == db.version
    hsd_path = tmp_path / "h1.json"
    assert main(["chs", "hsd", str(out), "h1", "--out", str(hsd_path)]) == 0
    from struct2hair.hsd import HSD

    assert len(HSD.load(hsd_path)) == 4
    # user errors: a clear message and status 2, no traceback
    assert main(["chs", "build", "--library", str(tmp_path / "none"), "--out",
                 str(out)]) == 2
    assert main(["chs", "hsd", str(out), "nope", "--out", str(hsd_path)]) == 2
    err = capsys.readouterr().err
    assert "error[invalid_input]" in err and "error[unknown_source]" in err


def test_library_hairstyles_give_centres_rooted_on_the_scalp(small_chs):
    from scipy.spatial import cKDTree

    from struct2hair.head import standard_head
    from struct2hair.hsd import hsd_from_chs

    head = standard_head()
    db = small_chs
    assert len(db) == 10 * len(db.sources) and db.points.shape[1:] == (32, 3)
    # centres are real strands of the hairstyles: their roots are scalp roots of the head
    dist, _ = cKDTree(head.roots).query(db.roots)
    assert dist.max() < 1e-5
    assert np.all(head.signed_distance(db.points[:, 1:].reshape(-1, 3)) > -0.003)
    # families differ: long_wavy centres are much longer than short_straight ones
    long = db.lengths[np.char.startswith(db.source, "long_wavy")]
    short = db.lengths[np.char.startswith(db.source, "short_straight")]
    assert np.median(long) > 3 * np.median(short)
    hsd = hsd_from_chs(db, db.sources[0])
    assert len(hsd) == 10 and np.allclose(hsd.strokes.roots, db.roots[db.source == db.sources[0]])


def test_default_database_records_sources_and_caches(tmp_path):
    """The default library covers every family, each source's meta says how to regrow
    it (family, seed, params), its seeds stay below the held-out evaluation seeds, and
    a second call loads the cache instead of rebuilding."""
    from struct2hair.eval_set import EVAL_SEED_BASE
    from struct2hair.head import standard_head
    from struct2hair.library import FAMILIES, generate_hairstyle

    options = dict(per_family=1, n_strands=40, k=4, m=8, progress=False, jobs=1)
    db = chs.default_chs_database(tmp_path, **options)
    assert sorted(map(str, db.sources)) == sorted(f"{f}_000" for f in FAMILIES)
    meta = db.meta["library"]["sources"]
    assert set(meta) == set(map(str, db.sources))
    head = standard_head()
    for source in ("afro_000", "bun_000"):
        entry = meta[source]
        assert set(entry) == {"family", "seed", "params"}
        assert 0 <= entry["seed"] < EVAL_SEED_BASE
        strands, params = generate_hairstyle(entry["family"], head, seed=entry["seed"],
                                             n_strands=40)
        assert {k: v for k, v in params.items() if k not in ("family", "seed")} \
            == entry["params"]
        # The centres are this hairstyle's: their roots are among its roots.
        gap = cKDTree(strands.roots).query(db.roots[db.indices_of(source)])[0]
        assert gap.max() < 1e-6
    again = chs.default_chs_database(tmp_path, **options)
    assert again.version == db.version and again.meta["library"]["sources"] == meta
    assert len(list(tmp_path.glob("chs_default_*.npz"))) == 1
    with pytest.raises(InputError, match="evaluation"):
        chs.default_chs_database(tmp_path, **{**options, "seed": 90})
