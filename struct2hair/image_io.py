"""Portrait, trimap and mask inputs, decoded safely.

Every loader accepts a path, the encoded bytes, a binary file object, a
:class:`PIL.Image.Image` or an already-decoded numpy array, so that the CLI, the
library and the web service share one decoding path.  Encoded images are checked
against a pixel budget from their *header*, before any pixel is decoded, so that a
decompression bomb (a tiny PNG claiming 50,000 x 50,000 pixels) fails fast with
:class:`~struct2hair.errors.ImageTooLargeError` instead of allocating gigabytes.

Trimap convention (thesis §4.1.1, Fig. 4.1): 0 = background, 255 = hair (sure
foreground), anything else = unknown (to be solved by matting).
"""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from .errors import ImageError, ImageTooLargeError, InputError, NoHairError
from .masks import MASK_THRESHOLD, mask_coverage

__all__ = [
    "DEFAULT_MAX_PIXELS",
    "TRIMAP_BACKGROUND",
    "TRIMAP_UNKNOWN",
    "TRIMAP_HAIR",
    "load_portrait",
    "load_trimap",
    "load_mask",
    "mask_to_trimap",
    "padding_bars",
]

DEFAULT_MAX_PIXELS = 40_000_000
TRIMAP_BACKGROUND = 0
TRIMAP_UNKNOWN = 128
TRIMAP_HAIR = 255

# A trimap saved as JPEG has values a few levels off 0 and 255; they still mean
# "sure background" and "sure hair" rather than "unknown".
_TRIMAP_TOLERANCE = 16

_SUPPORTED_FORMATS = ("JPEG", "PNG", "WEBP", "PPM", "BMP", "TIFF", "MPO")


def _describe(source) -> str:
    if isinstance(source, (str, os.PathLike)):
        return str(source)
    if isinstance(source, (bytes, bytearray, memoryview)):
        return f"<{len(source)} bytes>"
    return f"<{type(source).__name__}>"


