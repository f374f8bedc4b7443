"""Hair volumes: an occupancy grid with a 3D orientation field, and growth inside it.

The *fitted* reconstruction starts from a whole example hairstyle deformed to the
photo.  Its strands are turned into a :class:`HairVolume` (where hair is, and which way
it runs from root to tip, voxel by voxel); the volume is carved and extruded to the
photo's hair region (:func:`carve_to_region`, :func:`extrude_to_region`); its visible
orientation is made to follow the photo's dense 2D orientation map
(:func:`constrain_orientation`, after Chai et al. 2013); and new strands are grown from
the scalp along the field until the occupancy ends or the direction turns sharply
(:func:`grow_strands`, after MonoHair's growth), so that strand lengths come from the
volume.

Conventions (see ``docs/ARCHITECTURE.md``, "Frames and units"): head frame in metres;
voxel ``(i, j, k)`` covers ``origin + voxel_size * [i, i + 1) x [j, j + 1) x [k, k + 1)``
and its centre is ``origin + voxel_size * (i + 0.5, j + 0.5, k + 0.5)``; orientation
vectors are unit root-to-tip directions (zero in empty voxels); image angles ``theta``
are radians in [0, π) from +u toward +v.

References
----------
.. [1] M. Chai, L. Wang, Y. Weng, X. Jin, K. Zhou, "Dynamic hair manipulation in images
   and videos", ACM Trans. Graph. 32(4), 2013.
.. [2] K. Wu et al., "MonoHair: High-fidelity hair modeling from a monocular video",
   CVPR 2024 (strand growth in an occupancy and orientation volume).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numba
import numpy as np
from scipy import ndimage

from .camera import AffineCamera
from .diffusion import _push_point
from .errors import InputError
from .strands import Strands

__all__ = [
    "HairVolume",
    "MAX_VOXELS",
    "carve_to_region",
    "constrain_orientation",
    "extrude_to_region",
    "grow_strands",
    "head_occlusion",
    "project_points",
    "volume_from_strands",
]

#: Most voxels a volume may have (about 1 GB of orientation at float32).
MAX_VOXELS = 80_000_000
#: Farthest a root-to-tip walk may go, in metres, when the caller gives no bound.
_DEFAULT_MAX_LENGTH = 1.2
#: Strands walked per kernel call (bounds the raw walks' memory: ~50 MB at 1.2 m).
_GROW_CHUNK = 8192


# ====================================================================== validation
def _points3(points, name: str = "points") -> np.ndarray:
    """(N, 3) float64 finite points (a single (3,) point is accepted)."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be an (N, 3) array of numbers") from None
    if p.ndim == 1 and p.size == 3:
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise InputError(f"{name} contain NaN or infinite values")
    return p


def _positive(value, name: str, *, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
        raise InputError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and 0 < value <= hi):
        raise InputError(f"{name} must be in (0, {hi}], got {value}")
    return value


def _count(value, name: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name} must be an integer, got {value!r}")
    if not lo <= int(value) <= hi:
        raise InputError(f"{name} must be in [{lo}, {hi}], got {value}")
    return int(value)


def _check_head(head) -> None:
    missing = [n for n in ("roots", "root_normals", "signed_distance", "sdf_gradient",
                           "sdf_grid") if not hasattr(head, n)]
    if missing:
        raise InputError(f"expected a Head, got {type(head).__name__} without "
                         f"{', '.join(missing)}")


def _check_camera(camera) -> AffineCamera:
    if isinstance(camera, AffineCamera):
        return camera
    if hasattr(camera, "P"):
        return AffineCamera(camera.P)
    raise InputError(f"camera must be an AffineCamera, got {type(camera).__name__}")


def _check_mask(mask, name: str = "region_mask") -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 2 or min(m.shape) < 1:
        raise InputError(f"{name} must be a 2-D (H, W) image, got shape {m.shape}")
    if m.dtype != bool:
        if not np.issubdtype(m.dtype, np.number) or not np.isfinite(m).all():
            raise InputError(f"{name} must be boolean or numeric and finite")
        m = m > (0.5 if m.max(initial=0) <= 1 else 127)
    return m


def _check_volume(volume) -> HairVolume:
    if not isinstance(volume, HairVolume):
        raise InputError(f"expected a HairVolume, got {type(volume).__name__}")
    return volume


def _disk(radius_px: float) -> np.ndarray:
    r = int(math.ceil(max(radius_px, 0.0)))
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    return x * x + y * y <= radius_px * radius_px + 1e-9


def _unit_rows(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-12, v / np.where(n > 1e-12, n, 1.0), 0.0)


