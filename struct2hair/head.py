"""The head the hair grows on: a procedural standard head, user heads, and a fast SDF.

Every hairstyle in Struct2Hair grows from the scalp of one head model, in the **head
frame**: metres, right-handed, +Y up, +Z out of the face, origin at the centre of the
head (between the ears, at eye height).  The thesis uses the USC-HairSalon standard head
(Hu *et al.* 2014; thesis §3.1.1, §4.4) with 10,000 evenly spread scalp roots; that mesh
cannot ship with the project, so :func:`standard_head` builds an equivalent one from an
implicit surface (a smooth union of ellipsoids for cranium, face, jaw, nose and ears
plus a neck), meshes it with marching cubes and places

* the scalp (hair-bearing) faces: above the forehead hairline and the ears, down the back
  of the head to the nape;
* ``n_roots`` blue-noise hair roots on the scalp (farthest-point order, so any prefix of
  the roots is itself evenly spread) with outward unit normals;
* the 68 iBUG facial landmarks (dlib's order) on the face surface, mirror-symmetric.

A user head (for instance the USC-HairSalon head) is loaded from a folder with
:func:`load_head`.

Every :class:`Head` answers signed-distance queries (negative inside) from a voxel grid
precomputed once per head and interpolated trilinearly, so pushing millions of strand
points out of the head costs a few gathers per point.

References
----------
W. Zhang, *Hairstyle Modelling Based on A Single Image*, §3.1.1 (standard head and its
10,000 scalp roots), §4.4 (landmarks on the standard head for pose estimation), §5.3
(strands grown from evenly distributed roots), §5.4.2.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .errors import FormatError, InputError
from .vectors import unitize

__all__ = [
    "Head",
    "IBUG_MIRROR",
    "standard_head",
    "load_head",
    "save_head",
    "farthest_point_order",
]

#: Bump when the standard head's geometry or the cache layout changes.
_STANDARD_HEAD_VERSION = 7
_MAX_ROOTS = 200_000            # roots of a user head
_MAX_STANDARD_ROOTS = 100_000   # the diffusion grows up to 100,000 strands
_MAX_GRID_CELLS = 8_000_000     # ~60 bytes per cell at peak while building the SDF
_MAX_MESH_FACES = 5_000_000
_PUSH_BLOCK = 65_536            # points per block of Head.push_outside

#: ``IBUG_MIRROR[i]`` is the landmark that is the mirror image (x -> -x) of landmark ``i``.
IBUG_MIRROR = np.array(
    list(range(16, -1, -1))                      # jaw 0-16
    + list(range(26, 21, -1)) + list(range(21, 16, -1))  # brows 17-21 <-> 26-22
    + [27, 28, 29, 30] + [35, 34, 33, 32, 31]    # nose bridge, nostrils
    + [45, 44, 43, 42, 47, 46]                   # right eye 36-41 <-> left eye
    + [39, 38, 37, 36, 41, 40]                   # left eye 42-47 <-> right eye
    + [54, 53, 52, 51, 50, 49, 48]               # outer upper lip 48-54
    + [59, 58, 57, 56, 55]                       # outer lower lip 55-59
    + [64, 63, 62, 61, 60]                       # inner upper lip 60-64
    + [67, 66, 65],                              # inner lower lip 65-67
    dtype=np.int64,
)


# ====================================================================== SDF grid
@dataclass(frozen=True)
class _SDFGrid:
    """Signed distances (and their gradients) sampled on a regular grid.

    ``table[i, j, k] = (d, dd/dx, dd/dy, dd/dz)`` at ``origin + cell * (i, j, k)``.
    """

    origin: np.ndarray   # (3,) float64, position of node (0, 0, 0), in metres
    cell: float          # grid spacing, in metres
    table: np.ndarray    # (nx, ny, nz, 4) float32

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.table.shape[:3])

    def query(self, points: np.ndarray, gradient: bool = True):
        """Trilinear distance (N,) and, if asked, gradient (N, 3) at ``points`` (N, 3).

        Outside the grid the value at the nearest grid point plus the distance to it
        is returned (positive, since the grid's border lies outside the surface), with
        the direction away from the grid as gradient.
        """
        p = np.asarray(points, dtype=np.float64)
        shape = np.array(self.shape)
        g = (p - self.origin) / self.cell
        g_clamped = np.clip(g, 0.0, shape - 1.0)
        values = self._interpolate(g_clamped, 4 if gradient else 1)
        dist = values[:, 0]
        grad = values[:, 1:4] if gradient else None
        outside = np.any(g != g_clamped, axis=1)
        if np.any(outside):
            delta = (g[outside] - g_clamped[outside]) * self.cell
            gap = np.linalg.norm(delta, axis=1)
            dist[outside] += gap
            if gradient:
                grad[outside] = delta / np.maximum(gap, 1e-12)[:, None]
        return dist, grad

    def _interpolate(self, g: np.ndarray, channels: int) -> np.ndarray:
        """The first ``channels`` table values, trilinear at the clamped grid
        coordinates ``g`` (N, 3), as float64 (N, channels).

        The compiled kernel (:func:`_trilinear`) gives scipy's
        ``map_coordinates(order=1)`` result in a fifth of its time for the distance and
        the gradient together: both sum the eight corners in float64 and round to the
        table's float32, in another order, so the float64 sums differ by an ulp about
        half the time and the rounded values about once in 10^8-10^9 (none in the
        tests' and the pipeline comparisons' millions).  Rows with a non-finite
        coordinate, a grid too thin for a cell, and a table that is not float32 with
        the four channels keep scipy's own handling.
        """
        table = self.table
        fast = (min(self.shape) >= 2 and table.dtype == np.float32 and table.ndim == 4
                and table.shape[3] >= channels)
        out = np.empty((len(g), channels), table.dtype)
        finite = np.isfinite(g).all(axis=1)
        rows = finite if fast else np.zeros(len(g), bool)
        if fast and rows.all():
            _trilinear(self._table(), np.ascontiguousarray(g), channels, out)
        else:
            if rows.any():
                part = np.empty((int(rows.sum()), channels), np.float32)
                _trilinear(self._table(), np.ascontiguousarray(g[rows]), channels, part)
                out[rows] = part
            rest = ~rows
            for c in range(channels):
                out[rest, c] = ndimage.map_coordinates(
                    np.ascontiguousarray(self.table[..., c]), g[rest].T, order=1,
                    prefilter=False)
        return out.astype(np.float64)

    def _table(self) -> np.ndarray:
        cache = self.__dict__.setdefault("_contiguous", {})
        if "table" not in cache:
            cache["table"] = np.ascontiguousarray(self.table)  # float32 (``fast``)
        return cache["table"]


@numba.njit(cache=True)
def _trilinear(table, g, channels, out):  # pragma: no cover - compiled
    """``out[p, c]``: channel ``c`` of ``table`` (nx, ny, nz, C) trilinear at the
    finite grid coordinates ``g[p]`` within ``[0, n - 1]`` (a coordinate on the last
    node uses the cell below it, with weight 1 on that node)."""
    nx, ny, nz = table.shape[0], table.shape[1], table.shape[2]
    for p in range(g.shape[0]):
        x, y, z = g[p, 0], g[p, 1], g[p, 2]
        i = min(int(np.floor(x)), nx - 2)
        j = min(int(np.floor(y)), ny - 2)
        k = min(int(np.floor(z)), nz - 2)
        fx, fy, fz = x - i, y - j, z - k
        for c in range(channels):
            acc = 0.0
            for dx in range(2):
                wx = fx if dx else 1.0 - fx
                for dy in range(2):
                    wy = fy if dy else 1.0 - fy
                    for dz in range(2):
                        wz = fz if dz else 1.0 - fz
                        acc += wx * wy * wz * table[i + dx, j + dy, k + dz, c]
            out[p, c] = np.float32(acc)


def _mesh_sdf_grid(vertices: np.ndarray, faces: np.ndarray, *, cell: float = 0.0025,
                   margin: float = 0.03, seed: int = 0) -> _SDFGrid:
    """Signed distance grid of a triangle mesh, right even for meshes with small holes.

    Inside/outside comes from a voxel flood fill (:func:`_flood_fill_inside`): the
    voxels the surface passes through (found by dense surface sampling, then dilated so
    that holes in the mesh are closed) separate the grid; whatever the fill from the grid
    border cannot reach is inside.  The magnitude is the distance to a surface sample: the
    sample kept in the nearest surface voxel (Euclidean distance transform with feature
    indices) everywhere, refined within four cells (1 cm) of the surface to the signed distance
    to the tangent plane of the nearest sample (KD-tree), so the zero level set is the
    mesh to a fraction of a millimetre.  The sample normals are oriented with the
    flood-fill mask, so inconsistent face winding does not matter.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    lo = v.min(axis=0) - margin
    box = v.max(axis=0) + margin - lo
    # A big mesh (a whole body) gets coarser cells rather than gigabytes of grid.
    cell = max(cell, float(np.cbrt(np.prod(box) / _MAX_GRID_CELLS)) * 1.01)
    shape = np.ceil(box / cell).astype(np.int64) + 1
    samples, normals = _dense_surface_samples(v, f, spacing=cell / 2.0, seed=seed)

    surface = np.zeros(shape, bool)
    ijk = np.clip(np.rint((samples - lo) / cell).astype(np.int64), 0, shape - 1)
    surface[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    inside = _flood_fill_inside(surface)

    # Orient every sample normal so that it points from inside to outside.
    probe = 1.5 * cell
    plus = _mask_lookup(inside, lo, cell, samples + probe * normals)
    minus = _mask_lookup(inside, lo, cell, samples - probe * normals)
    normals[plus & ~minus] *= -1.0

    # Far field: distance to the sample held by the nearest surface voxel.
    rep = np.zeros(tuple(shape) + (3,), np.float32)
    rep[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = samples
    nearest = ndimage.distance_transform_edt(~surface, return_distances=False,
                                             return_indices=True)
    rep = rep[nearest[0], nearest[1], nearest[2]]
    del nearest
    nodes = np.stack(np.meshgrid(*[lo[i] + cell * np.arange(shape[i], dtype=np.float32)
                                   for i in range(3)], indexing="ij"), axis=-1)
    sdf = np.linalg.norm(nodes - rep, axis=-1)
    del rep
    sdf[inside] *= -1.0

    # Near band: signed distance to the nearest sample's tangent plane.
    near_idx = np.argwhere(ndimage.binary_dilation(surface, iterations=4))
    near = nodes[near_idx[:, 0], near_idx[:, 1], near_idx[:, 2]].astype(np.float64)
    del nodes
    d, j = cKDTree(samples).query(near)
    plane = np.einsum("ij,ij->i", near - samples[j], normals[j])
    sdf[near_idx[:, 0], near_idx[:, 1], near_idx[:, 2]] = np.where(
        d < 1.5 * cell, plane, np.sign(plane) * d)

    grad = np.stack(np.gradient(sdf, cell), axis=-1)
    table = np.concatenate([sdf[..., None], grad], axis=-1).astype(np.float32)
    return _SDFGrid(origin=lo, cell=float(cell), table=table)


def _flood_fill_inside(surface: np.ndarray, max_closing: int = 8) -> np.ndarray:
    """Voxels enclosed by the ``surface`` voxels, closing holes in the surface.

    The surface is dilated by ``k`` voxels before filling from the grid border, and the
    outside is grown back by ``k`` voxels after, which closes holes up to about
    ``2 k`` voxels wide.  ``k`` starts at 1 and grows while the fill leaks inside (the
    enclosed volume stays empty), up to ``max_closing``.
    """
    for k in range(1, max_closing + 1):
        shell = ndimage.binary_dilation(surface, iterations=k)
        labels, _ = ndimage.label(~shell)
        border = np.unique(np.concatenate([
            labels[0].ravel(), labels[-1].ravel(), labels[:, 0].ravel(),
            labels[:, -1].ravel(), labels[:, :, 0].ravel(), labels[:, :, -1].ravel()]))
        outside = np.isin(labels, border[border > 0])
        enclosed = np.count_nonzero(~outside & ~shell)
        if enclosed > 0.02 * surface.size:
            break
    # Give back the layers the dilation took from the outside.
    outside = ndimage.binary_dilation(outside, iterations=k, mask=~surface)
    return ~outside


def _mask_lookup(mask: np.ndarray, lo: np.ndarray, cell: float, points: np.ndarray):
    ijk = np.rint((points - lo) / cell).astype(np.int64)
    inb = np.all((ijk >= 0) & (ijk < np.array(mask.shape)), axis=1)
    out = np.zeros(points.shape[0], bool)
    ijk = ijk[inb]
    out[inb] = mask[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
    return out


def _dense_surface_samples(vertices, faces, *, spacing: float, seed: int,
                           max_samples: int = 2_000_000):
    """Area-weighted random surface points about ``spacing`` apart, with face normals.

    The mesh's vertices are appended after the random points, so thin features are
    never missed.
    """
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    total = 0.5 * double_area.sum()
    if not np.isfinite(total) or total <= 0:
        raise FormatError("head mesh has zero surface area")
    count = int(min(max_samples, max(10_000, total / spacing**2)))
    pts, face = _random_surface_points(tri, double_area, count, seed)
    pts = np.concatenate([pts, vertices])
    vert_face = np.zeros(len(vertices), np.int64)
    vert_face[faces.ravel()] = np.repeat(np.arange(len(faces)), 3)
    face = np.concatenate([face, vert_face])
    n = cross[face] / np.maximum(double_area[face], 1e-300)[:, None]
    return pts, n


def _random_surface_points(tri, double_area, count: int, seed: int):
    """``count`` area-uniform random points on triangles ``tri`` (F, 3, 3), and their faces."""
    rng = np.random.default_rng(seed)
    face = rng.choice(len(tri), size=count, p=double_area / double_area.sum())
    a, b = rng.random((2, count))
    swap = a + b > 1
    a[swap], b[swap] = 1 - a[swap], 1 - b[swap]
    t = tri[face]
    pts = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
    return pts, face


# ====================================================================== Head
@dataclass(eq=False)
class Head:
    """A head mesh with its hair roots, landmarks and signed distance field.

    Parameters
    ----------
    vertices : ndarray, shape (V, 3)
        Mesh vertices in the head frame, in metres.
    faces : ndarray, shape (F, 3)
        Triangles (vertex indices), wound counter-clockwise seen from outside.
    roots : ndarray, shape (N, 3)
        Hair roots on the scalp, in metres (``float32``).
    root_normals : ndarray, shape (N, 3)
        Outward unit surface normals at the roots (``float32``).
    landmarks : ndarray, shape (68, 3)
        The 68 iBUG facial landmarks in dlib's order, in metres.
    scalp_faces : ndarray of bool, shape (F,), optional
        Which faces bear hair.
    name : str
        ``"standard"`` for the procedural head, the folder name for user heads.
    landmark_ids : ndarray of int, shape (68,), optional
        Vertex nearest to each landmark.

    Examples
    --------
    >>> head = standard_head(n_roots=500)
    >>> head.signed_distance([[0, 0, 0], [0, 0, 1]]).round(2).tolist()  # inside, outside
    [-0.08, 0.89]
    """

    vertices: np.ndarray
    faces: np.ndarray
    roots: np.ndarray
    root_normals: np.ndarray
    landmarks: np.ndarray
    scalp_faces: np.ndarray | None = None
    name: str = "head"
    landmark_ids: np.ndarray | None = None
    _grid: _SDFGrid | None = field(default=None, repr=False)
    _spread_order: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self):
        self.vertices = np.ascontiguousarray(self.vertices, np.float64)
        self.faces = np.ascontiguousarray(self.faces, np.int64)
        self.roots = np.ascontiguousarray(self.roots, np.float32)
        self.root_normals = np.ascontiguousarray(self.root_normals, np.float32)
        self.landmarks = np.ascontiguousarray(self.landmarks, np.float64)
        _check_mesh(self.vertices, self.faces)
        if self.roots.ndim != 2 or self.roots.shape[1] != 3 or len(self.roots) == 0:
            raise InputError(f"head roots must have shape (N, 3) with N >= 1, got "
                             f"{self.roots.shape}")
        if self.root_normals.shape != self.roots.shape:
            raise InputError(f"root_normals must match roots {self.roots.shape}, got "
                             f"{self.root_normals.shape}")
        if not (np.isfinite(self.roots).all() and np.isfinite(self.root_normals).all()):
            raise InputError("head roots or root normals contain NaN or infinite values")
        if self.landmarks.shape != (68, 3) or not np.isfinite(self.landmarks).all():
            raise InputError(f"head landmarks must be 68 finite 3D points, got shape "
                             f"{self.landmarks.shape}")
        if self.scalp_faces is not None:
            self.scalp_faces = np.asarray(self.scalp_faces, bool)
            if self.scalp_faces.shape != (len(self.faces),):
                raise InputError("scalp_faces must be one flag per face")
        if self.landmark_ids is not None:
            self.landmark_ids = np.asarray(self.landmark_ids, np.int64)

    # ------------------------------------------------------------------ SDF
    @property
    def sdf_grid(self) -> _SDFGrid:
        if self._grid is None:
            self._grid = _mesh_sdf_grid(self.vertices, self.faces)
        return self._grid

    def signed_distance(self, points) -> np.ndarray:
        """Signed distance from the head surface, negative inside.

        Parameters
        ----------
        points : array_like, shape (N, 3) or (3,)
            Query points in the head frame, in metres.

        Returns
        -------
        ndarray, shape (N,)
            Distance in metres: trilinear interpolation of a grid of 2.5 mm cells
            (coarser for meshes much bigger than a head), accurate to a fraction of a
            millimetre near the surface; beyond the grid, the grid border's value plus
            the distance to the border.
        """
        return self.sdf_grid.query(_points3(points), gradient=False)[0]

    def sdf_gradient(self, points) -> np.ndarray:
        """Gradient of :meth:`signed_distance`, (N, 3) (about unit length, pointing out)."""
        return self.sdf_grid.query(_points3(points))[1]

    def push_outside(self, points, margin: float = 0.002, iterations: int = 6) -> np.ndarray:
        """Move every point closer than ``margin`` (or inside) out to ``margin``.

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Points in metres.
        margin : float
            Distance to keep from the surface, in metres (may be 0).
        iterations : int
            Projection steps along the SDF gradient (one is nearly exact near the
            surface; more handle deep points and curved regions).

        Returns
        -------
        ndarray, shape (N, 3)
            New points (same dtype as the input if it is floating point); points
            already at least ``margin`` outside are unchanged.

        References
        ----------
        Thesis §5.3: grown strands must stay outside the head model.

        Examples
        --------
        >>> head = standard_head(n_roots=500)
        >>> inside = head.roots[:3] - 0.01 * head.root_normals[:3]
        >>> bool((head.signed_distance(head.push_outside(inside)) > 0.0019).all())
        True
        """
        margin = float(margin)
        if not np.isfinite(margin) or margin < 0 or margin > 0.5:
            raise InputError(f"margin must be in [0, 0.5] metres, got {margin}")
        arr = _points3(points)
        dtype = arr.dtype if np.issubdtype(arr.dtype, np.floating) else np.float64
        p = arr.astype(np.float64, copy=True)
        # Every point moves on its own, so blocks of points give the same result as one
        # call; blocks keep the temporaries in cache (a million-point call was
        # memory-bound and allocated gigabytes of them).
        for start in range(0, len(p), _PUSH_BLOCK):
            self._push_block(p[start:start + _PUSH_BLOCK], margin, iterations)
        return p.astype(dtype, copy=False)

    def _push_block(self, p: np.ndarray, margin: float, iterations: int) -> None:
        """:meth:`push_outside` of the float64 points ``p`` (a view), in place."""
        active = np.arange(len(p))
        for _ in range(max(1, int(iterations))):
            d = self.sdf_grid.query(p[active], gradient=False)[0]
            low = d < margin
            if not low.any():
                break
            active = active[low]
            d = d[low]
            g = self.sdf_grid.query(p[active])[1]
            gn = np.linalg.norm(g, axis=1, keepdims=True)
            g = np.where(gn > 1e-9, g / np.maximum(gn, 1e-9), [0.0, 1.0, 0.0])
            p[active] += (margin - d + 1e-5)[:, None] * g

    # ------------------------------------------------------------------ roots
    def spread_root_indices(self, count: int) -> np.ndarray:
        """Indices of ``count`` evenly spread roots (a prefix of a farthest-point order).

        Parameters
        ----------
        count : int
            How many roots, 1 to ``len(roots)``.

        Returns
        -------
        ndarray of int64, shape (count,)

        Examples
        --------
        >>> head = standard_head(n_roots=500)
        >>> head.spread_root_indices(4).tolist()  # the standard head's roots are in order
        [0, 1, 2, 3]
        """
        count = int(count)
        if not 1 <= count <= len(self.roots):
            raise InputError(f"can pick 1 to {len(self.roots)} roots, asked for {count}")
        if self._spread_order is None or len(self._spread_order) < count:
            self._spread_order = farthest_point_order(self.roots, max(count, 0))
        return self._spread_order[:count].copy()


def _points3(points) -> np.ndarray:
    p = np.asarray(points)
    if p.ndim == 1 and p.shape[0] == 3:
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must have shape (N, 3), got {np.shape(points)}")
    if not np.issubdtype(p.dtype, np.number) or not np.isfinite(p).all():
        raise InputError("points must be finite numbers")
    return p


def _check_mesh(vertices, faces):
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 4:
        raise InputError(f"head vertices must have shape (V >= 4, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) < 4:
        raise InputError(f"head faces must have shape (F >= 4, 3), got {faces.shape}")
    if len(faces) > _MAX_MESH_FACES:
        raise InputError(f"head mesh has {len(faces)} faces; at most {_MAX_MESH_FACES}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError("head faces index vertices that do not exist")
    if not np.isfinite(vertices).all():
        raise InputError("head vertices contain NaN or infinite values")
    extent = np.ptp(vertices, axis=0)
    if extent.max() > 10.0 or extent.min() <= 0:
        raise InputError(f"head mesh extent {extent.round(3).tolist()} m is not a head "
                         "in metres")


def farthest_point_order(points, count: int | None = None, start: int = 0) -> np.ndarray:
    """Greedy farthest-point ordering: every prefix is an evenly spread subset.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Points, in metres.
    count : int, optional
        Stop after this many (default all).
    start : int
        Index of the first point.

    Returns
    -------
    ndarray of int64, shape (count,)

    Examples
    --------
    >>> farthest_point_order([[0, 0, 0], [0.1, 0, 0], [1, 0, 0]]).tolist()
    [0, 2, 1]
    """
    p = np.ascontiguousarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points must have shape (N, 3), got {p.shape}")
    n = len(p)
    count = n if count is None else int(min(count, n))
    if count <= 0:
        return np.zeros(0, np.int64)
    if not 0 <= int(start) < n:
        raise InputError(f"start index {start} out of range for {n} points")
    return _fps_kernel(p, count, int(start))


@functools.cache
def _fps_compiled():
    import numba

    # A greedy sequential loop: each pick depends on all previous ones.  Points are
    # bucketed in a uniform grid: a new pick can only lower the distances of points
    # closer to it than the current largest distance, so only the cells within that
    # radius are updated, and the next pick is found from per-cell maxima.
    @numba.njit(cache=True, nogil=True)
    def fps(p, count, start, cell):
        n = p.shape[0]
        lo = np.empty(3)
        dims = np.empty(3, np.int64)
        for a in range(3):
            lo[a] = p[:, a].min()
            dims[a] = int((p[:, a].max() - lo[a]) / cell) + 1
        n_cells = dims[0] * dims[1] * dims[2]
        cid = np.empty(n, np.int64)
        for i in range(n):
            ix = int((p[i, 0] - lo[0]) / cell)
            iy = int((p[i, 1] - lo[1]) / cell)
            iz = int((p[i, 2] - lo[2]) / cell)
            cid[i] = (ix * dims[1] + iy) * dims[2] + iz
        perm = np.argsort(cid, kind="mergesort")
        ps = p[perm]
        where = np.empty(n, np.int64)
        where[perm] = np.arange(n)
        cell_start = np.zeros(n_cells + 1, np.int64)
        for i in range(n):
            cell_start[cid[i] + 1] += 1
        for c in range(n_cells):
            cell_start[c + 1] += cell_start[c]
        best = np.full(n, np.inf)
        cell_max = np.full(n_cells, -1.0)
        for c in range(n_cells):
            if cell_start[c + 1] > cell_start[c]:
                cell_max[c] = np.inf
        order = np.empty(count, np.int64)
        current = where[start]
        for k in range(count):
            order[k] = perm[current]
            cx, cy, cz = ps[current, 0], ps[current, 1], ps[current, 2]
            radius2 = best[current]
            lo_i = np.zeros(3, np.int64)
            hi_i = dims - 1
            if radius2 < np.inf:
                r = np.sqrt(radius2)
                centre = (cx, cy, cz)
                for a in range(3):
                    lo_i[a] = max(0, int((centre[a] - r - lo[a]) / cell))
                    hi_i[a] = min(dims[a] - 1, int((centre[a] + r - lo[a]) / cell))
            for ix in range(lo_i[0], hi_i[0] + 1):
                for iy in range(lo_i[1], hi_i[1] + 1):
                    for iz in range(lo_i[2], hi_i[2] + 1):
                        c = (ix * dims[1] + iy) * dims[2] + iz
                        s, e = cell_start[c], cell_start[c + 1]
                        if s == e:
                            continue
                        m = -1.0
                        for i in range(s, e):
                            dx = ps[i, 0] - cx
                            dy = ps[i, 1] - cy
                            dz = ps[i, 2] - cz
                            d = dx * dx + dy * dy + dz * dz
                            if d < best[i]:
                                best[i] = d
                            if best[i] > m:
                                m = best[i]
                        cell_max[c] = m
            far_cell, far_value = 0, -1.0
            for c in range(n_cells):
                if cell_max[c] > far_value:
                    far_value = cell_max[c]
                    far_cell = c
            s, e = cell_start[far_cell], cell_start[far_cell + 1]
            current, far_value = s, -1.0
            for i in range(s, e):
                if best[i] > far_value:
                    far_value = best[i]
                    current = i
        return order

    return fps


def _fps_kernel(p: np.ndarray, count: int, start: int) -> np.ndarray:
    extent = float(np.ptp(p, axis=0).max()) if len(p) > 1 else 0.0
    cell = max(extent / 24.0, 1e-9)  # at most 24^3 cells
    return _fps_compiled()(p, count, start, cell)


# ====================================================================== procedural head
def _smooth_union(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two distance fields with blend radius ``k``."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def _ellipsoid(p: np.ndarray, centre, radii) -> np.ndarray:
    """Approximate signed distance to an axis-aligned ellipsoid (exact on its surface)."""
    (cx, cy, cz), (rx, ry, rz) = centre, radii
    qx, qy, qz = (p[..., 0] - cx) / rx, (p[..., 1] - cy) / ry, (p[..., 2] - cz) / rz
    k0 = np.sqrt(qx * qx + qy * qy + qz * qz)
    k1 = np.sqrt((qx / rx) ** 2 + (qy / ry) ** 2 + (qz / rz) ** 2)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


# Proportions of an average adult head (metres): 0.155 wide, 0.23 chin to crown,
# 0.20 glabella to back of the skull; eyes at y = 0.
_CRANIUM = ((0.0, 0.018, -0.006), (0.0785, 0.097, 0.099))
_FACE = ((0.0, -0.030, 0.030), (0.061, 0.080, 0.064))
_JAW = ((0.0, -0.086, 0.046), (0.040, 0.030, 0.040))
_NOSE = ((0.0, -0.026, 0.092), (0.0115, 0.024, 0.022))
_EAR_X = 0.075
_EAR = ((_EAR_X, -0.006, -0.012), (0.011, 0.030, 0.018))
_NECK_AXIS = (0.0, -0.020)      # (x, z) of the neck axis
_NECK_RADII = (0.052, 0.056)
_NECK_BOTTOM = -0.23


def _head_implicit(p: np.ndarray) -> np.ndarray:
    """Implicit standard head: negative inside, about metres near the surface."""
    d = _smooth_union(_ellipsoid(p, *_CRANIUM), _ellipsoid(p, *_FACE), 0.03)
    d = _smooth_union(d, _ellipsoid(p, *_JAW), 0.025)
    d = _smooth_union(d, _ellipsoid(p, *_NOSE), 0.012)
    left, right = _EAR
    d = _smooth_union(d, _ellipsoid(p, left, right), 0.006)
    d = _smooth_union(d, _ellipsoid(p, (-left[0], left[1], left[2]), right), 0.006)
    r = np.hypot((p[..., 0] - _NECK_AXIS[0]) / _NECK_RADII[0],
                 (p[..., 2] - _NECK_AXIS[1]) / _NECK_RADII[1])
    neck = (r - 1.0) * min(_NECK_RADII)
    neck = np.maximum(neck, np.maximum(p[..., 1] + 0.0, _NECK_BOTTOM - p[..., 1]))
    return _smooth_union(d, neck, 0.03)


def _ear_distance(p: np.ndarray) -> np.ndarray:
    left, radii = _EAR
    return np.minimum(_ellipsoid(p, left, radii),
                      _ellipsoid(p, (-left[0], left[1], left[2]), radii))


def _hairline_height(azimuth: np.ndarray) -> np.ndarray:
    """Height (y, metres) of the hairline at azimuth ``atan2(x, z)`` around the head.

    A three-term cosine series through the forehead hairline (y = 0.065 m at the front),
    the top of the ears (0.02 m at the sides) and the nape (-0.075 m at the back).
    """
    front, side, back = 0.065, 0.02, -0.075
    a_plus_c = 0.5 * (front + back)
    b = 0.5 * (front - back)
    a = 0.5 * (a_plus_c + side)
    c = a_plus_c - a
    return a + b * np.cos(azimuth) + c * np.cos(2.0 * azimuth)


def _scalp_mask(points: np.ndarray) -> np.ndarray:
    azimuth = np.arctan2(points[:, 0], points[:, 2])
    above = points[:, 1] > _hairline_height(azimuth)
    return above & (_ear_distance(points) > 0.008)


def _landmark_template() -> np.ndarray:
    """(68, 2) frontal (x, y) positions of the iBUG landmarks on an average face, metres.

    Built for the subject's right side (-X) and mirrored, so the set is symmetric.
    """
    pts = np.zeros((68, 2))
    theta = np.linspace(0.0, np.pi, 17)
    pts[0:17, 0] = -0.066 * np.cos(theta)
    pts[0:17, 1] = -0.008 - 0.104 * np.sin(theta) ** 1.3
    brow = np.array([[-0.058, 0.018], [-0.048, 0.027], [-0.036, 0.030], [-0.024, 0.028],
                     [-0.012, 0.024]])
    pts[17:22] = brow
    pts[22:27] = brow[::-1] * [-1, 1]
    pts[27:31] = np.column_stack([np.zeros(4), [0.004, -0.007, -0.018, -0.028]])
    pts[31:36] = [[-0.014, -0.043], [-0.007, -0.045], [0.0, -0.046], [0.007, -0.045],
                  [0.014, -0.043]]
    right_eye = np.array([[-0.046, 0.0], [-0.039, 0.005], [-0.030, 0.0055], [-0.019, 0.001],
                          [-0.028, -0.004], [-0.038, -0.0035]])
    pts[36:42] = right_eye
    pts[42:48] = right_eye[[3, 2, 1, 0, 5, 4]] * [-1, 1]
    # The outer lip (48-59) goes round the mouth as dlib orders it: from the right
    # corner 48 along the upper lip to the left corner 54, back along the lower lip.
    upper = np.array([[-0.025, -0.068], [-0.016, -0.062], [-0.006, -0.059], [0.0, -0.060]])
    lower = np.array([[-0.016, -0.075], [-0.007, -0.079], [0.0, -0.080]])
    pts[48:52] = upper
    pts[52:55] = upper[2::-1] * [-1, 1]
    pts[55:57] = lower[:2] * [-1, 1]
    pts[57] = lower[2]
    pts[58:60] = lower[1::-1]
    pts[60] = [-0.021, -0.068]
    pts[61:64] = [[-0.008, -0.066], [0.0, -0.0665], [0.008, -0.066]]
    pts[64] = [0.021, -0.068]
    pts[65:68] = [[0.008, -0.070], [0.0, -0.0705], [-0.008, -0.070]]
    return pts


def _project_to_face(xy: np.ndarray, *, z_start: float = 0.2, z_end: float = -0.05,
                     steps: int = 600) -> np.ndarray:
    """First crossing of the implicit surface along -Z from ``z_start`` (vectorised)."""
    z = np.linspace(z_start, z_end, steps)
    grid = np.stack(np.broadcast_arrays(xy[:, None, 0], xy[:, None, 1], z[None, :]), axis=-1)
    inside = _head_implicit(grid) < 0
    if not inside.any(axis=1).all():
        raise RuntimeError("landmark template misses the face")  # programming error
    first = inside.argmax(axis=1)
    hi = z[first - 1].copy()  # outside
    lo = z[first].copy()      # inside
    for _ in range(40):
        mid = 0.5 * (hi + lo)
        val = _head_implicit(np.column_stack([xy, mid]))
        outside = val > 0
        hi = np.where(outside, mid, hi)
        lo = np.where(outside, lo, mid)
    return np.column_stack([xy, 0.5 * (hi + lo)])


_MESH_CACHE: dict = {}


_MESH_KEYS = ("vertices", "faces", "scalp_faces", "landmarks", "landmark_ids")


def _standard_mesh():
    """Mesh, scalp mask, landmarks and SDF grid of the standard head (seed-independent):
    from memory, else from the cache file under ``data_dir()``, else built (and saved)."""
    if "mesh" in _MESH_CACHE:
        return _MESH_CACHE["mesh"]
    path = _cache_path("mesh")
    mesh = None
    if path.exists():
        try:
            with np.load(path) as data:
                arrays = [data[key] for key in _MESH_KEYS]
                grid = _SDFGrid(origin=np.asarray(data["grid_origin"], np.float64),
                                cell=float(data["grid_cell"]),
                                table=np.asarray(data["grid_table"]))
            for arr in arrays:
                arr.flags.writeable = False
            mesh = (*arrays, grid)
        except Exception:  # a corrupt or partial cache file: rebuild it
            mesh = None
    if mesh is None:
        _remove_stale_caches(path.parent)
        mesh = _build_standard_mesh()
        grid = mesh[-1]
        arrays = dict(zip(_MESH_KEYS, mesh[:-1], strict=True))
        _save_npz(path, {**arrays, "grid_origin": grid.origin,
                         "grid_cell": np.float64(grid.cell), "grid_table": grid.table})
    _MESH_CACHE["mesh"] = mesh
    return mesh


def _remove_stale_caches(folder: Path) -> None:
    """Delete standard-head cache files of other geometry versions (tens of MB each)."""
    current = f"standard_head_v{_STANDARD_HEAD_VERSION}_"
    for old in folder.glob("standard_head_v*.npz"):
        if not old.name.startswith(current):
            old.unlink(missing_ok=True)


def _save_npz(path: Path, arrays: dict) -> None:
    """Write atomically (a concurrent reader never sees a partial file); best effort."""
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)


def _build_standard_mesh(cell: float = 0.002):
    import trimesh
    from skimage.measure import marching_cubes

    lo = np.array([-0.1, _NECK_BOTTOM - 0.0111, -0.1251])  # no node on the neck cap
    hi = np.array([0.1, 0.13, 0.135])
    n = np.ceil((hi - lo) / cell).astype(int) + 1
    axes = [lo[i] + cell * np.arange(n[i]) for i in range(3)]
    # Centre the grid on x = 0 so that the mesh is mirror-symmetric.
    axes[0] = cell * (np.arange(n[0]) - (n[0] - 1) / 2.0)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    volume = _head_implicit(grid)
    verts, faces, _, _ = marching_cubes(volume, level=0.0, spacing=(cell,) * 3,
                                        gradient_direction="ascent")
    verts += np.array([axes[0][0], axes[1][0], axes[2][0]])
    mesh = trimesh.Trimesh(verts, faces, process=True)
    mesh.remove_unreferenced_vertices()
    trimesh.repair.fix_normals(mesh)
    if not mesh.is_watertight or mesh.volume <= 0:
        raise RuntimeError("procedural head is not a closed outward mesh")  # programming
    vertices = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces, np.int64)
    scalp = _scalp_mask(vertices[faces].mean(axis=1))
    landmarks = _project_to_face(_landmark_template())
    landmark_ids = cKDTree(vertices).query(landmarks)[1]
    grid = _mesh_sdf_grid(vertices, faces)
    for arr in (vertices, faces, scalp, landmarks, landmark_ids):
        arr.flags.writeable = False
    return vertices, faces, scalp, landmarks, landmark_ids, grid


def _standard_roots(vertices, faces, scalp, n_roots: int, seed: int) -> np.ndarray:
    """Blue-noise scalp roots: farthest-point order over dense random scalp points."""
    rng_seed = int(seed)
    pool = max(3 * n_roots, 30_000)
    scalp_faces_idx = np.flatnonzero(scalp)
    tri = vertices[faces[scalp_faces_idx]]
    double_area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    cand, _ = _random_surface_points(tri, double_area, pool, rng_seed)
    cand = cand[_scalp_mask(cand)]
    order = farthest_point_order(cand, n_roots, start=int(np.argmax(cand[:, 1])))
    return cand[order]


def _build_standard_head(n_roots: int, seed: int) -> Head:
    """The standard head with its roots, from the cached mesh; roots cached on disk too."""
    vertices, faces, scalp, landmarks, landmark_ids, grid = _standard_mesh()
    path = _cache_path("roots", n_roots, seed)
    roots = normals = None
    if path.exists():
        try:
            with np.load(path) as data:
                roots, normals = data["roots"], data["root_normals"]
            if roots.shape != (n_roots, 3) or normals.shape != (n_roots, 3):
                roots = normals = None
        except Exception:  # a corrupt or partial cache file: rebuild it
            roots = normals = None
    if roots is None:
        roots = _standard_roots(vertices, faces, scalp, n_roots, seed).astype(np.float32)
        normals = unitize(grid.query(roots)[1]).astype(np.float32)
        _save_npz(path, {"roots": roots, "root_normals": normals})
    head = Head(vertices=vertices, faces=faces, roots=roots, root_normals=normals,
                landmarks=landmarks, scalp_faces=scalp.copy(), name="standard",
                landmark_ids=landmark_ids.copy(), _grid=grid)
    head._spread_order = np.arange(len(roots))
    return head


def _cache_path(kind: str, *key) -> Path:
    from .paths import data_dir

    tag = "_".join(str(k) for k in key)
    digest = hashlib.sha1(repr((_STANDARD_HEAD_VERSION, kind, key)).encode()).hexdigest()[:10]
    name = f"standard_head_v{_STANDARD_HEAD_VERSION}_{kind}{'_' + tag if tag else ''}"
    return data_dir() / f"{name}_{digest}.npz"


@functools.lru_cache(maxsize=4)
def standard_head(n_roots: int = 10000, seed: int = 0) -> Head:
    """The procedural standard head with ``n_roots`` blue-noise scalp roots (cached).

    Parameters
    ----------
    n_roots : int
        Number of hair roots, 1 to 100,000 (the thesis uses 10,000).
    seed : int
        Seed of the root sampling.

    Returns
    -------
    Head
        Head frame (metres, +Y up, +Z out of the face, origin at the centre of the head
        at eye height): about 0.155 m wide, 0.23 m chin to crown, 0.20 m front to back,
        with a neck down to y = -0.23 m.  The roots are in farthest-point order, so
        ``roots[:k]`` is an evenly spread subset; for a given seed, the first ``k``
        roots are the same for every ``n_roots <= 10000``.  Built in a few seconds and
        cached in memory and under :func:`struct2hair.paths.data_dir` (one file for the
        mesh and its SDF grid, one small file per ``(n_roots, seed)``).

    Notes
    -----
    Do not modify the returned object's arrays: it is shared by every caller.

    References
    ----------
    Thesis §3.1.1 (a fixed standard head with about 10,000 evenly spread scalp roots),
    §4.4 (68 landmarks labelled on the standard head).

    Examples
    --------
    >>> head = standard_head(n_roots=1000)
    >>> head.roots.shape, head.landmarks.shape
    ((1000, 3), (68, 3))
    """
    n_roots = int(n_roots)
    if not 1 <= n_roots <= _MAX_STANDARD_ROOTS:
        raise InputError(f"n_roots must be between 1 and {_MAX_STANDARD_ROOTS}, got "
                         f"{n_roots}")
    return _build_standard_head(n_roots, int(seed))


# ====================================================================== user heads
_OBJ_V = re.compile(rb"^v\s+(\S+)\s+(\S+)\s+(\S+)", re.MULTILINE)


def _read_obj_points(path: Path) -> np.ndarray:
    rows = _OBJ_V.findall(path.read_bytes())
    if not rows:
        raise FormatError(f"{path} has no 'v x y z' lines")
    try:
        pts = np.asarray(rows, dtype=np.float64)
    except ValueError:
        raise FormatError(f"{path}: a 'v' line does not hold three numbers") from None
    return pts


def _read_obj_ids(path: Path) -> np.ndarray:
    ids = []
    for lineno, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        if line.startswith("v "):
            parts = line.split()
            try:
                ids.append(int(parts[1]))
            except (IndexError, ValueError):
                raise FormatError(f"{path.name}:{lineno}: expected 'v ID', got "
                                  f"{line!r}") from None
    return np.asarray(ids, np.int64)


def _load_npy(path: Path, shape_tail: tuple, what: str) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise FormatError(f"cannot read {what} from {path}: {exc}") from exc
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        raise FormatError(f"{path}: {what} must have shape (N, {', '.join(map(str, shape_tail))})"
                          f", got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number) or not np.isfinite(arr).all():
        raise FormatError(f"{path}: {what} must be finite numbers")
    return arr


def _head_mesh_path(folder: Path, noun: str = "head folder") -> Path:
    """The mesh of a head folder: ``head.obj``, else ``head_model.obj`` (USC-HairSalon).

    Raises
    ------
    InputError
        If ``folder`` is not a directory (``noun`` names it) or holds neither file.
    """
    if not folder.is_dir():
        raise InputError(f"{noun} {folder} does not exist")
    mesh_path = next((folder / n for n in ("head.obj", "head_model.obj")
                      if (folder / n).is_file()), None)
    if mesh_path is None:
        raise InputError(f"{folder} has no head.obj or head_model.obj")
    return mesh_path


def load_head(directory) -> Head:
    """Load a user head from a folder (for instance the USC-HairSalon head).

    The folder holds

    * the mesh: ``head.obj`` or ``head_model.obj`` (``v``/``f`` lines, read in file order
      without merging or reordering vertices, so vertex ids stay valid; polygons are
      fanned into triangles);
    * the roots: ``roots.npy`` (N, 3) or ``roots10k.obj`` (``v x y z`` lines);
    * optionally the root normals: ``root_normals.npy`` (N, 3); otherwise the mesh
      normal at the nearest surface point, oriented outwards with the head's SDF (whose
      sign comes from a flood fill, so the mesh's winding does not matter);
    * the landmarks: ``landmarks.npy`` (68, 3) positions, or ``landmark_ids.npy`` (68,)
      or ``landmark_id_uschair.obj`` (``v ID`` lines), 0-based vertex indices.

    Coordinates are taken as they are (metres, +Y up, +Z out of the face); the origin
    need not be the head centre (the USC head sits at y = 1.7 m).

    Parameters
    ----------
    directory : str or Path
        The folder.

    Returns
    -------
    Head
        ``name`` is the folder name; ``scalp_faces`` marks the faces within 1.5 root
        spacings of a root.

    Raises
    ------
    InputError
        If the folder or a required file is missing.
    FormatError
        If a file is malformed (bad counts, NaN, indices out of range).

    Examples
    --------
    >>> head = load_head("/path/to/usc_head")  # doctest: +SKIP
    >>> head.vertices.shape, head.roots.shape  # doctest: +SKIP
    ((6918, 3), (10000, 3))
    """
    folder = Path(directory)
    mesh_path = _head_mesh_path(folder)
    from .formats.obj import read_obj_triangles  # the one OBJ mesh reader

    vertices, faces = read_obj_triangles(mesh_path)
    _check_mesh(vertices, faces)

    if (folder / "roots.npy").is_file():
        roots = _load_npy(folder / "roots.npy", (3,), "roots")
    elif (folder / "roots10k.obj").is_file():
        roots = _read_obj_points(folder / "roots10k.obj")
    else:
        raise InputError(f"{folder} has no roots.npy or roots10k.obj")
    if not 1 <= len(roots) <= _MAX_ROOTS:
        raise FormatError(f"a head needs 1 to {_MAX_ROOTS} roots, {folder} has {len(roots)}")

    landmark_ids = None
    if (folder / "landmarks.npy").is_file():
        landmarks = _load_npy(folder / "landmarks.npy", (3,), "landmarks")
        if len(landmarks) != 68:
            raise FormatError(f"landmarks.npy must hold 68 points, got {len(landmarks)}")
    else:
        id_path = next((folder / n for n in ("landmark_ids.npy", "landmark_id_uschair.obj")
                        if (folder / n).is_file()), None)
        if id_path is None:
            raise InputError(f"{folder} has no landmarks.npy, landmark_ids.npy or "
                             "landmark_id_uschair.obj")
        if id_path.suffix == ".npy":
            landmark_ids = np.load(id_path, allow_pickle=False).ravel()
            if not np.issubdtype(landmark_ids.dtype, np.integer):
                raise FormatError(f"{id_path}: landmark ids must be integers")
        else:
            landmark_ids = _read_obj_ids(id_path)
        if landmark_ids.shape != (68,):
            raise FormatError(f"{id_path.name} must hold 68 vertex ids, got {landmark_ids.size}")
        if landmark_ids.min() < 0 or landmark_ids.max() >= len(vertices):
            raise FormatError(f"{id_path.name}: a landmark id is not a vertex of "
                              f"{mesh_path.name} ({len(vertices)} vertices, ids are 0-based)")
        landmarks = vertices[landmark_ids]

    head = Head(vertices=vertices, faces=faces, roots=roots, root_normals=np.zeros_like(roots),
                landmarks=landmarks, name=folder.resolve().name, landmark_ids=landmark_ids)
    if (folder / "root_normals.npy").is_file():
        normals = _load_npy(folder / "root_normals.npy", (3,), "root normals")
        if normals.shape != roots.shape:
            raise FormatError(f"root_normals.npy has {len(normals)} rows for {len(roots)} roots")
        head.root_normals = unitize(normals).astype(np.float32)
    else:
        head.root_normals = _surface_normals_at(head, head.roots).astype(np.float32)
    if head.landmark_ids is None:
        head.landmark_ids = cKDTree(vertices).query(head.landmarks)[1].astype(np.int64)
    head.scalp_faces = _faces_near(vertices, faces, head.roots)
    return head


def _surface_normals_at(head: Head, points: np.ndarray, k: int = 6) -> np.ndarray:
    """Outward mesh normal at the surface nearest to each point.

    The face normals of dense surface samples are oriented outwards with the head's
    SDF (so the mesh's winding does not matter) and the ``k`` samples nearest each point
    are averaged.
    """
    samples, normals = _dense_surface_samples(head.vertices, head.faces, spacing=0.001,
                                              seed=0, max_samples=500_000)
    probe = 0.002
    outward = (head.signed_distance(samples + probe * normals)
               >= head.signed_distance(samples - probe * normals))
    normals = np.where(outward[:, None], normals, -normals)
    dist, idx = cKDTree(samples).query(points, k=k)
    weights = 1.0 / (dist + 1e-4)
    return unitize(np.einsum("nk,nkj->nj", weights, normals[idx]))


def _faces_near(vertices, faces, roots) -> np.ndarray:
    """Faces whose centroid is within 1.5 root spacings (plus a mean edge) of a root."""
    tree = cKDTree(roots)
    spacing = np.median(tree.query(roots, k=2)[0][:, 1]) if len(roots) > 1 else 0.01
    edge = np.linalg.norm(vertices[faces[:, 0]] - vertices[faces[:, 1]], axis=1).mean()
    dist = tree.query(vertices[faces].mean(axis=1))[0]
    return dist < 1.5 * max(spacing, 1e-4) + edge


def save_head(head: Head, directory) -> Path:
    """Write a head as ``head.obj``, ``roots.npy``, ``root_normals.npy``,
    ``landmarks.npy`` and ``landmark_ids.npy`` (readable by :func:`load_head`).

    Parameters
    ----------
    head : Head
    directory : str or Path
        Created if missing.

    Returns
    -------
    Path
        The folder.

    Examples
    --------
    >>> import tempfile
    >>> folder = save_head(standard_head(n_roots=500), tempfile.mkdtemp())
    >>> len(load_head(folder).roots)
    500
    """
    folder = Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "head.obj", "w") as fh:
        fh.write(f"# Struct2Hair head '{head.name}': metres, +Y up, +Z out of the face\n")
        np.savetxt(fh, head.vertices, fmt="v %.7f %.7f %.7f")
        np.savetxt(fh, head.faces + 1, fmt="f %d %d %d")
    np.save(folder / "roots.npy", head.roots.astype(np.float32))
    np.save(folder / "root_normals.npy", head.root_normals.astype(np.float32))
    np.save(folder / "landmarks.npy", head.landmarks.astype(np.float64))
    ids = head.landmark_ids
    if ids is None:
        ids = cKDTree(head.vertices).query(head.landmarks)[1]
    np.save(folder / "landmark_ids.npy", np.asarray(ids, np.int64))
    return folder
