"""Bas-relief hair models from the filtered portrait (thesis §6.3).

Following Meili et al. (2010) and Wang et al. (2012) as the thesis does:

1. the *filtered image* ``I_f``: the response of an orientation filter of chapter 4
   (Gabor, steerable, Gaussian derivative or Sobel), which traces the strands;
2. unsharp masking ``I_d = I_f + a (I_f − G_s * I_f)`` enhances the strand details;
3. the gradient ``∇I_d`` is compressed non-linearly by ``G`` (gradient-domain
   attenuation ``G(∇I) = ∇I (α / |∇I|)^(1−β)`` of Fattal et al. 2002, or a log
   compression), which keeps fine strands and flattens the large steps;
4. its divergence ``g = ∇·G(∇I_d)`` (eq. 6.3) is the right-hand side of the Poisson
   equation ``∇²h = g`` (eq. 6.2), solved on the hair mask with ``h = 0`` on its
   border (sparse 5-point Laplacian, SciPy ``spsolve``);
5. ``h`` is scaled to the relief depth, optionally on a rounded base (a dome from
   the distance to the mask's border), and turned into a closed, printable solid
   (:func:`relief_mesh`: height-field top, flat back, side walls).

Units: the height field is in relief units (``depth`` = its maximum); the mesh is in
millimetres with ``pixel_size`` millimetres per pixel.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from .errors import ImageError, InputError, NoHairError
from .masks import as_mask
from .orientation import METHODS, orientation_map, to_gray

__all__ = [
    "COMPRESSIONS",
    "filtered_image",
    "unsharp_mask",
    "compress_gradient",
    "divergence",
    "poisson_laplacian",
    "solve_poisson",
    "bas_relief",
    "relief_mesh",
    "shade_relief",
]

COMPRESSIONS = ("attenuation", "log", "none")
_MAX_SIDE = 4096


def _check_mask(mask, shape) -> np.ndarray:
    m = np.asarray(mask)
    if m.shape != tuple(shape):
        raise ImageError(
            f"the hair mask is {m.shape[1] if m.ndim == 2 else m.shape}x{m.shape[0]} pixels but "
            f"the image is {shape[1]}x{shape[0]}"
        )
    m = as_mask(m)
    if m.sum() < 9:
        raise NoHairError("the hair mask has fewer than 9 pixels: nothing to carve")
    return m


# ----------------------------------------------------------------------------- image steps


def filtered_image(image, mask, filter: str = "gabor", **orientation_kwargs) -> np.ndarray:
    """The chapter-4 filter's response inside the hair, normalised to [0, 1].

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        The portrait.
    mask : ndarray, shape (H, W), bool
        Hair region.
    filter : {"gabor", "steerable", "dog", "sobel"}
        Orientation filter whose maximum response is the filtered image.
    **orientation_kwargs
        Passed to :func:`~struct2hair.orientation.orientation_map`.

    Returns
    -------
    ndarray, shape (H, W), float32
        Response divided by its 99th percentile in the mask and clipped to [0, 1]; 0
        outside the mask.

    References
    ----------
    Thesis §6.3 ("pre-processed hair images") and Fig. 4.7, 6.4–6.5.
    """
    if filter not in METHODS:
        raise InputError(f"unknown filter {filter!r}; choose one of {METHODS}")
    gray = to_gray(image)
    m = _check_mask(mask, gray.shape)
    orientation_kwargs.setdefault("refine_passes", 0)
    field = orientation_map(gray, m, method=filter, **orientation_kwargs)
    response = field.response
    top = float(np.percentile(response[m], 99)) if m.any() else 0.0
    if top <= 0:
        return np.zeros(gray.shape, np.float32)
    return np.where(m, np.clip(response / top, 0.0, 1.0), 0.0).astype(np.float32)


def unsharp_mask(image, sigma: float = 2.0, amount: float = 1.0) -> np.ndarray:
    """Unsharp masking ``I + amount (I − G_sigma * I)`` (thesis §6.3).

    Parameters
    ----------
    image : ndarray, shape (H, W)
    sigma : float
        Blur of the mask, in pixels.
    amount : float
        Gain of the detail layer (0 = no change).

    Returns
    -------
    ndarray, shape (H, W), float32

    Examples
    --------
    >>> x = np.zeros((9, 9), np.float32); x[4, 4] = 1
    >>> bool(unsharp_mask(x)[4, 4] > 1)
    True
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2:
        raise InputError(f"unsharp_mask needs an (H, W) image, got shape {img.shape}")
    if not (0.3 <= sigma <= 50) or not (0 <= amount <= 10):
        raise InputError(f"unsharp sigma must be in [0.3, 50] and amount in [0, 10], "
                         f"got {sigma}, {amount}")
    blurred = cv2.GaussianBlur(img, (0, 0), float(sigma), borderType=cv2.BORDER_REFLECT_101)
    return img + float(amount) * (img - blurred)