# ====================================================================== the volume
@dataclass(eq=False)
class HairVolume:
    """Where hair is, and which way it runs, on a regular voxel grid.

    Parameters
    ----------
    origin : array_like, shape (3,)
        Corner of voxel ``(0, 0, 0)`` (its lowest x, y, z), head frame, metres.
    voxel_size : float
        Edge of a voxel, in metres.
    occupancy : ndarray of bool, shape (X, Y, Z)
        Which voxels hold hair.
    orientation : ndarray of float32, shape (X, Y, Z, 3)
        Unit root-to-tip direction of the hair in each voxel; zero where the voxel is
        empty (and in occupied voxels with no known direction).

    Raises
    ------
    InputError
        If the shapes disagree, a value is not finite or the grid is too large.

    Examples
    --------
    >>> occ = np.ones((4, 4, 4), bool)
    >>> ori = np.zeros((4, 4, 4, 3), np.float32); ori[..., 1] = 1
    >>> vol = HairVolume(np.zeros(3), 0.01, occ, ori)
    >>> vol.contains([[0.015, 0.02, 0.035], [0.05, 0, 0]]).tolist()
    [True, False]
    >>> vol.sample_orientation([[0.02, 0.02, 0.02]]).round(3).tolist()
    [[0.0, 1.0, 0.0]]
    """

    origin: np.ndarray
    voxel_size: float
    occupancy: np.ndarray
    orientation: np.ndarray

    def __post_init__(self) -> None:
        self.origin = np.asarray(self.origin, dtype=np.float64).reshape(-1)
        if self.origin.shape != (3,) or not np.isfinite(self.origin).all():
            raise InputError(f"volume origin must be 3 finite numbers, got {self.origin}")
        self.voxel_size = _positive(self.voxel_size, "voxel_size", hi=1.0)
        occ = np.asarray(self.occupancy)
        if occ.ndim != 3 or min(occ.shape) < 1:
            raise InputError(f"occupancy must be an (X, Y, Z) array, got shape {occ.shape}")
        if occ.size > MAX_VOXELS:
            raise InputError(f"the volume has {occ.size:,} voxels, more than {MAX_VOXELS:,}; "
                             f"use a larger voxel_size")
        self.occupancy = np.ascontiguousarray(occ, dtype=bool)
        ori = np.asarray(self.orientation, dtype=np.float32)
        if ori.shape != occ.shape + (3,):
            raise InputError(f"orientation must have shape {occ.shape + (3,)}, got {ori.shape}")
        if not np.isfinite(ori).all():
            raise InputError("orientation contains NaN or infinite values")
        self.orientation = np.ascontiguousarray(ori)

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxels along x, y and z."""
        return tuple(int(n) for n in self.occupancy.shape)

    @property
    def bounds(self) -> np.ndarray:
        """Lowest and highest corner of the grid, (2, 3), metres."""
        return np.stack([self.origin, self.origin + self.voxel_size * np.array(self.shape)])

    @property
    def n_occupied(self) -> int:
        """Number of occupied voxels."""
        return int(np.count_nonzero(self.occupancy))

    def centres(self, index=None) -> np.ndarray:
        """Centres, (N, 3) metres, of the voxels ``index`` (N, 3) (default: occupied)."""
        idx = np.argwhere(self.occupancy) if index is None else np.asarray(index).reshape(-1, 3)
        return self.origin + self.voxel_size * (idx + 0.5)

    def index(self, points) -> np.ndarray:
        """Voxel index ``(i, j, k)`` of each point, (N, 3) int64 (may lie off the grid).

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Head-frame points, metres.
        """
        p = _points3(points)
        return np.floor((p - self.origin) / self.voxel_size).astype(np.int64)

    def inside_grid(self, index) -> np.ndarray:
        """Whether each voxel index (N, 3) lies on the grid, (N,) bool."""
        idx = np.asarray(index).reshape(-1, 3)
        return np.all((idx >= 0) & (idx < np.array(self.shape)), axis=1)

    def contains(self, points) -> np.ndarray:
        """Whether each point (N, 3), metres, lies in an occupied voxel, (N,) bool."""
        idx = self.index(points)
        ok = self.inside_grid(idx)
        out = np.zeros(idx.shape[0], bool)
        i = idx[ok]
        out[ok] = self.occupancy[i[:, 0], i[:, 1], i[:, 2]]
        return out

    def sample_orientation(self, points) -> np.ndarray:
        """Root-to-tip direction at each point, (N, 3): trilinear, renormalised.

        The field is interpolated between voxel centres (empty voxels count as zero);
        the result is scaled back to unit length, and is zero where every nearby voxel
        is empty or the directions cancel.

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Head-frame points, metres.

        Returns
        -------
        ndarray, shape (N, 3), float64
        """
        p = _points3(points)
        coords = ((p - self.origin) / self.voxel_size - 0.5).T
        out = np.column_stack([
            ndimage.map_coordinates(self.orientation[..., c], coords, order=1,
                                    mode="constant", cval=0.0, prefilter=False)
            for c in range(3)]).astype(np.float64)
        norm = np.linalg.norm(out, axis=1, keepdims=True)
        return np.where(norm > 1e-6, out / np.maximum(norm, 1e-6), 0.0)

    def with_(self, **changes) -> HairVolume:
        """A copy with some fields replaced (validated again)."""
        return replace(self, **changes)

    def copy(self) -> HairVolume:
        return HairVolume(self.origin.copy(), self.voxel_size, self.occupancy.copy(),
                          self.orientation.copy())


# ====================================================================== field helpers
def _fill_orientation(occupancy: np.ndarray, orientation: np.ndarray,
                      max_passes: int = 64) -> np.ndarray:
    """Directions for occupied voxels that have none, diffused from their neighbours.

    Normalised convolution: each pass averages the known directions of the 3x3x3
    neighbourhood (a box filter on the vector field and on the "known" mask) and gives
    the mean direction to the unknown occupied voxels it reaches, until none is left.
    Occupied voxels the known field never reaches (a separate blob without strands) get
    the downward direction, hair's default under gravity.
    """
    ori = orientation.astype(np.float32, copy=True)
    ori[~occupancy] = 0
    known = occupancy & (np.abs(ori).sum(axis=-1) > 0)
    todo = occupancy & ~known
    for _ in range(max_passes):
        if not todo.any() or not known.any():
            break
        w = ndimage.uniform_filter(known.astype(np.float32), size=3, mode="constant")
        reach = todo & (w > 0)
        if not reach.any():
            break
        mean = np.stack([ndimage.uniform_filter(ori[..., c], size=3, mode="constant")
                         for c in range(3)], axis=-1)
        ori[reach] = _unit_rows(mean[reach])
        known |= reach & (np.abs(ori).sum(axis=-1) > 0)
        todo &= ~known
    ori[todo] = (0.0, -1.0, 0.0)
    return ori


def _smooth_field(occupancy: np.ndarray, orientation: np.ndarray, target: np.ndarray,
                  weight: np.ndarray, iterations: int) -> np.ndarray:
    """Relax a direction field toward smoothness and soft per-voxel targets.

    Each Jacobi pass sets a voxel to the normalised sum of its occupied 6-neighbours'
    directions plus ``6 * weight`` times its target (the discrete minimiser of
    ``Σ |∇o|² + Σ w |o - t|²`` under the unit-length constraint, Chai et al. 2013).
    """
    ori = orientation.astype(np.float32, copy=True)
    occ = occupancy
    wt = (6.0 * weight).astype(np.float32)[..., None]
    tgt = target.astype(np.float32) * wt
    for _ in range(iterations):
        acc = tgt.copy()
        for axis in range(3):
            for shift in (1, -1):
                acc += np.roll(ori, shift, axis=axis) * _edge_mask(occ, axis, shift)[..., None]
        acc[~occ] = 0
        ori = _unit_rows(acc).astype(np.float32)
    return ori


def _edge_mask(occ: np.ndarray, axis: int, shift: int) -> np.ndarray:
    """Whether the neighbour ``shift`` along ``axis`` exists and is occupied (no wrap)."""
    rolled = np.roll(occ, shift, axis=axis)
    sl = [slice(None)] * 3
    sl[axis] = slice(0, 1) if shift == 1 else slice(-1, None)
    rolled[tuple(sl)] = False
    return rolled


def _grid_for(points: np.ndarray, voxel_size: float, pad: int):
    lo = points.min(axis=0) - pad * voxel_size
    hi = points.max(axis=0) + pad * voxel_size
    shape = np.maximum(np.ceil((hi - lo) / voxel_size).astype(np.int64), 1)
    if int(np.prod(shape)) > MAX_VOXELS:
        raise InputError(f"a {voxel_size * 1000:g} mm grid over these strands would have "
                         f"{int(np.prod(shape)):,} voxels (more than {MAX_VOXELS:,}); use "
                         f"a larger voxel_size")
    return lo, tuple(int(s) for s in shape)


def _head_mask(volume_origin, voxel_size, shape, head) -> np.ndarray:
    """Voxels whose centre lies inside the head by more than half a voxel."""
    idx = np.indices(shape).reshape(3, -1).T
    centres = volume_origin + voxel_size * (idx + 0.5)
    sd = np.asarray(head.signed_distance(centres)).reshape(shape)
    return sd < -0.5 * voxel_size


# ====================================================================== construction
def volume_from_strands(strands: Strands, head, *, voxel_size: float = 0.005,
                        dilate_voxels: int = 1, closing_voxels: int = 2) -> HairVolume:
    """The hair volume of a set of 3D strands.

    Occupancy: the voxels the strands pass through (strands resampled at a third of a
    voxel, so no voxel on a strand is skipped), closed by ``closing_voxels`` (fills the
    gaps between neighbouring strands), dilated by ``dilate_voxels``, and emptied where
    the voxel lies inside the head (:meth:`Head.signed_distance` at its centre below
    minus half a voxel).  Orientation: the mean unit root-to-tip tangent of the strand
    points in each voxel, diffused into occupied voxels no strand passes through.

    Parameters
    ----------
    strands : Strands
        3D strands, head frame, metres, root first.
    head : Head
        The head the hair grows on.
    voxel_size : float
        Voxel edge, metres (5 mm by default), in (0, 0.1].
    dilate_voxels : int
        Voxels added around the closed occupancy, 0 to 10.
    closing_voxels : int
        Iterations of the morphological closing, 0 to 10.

    Returns
    -------
    HairVolume

    Raises
    ------
    InputError
        If the strands are not 3D, are empty, or the grid would be too large.

    Examples
    --------
    >>> from struct2hair.head import standard_head
    >>> head = standard_head(n_roots=1000)
    >>> s = Strands.from_array(head.roots[:50, None] + np.linspace(0, 0.05, 10)[:, None]
    ...                        * head.root_normals[:50, None])
    >>> vol = volume_from_strands(s, head)
    >>> bool(vol.contains(s.points[5::10]).all())
    True
    """
    if not isinstance(strands, Strands):
        raise InputError(f"strands must be Strands, got {type(strands).__name__}")
    if strands.dim != 3 or len(strands) == 0:
        raise InputError(f"need a non-empty set of 3D strands, got {len(strands)} strands of "
                         f"dimension {strands.dim}")
    _check_head(head)
    voxel_size = _positive(voxel_size, "voxel_size", hi=0.1)
    dilate_voxels = _count(dilate_voxels, "dilate_voxels", 0, 10)
    closing_voxels = _count(closing_voxels, "closing_voxels", 0, 10)
    # Resampled points cover every voxel along a strand; the input points add the tips
    # (the resampling stops up to a step short of them).
    dense = strands.resample(step=voxel_size / 3)
    pts = np.concatenate([dense.points, strands.points]).astype(np.float64)
    tan = np.concatenate([dense.tangents(), strands.tangents()]).astype(np.float64)
    origin, shape = _grid_for(pts, voxel_size, dilate_voxels + closing_voxels + 2)
    idx = np.floor((pts - origin) / voxel_size).astype(np.int64)
    flat = np.ravel_multi_index(idx.T, shape)
    n_vox = int(np.prod(shape))
    hit = np.bincount(flat, minlength=n_vox) > 0
    sums = np.stack([np.bincount(flat, weights=tan[:, c], minlength=n_vox) for c in range(3)],
                    axis=-1)
    occ = hit.reshape(shape)
    ori = _unit_rows(sums).reshape(shape + (3,)).astype(np.float32)
    if closing_voxels:
        occ = ndimage.binary_closing(occ, iterations=closing_voxels) | occ
    if dilate_voxels:
        occ = ndimage.binary_dilation(occ, iterations=dilate_voxels)
    occ &= ~_head_mask(origin, voxel_size, shape, head)
    ori = _fill_orientation(occ, ori)
    return HairVolume(origin, voxel_size, occ, ori)


# ====================================================================== image constraints
def head_occlusion(head, camera, points, *, max_distance: float = 0.6) -> np.ndarray:
    """Whether the head hides each point from the camera, (N,) bool.

    Sphere tracing from the point toward the camera (along
    :attr:`AffineCamera.view_direction`) through the head's signed distance field: the
    point is hidden when the ray meets the head within ``max_distance`` metres.  Points
    inside the head count as hidden.

    Parameters
    ----------
    head : Head
        The head (its SDF).
    camera : AffineCamera
        The portrait's camera.
    points : array_like, shape (N, 3)
        Head-frame points, metres.
    max_distance : float
        How far to trace, metres.

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    _check_head(head)
    cam = _check_camera(camera)
    p = _points3(points)
    view = cam.view_direction
    hidden = np.zeros(p.shape[0], bool)
    t = np.zeros(p.shape[0])
    active = np.arange(p.shape[0])
    # Start a little off the surface so that a point resting on the scalp is visible.
    t[:] = 0.003
    for _ in range(64):
        if active.size == 0:
            break
        d = np.asarray(head.signed_distance(p[active] + t[active, None] * view))
        hit = d < 0.0005
        hidden[active[hit]] = True
        t[active] += np.maximum(d, 0.001)
        active = active[~hit & (t[active] < max_distance)]
    inside = np.asarray(head.signed_distance(p)) < 0
    hidden |= inside
    return hidden


