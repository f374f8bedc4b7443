"""Strand renderer: shaded, anti-aliased hair over a shaded head, and exact ground truth.

The renderer is a small vectorised z-buffer rasteriser for any affine camera
``[u, v] = P @ [x, y, z, 1]`` (head metres to pixels):

* every hair segment is sampled at ≤ 1-pixel steps along and across its width (clipped
  to the canvas), every head triangle over the pixel centres of its bounding box
  (edge-function inside test);
* each sample carries a 64-bit key ``(quantised depth << 32) | primitive id`` and a
  pixel keeps the largest key, i.e. the frontmost primitive: exact per-sample depth
  order (a per-pixel painter's algorithm).  The two scan loops are compiled with numba,
  since each segment and triangle needs a different number of samples and materialising
  them all costs more than drawing; everything else is vectorised numpy;
* hair is shaded per segment with the Kajiya–Kay model along the tangent, darkened
  toward the root and where it lies behind the outer layer of hair; the head per pixel
  with Lambert shading of interpolated vertex normals;
* anti-aliasing is supersampling followed by an area average in linear light.

:func:`render_ground_truth` runs the same rasteriser without supersampling and returns,
for every pixel, whether hair is frontmost, the image orientation of that strand and its
depth — exact labels for synthetic portraits.

Depth of a point is ``dot(x, view_direction)`` with
``view_direction = normalize(cross(P[1, :3], P[0, :3]))`` (toward the camera): larger is
nearer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numba
import numpy as np

from .errors import InputError
from .strands import Strands
from .vectors import vertex_normals

__all__ = [
    "GroundTruth",
    "DEFAULT_HAIR_RGB",
    "DEFAULT_BACKGROUND",
    "camera_matrix",
    "view_direction",
    "project",
    "kajiya_kay",
    "strand_colors",
    "render_strands",
    "render_ground_truth",
    "standard_views",
    "front_side_preview",
]

#: Base hair colour, sRGB in [0, 1] (medium brown).
DEFAULT_HAIR_RGB = (0.36, 0.24, 0.15)
#: Background colour, sRGB uint8.
DEFAULT_BACKGROUND = (240, 240, 240)
_HEAD_RGB = np.array([0.86, 0.74, 0.66])
_MAX_PIXELS = 4096 * 4096  # supersampled canvas guard (≈ 0.4 GB of buffers)
_MAX_SAMPLES = 2_000_000_000  # rasterisation work guard (≈ a minute): a runaway zoom


@dataclass
class GroundTruth:
    """Exact per-pixel labels of a rendered hairstyle.

    Attributes
    ----------
    image : ndarray (H, W, 3) uint8
        The render without anti-aliasing.
    mask : ndarray (H, W) bool
        Pixels where a hair strand is the frontmost surface.
    orientation : ndarray (H, W) float32
        Image orientation of that frontmost strand, radians in [0, π) from +u toward +v;
        NaN where ``mask`` is False.
    depth : ndarray (H, W) float32
        Depth (metres along the view direction, larger is nearer) of that strand; NaN
        where ``mask`` is False.
    """

    image: np.ndarray
    mask: np.ndarray
    orientation: np.ndarray
    depth: np.ndarray


# ====================================================================== cameras
def camera_matrix(camera) -> np.ndarray:
    """The 2×4 affine matrix of ``camera`` (an array or an object with attribute ``P``).

    Raises
    ------
    InputError
        If it is not a finite 2×4 matrix of rank 2 in its 3×3 part.
    """
    P = np.asarray(getattr(camera, "P", camera), dtype=np.float64)
    if P.shape != (2, 4):
        raise InputError(f"camera must be a 2x4 affine matrix P, got shape {P.shape}")
    if not np.isfinite(P).all():
        raise InputError("camera matrix contains NaN or infinite values")
    if np.linalg.norm(np.cross(P[1, :3], P[0, :3])) < 1e-12:
        raise InputError("camera matrix is degenerate: its two rows are parallel")
    return P


def view_direction(camera) -> np.ndarray:
    """Unit vector from the head toward the camera, ``normalize(cross(P[1,:3], P[0,:3]))``."""
    P = camera_matrix(camera)
    d = np.cross(P[1, :3], P[0, :3])
    return d / np.linalg.norm(d)


def project(points, camera) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates and depth of head-frame points.

    Parameters
    ----------
    points : array_like (N, 3)
        Points in the head frame, in metres.
    camera : ndarray (2, 4) or object with attribute ``P``

    Returns
    -------
    uv : ndarray (N, 2)
        ``P @ [x, 1]``, in pixels.
    depth : ndarray (N,)
        ``dot(x, view_direction)``, in metres (larger is nearer the camera).
    """
    P = camera_matrix(camera)
    x = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return _affine(x, P[:, :3], P[:, 3]), _affine(x, view_direction(P)[None], np.zeros(1))[:, 0]