def _forward_gradient(img: np.ndarray, mask: np.ndarray):
    """Forward differences; zero across the mask's border (no cliff at the silhouette)."""
    gx = np.zeros_like(img)
    gy = np.zeros_like(img)
    gx[:, :-1] = img[:, 1:] - img[:, :-1]
    gy[:-1, :] = img[1:, :] - img[:-1, :]
    gx[:, :-1] *= mask[:, 1:] & mask[:, :-1]
    gy[:-1, :] *= mask[1:, :] & mask[:-1, :]
    gx[:, -1] = 0
    gy[-1, :] = 0
    return gx, gy


def compress_gradient(gx, gy, method: str = "attenuation", *, alpha_ratio: float = 0.1,
                      beta: float = 0.85, mask=None):
    """Non-linear gradient compression G of eq. 6.3.

    ``attenuation``: ``G(∇I) = ∇I (α / |∇I|)^(1−β)`` (Fattal et al. 2002) with
    ``α = alpha_ratio · mean |∇I|`` over the mask: gradients above α shrink, those
    below grow, so strands of any contrast end up at a similar relief height.
    ``log``: ``G(∇I) = ∇I / |∇I| · log(1 + |∇I| / α) α``.  ``none``: identity.

    Parameters
    ----------
    gx, gy : ndarray, shape (H, W)
        Gradient components.
    method : {"attenuation", "log", "none"}
    alpha_ratio : float
        α relative to the mean gradient magnitude.
    beta : float
        Attenuation exponent β in (0, 1].
    mask : ndarray, optional
        Pixels over which the mean magnitude is taken.

    Returns
    -------
    gx, gy : ndarray, float32

    References
    ----------
    Thesis eq. 6.3; Fattal, Lischinski and Werman (2002).
    """
    if method not in COMPRESSIONS:
        raise InputError(f"unknown gradient compression {method!r}; choose one of {COMPRESSIONS}")
    gx = np.asarray(gx, np.float64)
    gy = np.asarray(gy, np.float64)
    if method == "none":
        return gx.astype(np.float32), gy.astype(np.float32)
    if not (0 < beta <= 1) or not (0 < alpha_ratio <= 10):
        raise InputError(f"beta must be in (0, 1] and alpha_ratio in (0, 10], got {beta}, "
                         f"{alpha_ratio}")
    mag = np.hypot(gx, gy)
    sel = mag > 0 if mask is None else (np.asarray(mask, bool) & (mag > 0))
    if not sel.any():
        return gx.astype(np.float32), gy.astype(np.float32)
    alpha = alpha_ratio * float(mag[sel].mean())
    with np.errstate(divide="ignore", invalid="ignore"):
        if method == "attenuation":
            factor = np.where(mag > 0, (alpha / mag) ** (1.0 - beta), 0.0)
        else:
            factor = np.where(mag > 0, alpha * np.log1p(mag / alpha) / mag, 0.0)
    return (gx * factor).astype(np.float32), (gy * factor).astype(np.float32)


def divergence(gx, gy) -> np.ndarray:
    """Backward-difference divergence ``g = ∂gx/∂u + ∂gy/∂v`` (eq. 6.3).

    Paired with the forward-difference gradient it gives the 5-point Laplacian:
    ``divergence(*forward_gradient(h)) == ∇²h``.

    Returns
    -------
    ndarray, shape (H, W), float64
    """
    gx = np.asarray(gx, np.float64)
    gy = np.asarray(gy, np.float64)
    div = gx.copy()
    div[:, 1:] -= gx[:, :-1]
    div += gy
    div[1:, :] -= gy[:-1, :]
    return div


# ----------------------------------------------------------------------------- Poisson