def project_points(camera, points) -> np.ndarray:
    """:meth:`AffineCamera.project` for many points, (N, 2) pixels.

    The same product with a contiguous 3x2 matrix: numpy's matmul with the transposed
    2x3 view falls back to a slow loop (about 1 s per million points).
    """
    cam = _check_camera(camera)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return p @ np.ascontiguousarray(cam.P[:, :3].T) + cam.P[:, 3]


def _head_front_depth(head, cam: AffineCamera, uv: np.ndarray) -> np.ndarray:
    """Depth of the head's surface nearest the camera along each pixel's ray (NaN if
    the ray misses the head), by sphere tracing its SDF from in front of it."""
    view = cam.view_direction
    hd = np.asarray(head.vertices) @ view
    start = hd.max() + 0.02
    travel = np.zeros(uv.shape[0])
    out = np.full(uv.shape[0], np.nan)
    active = np.arange(uv.shape[0])
    limit = start - hd.min() + 0.02
    for _ in range(80):
        if active.size == 0:
            break
        pts = cam.unproject(uv[active], start - travel[active])
        d = np.asarray(head.signed_distance(pts))
        hit = d < 0.0005
        out[active[hit]] = start - travel[active[hit]]
        travel[active] += np.maximum(d, 0.0005)
        active = active[~hit & (travel[active] < limit)]
    return out