def _affine(x: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``x @ A.T + b`` for small ``A`` as column operations (no BLAS thread start-up)."""
    out = np.empty((x.shape[0], A.shape[0]))
    for i in range(A.shape[0]):
        out[:, i] = x[:, 0] * A[i, 0] + x[:, 1] * A[i, 1] + x[:, 2] * A[i, 2] + b[i]
    return out


def _parse_size(size) -> tuple[int, int]:
    if np.ndim(size) == 0:
        h = w = int(size)
    else:
        if len(size) != 2:
            raise InputError(f"size must be an int or (height, width), got {size!r}")
        h, w = (int(s) for s in size)
    if h < 1 or w < 1 or h * w > _MAX_PIXELS:
        raise InputError(f"image size must be between 1x1 and {_MAX_PIXELS} pixels, got {h}x{w}")
    return h, w


def _light_frame(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eye and light directions (unit, head frame): the light sits above-left of the camera."""
    eye = np.cross(P[1, :3], P[0, :3])
    eye /= np.linalg.norm(eye)
    right = P[0, :3] / np.linalg.norm(P[0, :3])
    up = -P[1, :3] / np.linalg.norm(P[1, :3])
    light = eye + 0.6 * up - 0.4 * right
    return eye, light / np.linalg.norm(light)


# ====================================================================== shading
def kajiya_kay(tangents, light, eye, *, shininess: float = 60.0) -> tuple[np.ndarray, np.ndarray]:
    """Kajiya–Kay diffuse and specular terms for unit hair tangents.

    ``diffuse = sin(T, L) = sqrt(1 - (T·L)²)`` and
    ``specular = max(0, sin(T, L) sin(T, E) - (T·L)(T·E)) ** shininess``: the cosine of
    the angle between the eye direction and the cone of mirror reflections, whose
    directions ``R`` satisfy ``R·T = -L·T`` (a fibre keeps the tangential part of the
    incoming ray ``-L``).  With the eye at the light, fibres perpendicular to the view
    shine and fibres along it do not.

    Parameters
    ----------
    tangents : ndarray (N, 3)
        Unit strand tangents (a zero tangent gives a full diffuse term).
    light, eye : ndarray (3,)
        Unit directions toward the light and the camera.
    shininess : float, optional
        Specular exponent.

    Returns
    -------
    diffuse, specular : ndarray (N,)

    References
    ----------
    J. T. Kajiya and T. L. Kay, "Rendering fur with three dimensional textures",
    SIGGRAPH 1989, eq. for the diffuse and specular hair components.
    """
    t = np.asarray(tangents, dtype=np.float64)
    tl = t @ np.asarray(light, dtype=np.float64)
    te = t @ np.asarray(eye, dtype=np.float64)
    sin_tl = np.sqrt(np.clip(1.0 - tl * tl, 0.0, 1.0))
    sin_te = np.sqrt(np.clip(1.0 - te * te, 0.0, 1.0))
    specular = np.clip(sin_tl * sin_te - tl * te, 0.0, 1.0) ** shininess
    return sin_tl, specular


def strand_colors(n_strands: int, *, base=DEFAULT_HAIR_RGB, variation: float = 0.12,
                  seed: int = 0) -> np.ndarray:
    """Per-strand base colours (S, 3) in [0, 1]: ``base`` varied a little in brightness and hue.

    Parameters
    ----------
    n_strands : int
    base : sequence of 3 floats, optional
        sRGB colour in [0, 1].
    variation : float, optional
        Relative standard deviation of the brightness; hue jitter is a third of it.
    seed : int, optional
        Seed of the variation.
    """
    rng = np.random.default_rng(seed)
    base = np.asarray(base, dtype=np.float64).reshape(3)
    brightness = 1.0 + variation * rng.standard_normal((n_strands, 1))
    tint = 1.0 + variation / 3.0 * rng.standard_normal((n_strands, 3))
    return np.clip(base * brightness * tint, 0.0, 1.0)


def _base_colors(n: int, colors, hair_color, seed: int) -> np.ndarray:
    """Validated per-strand sRGB colours (n, 3) in [0, 1]."""
    if colors is None:
        from .formats.color import parse_color  # the one colour parser ('#rrggbb' too)

        base = parse_color(hair_color, "hair_color")
        return strand_colors(n, base=DEFAULT_HAIR_RGB if base is None else base, seed=seed)
    arr = np.asarray(colors, dtype=np.float64)
    if np.asarray(colors).dtype.kind in "ui" or arr.max(initial=0) > 1.0:
        arr = arr / 255.0
    if arr.shape == (3,):
        arr = np.broadcast_to(arr, (n, 3))
    if arr.shape != (n, 3) or not np.isfinite(arr).all():
        raise InputError(f"colors must be one RGB colour or one per strand ({n}, 3), "
                         f"got shape {np.shape(colors)}")
    return np.clip(arr, 0.0, 1.0)


def _segment_colors(strands: Strands, seg_start: np.ndarray, seg_strand: np.ndarray,
                    P: np.ndarray, base: np.ndarray, which: np.ndarray) -> np.ndarray:
    """Linear-light RGB of segments ``which``: per-strand colour × Kajiya–Kay shading.

    Only the segments that won a pixel are shaded (``which`` is the winner of each hair
    pixel), so the cost follows the image, not the hairstyle.
    """
    start = seg_start[which]
    strand = seg_strand[which]
    tangent = (strands.points[start + 1] - strands.points[start]).astype(np.float64)
    norm = np.sqrt((tangent * tangent).sum(axis=1, keepdims=True))
    tangent /= np.where(norm > 0, norm, 1.0)
    eye, light = _light_frame(P)
    diffuse, specular = kajiya_kay(tangent, light, eye)
    # Darker toward the root: a cheap stand-in for the self-shadowing inside the volume.
    counts = strands.counts[strand]
    along = (start - strands.offsets[strand]) / np.maximum(counts - 1, 1)
    shade = (0.25 + 0.85 * diffuse) * (0.65 + 0.35 * np.sqrt(along))
    linear_base = _srgb_to_linear(base)
    rgb = linear_base[strand] * shade[:, None]
    # The highlight keeps some hair colour (light also scatters through the fibre).
    rgb += (0.3 * specular)[:, None] * (0.3 + 0.7 * linear_base)[strand]
    return rgb


def _srgb_to_linear(c):
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _linear_to_srgb(c):
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


# ====================================================================== rasteriser
@dataclass
class _Raster:
    """Per-pixel winner of the z-buffer: primitive id (-1 none) and quantised depth."""

    ids: np.ndarray     # (H, W) int64; hair segment k -> k, head face f -> n_seg + f
    depth: np.ndarray   # (H, W) float32 depth in metres (-inf where empty)
    height: int
    width: int


def _segments(strands: Strands) -> tuple[np.ndarray, np.ndarray]:
    """Start point index and strand of every segment (one-point strands give none)."""
    counts = strands.counts
    n_seg = np.maximum(counts - 1, 0)
    seg_strand = np.repeat(np.arange(strands.n_strands), n_seg)
    local = np.arange(int(n_seg.sum())) - np.repeat(np.cumsum(n_seg) - n_seg, n_seg)
    return strands.offsets[:-1][seg_strand] + local, seg_strand


def _depth_quantiser(depths: list[np.ndarray]) -> tuple[float, float]:
    """Offset and scale mapping depths to 31-bit integers, so that (depth, primitive id)
    packs into one int64 z-buffer key and one comparison orders both."""
    values = [d for d in depths if d.size]
    lo = min(float(d.min()) for d in values) if values else 0.0
    hi = max(float(d.max()) for d in values) if values else 1.0
    return lo, (2**31 - 2) / max(hi - lo, 1e-12)


@numba.njit(cache=True, nogil=True)
def _splat_segments(keys, u0, v0, u1, v1, z0, z1, depth_lo, depth_scale, half_width,
                    id_offset):  # pragma: no cover - compiled
    """Z-buffer every segment: samples ≤ 1 pixel apart along it and across its width.

    A loop because each segment needs a different number of samples: materialising
    them all (tens of millions at 512² with supersampling) costs more than drawing.
    """
    h, w = keys.shape
    n_across = int(2.0 * half_width + 1e-9) + 1
    lo_u, hi_u = -1.0 - half_width, w + half_width
    lo_v, hi_v = -1.0 - half_width, h + half_width
    for s in range(u0.size):
        du = u1[s] - u0[s]
        dv = v1[s] - v0[s]
        # Liang-Barsky clip of the parameter range to the canvas (plus the line width).
        t_lo, t_hi = 0.0, 1.0
        for p0, dp, lo, hi in ((u0[s], du, lo_u, hi_u), (v0[s], dv, lo_v, hi_v)):
            if abs(dp) < 1e-12:
                if p0 < lo or p0 > hi:
                    t_hi = -1.0
            else:
                ta = (lo - p0) / dp
                tb = (hi - p0) / dp
                t_lo = max(t_lo, min(ta, tb))
                t_hi = min(t_hi, max(ta, tb))
        if t_hi < t_lo:
            continue
        n_along = int(math.ceil(max(abs(du), abs(dv)) * (t_hi - t_lo))) + 1
        norm = math.sqrt(du * du + dv * dv)
        nu, nv = (-dv / norm, du / norm) if norm > 0 else (1.0, 0.0)
        ident = s + id_offset
        for k in range(n_along):
            t = t_lo + (t_hi - t_lo) * k / max(n_along - 1, 1)
            u = u0[s] + du * t
            v = v0[s] + dv * t
            q = (z0[s] + (z1[s] - z0[s]) * t - depth_lo) * depth_scale
            key = (np.int64(min(max(q, 0.0), 2147483646.0)) << 32) | ident
            for a in range(n_across):
                offset = a - half_width
                c = int(math.floor(u + offset * nu + 0.5))
                r = int(math.floor(v + offset * nv + 0.5))
                if 0 <= r < h and 0 <= c < w and key > keys[r, c]:
                    keys[r, c] = key


@numba.njit(cache=True, nogil=True)
def _splat_triangles(keys, tu, tv, tz, depth_lo, depth_scale,
                     id_offset):  # pragma: no cover - compiled
    """Z-buffer every triangle over the pixel centres of its bounding box (edge functions)."""
    h, w = keys.shape
    for f in range(tu.shape[0]):
        u0, u1, u2 = tu[f, 0], tu[f, 1], tu[f, 2]
        v0, v1, v2 = tv[f, 0], tv[f, 1], tv[f, 2]
        area = (u1 - u0) * (v2 - v0) - (v1 - v0) * (u2 - u0)
        if abs(area) < 1e-12:
            continue
        c_lo = max(int(math.ceil(min(u0, u1, u2) - 1e-9)), 0)
        c_hi = min(int(math.floor(max(u0, u1, u2) + 1e-9)), w - 1)
        r_lo = max(int(math.ceil(min(v0, v1, v2) - 1e-9)), 0)
        r_hi = min(int(math.floor(max(v0, v1, v2) + 1e-9)), h - 1)
        ident = f + id_offset
        for r in range(r_lo, r_hi + 1):
            for c in range(c_lo, c_hi + 1):
                b0 = ((u2 - u1) * (r - v1) - (v2 - v1) * (c - u1)) / area
                b1 = ((u0 - u2) * (r - v2) - (v0 - v2) * (c - u2)) / area
                b2 = 1.0 - b0 - b1
                if b0 < -1e-9 or b1 < -1e-9 or b2 < -1e-9:
                    continue
                q = (b0 * tz[f, 0] + b1 * tz[f, 1] + b2 * tz[f, 2] - depth_lo) * depth_scale
                key = (np.int64(min(max(q, 0.0), 2147483646.0)) << 32) | ident
                if key > keys[r, c]:
                    keys[r, c] = key


def _edge(a, b, c):
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def _barycentric(tri_uv, q, area):
    w0 = _edge(tri_uv[:, 1], tri_uv[:, 2], q) / area
    w1 = _edge(tri_uv[:, 2], tri_uv[:, 0], q) / area
    return np.stack([w0, w1, 1.0 - w0 - w1], axis=1)


def _head_arrays(head):
    if head is None:
        return None
    from .formats import head_arrays

    vertices, faces = head_arrays(head)
    return vertices.astype(np.float64), faces.astype(np.int64)


@dataclass
class _Scene:
    P: np.ndarray
    strands: Strands
    seg_start: np.ndarray
    seg_strand: np.ndarray
    head: tuple | None


def _prepare(strands, camera, head) -> _Scene:
    if not isinstance(strands, Strands):
        raise InputError(f"expected a Strands object, got {type(strands).__name__}")
    if strands.dim != 3:
        raise InputError(f"render needs 3-D strands, got {strands.dim}-D")
    P = camera_matrix(camera)
    seg_start, seg_strand = _segments(strands)
    return _Scene(P, strands, seg_start, seg_strand, _head_arrays(head))


def _rasterise(scene: _Scene, height: int, width: int, ss: int, line_width: float) -> _Raster:
    """Z-buffer of the scene on an ``ss``-times supersampled canvas."""
    P = scene.P
    # Output pixel centre (c, r) is supersampled coordinate (c + 0.5) * ss - 0.5.
    Pss = P * ss
    Pss[:, 3] += 0.5 * ss - 0.5
    hs, ws = height * ss, width * ss
    uv, z = project(scene.strands.points, Pss)
    head_uv = head_z = None
    if scene.head is not None:
        head_uv, head_z = project(scene.head[0], Pss)
    lo, scale = _depth_quantiser([z, head_z if head_z is not None else np.zeros(0)])
    n_seg = scene.seg_start.size
    s0 = scene.seg_start
    half_width = max(line_width * ss - 1.0, 0.0) / 2.0
    _check_work(uv, s0, head_uv, scene.head, hs, ws, half_width)
    keys = np.full((hs, ws), -1, dtype=np.int64)
    if scene.head is not None:
        faces = scene.head[1]
        _splat_triangles(keys, np.ascontiguousarray(head_uv[:, 0][faces]),
                         np.ascontiguousarray(head_uv[:, 1][faces]), head_z[faces], lo, scale,
                         n_seg)
    if s0.size:
        _splat_segments(keys, uv[s0, 0], uv[s0, 1], uv[s0 + 1, 0], uv[s0 + 1, 1], z[s0],
                        z[s0 + 1], lo, scale, half_width, 0)
    depth = np.where(keys >= 0, (keys >> 32) / scale + lo, -np.inf).astype(np.float32)
    return _Raster(np.where(keys >= 0, keys & 0xFFFFFFFF, -1), depth, hs, ws)


def _check_work(uv, s0, head_uv, head, hs: int, ws: int, half_width: float) -> None:
    """Refuse a camera that would make the rasterisers run for minutes (an upper bound of
    their samples: segment lengths and triangle boxes clipped to the canvas)."""
    span = hs + ws
    work = 0.0
    if s0.size:
        du = np.abs(uv[s0 + 1, 0] - uv[s0, 0])
        dv = np.abs(uv[s0 + 1, 1] - uv[s0, 1])
        work += float((np.minimum(np.maximum(du, dv), span) + 1).sum()) * (2 * half_width + 1)
    if head is not None:
        tri = head_uv[head[1]]
        extent = np.minimum(np.ptp(tri, axis=1), [ws, hs]) + 1
        work += float((extent[:, 0] * extent[:, 1]).sum())
    if work > _MAX_SAMPLES:
        raise InputError(f"this camera would rasterise about {work:.2g} samples (limit "
                         f"{_MAX_SAMPLES:.0e}): it zooms far beyond the image; lower its scale")


def _shade(scene: _Scene, raster: _Raster, ss: int, background,
           base_colors: np.ndarray) -> np.ndarray:
    """Linear RGB canvas (hs, ws, 3) from the z-buffer winners."""
    hs, ws = raster.height, raster.width
    canvas = np.empty((hs, ws, 3), np.float32)
    canvas[:] = _background_linear(background, hs, ws, ss)
    ids = raster.ids
    n_seg = scene.seg_start.size
    hair = (ids >= 0) & (ids < n_seg)
    if hair.any():
        rgb = _segment_colors(scene.strands, scene.seg_start, scene.seg_strand, scene.P,
                              base_colors, ids[hair])
        canvas[hair] = rgb * _volume_occlusion(raster, hair, scene.P, ss)[:, None]
    if scene.head is not None:
        on_head = ids >= n_seg
        if on_head.any():
            canvas[on_head] = _head_shading(scene, ids[on_head] - n_seg,
                                            np.flatnonzero(on_head.reshape(-1)), ws, ss)
    return canvas


def _volume_occlusion(raster: _Raster, hair: np.ndarray, P: np.ndarray, ss: int,
                      reach_m: float = 0.006, radius_px: float = 3.0) -> np.ndarray:
    """Darkening of hair seen through gaps in the outer layer, per hair pixel in (0.45, 1].

    A strand whose depth lies ``d`` behind the nearest hair within ``radius_px`` output
    pixels is inside the volume, shadowed by the strands around it: its brightness falls
    linearly with ``d`` over ``reach_m`` metres (a screen-space stand-in for the deep
    shadow maps of offline hair renderers).
    """
    hair_depth = np.where(hair, raster.depth, -np.inf).astype(np.float32)
    size = 2 * int(round(radius_px * ss)) + 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    front = cv2.dilate(hair_depth, kernel)
    behind = front[hair] - hair_depth[hair]
    return np.clip(1.0 - 0.55 * behind / reach_m, 0.45, 1.0)


def _head_shading(scene: _Scene, face: np.ndarray, flat: np.ndarray, ws: int, ss: int):
    """Lambert shading with barycentric-interpolated vertex normals, lit two-sided."""
    vertices, faces = scene.head
    Pss = scene.P * ss
    Pss[:, 3] += 0.5 * ss - 0.5
    uv, _ = project(vertices, Pss)
    tri = faces[face]
    q = np.stack([flat % ws, flat // ws], axis=1).astype(np.float64)
    area = _edge(uv[tri[:, 0]], uv[tri[:, 1]], uv[tri[:, 2]])
    bary = _barycentric(uv[tri], q, area)
    normals = vertex_normals(vertices, faces)
    n = (bary[:, :, None] * normals[tri]).sum(axis=1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    eye, light = _light_frame(scene.P)
    n *= np.where(n @ eye < 0, -1.0, 1.0)[:, None]
    lambert = np.clip(n @ light, 0.0, 1.0)
    return _srgb_to_linear(_HEAD_RGB) * (0.3 + 0.7 * lambert[:, None])


# ====================================================================== face features
#: sRGB albedos of the painted facial features.
_FEATURE_RGB = {
    "sclera": (0.93, 0.91, 0.88),
    "iris": (0.33, 0.22, 0.14),
    "pupil": (0.03, 0.03, 0.03),
    "lid": (0.12, 0.08, 0.07),
    "brow": (0.20, 0.13, 0.09),
    "lip": (0.72, 0.40, 0.40),
    "mouth": (0.28, 0.11, 0.11),
    "nostril": (0.22, 0.12, 0.10),
}
#: A feature is painted where the frontmost head surface lies at most this far (metres)
#: in front of the feature's landmarks: the nose hides the far eye, not the near one.
_FEATURE_DEPTH_TOLERANCE = 0.008
#: The same for the soft shadows, which spread over curved skin around their landmarks.
_SHADOW_DEPTH_TOLERANCE = 0.03
#: Calibration of the painting to dlib's predictor (× the inter-ocular distance, along the
#: face's "up"): the brows are painted this far from their landmarks, the nose flanks start
#: this far above landmark 27 and the nostrils sit this far higher.  Painted exactly at
#: the landmarks, dlib reads the bridge and nostrils 2-4 px low relative to the eyes (at
#: 60 px between the eyes); since the nose stands ~2 cm in front of the eyes, that tilts
#: the camera estimated from the landmarks by ~6° and moves the projected hair roots by
#: ~17 px RMS.  These values, fitted on 9 renders, bring that to ~6 px.
_BROW_LIFT = -0.06
_BRIDGE_LIFT = 0.3
_NOSTRIL_LIFT = 0.08


def _head_landmarks(head) -> np.ndarray:
    """(68, 3) iBUG landmarks of ``head``; the face features need them."""
    landmarks = getattr(head, "landmarks", None)
    if landmarks is None:
        raise InputError("face_features=True needs a Head with 68 landmarks (head.landmarks), "
                         "not a bare (vertices, faces) mesh")
    landmarks = np.asarray(landmarks, np.float64)
    if landmarks.shape != (68, 3) or not np.isfinite(landmarks).all():
        raise InputError(f"head.landmarks must be 68 finite 3D points, got {landmarks.shape}")
    return landmarks


def _closed_contour(points: np.ndarray) -> np.ndarray:
    """The points ordered by angle around their centroid: a simple polygon even when a
    landmark set lists two neighbours in swapped order."""
    d = points - points.mean(axis=0)
    return points[np.argsort(np.arctan2(d[:, 1], d[:, 0]))]


class _FacePainter:
    """Albedo and shading layers of the facial features over a crop of the canvas.

    ``albedo`` starts as the skin colour (linear RGB) and every feature is composited
    over it with its coverage ``alpha`` (anti-aliased polygons on the supersampled canvas);
    ``shade`` multiplies the lit colour (soft shadows of the eye sockets and under the
    jaw).  Coordinates are supersampled pixels of the crop.
    """

    _SHIFT = 4  # cv2 sub-pixel bits

    def __init__(self, shape: tuple[int, int], surface_depth: np.ndarray):
        self.shape = shape
        self.albedo = np.empty(shape + (3,), np.float32)
        self.albedo[:] = _srgb_to_linear(_HEAD_RGB)
        self.shade = np.ones(shape, np.float32)
        self.surface_depth = surface_depth

    def _coverage(self, draw) -> np.ndarray:
        layer = np.zeros(self.shape, np.uint8)
        draw(layer)
        return layer.astype(np.float32) / 255.0

    def _fixed(self, pts) -> np.ndarray:
        return np.round(np.asarray(pts, np.float64) * (1 << self._SHIFT)).astype(np.int32)

    def polygon(self, pts) -> np.ndarray:
        return self._coverage(lambda m: cv2.fillPoly(m, [self._fixed(pts)], 255, cv2.LINE_AA,
                                                     self._SHIFT))

    def polyline(self, pts, thickness: float) -> np.ndarray:
        t = max(1, int(round(thickness)))
        return self._coverage(lambda m: cv2.polylines(m, [self._fixed(pts)], False, 255, t,
                                                      cv2.LINE_AA, self._SHIFT))

    def ellipse(self, centre, axes, angle_deg: float) -> np.ndarray:
        c = tuple(int(v) for v in self._fixed(centre))
        a = tuple(max(1, int(v)) for v in self._fixed(axes))
        return self._coverage(lambda m: cv2.ellipse(m, c, a, angle_deg, 0, 360, 255, -1,
                                                    cv2.LINE_AA, self._SHIFT))

    def paint(self, alpha: np.ndarray, name: str, depth: float) -> None:
        """Composite feature ``name`` where no head surface lies in front of it."""
        x, y, w, h = cv2.boundingRect((alpha > 0).view(np.uint8))
        if w == 0 or h == 0:
            return
        box = (slice(y, y + h), slice(x, x + w))  # the feature's pixels only: cheap
        visible = self.surface_depth[box] <= depth + _FEATURE_DEPTH_TOLERANCE
        a = (alpha[box] * visible)[..., None]
        colour = _srgb_to_linear(np.asarray(_FEATURE_RGB[name])).astype(np.float32)
        self.albedo[box] = self.albedo[box] * (1.0 - a) + colour * a

    def darken(self, alpha: np.ndarray, amount: float, blur_px: float, depth: float) -> None:
        """A soft shadow, on surfaces near the face's depth (not, say, the back of the
        head when the camera looks at it from behind)."""
        if blur_px > 0.5:
            alpha = cv2.GaussianBlur(alpha, (0, 0), blur_px)
        visible = self.surface_depth <= depth + _SHADOW_DEPTH_TOLERANCE
        self.shade *= 1.0 - amount * alpha * visible


def _paint_face(uv: np.ndarray, depth: np.ndarray, surface_depth: np.ndarray,
                on_head: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[slice, slice]]:
    """Albedo (h, w, 3) and shade (h, w) of the facial features over a crop of the canvas.

    Everything is sized from the inter-ocular distance, so the features follow the
    camera's scale, and from the face's screen "up" (perpendicular to the eye line),
    so they follow its roll; the landmark polygons themselves carry yaw and pitch.

    Parameters
    ----------
    uv, depth : ndarray (68, 2), (68,)
        Landmarks in supersampled pixels and their depths (metres, larger is nearer).
    surface_depth : ndarray (H, W)
        Depth of the frontmost head surface (``-inf`` elsewhere).
    on_head : ndarray (H, W) bool
        Pixels whose frontmost primitive is the head.

    Returns
    -------
    albedo, shade, crop
        ``crop`` is the (rows, cols) slice of the canvas the layers cover.
    """
    hs, ws = on_head.shape
    right_eye, left_eye = uv[36:42].mean(axis=0), uv[42:48].mean(axis=0)
    eye_line = left_eye - right_eye  # toward the image right for a frontal face
    iod = float(np.linalg.norm(eye_line))
    lo = np.floor(uv.min(axis=0) - 0.8 * iod).astype(int)
    hi = np.ceil(uv.max(axis=0) + 0.8 * iod).astype(int)
    c0, r0 = max(lo[0], 0), max(lo[1], 0)
    c1, r1 = min(hi[0], ws), min(hi[1], hs)
    crop = (slice(r0, max(r1, r0)), slice(c0, max(c1, c0)))
    if iod < 2.0 or r1 <= r0 or c1 <= c0:  # face too small or off the canvas
        return None, None, crop
    pts = uv - [c0, r0]
    up = np.array([eye_line[1], -eye_line[0]]) / iod  # screen "up" of the face
    angle = float(np.degrees(np.arctan2(eye_line[1], eye_line[0])))
    painter = _FacePainter((r1 - r0, c1 - c0), np.asarray(surface_depth[crop], np.float32))

    # Soft shadows: eye sockets under the brows, the neck under the jaw.
    for eye, brow in ((range(36, 42), range(17, 22)), (range(42, 48), range(22, 27))):
        ring = np.concatenate([pts[list(brow)] - 0.05 * iod * up,
                               pts[list(eye)] - 0.12 * iod * up,
                               pts[list(eye)] - 0.18 * iod * up])
        hull = cv2.convexHull(ring.astype(np.float32)).reshape(-1, 2)
        painter.darken(painter.polygon(hull), 0.28, 0.08 * iod,
                       float(depth[list(eye) + list(brow)].mean()))
    jaw = pts[0:17]
    below = np.concatenate([jaw, jaw[::-1] - 0.9 * iod * up])
    neck = painter.polygon(below) * (1.0 - painter.polygon(np.concatenate(
        [jaw, jaw[::-1] + 2.0 * iod * up])))
    painter.darken(neck, 0.35, 0.06 * iod, float(depth[0:17].mean()))
    # Nose: shadowed flanks along the bridge and under the tip, dark nostrils.
    bridge = np.concatenate([pts[27:28] + _BRIDGE_LIFT * iod * up, pts[27:31]])
    for side in (-1.0, 1.0):
        flank = bridge + side * 0.11 * iod * (eye_line / iod)
        painter.darken(painter.polyline(flank, 0.06 * iod), 0.22, 0.04 * iod,
                       float(depth[27:31].mean()))
    nose_lift = _NOSTRIL_LIFT * iod * up
    painter.darken(painter.polyline(pts[31:36] - 0.03 * iod * up + nose_lift, 0.06 * iod),
                   0.25, 0.03 * iod, float(depth[31:36].mean()))
    for a, b in ((31, 32), (34, 35)):
        centre = 0.5 * (pts[a] + pts[b]) + 0.02 * iod * up + nose_lift
        alpha = painter.ellipse(centre, (0.045 * iod, 0.022 * iod), angle)
        painter.paint(alpha, "nostril", float(depth[[a, b]].mean()))
    # Eyebrows: a band around the landmark line, thicker at the inner end.
    for brow in (np.arange(17, 22), np.arange(26, 21, -1)):
        half = np.linspace(0.045, 0.07, 5)[:, None] * iod  # outer -> inner
        line = pts[brow] + _BROW_LIFT * iod * up
        band = np.concatenate([line + half * up, (line - half * up)[::-1]])
        painter.paint(painter.polygon(band), "brow", float(depth[brow].mean()))
    # Eyes: white sclera, iris and pupil inside it, dark upper lid and lashes.
    for eye in (np.arange(36, 42), np.arange(42, 48)):
        outline = pts[eye]
        eye_depth = float(depth[eye].mean())
        inside = painter.polygon(outline)
        painter.paint(inside, "sclera", eye_depth)
        width = float(np.linalg.norm(outline[3] - outline[0]))
        centre = outline.mean(axis=0)
        iris = painter.ellipse(centre, (0.23 * width, 0.24 * iod * 0.45), angle)
        painter.paint(iris * inside, "iris", eye_depth)
        pupil = painter.ellipse(centre, (0.09 * width, 0.09 * iod * 0.45), angle)
        painter.paint(pupil * inside, "pupil", eye_depth)
        painter.paint(painter.polyline(outline[[0, 1, 2, 3]], 0.045 * iod), "lid", eye_depth)
        lower = painter.polyline(outline[[3, 4, 5, 0]], 0.015 * iod)
        painter.paint(0.6 * lower, "lid", eye_depth)
    # Lips and the line between them.
    mouth_depth = float(depth[48:68].mean())
    painter.paint(painter.polygon(_closed_contour(pts[48:60])), "lip", mouth_depth)
    painter.paint(painter.polyline(pts[[48, 60, 61, 62, 63, 64, 54]], 0.03 * iod), "mouth",
                  mouth_depth)
    head_crop = on_head[crop]
    painter.shade = np.where(head_crop, painter.shade, 1.0)
    return painter.albedo, painter.shade, crop


def _apply_face(scene: _Scene, raster: _Raster, canvas: np.ndarray, ss: int,
                landmarks: np.ndarray) -> None:
    """Paint the facial features over the head pixels of ``canvas`` (in place)."""
    Pss = scene.P * ss
    Pss[:, 3] += 0.5 * ss - 0.5
    uv, depth = project(landmarks, Pss)
    on_head = raster.ids >= scene.seg_start.size
    surface = np.where(on_head, raster.depth, -np.inf)
    albedo, shade, crop = _paint_face(uv, depth, surface, on_head)
    if albedo is None:
        return
    head_crop = on_head[crop]
    skin = _srgb_to_linear(_HEAD_RGB).astype(np.float32)
    region = canvas[crop]
    lit = region / skin  # the Lambert factor of each head pixel
    painted = albedo * (lit * shade[..., None])
    region[head_crop] = painted[head_crop]


def _background_linear(background, hs: int, ws: int, ss: int):
    if background is None:
        background = DEFAULT_BACKGROUND
    bg = np.asarray(background)
    if bg.ndim == 1:
        if bg.shape != (3,):
            raise InputError(f"background must be an RGB colour or an image, got {bg.shape}")
        return _srgb_to_linear(bg.astype(np.float64) / 255.0)
    if bg.ndim != 3 or bg.shape[2] != 3 or bg.shape[0] * ss != hs or bg.shape[1] * ss != ws:
        raise InputError(f"background image must have shape ({hs // ss}, {ws // ss}, 3), "
                         f"got {bg.shape}")
    linear = _srgb_to_linear(bg.astype(np.float64) / (255.0 if bg.dtype.kind in "ui" else 1.0))
    return np.repeat(np.repeat(linear, ss, axis=0), ss, axis=1)


def _to_uint8(canvas: np.ndarray, ss: int) -> np.ndarray:
    if ss > 1:  # area average in linear light, the anti-aliasing step
        h, w = canvas.shape[0] // ss, canvas.shape[1] // ss
        canvas = canvas.reshape(h, ss, w, ss, 3).mean(axis=(1, 3))
    return np.rint(_linear_to_srgb(canvas) * 255.0).astype(np.uint8)


# ====================================================================== public API
def render_strands(strands: Strands, camera, size, *, head=None, colors=None, background=None,
                   line_width: float = 1.0, supersample: int = 2,
                   hair_color=DEFAULT_HAIR_RGB, seed: int = 0,
                   face_features: bool = False) -> np.ndarray:
    """Render strands as shaded, anti-aliased lines over the shaded head.

    Parameters
    ----------
    strands : Strands
        3-D strands in the head frame, in metres.
    camera : ndarray (2, 4) or object with attribute ``P``
        Affine camera, head metres to pixels.
    size : int or (int, int)
        Image size in pixels: ``height`` = ``width`` = ``size``, or ``(height, width)``.
    head : Head or (vertices, faces), optional
        Head mesh drawn (z-buffered, Lambert shaded) under and around the hair.
    colors : array_like (3,) or (S, 3), optional
        Hair colour per strand (floats in [0, 1] or uint8); default: ``hair_color`` varied
        a little per strand (seeded).
    background : array_like (3,) uint8 or (H, W, 3) image, optional
        Background colour or picture (e.g. the portrait, for an overlay).
    line_width : float, optional
        Strand width in output pixels.
    supersample : int, optional
        Supersampling factor per axis for anti-aliasing (1 = aliased, exact pixels).
    hair_color : str or sequence of 3 floats, optional
        sRGB base hair colour: ``'#rrggbb'`` or floats in [0, 1].
    seed : int, optional
        Seed of the per-strand colour variation.
    face_features : bool, optional
        Paint eyes (sclera, iris, pupil, lids), eyebrows, nostrils, lips and soft shadows
        (eye sockets, nose flanks, under the jaw) on the head from its 68 landmarks
        (``head.landmarks``, projected with ``camera``), hidden by hair and by the head's
        own nearer surfaces through the z-buffer: a face that dlib's HOG detector and
        68-point predictor accept.  Needs a ``Head``.

    Returns
    -------
    ndarray (H, W, 3) uint8
        RGB image.

    Raises
    ------
    InputError
        On a malformed camera, size, head, colour or background, or ``face_features``
        without head landmarks.

    References
    ----------
    Kajiya & Kay (1989) hair shading; the thesis renders its results as shaded strands
    over the head (Ch. 5 figures).

    Examples
    --------
    >>> s = Strands.from_list([[[0, 0.1, 0], [0, -0.1, 0]]])
    >>> P = np.array([[500.0, 0, 0, 64], [0, -500.0, 0, 64]])
    >>> img = render_strands(s, P, 128, background=(0, 0, 0))
    >>> img.shape, bool(img[64, 64].any()), bool(img[64, 10].any())
    ((128, 128, 3), True, False)
    """
    height, width = _parse_size(size)
    ss = int(supersample)
    if ss < 1 or ss > 8:
        raise InputError(f"supersample must be between 1 and 8, got {supersample}")
    if not np.isfinite(line_width) or not 0 < line_width <= 64:
        raise InputError(f"line_width must be in (0, 64] pixels, got {line_width}")
    _parse_size((height * ss, width * ss))
    scene = _prepare(strands, camera, head)
    base = _base_colors(scene.strands.n_strands, colors, hair_color, seed)
    _background_linear(background, height, width, 1)  # validate before the work
    landmarks = _head_landmarks(head) if face_features else None
    raster = _rasterise(scene, height, width, ss, line_width)
    canvas = _shade(scene, raster, ss, background, base)
    if landmarks is not None:
        _apply_face(scene, raster, canvas, ss, landmarks)
    return _to_uint8(canvas, ss)


def render_ground_truth(strands: Strands, camera, size, *, head=None,
                        line_width: float = 1.0) -> GroundTruth:
    """Exact per-pixel labels of the frontmost strand (no anti-aliasing).

    Parameters
    ----------
    strands : Strands
        3-D strands in the head frame, in metres.
    camera : ndarray (2, 4) or object with attribute ``P``
    size : int or (int, int)
        ``size`` or ``(height, width)`` in pixels.
    head : Head or (vertices, faces), optional
        Occludes the hair behind it.
    line_width : float, optional
        Strand width in pixels.

    Returns
    -------
    GroundTruth
        ``image`` (the aliased render), ``mask`` (hair frontmost), ``orientation``
        (radians in [0, π) from +u toward +v, NaN off hair) and ``depth`` (NaN off hair).

    Examples
    --------
    >>> s = Strands.from_list([[[-0.1, 0, 0], [0.1, 0.1, 0]]])
    >>> P = np.array([[500.0, 0, 0, 64], [0, -500.0, 0, 64]])
    >>> gt = render_ground_truth(s, P, 128)
    >>> round(float(np.degrees(np.nanmedian(gt.orientation))))  # up-right on screen
    153
    """
    height, width = _parse_size(size)
    if not np.isfinite(line_width) or not 0 < line_width <= 64:
        raise InputError(f"line_width must be in (0, 64] pixels, got {line_width}")
    scene = _prepare(strands, camera, head)
    raster = _rasterise(scene, height, width, 1, line_width)
    base = _base_colors(scene.strands.n_strands, None, DEFAULT_HAIR_RGB, 0)
    image = _to_uint8(_shade(scene, raster, 1, None, base), 1)
    ids = raster.ids
    mask = (ids >= 0) & (ids < scene.seg_start.size)
    orientation = np.full((height, width), np.nan, np.float32)
    depth = np.full((height, width), np.nan, np.float32)
    if mask.any():
        seg = ids[mask]
        p = scene.strands.points.astype(np.float64)
        start, end = scene.seg_start[seg], scene.seg_start[seg] + 1
        duv = (p[end] - p[start]) @ scene.P[:, :3].T
        orientation[mask] = _orientation_angle(duv)
        # Depth at the pixel: the segment point nearest the pixel centre.
        uv0, z0 = project(p[start], scene.P)
        uv1, z1 = project(p[end], scene.P)
        rows, cols = np.nonzero(mask)
        q = np.stack([cols, rows], axis=1).astype(np.float64)
        dd = uv1 - uv0
        t = np.clip(((q - uv0) * dd).sum(axis=1) / np.maximum((dd * dd).sum(axis=1), 1e-12),
                    0.0, 1.0)
        depth[mask] = z0 + (z1 - z0) * t
    return GroundTruth(image=image, mask=mask, orientation=orientation, depth=depth)


def _orientation_angle(duv: np.ndarray) -> np.ndarray:
    """Undirected image orientation in [0, π) of (du, dv) vectors (ARCHITECTURE frames)."""
    theta = np.mod(np.arctan2(duv[:, 1], duv[:, 0]), np.pi)
    return np.where(theta >= np.pi, 0.0, theta).astype(np.float32)


_VIEW_DIRECTIONS = {
    "front": (0.0, 0.0, 1.0),
    "side": (1.0, 0.0, 0.0),
    "back": (0.0, 0.0, -1.0),
    "three_quarter": (np.sqrt(0.5), 0.0, np.sqrt(0.5)),
}


def _bounds_of(head_or_bounds) -> np.ndarray:
    obj = head_or_bounds
    if isinstance(obj, Strands):
        pts = obj.points
    elif hasattr(obj, "vertices"):
        pts = obj.vertices
    else:
        pts = obj
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0 or not np.isfinite(pts).all():
        raise InputError("standard_views needs a head, strands, (N, 3) points or (2, 3) "
                         f"bounds, got shape {pts.shape}")
    return np.stack([pts.min(axis=0), pts.max(axis=0)])


def standard_views(head_or_bounds, size, *, margin: float = 0.06) -> dict[str, np.ndarray]:
    """Orthographic cameras ``front``, ``side`` (from +X), ``back`` and ``three_quarter``.

    All views share one scale, chosen so that the bounding box fits every view with
    ``margin`` (a fraction of the image) on each side; each view is centred on it.

    Parameters
    ----------
    head_or_bounds : Head, Strands, ndarray (N, 3) or (2, 3)
        What to frame: a head (its vertices), strands, points, or min/max bounds.
    size : int or (int, int)
        ``size`` or ``(height, width)`` in pixels.
    margin : float, optional
        Empty border as a fraction of the image size.

    Returns
    -------
    dict of str to ndarray (2, 4)
        Camera matrices; ``view_direction`` of ``front`` is +Z, of ``side`` +X.

    Examples
    --------
    >>> views = standard_views(np.array([[-0.1, -0.1, -0.1], [0.1, 0.1, 0.1]]), 200)
    >>> np.round(view_direction(views["front"]), 6).tolist()
    [0.0, 0.0, 1.0]
    """
    height, width = _parse_size(size)
    if not 0 <= margin < 0.5:
        raise InputError(f"margin must be in [0, 0.5), got {margin}")
    bounds = _bounds_of(head_or_bounds)
    corners = np.array([[bounds[i, 0], bounds[j, 1], bounds[k, 2]]
                        for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    up = np.array([0.0, 1.0, 0.0])
    axes = {}
    for name, d in _VIEW_DIRECTIONS.items():
        d = np.asarray(d)
        right = np.cross(up, d)
        axes[name] = (right, np.cross(d, right))
    extents = []
    for right, vup in axes.values():
        extents.append((np.ptp(corners @ right), np.ptp(corners @ vup)))
    extents = np.maximum(np.array(extents), 1e-9)
    scale = (1 - 2 * margin) * min(np.min(width / extents[:, 0]), np.min(height / extents[:, 1]))
    views = {}
    for name, (right, vup) in axes.items():
        centre = corners.mean(axis=0)
        P = np.zeros((2, 4))
        P[0, :3] = scale * right
        P[1, :3] = -scale * vup
        P[0, 3] = (width - 1) / 2 - P[0, :3] @ centre
        P[1, 3] = (height - 1) / 2 - P[1, :3] @ centre
        views[name] = P
    return views


def front_side_preview(strands: Strands, head=None, size: int = 512, **render_kwargs):
    """Front and side renders side by side, framing hair and head together.

    Parameters
    ----------
    strands : Strands
        3-D strands in the head frame.
    head : Head or (vertices, faces), optional
    size : int, optional
        Height and width of each view, in pixels.
    **render_kwargs
        Passed to :func:`render_strands` (``hair_color`` as ``'#rrggbb'`` or sRGB floats,
        ``colors``, ``line_width``...).

    Returns
    -------
    ndarray (size, 2 * size, 3) uint8
    """
    height, width = _parse_size(size)
    parts = [strands.points] if isinstance(strands, Strands) and strands.n_points else []
    if head is not None:
        parts.append(_head_arrays(head)[0])
    if not parts:
        raise InputError("nothing to preview: no strand points and no head")
    views = standard_views(np.concatenate(parts).astype(np.float64), (height, width))
    return np.concatenate([render_strands(strands, views[name], (height, width), head=head,
                                          **render_kwargs) for name in ("front", "side")],
                          axis=1)