def poisson_laplacian(mask) -> tuple[scipy.sparse.csr_matrix, np.ndarray]:
    """The 5-point Laplacian on the mask pixels with h = 0 outside (Dirichlet).

    Parameters
    ----------
    mask : ndarray, shape (H, W), bool

    Returns
    -------
    A : scipy.sparse.csr_matrix, shape (n, n)
        ``(A h)[i] = Σ_neighbours h_j − 4 h_i`` for the n mask pixels.
    index : ndarray, shape (H, W), int64
        Row of each mask pixel in A, −1 outside.
    """
    m = np.asarray(mask, bool)
    h, w = m.shape
    index = np.full(m.shape, -1, np.int64)
    n = int(m.sum())
    index[m] = np.arange(n)
    rows = [np.arange(n)]
    cols = [np.arange(n)]
    vals = [np.full(n, -4.0)]
    rr, cc = np.nonzero(m)
    for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        r2, c2 = rr + dr, cc + dc
        inside = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
        nb = np.full(n, -1, np.int64)
        nb[inside] = index[r2[inside], c2[inside]]
        ok = nb >= 0
        rows.append(np.arange(n)[ok])
        cols.append(nb[ok])
        vals.append(np.ones(int(ok.sum())))
    a = scipy.sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                        np.concatenate(cols))), shape=(n, n))
    return a, index


def solve_poisson(g, mask) -> np.ndarray:
    """Solve ``∇²h = g`` (eq. 6.2) on the mask with ``h = 0`` on and outside its border.

    Parameters
    ----------
    g : ndarray, shape (H, W)
        Right-hand side (the divergence of eq. 6.3).
    mask : ndarray, shape (H, W), bool
        Where h is unknown.

    Returns
    -------
    h : ndarray, shape (H, W), float64
        0 outside the mask.

    References
    ----------
    Thesis eq. 6.2.

    Examples
    --------
    >>> mask = np.zeros((5, 5), bool); mask[2, 2] = True
    >>> float(solve_poisson(np.full((5, 5), -4.0), mask)[2, 2])
    1.0
    """
    rhs = np.asarray(g, np.float64)
    m = np.asarray(mask, bool)
    if rhs.shape != m.shape:
        raise InputError(f"g of shape {rhs.shape} and mask of shape {m.shape} differ")
    if not np.all(np.isfinite(rhs[m])):
        raise InputError("the Poisson right-hand side contains NaN or infinite values")
    out = np.zeros(m.shape, np.float64)
    if not m.any():
        return out
    a, index = poisson_laplacian(m)
    # −A is symmetric positive definite; SuperLU on it is exact and fast for a
    # few hundred thousand pixels.
    sol = scipy.sparse.linalg.spsolve((-a).tocsc(), -rhs[m])
    out[m] = sol
    return out


# ----------------------------------------------------------------------------- relief


