"""The procedural standard head, user heads and the signed distance field."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from struct2hair.errors import FormatError, InputError, Struct2HairError
from struct2hair.head import (
    IBUG_MIRROR,
    Head,
    farthest_point_order,
    load_head,
    save_head,
    standard_head,
)


@pytest.fixture(scope="module")
def head() -> Head:
    return standard_head(n_roots=1000)


def test_standard_head_is_watertight_and_outward(head):
    mesh = trimesh.Trimesh(head.vertices, head.faces, process=False)
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    # Outward normals: positive volume, face normals point away from the inside.
    assert 0.004 < mesh.volume < 0.007  # m^3: an adult head plus a neck
    probe = mesh.triangles_center + 0.002 * mesh.face_normals
    assert np.mean(head.signed_distance(probe) > 0) > 0.99


def test_standard_head_frame_and_size(head):
    v = head.vertices
    cranium = v[(v[:, 1] > 0.03) & (v[:, 1] < 0.1)]  # above the ears and the nose
    assert np.ptp(cranium[:, 0]) == pytest.approx(0.155, abs=0.008)   # width
    assert np.ptp(cranium[:, 2]) == pytest.approx(0.20, abs=0.012)    # front to back
    crown = v[:, 1].max()
    chin = head.landmarks[8, 1]
    assert crown - chin == pytest.approx(0.23, abs=0.012)             # chin to crown
    # Origin at the centre of the head: between the ears, at eye height.
    assert abs(v[:, 0].max() + v[:, 0].min()) < 1e-6
    assert abs(head.landmarks[36:48, 1].mean()) < 0.01
    assert head.signed_distance([0.0, 0.0, 0.0])[0] < -0.05
    # The face looks at +Z: the nose tip is the frontmost landmark.
    assert np.argmax(head.landmarks[:, 2]) == 30


def test_landmarks_on_face_in_front_and_symmetric(head):
    lm = head.landmarks
    assert lm.shape == (68, 3)
    assert np.all(lm[:, 2] > 0)
    assert np.abs(head.signed_distance(lm)).max() < 0.001
    mirrored = lm[IBUG_MIRROR] * [-1, 1, 1]
    np.testing.assert_allclose(mirrored, lm, atol=1e-4)
    # "Right" is the subject's right, at -X: jaw point 0, right eye 36-41.
    assert lm[0, 0] < 0 < lm[16, 0]
    assert lm[36:42, 0].max() < 0 < lm[42:48, 0].min()
    # dlib order sanity: brows above eyes above nose tip above mouth above chin.
    ys = [lm[17:27, 1].mean(), lm[36:48, 1].mean(), lm[30, 1], lm[48:68, 1].mean(), lm[8, 1]]
    assert ys == sorted(ys, reverse=True)
    np.testing.assert_array_equal(
        head.landmark_ids, cKDTree(head.vertices).query(lm)[1])


def _signed_area(contour: np.ndarray) -> float:
    x, y = contour[:, 0], contour[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _segments_cross(segments: np.ndarray) -> bool:
    """Whether two non-adjacent segments of ``segments`` (M, 2, 2) properly cross."""
    def orient(a, b, c):
        return np.sign((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
                       - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0]))

    i, j = np.triu_indices(len(segments), k=2)
    closed_neighbours = (i == 0) & (j == len(segments) - 1)
    p, q = segments[i], segments[j]
    cross = ((orient(p[:, 0], p[:, 1], q[:, 0]) * orient(p[:, 0], p[:, 1], q[:, 1]) < 0)
             & (orient(q[:, 0], q[:, 1], p[:, 0]) * orient(q[:, 0], q[:, 1], p[:, 1]) < 0))
    return bool(np.any(cross & ~closed_neighbours))


@pytest.mark.parametrize("name, first, stop", [
    ("right eye", 36, 42), ("left eye", 42, 48), ("outer lip", 48, 60),
    ("inner lip", 60, 68)])
def test_landmark_contours_are_simple_and_clockwise(head, name, first, stop):
    """Closed contours go round in dlib's order: clockwise as seen from the front
    (x to the viewer's right, y up), and never cross themselves, so no two points of a
    contour are swapped (the lower lip once had 55<->56 and 58<->59 swapped)."""
    contour = head.landmarks[first:stop, :2]
    # dlib's own detections on a portrait have the same (negative) sign in this view.
    assert _signed_area(contour) < -1e-5, name
    closed = np.stack([contour, np.roll(contour, -1, axis=0)], axis=1)
    assert not _segments_cross(closed), name
    # Seen from its centroid the contour sweeps clockwise once, every step (a cupid's
    # bow may be concave, but no point goes back).
    rel = contour - contour.mean(axis=0)
    angle = np.arctan2(rel[:, 1], rel[:, 0])
    steps = np.angle(np.exp(1j * (np.roll(angle, -1) - angle)))
    assert np.all(steps < 0) and np.sum(steps) == pytest.approx(-2 * np.pi), name


def test_landmark_open_curves_run_from_right_to_left(head):
    """Jaw 0-16, brows 17-21 / 22-26 and the nostrils 31-35 run along +x (from the
    subject's right to the left); the jaw with its closing chord is a simple, clockwise
    outline and the nose bridge 27-30 runs downwards."""
    lm = head.landmarks[:, :2]
    for first, stop in [(0, 17), (17, 22), (22, 27), (31, 36)]:
        assert np.all(np.diff(lm[first:stop, 0]) > 0), (first, stop)
    assert np.all(np.diff(lm[27:31, 1]) < 0)
    jaw = lm[0:17]
    assert _signed_area(jaw[::-1]) < 0 < _signed_area(jaw)
    assert not _segments_cross(np.stack([jaw, np.roll(jaw, -1, axis=0)], axis=1))
    # The mouth lies inside the jaw outline, the lower lip below the upper lip.
    assert np.all(lm[55:60, 1] < lm[[53, 52, 51, 50, 49], 1])
    assert np.all(lm[65:68, 1] < lm[[63, 62, 61], 1])


def test_segments_cross_detects_a_swap():
    """The crossing check itself: a square is simple, the same square with two points
    swapped is a bow tie."""
    square = np.array([[0, 0], [0, 1], [1, 1], [1, 0]], float)
    bow_tie = square[[0, 2, 1, 3]]
    for contour, crosses in [(square, False), (bow_tie, True)]:
        closed = np.stack([contour, np.roll(contour, -1, axis=0)], axis=1)
        assert _segments_cross(closed) is crosses


def test_roots_on_scalp_evenly_spread_with_outward_normals(head):
    roots = head.roots
    assert roots.shape == (1000, 3) and roots.dtype == np.float32
    assert np.abs(head.signed_distance(roots)).max() < 0.0005
    nn = cKDTree(roots).query(roots, k=2)[0][:, 1]
    assert nn.min() >= 0.5 * nn.mean()
    normals = head.root_normals.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-4)
    assert np.all(head.signed_distance(roots + 0.003 * normals) > 0.002)
    assert np.all(head.signed_distance(roots - 0.003 * normals) < -0.002)
    # Scalp only: nothing on the face (below the forehead hairline at the front).
    front = roots[:, 2] > 0.06
    assert np.all(roots[front, 1] > head.landmarks[17:27, 1].max() + 0.02)
    assert roots[:, 1].min() < -0.05  # down the back to the nape
    assert head.scalp_faces is not None and 0.2 < head.scalp_faces.mean() < 0.6


def test_root_prefix_is_spread_and_shared(head):
    small = standard_head(n_roots=200)
    np.testing.assert_array_equal(small.roots, head.roots[:200])
    idx = head.spread_root_indices(100)
    assert len(np.unique(idx)) == 100
    nn = cKDTree(head.roots[idx]).query(head.roots[idx], k=2)[0][:, 1]
    assert nn.min() >= 0.5 * nn.mean()
    with pytest.raises(InputError):
        head.spread_root_indices(0)


def test_signed_distance_sign_and_accuracy(head, rng):
    # Against a brute-force distance to a dense surface sampling of the same mesh.
    mesh = trimesh.Trimesh(head.vertices, head.faces, process=False)
    dense = mesh.sample(200_000, seed=1)
    tree = cKDTree(dense)
    base = head.vertices[rng.integers(0, len(head.vertices), 3000)]
    queries = base + rng.normal(0, 0.01, base.shape)
    truth = tree.query(queries)[0]
    sdf = head.signed_distance(queries)
    clear = truth > 0.002
    assert np.abs(np.abs(sdf[clear]) - truth[clear]).max() < 0.002
    inside = head.signed_distance(queries) < 0
    # Deep points are inside, far points outside, points beyond the grid positive.
    assert np.all(head.signed_distance([[0, 0, 0], [0, 0.05, -0.02], [0, -0.15, -0.02]]) < -0.02)
    far = head.signed_distance([[0, 0, 2.0], [5.0, 0, 0]])
    np.testing.assert_allclose(far, [2.0 - 0.115, 5.0 - 0.086], atol=0.01)
    assert 0.2 < inside.mean() < 0.8
    grad = head.sdf_gradient(queries[clear & (truth < 0.01)])  # the hair's working range
    # A trilinear grid's gradient is a unit vector only up to the cell size near creases;
    # over ten seeds the 98th percentile ranges 0.093-0.122.
    assert np.percentile(np.abs(np.linalg.norm(grad, axis=1) - 1.0), 98) < 0.15


def test_sdf_query_matches_scipys_trilinear_interpolation_bit_for_bit(head, rng):
    """The compiled trilinear kernel against ``scipy.ndimage.map_coordinates(order=1)``
    on the grid's channels: inside the grid, on its first and last nodes, beyond it
    (clamped, plus the distance to it), and with a non-finite coordinate (scipy's own
    handling, the rest of the call unchanged)."""
    from scipy import ndimage

    grid = head.sdf_grid
    shape = np.array(grid.shape)
    g = rng.uniform(-0.1, 1.1, (5000, 3)) * (shape - 1)
    g[:3] = [0.0, 0.0, 0.0]
    g[3:6] = shape - 1.0  # the last node: the cell below it, weight 1 on the node
    g[6] = [shape[0] - 1.0, 0.5, shape[2] - 1.0]
    points = grid.origin + g * grid.cell
    dist, grad = grid.query(points)
    g = (points - grid.origin) / grid.cell  # as the query computes it (a node ± 1e-14)
    clamped = np.clip(g, 0.0, shape - 1.0)

    def scipy_channel(c, at):
        return ndimage.map_coordinates(np.ascontiguousarray(grid.table[..., c]), at.T,
                                       order=1, prefilter=False).astype(np.float64)

    inside = np.all(g == clamped, axis=1)
    assert inside.sum() > 2000 and (~inside).sum() > 1000
    np.testing.assert_array_equal(dist[inside], scipy_channel(0, clamped[inside]))
    np.testing.assert_array_equal(grad[inside], np.column_stack(
        [scipy_channel(c, clamped[inside]) for c in (1, 2, 3)]))
    # Beyond the grid: the clamped value plus the distance to the grid, pointing away.
    gap = np.linalg.norm((g - clamped)[~inside] * grid.cell, axis=1)
    np.testing.assert_allclose(dist[~inside], scipy_channel(0, clamped[~inside]) + gap,
                               rtol=0, atol=1e-12)
    clear = gap > 1e-9  # beyond the grid by more than rounding
    assert clear.sum() > 1000
    np.testing.assert_allclose(np.linalg.norm(grad[~inside][clear], axis=1), 1.0, atol=1e-9)
    # The distance alone is the same as with the gradient.
    np.testing.assert_array_equal(grid.query(points, gradient=False)[0], dist)
    # A non-finite row goes through scipy; the finite rows keep their values.
    broken = points[:50].copy()
    broken[7, 1] = np.nan
    d2, g2 = grid.query(broken)
    keep = np.arange(50) != 7
    np.testing.assert_array_equal(d2[keep], dist[:50][keep])
    np.testing.assert_array_equal(g2[keep], grad[:50][keep])
    # A grid one node thin, and a float64 table, are scipy's alone (the kernel needs
    # a cell and reads float32).
    from struct2hair.head import _SDFGrid

    for table in (grid.table[:1], grid.table.astype(np.float64)):
        small = _SDFGrid(origin=grid.origin, cell=grid.cell, table=table)
        n = np.array(small.shape)
        at = rng.uniform(0, 1, (200, 3)) * (n - 1)
        got = small.query(small.origin + at * small.cell)[0]
        want = ndimage.map_coordinates(np.ascontiguousarray(table[..., 0]),
                                       ((small.origin + at * small.cell - small.origin)
                                        / small.cell).T, order=1, prefilter=False)
        np.testing.assert_array_equal(got, want.astype(np.float64))
        assert got.dtype == np.float64


def test_push_outside_moves_inside_points_out(head, rng):
    pts = head.roots[:300].astype(np.float64) - 0.01 * head.root_normals[:300]
    assert np.all(head.signed_distance(pts) < 0)
    pushed = head.push_outside(pts, margin=0.002)
    assert pushed.dtype == np.float64
    assert head.signed_distance(pushed).min() > 0.0018
    # Points already far enough are not moved.
    outside = np.array([[0.0, 0.0, 0.3], [0.2, 0.1, 0.0]])
    np.testing.assert_array_equal(head.push_outside(outside), outside)
    with pytest.raises(InputError):
        head.push_outside(outside, margin=-1)
    with pytest.raises(InputError):
        head.signed_distance(np.zeros((3, 2)))
    with pytest.raises(InputError):
        head.signed_distance([[np.nan, 0, 0]])


def test_standard_head_cache_round_trip(tmp_path, monkeypatch):
    monkeypatch.setenv("STRUCT2HAIR_DATA_DIR", str(tmp_path))
    built = standard_head.__wrapped__(n_roots=150, seed=7)
    cached = list(tmp_path.glob("standard_head_*roots*.npz"))
    assert len(cached) == 1
    loaded = standard_head.__wrapped__(n_roots=150, seed=7)
    np.testing.assert_array_equal(built.roots, loaded.roots)
    np.testing.assert_array_equal(built.faces, loaded.faces)
    np.testing.assert_array_equal(built.sdf_grid.table, loaded.sdf_grid.table)
    other = standard_head.__wrapped__(n_roots=150, seed=8)
    assert not np.array_equal(other.roots, built.roots)
    cached[0].write_bytes(b"not an npz")  # a corrupt cache is rebuilt, not fatal
    again = standard_head.__wrapped__(n_roots=150, seed=7)
    np.testing.assert_array_equal(again.roots, built.roots)
    with pytest.raises(InputError):
        standard_head(n_roots=0)


def _write_user_head(folder, *, holes=False, flip=False, with_normals=False):
    """A small user head: an icosphere 'head' at y = 1.7 m (like the USC head), with
    roots on its upper half and landmark ids as ``v ID`` lines."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.09)
    v = sphere.vertices + [0.0, 1.7, 0.0]
    f = sphere.faces.copy()
    if flip:
        f = f[:, ::-1]
    if holes:
        f = f[3:]  # three missing triangles (2 cm wide): not watertight
    folder.mkdir()
    lines = ["# test head"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    lines += ["vn 0 0 1" for _ in range(3)]
    if with_normals:
        lines += [f"f {a + 1}//1 {b + 1}//1 {c + 1}//1" for a, b, c in f]
    else:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    (folder / "head_model.obj").write_text("\n".join(lines) + "\n")
    up = sphere.vertices[:, 1] > 0.02
    roots = v[up]
    (folder / "roots10k.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in roots))
    front = np.argsort(-sphere.vertices[:, 2])[:68]
    (folder / "landmark_id_uschair.obj").write_text(
        "#outline\n" + "".join(f"v {i}\n" for i in front))
    return v, roots, front


@pytest.mark.parametrize("holes,flip", [(False, False), (True, True)])
def test_load_user_head(tmp_path, holes, flip):
    v, roots, ids = _write_user_head(tmp_path / "usc", holes=holes, flip=flip, with_normals=True)
    head = load_head(tmp_path / "usc")
    np.testing.assert_allclose(head.vertices, v, atol=1e-6)  # file order, no merging
    np.testing.assert_allclose(head.roots, roots, atol=1e-6)
    np.testing.assert_array_equal(head.landmark_ids, ids)
    np.testing.assert_allclose(head.landmarks, v[ids], atol=1e-6)
    centre = np.array([0.0, 1.7, 0.0])
    # SDF sign right even with missing faces and reversed winding.
    assert head.signed_distance(centre)[0] == pytest.approx(-0.09, abs=0.003)
    assert head.signed_distance(centre + [0, 0, 0.2])[0] == pytest.approx(0.11, abs=0.003)
    radial = (head.roots - centre) / np.linalg.norm(head.roots - centre, axis=1)[:, None]
    alignment = np.einsum("ij,ij->i", head.root_normals, radial)
    assert np.all(alignment > 0) and np.mean(alignment > 0.95) > 0.95  # worst at the hole
    pushed = head.push_outside(centre + 0.05 * radial, margin=0.002)
    assert head.signed_distance(pushed).min() > 0.0015
    assert head.scalp_faces.any() and not head.scalp_faces.all()


def test_save_and_load_round_trip(tmp_path):
    _write_user_head(tmp_path / "u")
    head = load_head(tmp_path / "u")
    save_head(head, tmp_path / "h")
    for name in ("head.obj", "roots.npy", "root_normals.npy", "landmarks.npy",
                 "landmark_ids.npy"):
        assert (tmp_path / "h" / name).is_file()
    again = load_head(tmp_path / "h")
    np.testing.assert_allclose(again.vertices, head.vertices, atol=1e-6)
    np.testing.assert_array_equal(again.faces, head.faces)
    np.testing.assert_array_equal(again.roots, head.roots)
    np.testing.assert_allclose(again.root_normals, head.root_normals, atol=1e-6)
    np.testing.assert_allclose(again.landmarks, head.landmarks)
    np.testing.assert_array_equal(again.landmark_ids, head.landmark_ids)
    probe = head.roots[:50] + 0.004 * head.root_normals[:50]
    np.testing.assert_allclose(again.signed_distance(probe), head.signed_distance(probe),
                               atol=5e-4)


def test_load_head_bad_input(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_head(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="head.obj"):
        load_head(tmp_path / "empty")
    _write_user_head(tmp_path / "u")
    (tmp_path / "u" / "landmark_id_uschair.obj").write_text("v 1\nv 2\n")
    with pytest.raises(FormatError, match="68"):
        load_head(tmp_path / "u")
    (tmp_path / "u" / "landmark_id_uschair.obj").write_text("v 99999\n" * 68)
    with pytest.raises(FormatError, match="not a vertex"):
        load_head(tmp_path / "u")
    (tmp_path / "u" / "head_model.obj").write_text("v 0 0 nan\nf 1 2 3\n")
    with pytest.raises(Struct2HairError):
        load_head(tmp_path / "u")
    (tmp_path / "u" / "head_model.obj").write_text("v 0 0 0\nf 1 2 7\n")
    with pytest.raises(FormatError):
        load_head(tmp_path / "u")
    _write_user_head(tmp_path / "r")
    np.save(tmp_path / "r" / "roots.npy", np.zeros((5, 2)))
    with pytest.raises(FormatError, match="roots"):
        load_head(tmp_path / "r")


def test_farthest_point_order():
    pts = np.array([[0, 0, 0], [0.1, 0, 0], [1, 0, 0], [0.5, 0, 0]], float)
    np.testing.assert_array_equal(farthest_point_order(pts), [0, 2, 3, 1])
    assert farthest_point_order(pts, 2, start=2).tolist() == [2, 0]
    with pytest.raises(InputError):
        farthest_point_order(np.zeros((3, 2)))