def _pixels(cam: AffineCamera, points: np.ndarray, shape) -> tuple[np.ndarray, np.ndarray]:
    """Rounded pixel (row, col) of points and whether it lies in the image."""
    uv = project_points(cam, points)
    col = np.rint(uv[:, 0]).astype(np.int64)
    row = np.rint(uv[:, 1]).astype(np.int64)
    inside = (row >= 0) & (row < shape[0]) & (col >= 0) & (col < shape[1])
    return np.stack([np.clip(row, 0, shape[0] - 1), np.clip(col, 0, shape[1] - 1)]), inside


def _default_band(cam: AffineCamera, voxel_size: float) -> float:
    """Half a voxel's footprint plus two pixels: the slack of a voxel-centre test."""
    scale = float(np.linalg.norm(cam.P[0, :3]))  # pixels per metre
    return 0.5 * math.sqrt(3) * voxel_size * scale + 2.0


def carve_to_region(volume: HairVolume, camera, region_mask, *, head=None,
                    band_px: float | None = None) -> HairVolume:
    """Remove the voxels the photo shows to be background.

    A voxel is removed when its centre projects outside the hair region dilated by
    ``band_px`` (or outside the image), unless the head hides it from the camera (hair
    behind the head projects onto the face, which the region does not cover) — that
    test needs ``head``.  The photo says nothing about hidden hair, so it stays.

    Parameters
    ----------
    volume : HairVolume
    camera : AffineCamera
        The portrait's camera (head metres to pixels).
    region_mask : array_like, shape (H, W)
        The portrait's hair region (bool, or alpha in [0, 1], or 0-255).
    head : Head, optional
        When given, voxels the head hides are kept.
    band_px : float, optional
        Slack around the region, pixels; default half a voxel's projected diagonal
        plus two pixels.

    Returns
    -------
    HairVolume
        The carved volume (orientation zeroed where voxels were removed).
    """
    volume = _check_volume(volume)
    cam = _check_camera(camera)
    mask = _check_mask(region_mask)
    band = _default_band(cam, volume.voxel_size) if band_px is None else float(band_px)
    if not (math.isfinite(band) and 0 <= band <= 1000):
        raise InputError(f"band_px must be in [0, 1000], got {band_px}")
    grown = ndimage.binary_dilation(mask, structure=_disk(band)) if band >= 1 else mask
    idx = np.argwhere(volume.occupancy)
    centres = volume.centres(idx)
    (row, col), inside = _pixels(cam, centres, mask.shape)
    outside = ~(inside & grown[row, col])
    if head is not None and outside.any():
        hidden = head_occlusion(head, cam, centres[outside])
        outside[np.flatnonzero(outside)[hidden]] = False
    occ = volume.occupancy.copy()
    drop = idx[outside]
    occ[drop[:, 0], drop[:, 1], drop[:, 2]] = False
    ori = volume.orientation.copy()
    ori[~occ] = 0
    return HairVolume(volume.origin, volume.voxel_size, occ, ori)