def bas_relief(image, mask, filter: str = "gabor", *, depth: float = 1.0,
               dome: float = 0.5, unsharp_sigma: float = 2.0, unsharp_amount: float = 1.0,
               compression: str = "attenuation", alpha_ratio: float = 0.1, beta: float = 0.85,
               max_side: int = 640, **orientation_kwargs) -> np.ndarray:
    """A bas-relief height field of the hair (thesis §6.3, eq. 6.2–6.3).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3) or (H, W)
        The portrait.
    mask : ndarray, shape (H, W)
        Hair region (bool, or alpha > 0.5).
    filter : {"gabor", "steerable", "dog", "sobel"}
        Pre-processing filter of chapter 4.
    depth : float
        Height of the highest point, in relief units (the mesh's millimetres).
    dome : float
        Share of ``depth`` given to a rounded base (square root of the distance to
        the mask's border) under the strand detail; 0 = detail only.
    unsharp_sigma, unsharp_amount : float
        Unsharp masking of the filtered image.
    compression : {"attenuation", "log", "none"}
        Gradient compression G (see :func:`compress_gradient`).
    alpha_ratio, beta : float
        Parameters of G.
    max_side : int
        The relief is computed at most at this many pixels on the long side (the
        result is resized back to the input size).
    **orientation_kwargs
        Filter parameters (``wavelength``, ``n_orientations``, ``sigma``).

    Returns
    -------
    height : ndarray, shape (H, W), float32
        In [0, depth] inside the mask, 0 outside.

    Raises
    ------
    ImageError
        Bad image or a mask of another size.
    NoHairError
        Empty mask.

    References
    ----------
    Thesis §6.3, eq. 6.2–6.3; Meili et al. (2010); Wang et al. (2012).

    Examples
    --------
    >>> img = np.tile(np.sin(np.arange(64) * 2 * np.pi / 8), (64, 1))
    >>> mask = np.zeros((64, 64), bool); mask[8:56, 8:56] = True
    >>> h = bas_relief(img, mask, depth=2.0)
    >>> round(float(h.max()), 3), float(h[0, 0])
    (2.0, 0.0)
    """
    arr = np.asarray(image)
    if arr.ndim not in (2, 3):
        raise ImageError(f"the portrait must be (H, W) or (H, W, 3), got shape {arr.shape}")
    full_shape = arr.shape[:2]
    m = _check_mask(mask, full_shape)
    if not (0 < depth <= 1e4) or not (0 <= dome <= 1):
        raise InputError(f"depth must be in (0, 1e4] and dome in [0, 1], got {depth}, {dome}")
    if not isinstance(max_side, (int, np.integer)) or not 16 <= max_side <= _MAX_SIDE:
        raise InputError(f"max_side must be an integer in [16, {_MAX_SIDE}], got {max_side!r}")
    scale = min(1.0, max_side / max(full_shape))
    if scale < 1.0:
        size = (max(1, int(round(full_shape[1] * scale))),
                max(1, int(round(full_shape[0] * scale))))
        arr = cv2.resize(np.ascontiguousarray(arr), size, interpolation=cv2.INTER_AREA)
        m = cv2.resize(m.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
        m = _check_mask(m, m.shape)
    detail = filtered_image(arr, m, filter, **orientation_kwargs)
    enhanced = unsharp_mask(detail, unsharp_sigma, unsharp_amount)
    gx, gy = _forward_gradient(enhanced, m)
    gx, gy = compress_gradient(gx, gy, compression, alpha_ratio=alpha_ratio, beta=beta, mask=m)
    h = solve_poisson(divergence(gx, gy), m)
    height = _normalise(h, m)
    if dome > 0:
        dist = cv2.distanceTransform(np.pad(m, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
        base = np.sqrt(dist / max(float(dist.max()), 1e-9))
        height = (1.0 - dome) * height + dome * base
        height = _normalise(height, m, shift=False)
    height = np.where(m, height * depth, 0.0).astype(np.float32)
    if scale < 1.0:
        height = cv2.resize(height, (full_shape[1], full_shape[0]), interpolation=cv2.INTER_LINEAR)
        height = np.where(_check_mask(mask, full_shape), np.clip(height, 0, depth), 0.0)
        height = height.astype(np.float32)
    return height


def _normalise(h: np.ndarray, mask: np.ndarray, shift: bool = True) -> np.ndarray:
    vals = h[mask]
    lo = float(vals.min()) if shift else 0.0
    span = float(vals.max()) - lo
    if span <= 0:
        return np.zeros_like(h)
    return np.where(mask, (h - lo) / span, 0.0)


def shade_relief(height, mask=None, *, azimuth_deg: float = 315.0,
                 altitude_deg: float = 45.0, z_scale: float = 1.0) -> np.ndarray:
    """A hill-shaded picture of a height field (Lambertian, light from the top left).

    Parameters
    ----------
    height : ndarray, shape (H, W)
        Heights, in pixels' units times ``z_scale``.
    mask : ndarray, shape (H, W), optional
        Pixels outside are drawn black.
    azimuth_deg, altitude_deg : float
        Light direction (azimuth clockwise from +v-up, i.e. 315° = top left).
    z_scale : float
        Vertical exaggeration.

    Returns
    -------
    ndarray, shape (H, W), uint8
    """
    z = np.asarray(height, np.float64) * float(z_scale)
    if z.ndim != 2:
        raise InputError(f"height must be (H, W), got shape {z.shape}")
    dzdv, dzdu = np.gradient(z)
    normal = np.dstack([-dzdu, dzdv, np.ones_like(z)])  # (x = u, y = −v, z up)
    normal /= np.linalg.norm(normal, axis=2, keepdims=True)
    az, alt = math.radians(azimuth_deg), math.radians(altitude_deg)
    light = np.array([math.sin(az) * math.cos(alt), math.cos(az) * math.cos(alt), math.sin(alt)])
    shade = np.clip(normal @ light, 0.0, 1.0)
    img = (0.15 + 0.85 * shade) * 255.0
    if mask is not None:
        img = np.where(np.asarray(mask, bool), img, 0.0)
    return np.clip(img, 0, 255).astype(np.uint8)


def relief_mesh(height, mask, *, pixel_size: float = 0.2, base: float = 2.0,
                solid: bool = True):
    """Triangulate a height field over the mask into a printable solid.

    The top surface has one vertex per mask pixel at ``(u·s, −v·s, base + h)`` (x to
    the right, y up, z toward the viewer, ``s = pixel_size``) and two triangles per
    2x2 block of mask pixels; with ``solid`` the flat back (z = 0) and the side walls
    along the surface's boundary close it into a watertight volume.

    Parameters
    ----------
    height : ndarray, shape (H, W)
        Relief heights in millimetres (e.g. from :func:`bas_relief`).
    mask : ndarray, shape (H, W), bool
        Pixels to cover.
    pixel_size : float
        Millimetres per pixel.
    base : float
        Thickness of the plate under the relief, in millimetres (> 0 for a solid).
    solid : bool
        Add the back and the walls.

    Returns
    -------
    trimesh.Trimesh

    Raises
    ------
    NoHairError
        If the mask has no 2x2 block of pixels to triangulate.

    References
    ----------
    Thesis §6.3, Fig. 6.4–6.5.

    Examples
    --------
    >>> mask = np.zeros((6, 6), bool); mask[1:5, 1:5] = True
    >>> mesh = relief_mesh(np.ones((6, 6)), mask, pixel_size=1.0, base=1.0)
    >>> bool(mesh.is_watertight), round(float(mesh.volume), 3)
    (True, 18.0)
    """
    import trimesh

    z = np.asarray(height, np.float64)
    m = _check_mask(mask, z.shape)
    if not np.all(np.isfinite(z[m])):
        raise InputError("the height field contains NaN or infinite values in the mask")
    if not (0 < pixel_size <= 1e3) or not (0 <= base <= 1e4) or (solid and base <= 0):
        raise InputError(f"pixel_size must be in (0, 1000] and base > 0 for a solid, got "
                         f"{pixel_size}, {base}")
    quads = _remove_pinches(m[:-1, :-1] & m[:-1, 1:] & m[1:, :-1] & m[1:, 1:])
    if not quads.any():
        raise NoHairError("the hair mask has no 2x2 block of pixels: nothing to triangulate")
    used = np.zeros(m.shape, bool)
    used[:-1, :-1] |= quads
    used[:-1, 1:] |= quads
    used[1:, :-1] |= quads
    used[1:, 1:] |= quads
    index = np.full(m.shape, -1, np.int64)
    n = int(used.sum())
    index[used] = np.arange(n)
    rr, cc = np.nonzero(used)
    top = np.column_stack([cc * pixel_size, -rr * pixel_size, base + z[rr, cc]])
    qr, qc = np.nonzero(quads)
    a = index[qr, qc]
    b = index[qr, qc + 1]
    c = index[qr + 1, qc]
    d = index[qr + 1, qc + 1]
    # Counter-clockwise seen from +z (y = −v flips the image's handedness).
    faces = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    if not solid:
        return trimesh.Trimesh(top, faces, process=False)
    bottom = top.copy()
    bottom[:, 2] = 0.0
    vertices = np.vstack([top, bottom])
    back = faces[:, ::-1] + n
    walls = _boundary_walls(faces, n)
    return trimesh.Trimesh(vertices, np.concatenate([faces, back, walls]), process=False)


def _remove_pinches(quads: np.ndarray) -> np.ndarray:
    """Drop quads that touch others only at a corner (a vertex shared by two boundary
    loops would give its wall edge four faces and break the manifold)."""
    q = quads.copy()
    while True:
        a, b = q[:-1, :-1], q[:-1, 1:]
        c, d = q[1:, :-1], q[1:, 1:]
        diagonal = a & d & ~b & ~c
        anti = b & c & ~a & ~d
        if not (diagonal.any() or anti.any()):
            return q
        # Remove the lower-right / lower-left quad of each pinch.
        q[1:, 1:] &= ~diagonal
        q[1:, :-1] &= ~anti


def _boundary_walls(faces: np.ndarray, n: int) -> np.ndarray:
    """Quads (as triangle pairs) joining each boundary edge of the top to the back."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[counts[inverse.ravel()] == 1]  # directed as in their face
    i, j = boundary[:, 0], boundary[:, 1]
    # The top face runs i -> j; the wall must run j -> i on top, going down.
    return np.concatenate([np.column_stack([j, i, i + n]), np.column_stack([j, i + n, j + n])])