def _open_encoded(source, max_pixels: int) -> Image.Image:
    """Open an encoded image lazily and check its header size against ``max_pixels``."""
    what = _describe(source)
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.is_file():
            raise ImageError(f"{path}: no such image file", code="not_found")
        data = path.read_bytes()
    elif isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
    elif hasattr(source, "read"):
        data = source.read()
        if not isinstance(data, (bytes, bytearray)):
            raise ImageError(f"{what}: file object must be opened in binary mode")
        data = bytes(data)
    else:
        raise ImageError(
            f"cannot read an image from a {type(source).__name__}; "
            "give a path, bytes, a binary file, a PIL image or a numpy array"
        )
    if len(data) == 0:
        raise ImageError(f"{what}: the image file is empty")
    try:
        # Our own header check below replaces PIL's bomb guard; silence its warning
        # and turn its hard error (for > 2x its limit) into ours.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            img = Image.open(io.BytesIO(data))
    except Image.DecompressionBombError as exc:
        raise ImageTooLargeError(
            f"{what}: the image header claims more pixels than allowed ({exc})",
            details={"max_pixels": int(max_pixels)},
        ) from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise ImageError(f"{what}: not a readable image ({exc})") from None
    width, height = img.size
    if width * height > max_pixels:
        raise ImageTooLargeError(
            f"{what}: {width}x{height} = {width * height:,} pixels exceeds the limit of "
            f"{max_pixels:,} pixels",
            details={"width": width, "height": height, "max_pixels": int(max_pixels)},
        )
    if width == 0 or height == 0:
        raise ImageError(f"{what}: the image has no pixels ({width}x{height})")
    if img.format not in _SUPPORTED_FORMATS:
        raise ImageError(
            f"{what}: unsupported image format {img.format}; use JPEG, PNG or WebP"
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            img.load()
    except Image.DecompressionBombError as exc:
        raise ImageTooLargeError(f"{what}: {exc}") from None
    except (OSError, SyntaxError, ValueError, EOFError) as exc:
        raise ImageError(f"{what}: the image data is truncated or corrupt ({exc})") from None
    try:
        img = ImageOps.exif_transpose(img)
    except Exception:  # a malformed EXIF block must not reject an otherwise fine image
        pass
    return img


def _to_8bit(img: Image.Image) -> Image.Image:
    """Map 16-bit and 32-bit integer / float modes to 8-bit grey, keep the others."""
    if img.mode in ("I;16", "I;16B", "I;16L", "I"):
        arr = np.asarray(img, dtype=np.float64)
        peak = 65535.0 if img.mode.startswith("I;16") or arr.max() > 255 else 255.0
        return Image.fromarray(np.clip(arr / peak * 255.0 + 0.5, 0, 255).astype(np.uint8))
    if img.mode == "F":
        arr = np.asarray(img, dtype=np.float64)
        return Image.fromarray(np.clip(arr * _float_scale(arr) + 0.5, 0, 255).astype(np.uint8))
    return img


#: A float image whose maximum is at most this is in [0, 1] (a bicubic resize of a
#: [0, 1] image overshoots to ~1.1); above it, in [0, 255].  Reading an overshooting
#: [0, 1] image as 0-255 would return it nearly black.
_UNIT_FLOAT_MAX = 1.5


def _float_scale(arr: np.ndarray) -> float:
    """Factor taking a float image to 0-255: 255 for a [0, 1] image, 1 for a [0, 255] one."""
    return 255.0 if float(np.max(arr)) <= _UNIT_FLOAT_MAX else 1.0


def _array_to_uint8(arr: np.ndarray, what: str) -> np.ndarray:
    if arr.dtype == np.uint8:
        return arr
    if arr.dtype == bool:
        return arr.astype(np.uint8) * 255
    if np.issubdtype(arr.dtype, np.floating):
        if not np.all(np.isfinite(arr)):
            raise ImageError(f"{what}: the image array contains NaN or infinite values")
        scale = _float_scale(arr)
        # Resampling over- and undershoot (a few per cent of the range) is clipped.
        lo, hi = float(arr.min()) * scale, float(arr.max()) * scale
        if lo < -0.5 * 255 or hi > 1.5 * 255:
            raise ImageError(f"{what}: float pixel values must lie in [0, 1] or [0, 255], "
                             f"got {lo / scale:g}..{hi / scale:g}")
        return np.clip(arr * scale + 0.5, 0, 255).astype(np.uint8)
    if arr.dtype == np.uint16:
        return (arr >> 8).astype(np.uint8)
    if np.issubdtype(arr.dtype, np.integer):
        if arr.min() < 0 or arr.max() > 255:
            raise ImageError(f"{what}: integer pixel values must lie in [0, 255]")
        return arr.astype(np.uint8)
    raise ImageError(f"{what}: unsupported pixel type {arr.dtype}")


def _decode(source, max_pixels: int) -> tuple[np.ndarray, bool]:
    """Decode ``source`` to a uint8 array (H, W) or (H, W, C); also say if it has alpha."""
    if not isinstance(max_pixels, (int, np.integer)) or max_pixels <= 0:
        raise InputError(f"max_pixels must be a positive integer, got {max_pixels!r}")
    what = _describe(source)
    if isinstance(source, np.ndarray):
        arr = source
        if arr.ndim == 3 and arr.shape[2] == 1:
            arr = arr[:, :, 0]
        if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] not in (3, 4)):
            raise ImageError(
                f"{what}: an image array must have shape (H, W), (H, W, 3) or (H, W, 4), "
                f"got {arr.shape}"
            )
        if arr.shape[0] == 0 or arr.shape[1] == 0:
            raise ImageError(f"{what}: the image has no pixels {arr.shape}")
        if arr.shape[0] * arr.shape[1] > max_pixels:
            raise ImageTooLargeError(
                f"{what}: {arr.shape[1]}x{arr.shape[0]} pixels exceeds the limit of "
                f"{max_pixels:,} pixels"
            )
        arr = _array_to_uint8(np.asarray(arr), what)
        return np.ascontiguousarray(arr), arr.ndim == 3 and arr.shape[2] == 4
    if isinstance(source, Image.Image):
        img = source
        if img.size[0] * img.size[1] > max_pixels:
            raise ImageTooLargeError(
                f"{what}: {img.size[0]}x{img.size[1]} pixels exceeds the limit of "
                f"{max_pixels:,} pixels"
            )
    else:
        img = _open_encoded(source, max_pixels)
    img = _to_8bit(img)
    has_alpha = img.mode in ("RGBA", "LA", "PA") or (
        img.mode == "P" and "transparency" in img.info
    )
    if img.mode == "P":
        img = img.convert("RGBA" if has_alpha else "RGB")
    elif img.mode == "PA":
        img = img.convert("RGBA")
    elif img.mode not in ("L", "LA", "RGB", "RGBA"):
        img = img.convert("RGB")
    arr = np.asarray(img)
    if img.mode == "LA":
        arr = np.dstack([arr[:, :, 0]] * 3 + [arr[:, :, 1]])
    return np.ascontiguousarray(arr), has_alpha