def extrude_to_region(volume: HairVolume, camera, region_mask, head, *,
                      thickness_m: float | None = None, max_pad_m: float = 0.15) -> HairVolume:
    """Add volume where the photo shows hair that the volume does not cover.

    Image cells (one voxel's footprint) of the region that no occupied voxel projects
    to are *missing*.  The volume grows into them from its neighbouring voxels, one
    voxel per pass (3D region growing: a voxel joins when it touches the volume,
    projects into a missing cell and lies outside the head), so the new hair takes
    the depth of the hair next to it — side hair below a too-short prior continues
    down at the depth of the side hair.  Missing cells the growth cannot reach (no
    voxel path to them) get a slab copied from the depth range of the nearest covered
    cell, at most ``thickness_m`` thick and moved in front of the head where it would
    lie behind it (hair the photo shows is not hidden).  The new voxels' orientation is
    diffused from the existing field.

    Parameters
    ----------
    volume : HairVolume
    camera : AffineCamera
    region_mask : array_like, shape (H, W)
        The hair region.
    head : Head
        Keeps the new voxels outside the head.
    thickness_m : float, optional
        Cap on a copied slab, metres (default 6 voxels).
    max_pad_m : float
        Most the grid (and the growth) may extend on each side, metres.

    Returns
    -------
    HairVolume
        The grid enlarged as needed; every voxel of ``volume`` is still occupied.
    """
    volume = _check_volume(volume)
    cam = _check_camera(camera)
    mask = _check_mask(region_mask)
    _check_head(head)
    vs = volume.voxel_size
    thickness = 6 * vs if thickness_m is None else _positive(thickness_m, "thickness_m", hi=1.0)
    max_pad = _positive(max_pad_m, "max_pad_m", hi=1.0)
    view = cam.view_direction
    if not mask.any():
        return volume.copy()
    scale = float(np.linalg.norm(cam.P[0, :3]))
    cell = max(1.0, vs * scale)
    rows, cols = np.nonzero(mask)
    cr, cc = (rows / cell).astype(np.int64), (cols / cell).astype(np.int64)
    cshape = (int(cr.max()) + 2, int(cc.max()) + 2)
    region = np.zeros(cshape, bool)
    region[cr, cc] = True

    def depth_range(vol):
        """Front and back depth of the occupied voxels per image cell (-inf / inf)."""
        front = np.full(cshape, -np.inf)
        back = np.full(cshape, np.inf)
        idx = np.argwhere(vol.occupancy)
        if idx.size:
            c = vol.centres(idx)
            uv = project_points(cam, c)
            vr = np.floor(uv[:, 1] / cell).astype(np.int64)
            vc = np.floor(uv[:, 0] / cell).astype(np.int64)
            ok = (vr >= 0) & (vr < cshape[0]) & (vc >= 0) & (vc < cshape[1])
            depth = c[ok] @ view
            np.maximum.at(front, (vr[ok], vc[ok]), depth)
            np.minimum.at(back, (vr[ok], vc[ok]), depth)
        return front, back

    front, back = depth_range(volume)
    missing = region & ~np.isfinite(front)
    if not missing.any():
        return volume.copy()

    # Enlarge the grid to hold the missing cells' rays over the head's and the hair's
    # depth range (within max_pad of the old grid).
    hd = np.asarray(head.vertices) @ view
    occ_depth = front[np.isfinite(front)]
    d_lo = min(hd.min(), occ_depth.min() if occ_depth.size else hd.min()) - vs
    d_hi = max(hd.max(), occ_depth.max() if occ_depth.size else hd.max()) + thickness
    mr, mc = np.nonzero(missing)
    uv = np.column_stack([(mc + 0.5) * cell, (mr + 0.5) * cell])
    ends = np.concatenate([cam.unproject(uv, np.full(len(uv), d_lo)),
                           cam.unproject(uv, np.full(len(uv), d_hi))])
    lo = np.maximum(np.minimum(volume.bounds[0], ends.min(axis=0) - vs),
                    volume.bounds[0] - max_pad)
    hi = np.minimum(np.maximum(volume.bounds[1], ends.max(axis=0) + vs),
                    volume.bounds[1] + max_pad)
    shift = np.ceil((volume.bounds[0] - lo) / vs).astype(np.int64)
    origin = volume.origin - shift * vs
    shape = tuple(int(s) for s in np.ceil((hi - origin) / vs).astype(np.int64))
    if int(np.prod(shape)) > MAX_VOXELS:
        raise InputError("the extruded volume would be too large; use a larger voxel_size")
    occ = np.zeros(shape, bool)
    ori = np.zeros(shape + (3,), np.float32)
    sl = tuple(slice(int(s), int(s) + n) for s, n in zip(shift, volume.shape, strict=True))
    occ[sl] = volume.occupancy
    ori[sl] = volume.orientation

    # Voxels that may join: their centre projects into a missing cell, outside the head
    # and not behind it (the photo shows the hair at that pixel, so it is in front),
    # within the depth range of the existing hair.
    idx = np.indices(shape).reshape(3, -1).T
    centres = origin + vs * (idx + 0.5)
    uvc = project_points(cam, centres)
    vr = np.floor(uvc[:, 1] / cell).astype(np.int64)
    vc = np.floor(uvc[:, 0] / cell).astype(np.int64)
    ok = (vr >= 0) & (vr < cshape[0]) & (vc >= 0) & (vc < cshape[1])
    ok[ok] = missing[vr[ok], vc[ok]]
    surface = np.full(cshape, -np.inf)
    surface[mr, mc] = np.nan_to_num(_head_front_depth(head, cam, uv), nan=-np.inf)
    sel = np.flatnonzero(ok)
    if sel.size:
        depth = centres[sel] @ view
        bad = np.asarray(head.signed_distance(centres[sel])) <= 0.5 * vs
        bad |= depth < surface[vr[sel], vc[sel]]
        if occ_depth.size:
            all_back = back[np.isfinite(back)]
            bad |= (depth > occ_depth.max() + vs) | (depth < all_back.min() - vs)
        ok[sel[bad]] = False
    candidate = ok.reshape(shape) & ~occ
    grown = occ.copy()
    for _ in range(int(math.ceil(max_pad / vs))):
        add = ndimage.binary_dilation(grown, iterations=1, mask=candidate) & ~grown
        if not add.any():
            break
        grown |= add

    # Cells still uncovered: a slab from the nearest covered cell, in front of the head.
    new_vol = HairVolume(origin, vs, grown, np.zeros(shape + (3,), np.float32))
    front2, back2 = depth_range(new_vol)
    covered = np.isfinite(front2)
    left = region & ~covered
    if left.any() and covered.any():
        _, (nr, nc) = ndimage.distance_transform_edt(~covered, return_indices=True)
        lr, lc = np.nonzero(left)
        f = front2[nr[lr, lc], nc[lr, lc]]
        b = np.maximum(back2[nr[lr, lc], nc[lr, lc]], f - thickness)
        luv = np.column_stack([(lc + 0.5) * cell, (lr + 0.5) * cell])
        surface = _head_front_depth(head, cam, luv)
        hit = np.isfinite(surface)
        slab = np.maximum(f - b, 2 * vs)
        b = np.where(hit, np.maximum(b, surface + 0.5 * vs), b)
        f = np.maximum(f, b + slab)
        fmap = np.full(cshape, -np.inf)
        bmap = np.full(cshape, np.inf)
        fmap[lr, lc], bmap[lr, lc] = f, b
        inleft = np.zeros(idx.shape[0], bool)
        inb = (vr >= 0) & (vr < cshape[0]) & (vc >= 0) & (vc < cshape[1])
        inleft[inb] = left[vr[inb], vc[inb]]
        sel = np.flatnonzero(inleft)
        depth = centres[sel] @ view
        within = (depth <= fmap[vr[sel], vc[sel]] + 0.5 * vs) & \
            (depth >= bmap[vr[sel], vc[sel]] - 0.5 * vs)
        sel = sel[within]
        if sel.size:
            sel = sel[np.asarray(head.signed_distance(centres[sel])) > 0.5 * vs]
            grown.reshape(-1)[sel] = True
    if not (grown & ~occ).any():
        return HairVolume(origin, vs, occ, ori)
    return HairVolume(origin, vs, grown, _fill_orientation(grown, ori))


