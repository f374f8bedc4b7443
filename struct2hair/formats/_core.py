"""The codec table every format module registers into, and the checks they share.

A codec is the pair of functions that turn :class:`~struct2hair.strands.Strands` into
the bytes of one file format and back, plus what the format can hold (a head mesh, a
colour).  Each ``struct2hair.formats.<codec>`` module builds its :class:`Codec` and
calls :func:`register`; :mod:`struct2hair.formats` dispatches every ``read_*`` /
``write_*`` by extension through :data:`LOADERS` (trimesh's ``exchange/`` pattern, where
each module's ``_*_loaders`` dict is merged into one table).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError
from ..strands import Strands

__all__ = [
    "Codec",
    "LOADERS",
    "register",
    "codec_for",
    "DEFAULT_HAIR_COLOR",
    "DEFAULT_HAIR_WIDTH",
    "DEFAULT_TIP_RATIO",
    "head_arrays",
    "taper_widths",
    "along_strand",
    "segment_pairs",
]

#: Hair base colour (linear RGB) written where a format stores one and none is given.
DEFAULT_HAIR_COLOR = (0.23, 0.14, 0.08)
#: Strand width / thickness at the root, metres (a human hair is ≈ 80 µm).
DEFAULT_HAIR_WIDTH = 8e-5
#: Tip width as a fraction of the root width for the root→tip taper.
DEFAULT_TIP_RATIO = 0.3


@dataclass(frozen=True)
class Codec:
    """One file format.

    Attributes
    ----------
    ext : str
        Canonical extension with its dot, e.g. ``".glb"``.
    content_type : str
        MIME type to serve the bytes with.
    encode : callable
        ``encode(strands, *, head=None, color=None, **options) -> bytes``; ``color`` is
        an sRGB triple in [0, 1] (already parsed) or None; unknown options raise.
    decode : callable
        ``decode(buf: bytes) -> Strands``.
    decode_with_head : callable or None
        ``decode_with_head(buf) -> (Strands, (vertices, faces) or None)`` where the format
        can hold a head mesh.
    read_color : callable or None
        ``read_color(buf) -> sRGB triple or None`` where the format stores a colour.
    aliases : tuple of str
        Other extensions that mean this format (``.usd`` for ``.usdc``).
    """

    ext: str
    content_type: str
    encode: Callable[..., bytes]
    decode: Callable[[bytes], Strands]
    decode_with_head: Callable | None = None
    read_color: Callable | None = None
    aliases: tuple[str, ...] = ()

    @property
    def holds_head(self) -> bool:
        return self.decode_with_head is not None


#: Extension -> codec, in registration order (which is the order of ``FORMATS``).
LOADERS: dict[str, Codec] = {}
_ALIASES: dict[str, str] = {}


def register(codec: Codec) -> Codec:
    """Add ``codec`` to :data:`LOADERS` (a module registers its codec on import)."""
    LOADERS[codec.ext] = codec
    for alias in codec.aliases:
        _ALIASES[alias] = codec.ext
    return codec


def normalise_format(fmt: str) -> str:
    """``"glb"``, ``".GLB"`` -> ``".glb"``; FormatError for anything not registered."""
    text = str(fmt).strip().lower()
    ext = text if text.startswith(".") else "." + text
    ext = _ALIASES.get(ext, ext)
    if ext not in LOADERS:
        raise FormatError(
            f"unknown hair file format {fmt!r}; expected one of {', '.join(LOADERS)}",
            code="unknown_format",
        )
    return ext


def path_format(path) -> str:
    """The canonical extension of ``path`` (see :func:`normalise_format`)."""
    suffix = Path(path).suffix
    if not suffix:
        raise FormatError(
            f"cannot tell the hair format of {str(path)!r}: no extension (expected one of "
            f"{', '.join(LOADERS)})",
            code="unknown_format",
        )
    return normalise_format(suffix)


def codec_for(fmt_or_path, *, is_path: bool = False) -> Codec:
    """The registered codec of an extension (``"glb"``) or, with ``is_path``, a file name."""
    return LOADERS[path_format(fmt_or_path) if is_path else normalise_format(fmt_or_path)]


def check_strands(strands: Strands) -> Strands:
    """``strands`` if it is a 3-D :class:`Strands` store, else InputError."""
    if not isinstance(strands, Strands):
        raise InputError(f"expected a Strands object, got {type(strands).__name__}")
    if strands.dim != 3:
        raise InputError(f"hair files store 3-D strands, got {strands.dim}-D strands")
    return strands


def strands_or_format_error(points, offsets, what: str) -> Strands:
    """Build a Strands store, turning its validation errors into FormatError."""
    points = np.asarray(points)
    if points.size and not np.isfinite(points).all():
        bad = int(np.flatnonzero(~np.isfinite(points).all(axis=1))[0])
        raise FormatError(f"{what}: point {bad} has a NaN or infinite coordinate")
    try:
        return Strands(points, offsets)
    except InputError as exc:
        raise FormatError(f"{what}: {exc.message}") from exc


def read_bytes(path) -> bytes:
    """The bytes of a file; FormatError for a directory."""
    path = Path(path)
    if path.is_dir():
        raise FormatError(f"{path} is a directory, not a hair file")
    return path.read_bytes()


def taper_widths(strands: Strands, root_width: float = DEFAULT_HAIR_WIDTH,
                 tip_ratio: float = DEFAULT_TIP_RATIO) -> np.ndarray:
    """Per-point strand widths tapering linearly from the root to the tip.

    Parameters
    ----------
    strands : Strands
    root_width : float, optional
        Width at the root, metres.
    tip_ratio : float, optional
        Width at the tip as a fraction of ``root_width``, in (0, 1].

    Returns
    -------
    ndarray (P,) float32
        Width of every point, metres: ``root_width * (1 - (1 - tip_ratio) * t)`` with
        ``t`` the point's index along its strand over (count - 1); one-point strands get
        ``root_width``.

    Raises
    ------
    InputError
        If ``root_width`` is not positive or ``tip_ratio`` is outside (0, 1].
    """
    if not np.isfinite(root_width) or root_width <= 0:
        raise InputError(f"root width must be a positive number of metres, got {root_width}")
    if not np.isfinite(tip_ratio) or not 0 < tip_ratio <= 1:
        raise InputError(f"tip_ratio must be in (0, 1], got {tip_ratio}")
    t = along_strand(strands)
    return (root_width * (1.0 - (1.0 - tip_ratio) * t)).astype(np.float32)


def along_strand(strands: Strands) -> np.ndarray:
    """(P,) float64 position of every point along its strand: 0 at the root, 1 at the tip
    (by index, which is by length for evenly resampled strands; 0 for one-point strands)."""
    counts = strands.counts
    strand_of = np.repeat(np.arange(strands.n_strands), counts)
    local = np.arange(strands.n_points) - strands.offsets[:-1][strand_of]
    return local / np.maximum(counts[strand_of] - 1, 1)


def reject_options(fmt: str, options: dict) -> None:
    """InputError naming the options a format does not take."""
    if options:
        raise InputError(f"the {fmt} writer takes no option {', '.join(sorted(options))}")


def head_arrays(head) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices (V, 3) float32 and triangle faces (F, 3) uint32 of a head.

    Parameters
    ----------
    head : Head, (vertices, faces) or None
        A :class:`struct2hair.head.Head`, anything with ``vertices`` and ``faces``
        attributes (e.g. ``trimesh.Trimesh``), or a ``(vertices, faces)`` pair.

    Returns
    -------
    tuple of ndarray or None
        ``None`` when ``head`` is ``None``.

    Raises
    ------
    InputError
        If the arrays are not (V, 3) finite vertices and (F, 3) in-range faces.
    """
    if head is None:
        return None
    if hasattr(head, "vertices") and hasattr(head, "faces"):
        vertices, faces = head.vertices, head.faces
    else:
        try:
            vertices, faces = head
        except (TypeError, ValueError) as exc:
            raise InputError("head must be a Head, a mesh or a (vertices, faces) pair") from exc
    v = np.ascontiguousarray(vertices, dtype=np.float32)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise InputError(f"head vertices must have shape (V, 3) with V > 0, got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise InputError(f"head faces must be triangles of shape (F, 3), got {f.shape}")
    if not np.isfinite(v).all():
        raise InputError("head vertices contain NaN or infinite coordinates")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise InputError(f"head faces index vertices outside 0..{v.shape[0] - 1}")
    return v, np.ascontiguousarray(f, dtype=np.uint32)


def segment_pairs(strands: Strands) -> np.ndarray:
    """(segments, 2) int64 0-based point-index pairs of every strand segment, in order.

    A one-point strand becomes the degenerate pair ``(i, i)`` so that it survives formats
    made of line segments (glTF ``LINES``, OBJ ``l`` records).
    """
    counts = strands.counts
    n_seg = np.maximum(counts - 1, 1)
    seg_strand = np.repeat(np.arange(strands.n_strands), n_seg)
    local = np.arange(int(n_seg.sum())) - np.repeat(np.cumsum(n_seg) - n_seg, n_seg)
    start = strands.offsets[:-1][seg_strand] + local
    return np.stack([start, np.where(counts[seg_strand] > 1, start + 1, start)], axis=1)