def load_portrait(source, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    """Load a portrait as an RGB image.

    Parameters
    ----------
    source : str, Path, bytes, binary file, PIL.Image.Image or ndarray
        The portrait: a JPEG, PNG or WebP file (8-bit grey, colour, palette or with
        alpha; 16-bit is scaled to 8-bit) or a decoded array (H, W), (H, W, 3) or
        (H, W, 4) of uint8 or floats in [0, 1].
    max_pixels : int, optional
        Largest accepted ``width * height``, checked from the file header before
        decoding.

    Returns
    -------
    image : ndarray, shape (H, W, 3), uint8
        RGB pixels, rotated upright according to the EXIF orientation tag; an alpha
        channel is dropped.

    Raises
    ------
    ImageTooLargeError
        If the image has more than ``max_pixels`` pixels.
    ImageError
        If ``source`` is not an image, is empty, truncated or of an unsupported type.

    References
    ----------
    Thesis §4.1 (the portrait is the single input of the pipeline).

    Examples
    --------
    >>> import numpy as np
    >>> load_portrait(np.zeros((4, 6), np.uint8)).shape
    (4, 6, 3)
    """
    arr, _ = _decode(source, max_pixels)
    if arr.ndim == 2:
        return np.repeat(arr[:, :, None], 3, axis=2)
    return np.ascontiguousarray(arr[:, :, :3])


def _check_shape(arr: np.ndarray, shape, what: str, kind: str) -> None:
    if shape is None:
        return
    shape = tuple(int(s) for s in tuple(shape)[:2])
    if arr.shape[:2] != shape:
        raise ImageError(
            f"{what}: the {kind} is {arr.shape[1]}x{arr.shape[0]} pixels but the portrait is "
            f"{shape[1]}x{shape[0]}; they must have the same size",
            details={"expected": list(shape), "got": list(arr.shape[:2])},
        )


def _grey(arr: np.ndarray) -> np.ndarray:
    if arr.ndim == 2:
        return arr
    return cv2.cvtColor(np.ascontiguousarray(arr[:, :, :3]), cv2.COLOR_RGB2GRAY)


def load_trimap(source, shape=None, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    """Load a hair trimap.

    Parameters
    ----------
    source : str, Path, bytes, binary file, PIL.Image.Image or ndarray
        Grey (or colour, converted to grey) image: 0 = background, 255 = hair, any
        other value = unknown.  Values within 16 levels of 0 or 255 count as 0 or 255
        (JPEG-compressed trimaps).
    shape : tuple of int, optional
        ``(H, W)`` (or the portrait's full shape) the trimap must match.
    max_pixels : int, optional
        Largest accepted pixel count.

    Returns
    -------
    trimap : ndarray, shape (H, W), uint8
        Values in {0, 128, 255} (background, unknown, hair).

    Raises
    ------
    ImageError
        If the trimap cannot be decoded or its size differs from ``shape`` (the
        message gives both sizes).
    NoHairError
        If no pixel is marked as hair.

    References
    ----------
    Thesis §4.1.1, Fig. 4.1 and 4.2(b).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.zeros((4, 4), np.uint8); t[1:3, 1:3] = 255; t[0, 0] = 100
    >>> np.unique(load_trimap(t, (4, 4))).tolist()
    [0, 128, 255]
    """
    what = _describe(source)
    arr, _ = _decode(source, max_pixels)
    grey = _grey(arr)
    _check_shape(grey, shape, what, "trimap")
    trimap = np.full(grey.shape, TRIMAP_UNKNOWN, np.uint8)
    trimap[grey < _TRIMAP_TOLERANCE] = TRIMAP_BACKGROUND
    trimap[grey > 255 - _TRIMAP_TOLERANCE] = TRIMAP_HAIR
    if not np.any(trimap == TRIMAP_HAIR):
        raise NoHairError(
            f"{what}: the trimap marks no pixel as hair (value 255); mark the sure hair in white"
        )
    return trimap


def load_mask(source, shape=None, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    """Load a binary or soft hair mask.

    Parameters
    ----------
    source : str, Path, bytes, binary file, PIL.Image.Image or ndarray
        A grey image (0 = no hair, 255 = hair, in-between = partial coverage), an
        RGBA image whose alpha channel is the coverage (when the alpha is not
        constant), or an array; values follow :func:`~struct2hair.masks.mask_coverage`
        (bool, 0/1, 0/255 or float alpha all mean the same mask).
    shape : tuple of int, optional
        ``(H, W)`` the mask must match.
    max_pixels : int, optional
        Largest accepted pixel count.

    Returns
    -------
    mask : ndarray, shape (H, W), float32
        Hair coverage in [0, 1].

    Raises
    ------
    ImageError
        If the mask cannot be decoded or its size differs from ``shape``.

    References
    ----------
    Thesis §4.1.1 (the matte alpha of eq. 4.1).

    Examples
    --------
    >>> import numpy as np
    >>> load_mask(np.array([[0, 255]], np.uint8)).tolist()
    [[0.0, 1.0]]
    """
    what = _describe(source)
    if isinstance(source, np.ndarray) and source.ndim == 2:
        # Arrays follow the one mask convention (bool, 0/1, 0/255, float alpha).
        mask = mask_coverage(source, what=f"{what}: the mask")
    else:
        arr, has_alpha = _decode(source, max_pixels)
        if has_alpha and arr[:, :, 3].min() != arr[:, :, 3].max():
            coverage = arr[:, :, 3]
        else:
            coverage = _grey(arr)
        mask = mask_coverage(coverage, what=f"{what}: the mask")
    _check_shape(mask, shape, what, "mask")
    return mask


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def mask_to_trimap(mask, band_px: int | None = None, *, allow_thin: bool = False) -> np.ndarray:
    """Turn a (soft) hair mask into a trimap with an unknown band along its border.

    The mask is thresholded at 0.5; its erosion by ``band_px`` is sure hair, the
    outside of its dilation by ``band_px`` is sure background, and the band between,
    plus every clearly partial pixel (0.05 < mask < 0.95), is unknown.

    Parameters
    ----------
    mask : array_like, shape (H, W)
        Bool, 0/1, 0/255 or float alpha (:func:`~struct2hair.masks.mask_coverage`).
    band_px : int, optional
        Half-width of the unknown band, in pixels.  Default: 2 % of the smaller
        image side, between 3 and 25 pixels.
    allow_thin : bool, optional
        Return the trimap even when no sure hair survives the erosion (it then has no
        sure hair; the caller marks some).  Default: raise.

    Returns
    -------
    trimap : ndarray, shape (H, W), uint8
        Values in {0, 128, 255}.

    Raises
    ------
    NoHairError
        If the mask is empty, or so thin that no sure hair survives the erosion (unless
        ``allow_thin``).

    References
    ----------
    Thesis §4.1.1, Fig. 4.1 (trimap: sure foreground, unknown, sure background).

    Examples
    --------
    >>> import numpy as np
    >>> m = np.zeros((40, 40), np.float32); m[10:30, 10:30] = 1
    >>> t = mask_to_trimap(m, band_px=3)
    >>> int(t[20, 20]), int(t[10, 10]), int(t[0, 0])
    (255, 128, 0)
    """
    m = mask_coverage(mask)
    if band_px is None:
        band_px = int(np.clip(round(0.02 * min(m.shape)), 3, 25))
    if band_px < 1:
        raise InputError(f"band_px must be at least 1 pixel, got {band_px}")
    hard = (m >= MASK_THRESHOLD).astype(np.uint8)
    if not hard.any():
        raise NoHairError("the hair mask is empty: no pixel has coverage of 0.5 or more")
    kernel = _disk(int(band_px))
    sure = cv2.erode(hard, kernel, borderType=cv2.BORDER_REPLICATE).astype(bool)
    maybe = cv2.dilate(hard, kernel, borderType=cv2.BORDER_REPLICATE).astype(bool)
    partial = (m > 0.05) & (m < 0.95)
    sure &= ~partial
    if not sure.any() and not allow_thin:
        raise NoHairError(
            f"the hair mask is too thin: nothing is left after eroding it by {band_px} pixels"
        )
    trimap = np.full(m.shape, TRIMAP_BACKGROUND, np.uint8)
    trimap[maybe | partial] = TRIMAP_UNKNOWN
    trimap[sure] = TRIMAP_HAIR
    return trimap


#: A padding bar is one colour: every channel within this many levels of the colour at
#: the image's edge (JPEG ringing stays within a few).
_BAR_TOLERANCE = 6
#: The bar ends on a straight line (level, or slanted where the photo was rotated
#: before padding): its extent from the edge, per column (row), fits a line within this
#: many pixels at this share of the columns (rows); JPEG frays an edge by a few (HairNet
#: 2's slanted bars: 4 px).  A plain background above a head is one colour too, but it
#: ends on the head's curve, or nowhere beside it (no bar on the 38 tune-set renders).
_BAR_LINE_PX, _BAR_LINE_SHARE = 4.0, 0.9
#: A bar covers at least 1 % and at most 30 % of the image's side (mean extent).
_BAR_MIN_SHARE, _BAR_MAX_SHARE = 0.01, 0.3


def padding_bars(image) -> np.ndarray:
    """The letterbox or pillarbox bars a photo was padded with, as a mask.

    A bar is, at one image edge, the pixels of the edge's colour (within
    :data:`_BAR_TOLERANCE` levels) reached from that edge along each column (row), when
    those extents lie on one straight line (:data:`_BAR_LINE_PX`,
    :data:`_BAR_LINE_SHARE`) and cover 1-30 % of that side.  The photo shows nothing
    there: hair that a reconstruction hangs over a bar is neither confirmed nor refuted
    (:func:`~struct2hair.retrieval.rank_hairstyles`' ``unseen``).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8

    Returns
    -------
    ndarray, shape (H, W), bool
        True on the bars; all False for a photo without.

    Raises
    ------
    ImageError
        If ``image`` is not an (H, W, 3) array.

    Examples
    --------
    >>> img = np.random.default_rng(0).integers(0, 256, (100, 80, 3), dtype=np.uint8)
    >>> img[:10] = 0
    >>> m = padding_bars(img)
    >>> int(m.sum()), bool(m[:10].all())
    (800, True)
    """
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ImageError(f"the portrait must be an (H, W, 3) image, got shape {arr.shape}")
    arr = arr.astype(np.int16)
    h, w = arr.shape[:2]

    def extent(lines: np.ndarray) -> np.ndarray | None:
        """Bar extent per line across ``lines`` (n_deep, n_across, 3) from index 0."""
        colour = np.median(lines[0], axis=0)
        same = np.abs(lines - colour).max(axis=2) <= _BAR_TOLERANCE
        depth = np.where(same.all(axis=0), len(lines), np.argmin(same, axis=0))
        if not (_BAR_MIN_SHARE * len(lines) <= depth.mean() <= _BAR_MAX_SHARE * len(lines)):
            return None
        x = np.arange(len(depth), dtype=np.float64)
        fit = np.polyval(np.polyfit(x, depth.astype(np.float64), 1), x)
        if (np.abs(depth - fit) <= _BAR_LINE_PX).mean() < _BAR_LINE_SHARE:
            return None
        return np.minimum(depth, np.ceil(fit + _BAR_LINE_PX)).astype(np.int64)

    out = np.zeros((h, w), bool)
    rows, cols = np.arange(h)[:, None], np.arange(w)[None, :]
    for lines, mark in ((arr, lambda e: rows < e[None, :]),
                        (arr[::-1], lambda e: rows >= h - e[None, :]),
                        (arr.transpose(1, 0, 2), lambda e: cols < e[:, None]),
                        (arr.transpose(1, 0, 2)[::-1], lambda e: cols >= w - e[:, None])):
        e = extent(lines)
        if e is not None:
            out |= mark(e)
    return out