def constrain_orientation(volume: HairVolume, camera, theta, confidence, mask, *,
                          strokes: Strands | None = None, head=None,
                          image_weight: float = 1.0, stroke_weight: float = 10.0,
                          scalp_weight: float = 0.3, visible_depth_m: float | None = None,
                          iterations: int = 8) -> HairVolume:
    """Make the volume's orientation field follow the photo (Chai et al. 2013).

    Constraints, each a target direction with a weight per voxel, then a smoothing
    that trades them against the field's smoothness (:func:`_smooth_field`):

    * **image**: the visible voxels — within ``visible_depth_m`` of the front-most
      occupied voxel of their image cell, projecting inside ``mask``, and not hidden by
      the head — take the 2D orientation ``theta`` lifted to 3D: the direction in the
      image plane that projects along ``(cos θ, sin θ)``, with the depth component of
      the existing field kept, and the sign that agrees with the existing root-to-tip
      field; weight ``image_weight · min(confidence, 1)``;
    * **strokes** (optional, e.g. the HSD's 3D strokes): the stroke tangent in every
      voxel a stroke passes through, weight ``stroke_weight``;
    * **scalp** (when ``head`` is given): voxels within two voxels of the scalp lean
      toward the scalp normal (the SDF gradient), weight ``scalp_weight``, so strands
      leave the head instead of sliding along it.

    Parameters
    ----------
    volume : HairVolume
    camera : AffineCamera
        The portrait's camera.
    theta : array_like, shape (H, W)
        Orientation, radians in [0, π), image frame (NaN where unknown).
    confidence : array_like, shape (H, W)
        Orientation confidence (mean about 1 over the hair, 0 or NaN where unknown).
    mask : array_like, shape (H, W)
        Hair region the orientation is valid in.
    strokes : Strands, optional
        3D strokes, root first, metres.
    head : Head, optional
        Enables the scalp constraint and the head-occlusion test of visibility.
    image_weight, stroke_weight, scalp_weight : float
        Constraint weights (0 disables one), relative to the smoothness term.
    visible_depth_m : float, optional
        Thickness of the visible layer, metres (default three voxels).
    iterations : int
        Smoothing passes (0 to 200).

    Returns
    -------
    HairVolume
        Same occupancy, new orientation.

    References
    ----------
    M. Chai et al., "Dynamic hair manipulation in images and videos", ACM TOG 32(4),
    2013, §4 (3D orientation field from 2D orientation, strokes and scalp normals).
    """
    volume = _check_volume(volume)
    cam = _check_camera(camera)
    m = _check_mask(mask, "mask")
    th = np.asarray(theta, dtype=np.float64)
    # NaN / infinite confidence (unknown orientation) weighs nothing.
    conf = np.asarray(confidence, dtype=np.float64)
    conf = np.where(np.isfinite(conf), conf, 0.0)
    if th.shape != m.shape or conf.shape != m.shape:
        raise InputError(f"theta {th.shape}, confidence {conf.shape} and mask {m.shape} "
                         f"must have the same (H, W) shape")
    weights = {}
    for name, value in (("image_weight", image_weight), ("stroke_weight", stroke_weight),
                        ("scalp_weight", scalp_weight)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) \
                or not (math.isfinite(float(value)) and 0 <= float(value) <= 1000):
            raise InputError(f"{name} must be in [0, 1000], got {value!r}")
        weights[name] = float(value)
    iterations = _count(iterations, "iterations", 0, 200)
    vs = volume.voxel_size
    layer = 3 * vs if visible_depth_m is None else _positive(visible_depth_m, "visible_depth_m",
                                                             hi=1.0)
    if strokes is not None and (not isinstance(strokes, Strands) or strokes.dim != 3):
        raise InputError("strokes must be 3D Strands")
    if head is not None:
        _check_head(head)

    occ = volume.occupancy
    shape = volume.shape
    target = np.zeros(shape + (3,), np.float32)
    weight = np.zeros(shape, np.float32)
    idx = np.argwhere(occ)
    if idx.size == 0:
        return volume.copy()
    centres = volume.centres(idx)
    current = volume.orientation[idx[:, 0], idx[:, 1], idx[:, 2]].astype(np.float64)

    if weights["image_weight"] > 0:
        view = cam.view_direction
        depth = centres @ view
        scale = float(np.linalg.norm(cam.P[0, :3]))
        cell = max(1.0, vs * scale)
        uv = project_points(cam, centres)
        cr = np.floor(uv[:, 1] / cell).astype(np.int64)
        cc = np.floor(uv[:, 0] / cell).astype(np.int64)
        cr -= cr.min()
        cc -= cc.min()
        key = cr * (int(cc.max()) + 1) + cc
        front = np.full(int(key.max()) + 1, -np.inf)
        np.maximum.at(front, key, depth)
        visible = depth >= front[key] - layer
        (row, col), inside = _pixels(cam, centres, m.shape)
        visible &= inside & m[row, col] & np.isfinite(th[row, col])
        if head is not None and visible.any():
            hid = head_occlusion(head, cam, centres[visible])
            visible[np.flatnonzero(visible)[hid]] = False
        v = np.flatnonzero(visible)
        if v.size:
            t = th[row[v], col[v]]
            d2 = np.column_stack([np.cos(t), np.sin(t)])
            in_plane = _unit_rows(d2 @ np.linalg.pinv(cam.P[:, :3]).T)  # ⊥ view
            cur = current[v]
            dz = np.clip(cur @ view, -0.95, 0.95)
            lifted = in_plane * np.sqrt(1 - dz * dz)[:, None] + dz[:, None] * view
            flip = np.sum(lifted * cur, axis=1) < 0
            # Sign from root to tip: agree with the existing field's in-plane part.
            lifted[flip] = -in_plane[flip] * np.sqrt(1 - dz[flip] ** 2)[:, None] \
                + dz[flip, None] * view
            w = weights["image_weight"] * np.clip(conf[row[v], col[v]], 0, 1)
            vi = idx[v]
            target[vi[:, 0], vi[:, 1], vi[:, 2]] = lifted
            weight[vi[:, 0], vi[:, 1], vi[:, 2]] = w

    if head is not None and weights["scalp_weight"] > 0:
        sd = np.asarray(head.signed_distance(centres))
        near = sd < 2 * vs
        if near.any():
            n = _unit_rows(np.asarray(head.sdf_gradient(centres[near])))
            ni = idx[near]
            w0 = weight[ni[:, 0], ni[:, 1], ni[:, 2]]
            t0 = target[ni[:, 0], ni[:, 1], ni[:, 2]]
            ws = weights["scalp_weight"]
            target[ni[:, 0], ni[:, 1], ni[:, 2]] = _unit_rows(t0 * w0[:, None] + n * ws)
            weight[ni[:, 0], ni[:, 1], ni[:, 2]] = w0 + ws

    if strokes is not None and len(strokes) and weights["stroke_weight"] > 0:
        dense = strokes.resample(step=vs / 2)
        sp = dense.points.astype(np.float64)
        st = dense.tangents().astype(np.float64)
        si = volume.index(sp)
        ok = volume.inside_grid(si)
        si, st = si[ok], st[ok]
        ok = occ[si[:, 0], si[:, 1], si[:, 2]]
        si, st = si[ok], st[ok]
        if si.size:
            flat = np.ravel_multi_index(si.T, shape)
            n_vox = int(np.prod(shape))
            sums = np.stack([np.bincount(flat, weights=st[:, c], minlength=n_vox)
                             for c in range(3)], axis=-1)
            hit = np.bincount(flat, minlength=n_vox) > 0
            tgt = _unit_rows(sums[hit])
            hv = np.unravel_index(np.flatnonzero(hit), shape)
            target[hv] = tgt
            weight[hv] = weights["stroke_weight"]

    ori = volume.orientation.copy()
    hard = weight > 0
    # Start from the targets where there are any, so that few passes suffice.
    start = _unit_rows(ori * (1 - np.minimum(weight, 1))[..., None]
                       + target * np.minimum(weight, 1)[..., None]).astype(np.float32)
    ori[hard] = start[hard]
    ori = _smooth_field(occ, ori, target, weight, iterations)
    ori[~occ] = 0
    return HairVolume(volume.origin, vs, occ, ori)


