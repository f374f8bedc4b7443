"""cyHair ``.hair`` files (Cem Yuksel's hair model format): points, per-point
thickness (the root→tip taper), transparency and colour."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError
from ..strands import Strands
from ._core import (
    DEFAULT_HAIR_COLOR,
    DEFAULT_HAIR_WIDTH,
    DEFAULT_TIP_RATIO,
    Codec,
    along_strand,
    check_strands,
    read_bytes,
    register,
    reject_options,
    strands_or_format_error,
    taper_widths,
)
from .color import linear_to_srgb, parse_color, srgb_to_linear

__all__ = ["read_hair", "write_hair"]

_HAIR_HEADER = struct.Struct("<4sIIIIff3f88s")  # 128 bytes
_HAIR_SEGMENTS, _HAIR_POINTS, _HAIR_THICKNESS, _HAIR_TRANSPARENCY, _HAIR_COLOR = (
    1, 2, 4, 8, 16)
_HAIR_MAX_POINTS_PER_STRAND = 65536  # uint16 segment counts


def _decode_hair(buf: bytes) -> tuple[Strands, dict]:
    n_bytes = len(buf)
    if n_bytes < _HAIR_HEADER.size:
        raise FormatError(
            f".hair file too short: {n_bytes} bytes, the header alone is {_HAIR_HEADER.size}"
        )
    (signature, n_hairs, n_points, flags, d_segments, d_thickness, d_transparency,
     *d_color_and_info) = _HAIR_HEADER.unpack_from(buf, 0)
    d_color, info = d_color_and_info[:3], d_color_and_info[3]
    if signature != b"HAIR":
        raise FormatError(f".hair signature is {signature!r} at byte offset 0, expected b'HAIR'")
    if not flags & _HAIR_POINTS:
        raise FormatError(".hair file has no points array (flag bit 1 is clear): nothing to read")
    sizes = [
        ("segments", _HAIR_SEGMENTS, 2 * n_hairs),
        ("points", _HAIR_POINTS, 12 * n_points),
        ("thickness", _HAIR_THICKNESS, 4 * n_points),
        ("transparency", _HAIR_TRANSPARENCY, 4 * n_points),
        ("color", _HAIR_COLOR, 12 * n_points),
    ]
    needed = _HAIR_HEADER.size + sum(size for _, bit, size in sizes if flags & bit)
    if needed > n_bytes:
        raise FormatError(
            f".hair header declares {n_hairs} hairs and {n_points} points (flags {flags:#x}) "
            f"needing {needed} bytes, but the file has {n_bytes}"
        )
    arrays: dict[str, np.ndarray] = {}
    pos = _HAIR_HEADER.size
    for name, bit, size in sizes:
        if flags & bit:
            dtype = "<u2" if name == "segments" else "<f4"
            arrays[name] = np.frombuffer(buf, dtype=dtype, count=size // np.dtype(dtype).itemsize,
                                         offset=pos)
            pos += size
    if "segments" in arrays:
        counts = arrays["segments"].astype(np.int64) + 1
    else:
        counts = np.full(n_hairs, int(d_segments) + 1, dtype=np.int64)
    if int(counts.sum()) != n_points:
        raise FormatError(
            f".hair segment counts imply {int(counts.sum())} points but the header declares "
            f"{n_points} (byte offset 8)"
        )
    points = arrays["points"].reshape(-1, 3)
    strands = strands_or_format_error(points, np.concatenate([[0], np.cumsum(counts)]), ".hair")
    attributes: dict = {
        "default_segments": int(d_segments),
        "default_thickness": float(d_thickness),
        "default_transparency": float(d_transparency),
        "default_color": tuple(float(c) for c in d_color),
        "info": info.split(b"\0", 1)[0].decode("utf-8", errors="replace"),
    }
    for name in ("thickness", "transparency", "color"):
        if name in arrays:
            values = arrays[name].reshape(n_points, 3) if name == "color" else arrays[name]
            if not np.isfinite(values).all():
                raise FormatError(f".hair {name} array contains NaN or infinite values")
            attributes[name] = values.astype(np.float32)
    return strands, attributes


def _per_point(values, strands: Strands, name: str, width: int) -> np.ndarray:
    arr = np.asarray(values, dtype="<f4")
    shape = (strands.n_points,) if width == 1 else (strands.n_points, width)
    if arr.shape != shape:
        raise InputError(f"{name} must have shape {shape} (one per point), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"{name} contains NaN or infinite values")
    return arr


#: The optional per-point arrays of a .hair file, in file order: name, flag, values each.
_HAIR_CHANNELS = (("thickness", _HAIR_THICKNESS, 1), ("transparency", _HAIR_TRANSPARENCY, 1),
                  ("color", _HAIR_COLOR, 3))


def _uniform_value(values, width: int):
    """The header default a channel given as one value for every point stands for.

    A number for thickness and transparency, a colour (``"#rrggbb"`` or sRGB triple) for
    ``color`` (converted to linear RGB); ``None`` when ``values`` are per point.
    """
    if width == 1:
        return float(values) if np.ndim(values) == 0 else None
    if isinstance(values, str) or np.ndim(values) == 1:
        return tuple(float(c) for c in srgb_to_linear(parse_color(values)))
    return None


def _encode_hair(strands: Strands, thickness=None, color=None, transparency=None,
                 info: str = "struct2hair") -> bytes:
    check_strands(strands)
    counts = strands.counts
    if counts.size and int(counts.max()) > _HAIR_MAX_POINTS_PER_STRAND:
        worst = int(np.argmax(counts))
        raise InputError(
            f"strand {worst} has {int(counts[worst])} points; the .hair format stores at most "
            f"{_HAIR_MAX_POINTS_PER_STRAND} per strand (uint16 segment counts): resample it"
        )
    if strands.n_points >= 2**32:
        raise InputError("too many points for the .hair uint32 point count")
    flags = _HAIR_SEGMENTS | _HAIR_POINTS
    defaults = {"thickness": DEFAULT_HAIR_WIDTH, "transparency": 0.0,
                "color": DEFAULT_HAIR_COLOR}
    given = {"thickness": thickness, "transparency": transparency, "color": color}
    blocks = [(counts - 1).astype("<u2").tobytes(), strands.points.astype("<f4").tobytes()]
    for name, flag, width in _HAIR_CHANNELS:  # the file's order of the optional arrays
        if given[name] is None:
            continue
        value = _uniform_value(given[name], width)
        if value is not None:
            defaults[name] = value
        else:
            flags |= flag
            blocks.append(_per_point(given[name], strands, name, width).tobytes())
    d_thickness, d_transparency, d_color = (defaults[k] for k in
                                            ("thickness", "transparency", "color"))
    info_bytes = info.encode("utf-8")[:87]
    d_segments = int(counts[0]) - 1 if counts.size and np.all(counts == counts[0]) else 0
    header = _HAIR_HEADER.pack(b"HAIR", strands.n_strands, strands.n_points, flags,
                               d_segments, d_thickness, d_transparency, *d_color, info_bytes)
    return header + b"".join(blocks)


def read_hair(path, return_attributes: bool = False):
    """Read a cyHair ``.hair`` file (Cem Yuksel's hair model format).

    Layout (little-endian): a 128-byte header — ``b"HAIR"``, ``uint32`` hair count,
    ``uint32`` point count, ``uint32`` flags (bit 0 segments, 1 points, 2 thickness,
    3 transparency, 4 colour arrays present), ``uint32`` default segments, ``float32``
    default thickness, default transparency, default colour (3 floats), 88-byte info
    string — then the present arrays in that order: ``uint16`` segments per hair
    (points − 1), ``float32`` × 3 points, ``float32`` thickness per point, ``float32``
    transparency per point, ``float32`` × 3 colour per point.  Without a segments array
    every hair has the default segment count.

    Parameters
    ----------
    path : str or Path
        The ``.hair`` file.
    return_attributes : bool, optional
        Also return a dict with ``default_segments``, ``default_thickness``,
        ``default_transparency``, ``default_color``, ``info`` and, when present in the
        file, the per-point arrays ``thickness`` (P,), ``transparency`` (P,) and
        ``color`` (P, 3).

    Returns
    -------
    Strands or (Strands, dict)

    Raises
    ------
    FormatError
        On a wrong signature, a missing points array, counts that need more bytes than
        the file has, segment counts that disagree with the point count, or NaN.

    References
    ----------
    C. Yuksel, HAIR file format, http://www.cemyuksel.com/research/hairmodels/

    Examples
    --------
    >>> import tempfile, pathlib
    >>> s = Strands.from_list([[[0, 0, 0], [0, 1, 0]]])
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.hair"
    >>> write_hair(p, s, thickness=[1e-4, 5e-5])
    >>> read_hair(p, return_attributes=True)[1]["thickness"].tolist()
    [9.999999747378752e-05, 4.999999873689376e-05]
    """
    strands, attributes = _decode_hair(read_bytes(path))
    return (strands, attributes) if return_attributes else strands


def write_hair(path, strands: Strands, *, thickness=None, color=None, transparency=None,
               info: str = "struct2hair") -> None:
    """Write strands as a cyHair ``.hair`` file (see :func:`read_hair`).

    Segments and points are always written.  ``thickness`` / ``transparency`` given
    as a scalar become the header default, as a (P,) array a per-point array;
    ``color`` as ``'#rrggbb'`` or 3 sRGB floats the default colour (stored linear), as
    (P, 3) a per-point array of linear RGB.  Without them the defaults are
    ``DEFAULT_HAIR_WIDTH`` (metres), 0 and ``DEFAULT_HAIR_COLOR`` (linear).

    Parameters
    ----------
    path : str or Path
        Output file.
    strands : Strands
        3-D strands with at most 65,536 points each.
    thickness, transparency : float or array_like (P,), optional
    color : str, array_like (3,) or (P, 3), optional
        sRGB hair colour (``'#rrggbb'`` or floats in [0, 1]) or per-point linear RGB.
    info : str, optional
        Free text for the 88-byte info field (truncated to 87 UTF-8 bytes).

    Raises
    ------
    InputError
        If a strand has more than 65,536 points or an attribute has the wrong shape.
    """
    Path(path).write_bytes(_encode_hair(strands, thickness, color, transparency, info))


def _root_to_tip(strands: Strands, root, tip) -> np.ndarray:
    """Per-point linear colours blending ``root`` into ``tip`` (both linear RGB)."""
    t = along_strand(strands)
    return (np.asarray(root)[None] * (1 - t[:, None]) + np.asarray(tip)[None] * t[:, None])


def _encode(strands, *, head=None, color=None, tip_color=None, width=DEFAULT_HAIR_WIDTH,
            tip_ratio=DEFAULT_TIP_RATIO, **options) -> bytes:
    reject_options(".hair", options)
    check_strands(strands)
    thickness = taper_widths(strands, width, tip_ratio) if tip_ratio != 1 else width
    tip = parse_color(tip_color, "tip_color")
    if tip is not None:
        root = srgb_to_linear(color if color is not None else linear_to_srgb(DEFAULT_HAIR_COLOR))
        per_point = _root_to_tip(strands, root, srgb_to_linear(tip)).astype(np.float32)
        return _encode_hair(strands, thickness=thickness, color=per_point)
    return _encode_hair(strands, thickness=thickness, color=color)


def _read_color(buf: bytes):
    """sRGB hair colour of a ``.hair`` file: its per-point colours' mean, else the default."""
    _, attributes = _decode_hair(buf)
    linear = attributes["color"].mean(axis=0) if "color" in attributes and len(
        attributes["color"]) else attributes["default_color"]
    return tuple(float(c) for c in linear_to_srgb(linear))


CODEC = register(Codec(".hair", "application/octet-stream", _encode,
                       lambda buf: _decode_hair(buf)[0], read_color=_read_color))
