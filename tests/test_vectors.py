"""unitize and vertex_normals: the one rule for degenerate vectors, and its edge cases."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair.errors import InputError
from struct2hair.vectors import DEGENERATE_NORM, unitize, vertex_normals


def test_unitize_normalises_along_the_last_axis():
    v = np.random.default_rng(0).normal(size=(4, 5, 3))
    u = unitize(v)
    assert u.shape == v.shape and u.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(u, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(u * np.linalg.norm(v, axis=-1, keepdims=True), v, atol=1e-12)
    np.testing.assert_allclose(unitize([3, 4]), [0.6, 0.8])        # integers, one vector


def test_degenerate_vectors_get_zeros_or_the_fallback():
    v = np.array([[0.0, 0.0, 0.0], [1e-13, 0.0, 0.0], [0.0, 2.0, 0.0]])
    np.testing.assert_array_equal(unitize(v), [[0, 0, 0], [0, 0, 0], [0, 1, 0]])
    up = unitize(v, fallback=[0.0, 0.0, 1.0])
    np.testing.assert_array_equal(up, [[0, 0, 1], [0, 0, 1], [0, 1, 0]])
    per_row = unitize(v, fallback=np.eye(3))                       # one fallback per vector
    np.testing.assert_array_equal(per_row, [[1, 0, 0], [0, 1, 0], [0, 1, 0]])
    # Just above the threshold a vector is still a direction.
    np.testing.assert_allclose(unitize([2 * DEGENERATE_NORM, 0.0]), [1.0, 0.0])
    assert not np.isnan(unitize(np.zeros((2, 3)))).any()


def test_unitize_keeps_float32_and_rejects_bad_input():
    u = unitize(np.array([[0.0, 3.0, 4.0]], np.float32), fallback=[1, 0, 0])
    assert u.dtype == np.float32
    np.testing.assert_allclose(u, [[0.0, 0.6, 0.8]], rtol=1e-6)
    with pytest.raises(InputError, match="scalar"):
        unitize(3.0)
    with pytest.raises(InputError, match="broadcast"):
        unitize(np.ones((4, 3)), fallback=[1.0, 0.0])


def test_vertex_normals_of_a_cube_point_outwards():
    import trimesh

    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    normals = vertex_normals(box.vertices, box.faces)
    assert normals.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    # Every corner's normal points away from the centre, into its own octant.
    assert np.all(np.sign(normals) == np.sign(box.vertices))


def test_vertex_normals_of_unused_or_degenerate_vertices_get_the_fallback():
    vertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5], [9, 9, 9]]
    faces = [[0, 1, 2], [4, 4, 4]]                          # vertex 3 unused, face 1 flat
    normals = vertex_normals(vertices, faces)
    np.testing.assert_array_equal(normals[:3], [[0, 0, 1]] * 3)
    np.testing.assert_array_equal(normals[3:], np.zeros((2, 3)))
    up = vertex_normals(vertices, faces, fallback=(0.0, 1.0, 0.0))
    np.testing.assert_array_equal(up[3:], [[0, 1, 0], [0, 1, 0]])
    assert vertex_normals(vertices, np.zeros((0, 3), int)).shape == (5, 3)


@pytest.mark.parametrize("vertices, faces, match", [
    (np.zeros((3, 2)), [[0, 1, 2]], "vertices"),
    (np.zeros((3, 3)), [[0, 1]], "faces"),
    (np.zeros((3, 3)), [[0.0, 1.0, 2.0]], "faces"),
    (np.zeros((3, 3)), [[0, 1, 3]], "outside"),
    (np.zeros((3, 3)), [[-1, 1, 2]], "outside"),
])
def test_vertex_normals_reject_bad_meshes(vertices, faces, match):
    with pytest.raises(InputError, match=match):
        vertex_normals(vertices, faces)


def test_row_norms_are_numpys_norms_exactly():
    """The ranking's segment lengths moved from ``np.linalg.norm(..., axis=1)`` to
    ``row_norms``: the same numbers bit for bit (the ranking's scores must not move),
    for 2 and 3 components over many magnitudes."""
    from struct2hair.vectors import row_norms

    rng = np.random.default_rng(7)
    for shape in ((20_000, 2), (20_000, 3), (40, 9, 3)):
        for scale in (1e-4, 1.0, 1e4):
            v = rng.normal(size=shape) * scale
            assert np.array_equal(row_norms(v), np.linalg.norm(v, axis=-1))
    assert row_norms([3.0, 4.0]) == 5.0
    with pytest.raises(InputError, match="2 or 3 components"):
        row_norms(np.ones((4, 4)))