# ====================================================================== growth
@numba.njit(cache=True, nogil=True, inline="always")
def _sample_field(ori, origin, vs, x, y, z, out):
    """Trilinear root-to-tip direction at (x, y, z) into ``out``; returns its norm."""
    gx = (x - origin[0]) / vs - 0.5
    gy = (y - origin[1]) / vs - 0.5
    gz = (z - origin[2]) / vs - 0.5
    nx, ny, nz = ori.shape[0], ori.shape[1], ori.shape[2]
    i0 = int(math.floor(gx))
    j0 = int(math.floor(gy))
    k0 = int(math.floor(gz))
    fx, fy, fz = gx - i0, gy - j0, gz - k0
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    for di in range(2):
        i = i0 + di
        if i < 0 or i >= nx:
            continue
        wx = fx if di else 1.0 - fx
        for dj in range(2):
            j = j0 + dj
            if j < 0 or j >= ny:
                continue
            wy = fy if dj else 1.0 - fy
            for dk in range(2):
                k = k0 + dk
                if k < 0 or k >= nz:
                    continue
                w = wx * wy * (fz if dk else 1.0 - fz)
                out[0] += w * ori[i, j, k, 0]
                out[1] += w * ori[i, j, k, 1]
                out[2] += w * ori[i, j, k, 2]
    norm = math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])
    if norm > 1e-6:
        out[0] /= norm
        out[1] /= norm
        out[2] /= norm
    return norm


@numba.njit(cache=True, nogil=True, inline="always")
def _direction_or_fallback(ori, origin, vs, x, y, z, out, fallback, may_fall_back):
    """One half of the midpoint step: the field direction at (x, y, z) into ``out``.

    Where the field vanishes, ``fallback`` is copied into ``out`` if ``may_fall_back``
    (the strand is still within its grace steps); otherwise the strand stops.

    Returns
    -------
    bool
        False when the strand must stop here.
    """
    if _sample_field(ori, origin, vs, x, y, z, out) <= 1e-6:
        if not may_fall_back:
            return False
        for c in range(3):
            out[c] = fallback[c]
    return True


@numba.njit(cache=True, nogil=True, inline="always")
def _occupied(occ, origin, vs, x, y, z):
    i = int(math.floor((x - origin[0]) / vs))
    j = int(math.floor((y - origin[1]) / vs))
    k = int(math.floor((z - origin[2]) / vs))
    if i < 0 or j < 0 or k < 0 or i >= occ.shape[0] or j >= occ.shape[1] or k >= occ.shape[2]:
        return False
    return occ[i, j, k]


@numba.njit(cache=True, nogil=True, parallel=True)
def _grow_kernel(roots, start_dir, occ, ori, origin, vs, h, max_steps, cos_turn, grace,
                 table, sdf_origin, cell, margin, out, counts):
    """Walk every strand from its root along the field (midpoint rule), in parallel.

    A strand stops before a point that leaves the occupied voxels (after ``grace``
    steps, which lets it cross the scalp's partly empty boundary voxels), when the
    field vanishes, or when the field's heading turns by more than ``acos(cos_turn)``
    in one step.  Every point is pushed out of the head by ``margin``.
    """
    n = roots.shape[0]
    for s in numba.prange(n):
        d = np.empty(3)
        mid = np.empty(3)
        p = np.empty(3)
        prev = np.empty(3)
        heading = np.empty(3)
        for c in range(3):
            p[c] = roots[s, c]
            prev[c] = start_dir[s, c]
            heading[c] = start_dir[s, c]
            out[s, 0, c] = p[c]
        count = 1
        for step in range(max_steps):
            # midpoint (RK2) step along the field
            if not _direction_or_fallback(ori, origin, vs, p[0], p[1], p[2], d, prev,
                                          step < grace):
                break
            for c in range(3):
                mid[c] = p[c] + 0.5 * h * d[c]
            if not _direction_or_fallback(ori, origin, vs, mid[0], mid[1], mid[2], mid, d,
                                          step < grace):
                break
            # The turn is measured between field headings, not against the step actually
            # taken, which the head may have deflected (a strand sliding over the scalp).
            cosang = mid[0] * heading[0] + mid[1] * heading[1] + mid[2] * heading[2]
            if step > 0 and cosang < cos_turn:
                break
            for c in range(3):
                heading[c] = mid[c]
            q0 = p[0] + h * mid[0]
            q1 = p[1] + h * mid[1]
            q2 = p[2] + h * mid[2]
            if step >= grace and not _occupied(occ, origin, vs, q0, q1, q2):
                break
            d[0], d[1], d[2] = q0, q1, q2
            _push_point(d, table, sdf_origin, cell, margin, 6)
            sl = math.sqrt((d[0] - p[0]) ** 2 + (d[1] - p[1]) ** 2 + (d[2] - p[2]) ** 2)
            if sl < 1e-9:
                break
            for c in range(3):
                prev[c] = (d[c] - p[c]) / sl
                p[c] = d[c]
                out[s, count, c] = p[c]
            count += 1
        counts[s] = count


@numba.njit(cache=True, nogil=True, parallel=True)
def _resample_kernel(walks, counts, table, sdf_origin, cell, margin, res):
    """Resample every walk (its first ``counts[i]`` points) at ``res.shape[1]`` points
    equally spaced in arc length, linearly; all but the root pushed ``margin`` off the
    head."""
    n_out = res.shape[1]
    for i in numba.prange(walks.shape[0]):
        n = counts[i]
        cum = np.empty(n)
        cum[0] = 0.0
        for k in range(1, n):
            d = 0.0
            for c in range(3):
                e = float(walks[i, k, c]) - float(walks[i, k - 1, c])
                d += e * e
            cum[k] = cum[k - 1] + math.sqrt(d)
        total = cum[n - 1]
        seg = 0
        p = np.empty(3)
        for t in range(n_out):
            target = total * t / (n_out - 1)
            while seg < n - 2 and cum[seg + 1] < target:
                seg += 1
            span = cum[seg + 1] - cum[seg] if n > 1 else 0.0
            f = (target - cum[seg]) / span if span > 0 else 0.0
            f = min(max(f, 0.0), 1.0)
            for c in range(3):
                a = float(walks[i, seg, c])
                b = float(walks[i, min(seg + 1, n - 1), c])
                p[c] = a + (b - a) * f
            if t > 0:
                _push_point(p, table, sdf_origin, cell, margin, 6)
            for c in range(3):
                res[i, t, c] = p[c]


