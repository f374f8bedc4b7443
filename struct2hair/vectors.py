"""Unit vectors and mesh vertex normals: one rule for degenerate input, used everywhere.

Before this module, four private ``_unit`` copies had three rules for a zero vector (a
near-zero result, a zero vector, a caller's fallback) and two ``_vertex_normals`` copies
returned float32 with a +Y fallback or float64 with zeros.  Here a vector whose norm is
at most ``threshold`` (1e-12, as trimesh's ``util.unitize``) is *degenerate* and becomes
``fallback`` (zeros unless the caller names one); every other vector is divided by its
norm.

References
----------
trimesh, ``trimesh.util.unitize`` (the pattern: unit vectors along the last axis, a
threshold below which a vector is invalid).
"""

from __future__ import annotations

import numpy as np

from .errors import InputError

__all__ = ["DEGENERATE_NORM", "row_norms", "unitize", "vertex_normals"]

#: Vectors with a norm at most this are degenerate (no direction): they get the fallback.
DEGENERATE_NORM = 1e-12


def row_norms(vectors) -> np.ndarray:
    """Euclidean norms of vectors of 2 or 3 components along the last axis (float64).

    The same numbers as ``np.linalg.norm(vectors, axis=-1)`` (the squares summed in
    order, then the square root), several times faster on millions of short vectors,
    where the generic reduction over a two- or three-long axis is most of the cost.

    Parameters
    ----------
    vectors : array_like, shape (..., 2) or (..., 3)

    Returns
    -------
    ndarray, shape ``vectors.shape[:-1]``

    Raises
    ------
    InputError
        If the last axis is not 2 or 3 long.

    Examples
    --------
    >>> row_norms([[3.0, 4.0], [0.0, 0.0]]).tolist()
    [5.0, 0.0]
    """
    v = np.asarray(vectors, np.float64)
    if v.ndim == 0 or v.shape[-1] not in (2, 3):
        raise InputError(f"row_norms needs vectors of 2 or 3 components, got shape {v.shape}")
    squares = v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]
    if v.shape[-1] == 3:
        squares += v[..., 2] * v[..., 2]
    return np.sqrt(squares)


def unitize(vectors, *, fallback=None, threshold: float = DEGENERATE_NORM) -> np.ndarray:
    """Unit vectors along the last axis; degenerate vectors become ``fallback``.

    Parameters
    ----------
    vectors : array_like, shape (..., D)
        Vectors (any float or integer dtype; computed in float64 unless float32 is given).
    fallback : array_like, optional
        What a degenerate vector (norm <= ``threshold``) becomes: broadcast against
        ``vectors`` (one vector, or one per input vector). Default zeros.
    threshold : float
        Norm at or below which a vector is degenerate (default 1e-12).

    Returns
    -------
    ndarray, shape of ``vectors``
        Float (float32 for float32 input, else float64).

    Raises
    ------
    InputError
        If ``vectors`` has no last axis, or ``fallback`` does not broadcast to it.

    Examples
    --------
    >>> unitize([[3.0, 4.0], [0.0, 0.0]]).tolist()
    [[0.6, 0.8], [0.0, 0.0]]
    >>> unitize([0.0, 0.0, 0.0], fallback=[0.0, 1.0, 0.0]).tolist()
    [0.0, 1.0, 0.0]
    """
    v = np.asarray(vectors)
    if v.ndim == 0:
        raise InputError("unitize needs vectors (an array with a last axis), got a scalar")
    if v.dtype != np.float32:
        v = v.astype(np.float64, copy=False)
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = norm > threshold
    out = v / np.where(ok, norm, 1.0)
    if fallback is None:
        return np.where(ok, out, 0.0).astype(v.dtype, copy=False)
    try:
        fb = np.broadcast_to(np.asarray(fallback, v.dtype), v.shape)
    except ValueError:
        raise InputError(f"fallback of shape {np.shape(fallback)} does not broadcast to "
                         f"vectors of shape {v.shape}") from None
    return np.where(ok, out, fb)


def vertex_normals(vertices, faces, *, fallback=None) -> np.ndarray:
    """Area-weighted unit vertex normals of a triangle mesh (float64).

    Parameters
    ----------
    vertices : array_like, shape (V, 3)
    faces : array_like of int, shape (F, 3)
        Counter-clockwise triangles (seen from outside) index ``vertices``.
    fallback : array_like, optional
        Normal of a vertex no face (of non-zero area) touches, see :func:`unitize`;
        default zeros.

    Returns
    -------
    ndarray of float64, shape (V, 3)

    Raises
    ------
    InputError
        If the shapes are wrong or a face indexes a missing vertex.

    Examples
    --------
    >>> vertex_normals([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]).tolist()
    [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"vertices must have shape (V, 3), got {v.shape}")
    if f.size == 0:
        f = f.reshape(0, 3)
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"faces must be integer triangles of shape (F, 3), got {f.shape} "
                         f"{f.dtype}")
    f = f.astype(np.int64, copy=False)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise InputError(f"faces index vertices outside 0..{len(v) - 1}")
    tri = v[f]
    face_normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals = np.zeros_like(v)
    for corner in range(3):
        np.add.at(normals, f[:, corner], face_normal)
    return unitize(normals, fallback=fallback)