def _resolve_roots(head, roots):
    """Root positions (N, 3) and outward normals (N, 3) from points or root indices."""
    arr = np.asarray(roots)
    if arr.ndim == 1 and arr.size and np.issubdtype(arr.dtype, np.integer):
        if arr.min() < 0 or arr.max() >= len(head.roots):
            raise InputError(f"root indices must be in [0, {len(head.roots)}), got "
                             f"{int(arr.min())}..{int(arr.max())}")
        return (np.asarray(head.roots, np.float64)[arr],
                _unit_rows(np.asarray(head.root_normals, np.float64)[arr]))
    if arr.ndim == 1 and arr.size == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    p = _points3(arr, "roots")
    return p, _unit_rows(np.asarray(head.sdf_gradient(p), np.float64))


def grow_strands(volume: HairVolume, head, roots, *, n_points: int = 100,
                 step: float | None = None, max_turn_deg: float = 35.0,
                 max_length: float | None = None, margin: float = 0.001,
                 seed: int = 0) -> Strands:
    """Grow strands from scalp roots along the volume's orientation field.

    Each strand starts at its root, heading along the field just off the scalp (the
    root normal where the field is empty), and advances by a midpoint (RK2) step of
    ``h = voxel_size / 2`` along the trilinearly interpolated field.  It stops before a
    point outside the occupied voxels (so it ends within one voxel of the volume's
    boundary: strand lengths come from the volume), where the field vanishes, where
    its heading turns by more than ``max_turn_deg`` in one step, or at ``max_length``.
    Every point is pushed ``margin`` outside the head, so no strand enters it.  The
    walk is a compiled kernel, parallel over strands.

    Parameters
    ----------
    volume : HairVolume
        Occupancy and root-to-tip orientation.
    head : Head
        The head (its SDF keeps strands out).
    roots : array_like
        Either integer indices (N,) into ``head.roots`` or root points (N, 3), metres.
    n_points : int
        Points per output strand (2 to 2000); ignored when ``step`` is given.
    step : float, optional
        Output point spacing, metres (the strands are resampled at it).
    max_turn_deg : float
        Sharpest turn allowed in one step of ``h``, degrees (0, 180].
    max_length : float, optional
        Longest strand, metres (default: 1.2 m).
    margin : float
        Distance kept from the head surface, metres.
    seed : int
        Seed (the walk is deterministic; kept so that every random choice takes one).

    Returns
    -------
    Strands
        One strand per root, in the order given, root first.  A root where the volume
        has no hair gives a stub: the root and one point ``h`` along its normal.

    Raises
    ------
    InputError
        If an argument is malformed.

    References
    ----------
    K. Wu et al., MonoHair, CVPR 2024 (growth stops where occupancy ends or the
    direction turns sharply); M. Chai et al., ACM TOG 32(4), 2013.
    """
    volume = _check_volume(volume)
    _check_head(head)
    n_points = _count(n_points, "n_points", 2, 2000)
    turn = _positive(max_turn_deg, "max_turn_deg", hi=180.0)
    max_len = _DEFAULT_MAX_LENGTH if max_length is None else _positive(max_length,
                                                                         "max_length", hi=10.0)
    margin = float(margin)
    if not (math.isfinite(margin) and 0 <= margin <= 0.05):
        raise InputError(f"margin must be in [0, 0.05] metres, got {margin}")
    _count(seed, "seed", 0, 2**63 - 1)
    if step is not None:
        step = _positive(step, "step", hi=1.0)
    pts, normals = _resolve_roots(head, roots)
    if pts.shape[0] == 0:
        return Strands.empty(3)
    vs = volume.voxel_size
    h = 0.5 * vs
    max_steps = int(math.ceil(max_len / h))
    if pts.shape[0] > 1_000_000:
        raise InputError(f"at most 1,000,000 roots per call, got {pts.shape[0]}")
    # Heading at the root: the field just off the scalp, else the root normal.
    probe = pts + normals * vs
    field = volume.sample_orientation(probe)
    has = np.linalg.norm(field, axis=1) > 0.5
    start = np.where(has[:, None], field, normals)
    start = _unit_rows(start + 0.5 * normals * has[:, None])
    grid = head.sdf_grid
    grace = int(math.ceil(1.5 * vs / h))
    cos_turn = float(math.cos(math.radians(turn)))
    # Walk in chunks, so the raw walks (max_steps points each) never hold much memory.
    parts = []
    for lo in range(0, pts.shape[0], _GROW_CHUNK):
        sl = slice(lo, lo + _GROW_CHUNK)
        parts.append(_walk(volume, head, grid, pts[sl], start[sl], normals[sl], h, max_steps,
                           cos_turn, grace, margin, n_points, step))
    return Strands.concat(parts)


def _walk(volume, head, grid, pts, start, normals, h, max_steps, cos_turn, grace, margin,
          n_points, step) -> Strands:
    """Grow one chunk of strands (see :func:`grow_strands`) and resample them."""
    out = np.zeros((pts.shape[0], max_steps + 1, 3), np.float32)
    counts = np.zeros(pts.shape[0], np.int64)
    _grow_kernel(np.ascontiguousarray(pts), np.ascontiguousarray(start), volume.occupancy,
                 volume.orientation, volume.origin, float(volume.voxel_size), float(h),
                 max_steps, cos_turn, grace, grid.table, np.asarray(grid.origin, np.float64),
                 float(grid.cell), margin, out, counts)
    # Stubs: a root that could not move gets one step along its normal.
    stub = counts < 2
    if stub.any():
        out[stub, 1] = head.push_outside(pts[stub] + h * normals[stub], margin=margin)
        counts[stub] = 2
    if step is not None:
        offsets = np.concatenate([[0], np.cumsum(counts)])
        keep = np.arange(out.shape[1])[None, :] < counts[:, None]
        strands = Strands(out[keep], offsets).resample(step=step)
        # The spline through the points may dip a hair's breadth toward the scalp (the
        # roots stay where they are: on it).
        pts = strands.points.copy()
        body = np.ones(len(pts), bool)
        body[strands.offsets[:-1]] = False
        pts[body] = head.push_outside(pts[body], margin=0.5 * margin)
        return strands.with_points(pts)
    # n_points at equal arc length along each walk: linear between walk points half a
    # voxel apart (the walk turns little per step, so this is as smooth as a spline and
    # several times faster), then kept off the head like the walk.
    res = np.empty((pts.shape[0], n_points, 3), np.float32)
    _resample_kernel(out, counts, grid.table, np.asarray(grid.origin, np.float64),
                     float(grid.cell), 0.5 * margin, res)
    return Strands.from_array(res)
