"""Hair strand file formats: USC-HairSalon ``.data``, cyHair ``.hair``, glTF ``.glb``,
Wavefront ``.obj`` polylines and USD ``BasisCurves`` (``.usda`` / ``.usdc``).

Every reader validates the declared counts against the size of the data *before*
allocating anything, so a truncated or hostile file raises :class:`FormatError` (with
the byte offset or line number of the problem) instead of crashing, hanging or
allocating gigabytes.  Binary layouts are parsed with one ``np.frombuffer`` over the
payload; only the ``.data`` per-strand count headers need a (cheap) walk.

All formats store 3-D strands in the head frame (metres, +Y up, +Z out of the face);
the first point of each strand is its root.  See ``docs/formats.md`` for the byte
layouts and what each conversion keeps.
"""

from __future__ import annotations

import json
import math
import struct
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .errors import FormatError, InputError
from .strands import Strands
from .vectors import vertex_normals

__all__ = [
    "FORMATS",
    "CONTENT_TYPES",
    "HEAD_FORMATS",
    "read_strands",
    "write_strands",
    "strands_to_bytes",
    "strands_from_bytes",
    "read_data",
    "write_data",
    "read_hair",
    "write_hair",
    "read_glb",
    "write_glb",
    "read_obj",
    "write_obj",
    "read_usd",
    "write_usd",
    "head_arrays",
    "load_head_dir",
    "convert_file",
]

#: File extensions understood by :func:`read_strands` / :func:`write_strands`.
FORMATS: tuple[str, ...] = (".data", ".hair", ".glb", ".obj", ".usda", ".usdc")

#: MIME type to serve each format with.
CONTENT_TYPES: dict[str, str] = {
    ".data": "application/octet-stream",
    ".hair": "application/octet-stream",
    ".glb": "model/gltf-binary",
    ".obj": "model/obj",
    ".usda": "model/vnd.usda",
    ".usdc": "model/vnd.usd",
}

# ``.usd`` is accepted as an alias (USD's own default is the binary crate format).
_ALIASES = {".usd": ".usdc"}

#: Hair base colour (linear RGB) written where a format stores one.
DEFAULT_HAIR_COLOR = (0.23, 0.14, 0.08)
#: Strand width / thickness in metres written where a format stores one (a hair is ~80 µm).
DEFAULT_HAIR_WIDTH = 8e-5


# ====================================================================== helpers
def _normalise_format(fmt: str) -> str:
    """``"glb"``, ``".GLB"`` -> ``".glb"``; FormatError for anything not in FORMATS."""
    text = str(fmt).strip().lower()
    ext = text if text.startswith(".") else "." + text
    ext = _ALIASES.get(ext, ext)
    if ext not in FORMATS:
        raise FormatError(
            f"unknown hair file format {fmt!r}; expected one of {', '.join(FORMATS)}",
            code="unknown_format",
        )
    return ext


def _path_format(path) -> str:
    suffix = Path(path).suffix
    if not suffix:
        raise FormatError(
            f"cannot tell the hair format of {str(path)!r}: no extension (expected one of "
            f"{', '.join(FORMATS)})",
            code="unknown_format",
        )
    return _normalise_format(suffix)


def _check_strands(strands: Strands) -> Strands:
    if not isinstance(strands, Strands):
        raise InputError(f"expected a Strands object, got {type(strands).__name__}")
    if strands.dim != 3:
        raise InputError(f"hair files store 3-D strands, got {strands.dim}-D strands")
    return strands


def _strands_or_format_error(points, offsets, what: str) -> Strands:
    """Build a Strands store, turning its validation errors into FormatError."""
    points = np.asarray(points)
    if points.size and not np.isfinite(points).all():
        bad = int(np.flatnonzero(~np.isfinite(points).all(axis=1))[0])
        raise FormatError(f"{what}: point {bad} has a NaN or infinite coordinate")
    try:
        return Strands(points, offsets)
    except InputError as exc:
        raise FormatError(f"{what}: {exc.message}") from exc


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


def _read_bytes(path) -> bytes:
    path = Path(path)
    if path.is_dir():
        raise FormatError(f"{path} is a directory, not a hair file")
    return path.read_bytes()


# ====================================================================== .data
def _decode_data(buf: bytes) -> Strands:
    n_bytes = len(buf)
    if n_bytes < 4:
        raise FormatError(f".data file too short: {n_bytes} bytes, need at least 4")
    if n_bytes % 4:
        raise FormatError(f".data file size {n_bytes} is not a multiple of 4 bytes (truncated?)")
    words = np.frombuffer(buf, dtype="<i4")
    n_strands = int(words[0])
    if n_strands < 0:
        raise FormatError(f".data strand count is negative ({n_strands}) at byte offset 0")
    # Each strand needs at least its 4-byte vertex count: reject impossible counts early.
    if n_strands > words.size - 1:
        raise FormatError(
            f".data declares {n_strands} strands but the file has room for at most "
            f"{words.size - 1} ({n_bytes} bytes)"
        )
    header_word, counts = _walk_data_headers(words, n_strands)
    if header_word.size:
        end = int(header_word[-1]) + 1 + 3 * int(counts[-1])
    else:
        end = 1
    if end != words.size:
        raise FormatError(
            f".data has {4 * (words.size - end)} unexpected trailing bytes at byte offset "
            f"{4 * end} after the last strand"
        )
    is_coordinate = np.ones(words.size, dtype=bool)
    is_coordinate[0] = False
    is_coordinate[header_word] = False
    points = words.view("<f4")[is_coordinate].reshape(-1, 3)
    keep = counts > 0  # the Strands store has no empty strand: skip them
    offsets = np.concatenate([[0], np.cumsum(counts[keep])])
    return _strands_or_format_error(points, offsets, ".data")


def _walk_data_headers(words: np.ndarray, n_strands: int) -> tuple[np.ndarray, np.ndarray]:
    """Word index of every strand's vertex-count header, and the counts.

    The headers are interleaved with the coordinates, so they must be found one after
    the other; the loop touches only ``n_strands`` integers (≈ 2 ms per 10,000 strands).
    """
    header_word = np.empty(n_strands, dtype=np.int64)
    counts = np.empty(n_strands, dtype=np.int64)
    total = int(words.size)
    k = 1
    item = words.item
    for i in range(n_strands):
        if k >= total:
            raise FormatError(
                f".data truncated: strand {i} of {n_strands} starts at byte offset {4 * k}, "
                f"past the end of the file ({4 * total} bytes)"
            )
        n = item(k)
        if n < 0:
            raise FormatError(
                f".data strand {i} has a negative vertex count ({n}) at byte offset {4 * k}"
            )
        if k + 1 + 3 * n > total:
            raise FormatError(
                f".data truncated: strand {i} declares {n} vertices at byte offset {4 * k} "
                f"({12 * n} bytes) but only {4 * (total - k - 1)} bytes remain"
            )
        header_word[i] = k
        counts[i] = n
        k += 1 + 3 * n
    return header_word, counts


def _encode_data(strands: Strands) -> bytes:
    _check_strands(strands)
    n_strands, n_points = strands.n_strands, strands.n_points
    if n_strands >= 2**31 or int(strands.counts.max(initial=0)) >= 2**31:
        raise InputError("too many strands or points for the .data int32 counts")
    out = np.empty(1 + n_strands + 3 * n_points, dtype="<i4")
    out[0] = n_strands
    header_word = 1 + np.arange(n_strands) + 3 * strands.offsets[:-1]
    out[header_word] = strands.counts
    is_coordinate = np.ones(out.size, dtype=bool)
    is_coordinate[0] = False
    is_coordinate[header_word] = False
    out.view("<f4")[is_coordinate] = strands.points.astype("<f4").ravel()
    return out.tobytes()


def read_data(path) -> Strands:
    """Read a USC-HairSalon ``.data`` hairstyle.

    Layout (little-endian): ``int32`` strand count, then per strand an ``int32`` vertex
    count ``n`` followed by ``n`` × 3 ``float32`` (x, y, z).  Strands with **0 vertices**
    (the dataset uses them for bald roots) are **skipped**, since a :class:`Strands`
    store has no empty strand; one-vertex strands are kept.

    Parameters
    ----------
    path : str or Path
        The ``.data`` file.

    Returns
    -------
    Strands
        3-D strands, in the file's unit (metres for USC-HairSalon).

    Raises
    ------
    FormatError
        On a truncated file, negative counts, counts implying more bytes than the file
        has, trailing bytes, or NaN / infinite coordinates.

    References
    ----------
    Thesis §3.2 (the USC-HairSalon database the CHS is built from); L. Hu et al.,
    "Single-view hair modeling using a hairstyle database", SIGGRAPH 2015.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> s = Strands.from_list([[[0, 0, 0], [0, 1, 0]], [[1, 0, 0]]])
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.data"
    >>> write_data(p, s); read_data(p) == s
    True
    """
    return _decode_data(_read_bytes(path))


def write_data(path, strands: Strands) -> None:
    """Write strands as a USC-HairSalon ``.data`` file (see :func:`read_data`).

    Parameters
    ----------
    path : str or Path
        Output file.
    strands : Strands
        3-D strands.
    """
    Path(path).write_bytes(_encode_data(strands))


# ====================================================================== .hair (cyHair)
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
    strands = _strands_or_format_error(points, np.concatenate([[0], np.cumsum(counts)]), ".hair")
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


def _encode_hair(strands: Strands, thickness=None, color=None, transparency=None,
                 info: str = "struct2hair") -> bytes:
    _check_strands(strands)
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
    d_thickness, d_transparency = DEFAULT_HAIR_WIDTH, 0.0
    d_color = DEFAULT_HAIR_COLOR
    blocks = [(counts - 1).astype("<u2").tobytes(), strands.points.astype("<f4").tobytes()]
    if thickness is not None:
        if np.ndim(thickness) == 0:
            d_thickness = float(thickness)
        else:
            flags |= _HAIR_THICKNESS
            blocks.append(_per_point(thickness, strands, "thickness", 1).tobytes())
    if transparency is not None:
        if np.ndim(transparency) == 0:
            d_transparency = float(transparency)
        else:
            flags |= _HAIR_TRANSPARENCY
            blocks.append(_per_point(transparency, strands, "transparency", 1).tobytes())
    if color is not None:
        if np.ndim(color) == 1:
            d_color = tuple(float(c) for c in np.asarray(color).reshape(3))
        else:
            flags |= _HAIR_COLOR
            blocks.append(_per_point(color, strands, "color", 3).tobytes())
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
    strands, attributes = _decode_hair(_read_bytes(path))
    return (strands, attributes) if return_attributes else strands


def write_hair(path, strands: Strands, *, thickness=None, color=None, transparency=None,
               info: str = "struct2hair") -> None:
    """Write strands as a cyHair ``.hair`` file (see :func:`read_hair`).

    Segments and points are always written.  ``thickness`` / ``transparency`` given
    as a scalar become the header default, as a (P,) array a per-point array;
    ``color`` as 3 floats the default colour, as (P, 3) a per-point array.  Without
    them the defaults are ``DEFAULT_HAIR_WIDTH`` (metres), 0 and ``DEFAULT_HAIR_COLOR``.

    Parameters
    ----------
    path : str or Path
        Output file.
    strands : Strands
        3-D strands with at most 65,536 points each.
    thickness, transparency : float or array_like (P,), optional
    color : array_like (3,) or (P, 3), optional
    info : str, optional
        Free text for the 88-byte info field (truncated to 87 UTF-8 bytes).

    Raises
    ------
    InputError
        If a strand has more than 65,536 points or an attribute has the wrong shape.
    """
    Path(path).write_bytes(_encode_hair(strands, thickness, color, transparency, info))


# ====================================================================== .glb (glTF 2.0)
_GLB_MAGIC, _GLB_JSON, _GLB_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942
_GLTF_FLOAT, _GLTF_UINT = 5126, 5125
_GLTF_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_GLTF_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
_GLTF_LINES, _GLTF_LINE_STRIP, _GLTF_TRIANGLES = 1, 3, 4


def _pad4(data: bytes, fill: bytes) -> bytes:
    return data + fill * (-len(data) % 4)


def _line_indices(strands: Strands) -> np.ndarray:
    """Index pairs of every segment; a one-point strand becomes the degenerate pair (i, i)."""
    counts = strands.counts
    n_seg = np.maximum(counts - 1, 1)
    seg_strand = np.repeat(np.arange(strands.n_strands), n_seg)
    local = np.arange(int(n_seg.sum())) - np.repeat(np.cumsum(n_seg) - n_seg, n_seg)
    start = strands.offsets[:-1][seg_strand] + local
    end = np.where(counts[seg_strand] > 1, start + 1, start)
    return np.stack([start, end], axis=1).astype(np.uint32)


def _encode_glb(strands: Strands, head=None) -> bytes:
    _check_strands(strands)
    head_mesh = head_arrays(head)
    if strands.n_points >= 2**32:
        raise InputError("too many points for glTF uint32 indices")
    blobs: list[bytes] = []
    buffer_views: list[dict] = []
    accessors: list[dict] = []
    offset = 0

    def add_accessor(array: np.ndarray, component: int, kind: str, target: int,
                     with_bounds: bool = False) -> int:
        nonlocal offset
        data = array.tobytes()
        buffer_views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(data),
                             "target": target})
        accessor = {"bufferView": len(buffer_views) - 1, "componentType": component,
                    "count": int(array.shape[0]), "type": kind}
        if with_bounds:
            accessor["min"] = [float(x) for x in array.min(axis=0)]
            accessor["max"] = [float(x) for x in array.max(axis=0)]
        accessors.append(accessor)
        blobs.append(_pad4(data, b"\0"))
        offset += len(blobs[-1])
        return len(accessors) - 1

    meshes, nodes = [], []
    materials = [
        {"name": "hair", "pbrMetallicRoughness": {
            "baseColorFactor": [*DEFAULT_HAIR_COLOR, 1.0], "metallicFactor": 0.0,
            "roughnessFactor": 0.6}},
        {"name": "head", "pbrMetallicRoughness": {
            "baseColorFactor": [0.8, 0.7, 0.62, 1.0], "metallicFactor": 0.0,
            "roughnessFactor": 0.9}},
    ]
    if strands.n_strands:  # glTF forbids empty accessors: zero strands -> no hair mesh
        position = add_accessor(strands.points.astype("<f4"), _GLTF_FLOAT, "VEC3", 34962, True)
        indices = add_accessor(_line_indices(strands).reshape(-1).astype("<u4"), _GLTF_UINT,
                               "SCALAR", 34963)
        meshes.append({"name": "hair", "primitives": [
            {"attributes": {"POSITION": position}, "indices": indices, "mode": _GLTF_LINES,
             "material": 0}]})
        nodes.append({"name": "hair", "mesh": len(meshes) - 1})
    if head_mesh is not None:
        vertices, faces = head_mesh
        position = add_accessor(vertices.astype("<f4"), _GLTF_FLOAT, "VEC3", 34962, True)
        # Area-weighted normals so three.js shades the head smoothly; +Y where no face.
        shading = vertex_normals(vertices, faces, fallback=(0.0, 1.0, 0.0)).astype("<f4")
        normal = add_accessor(shading, _GLTF_FLOAT, "VEC3", 34962)
        indices = add_accessor(faces.reshape(-1).astype("<u4"), _GLTF_UINT, "SCALAR", 34963)
        meshes.append({"name": "head", "primitives": [
            {"attributes": {"POSITION": position, "NORMAL": normal}, "indices": indices,
             "mode": _GLTF_TRIANGLES, "material": 1}]})
        nodes.append({"name": "head", "mesh": len(meshes) - 1})
    document: dict = {
        "asset": {"version": "2.0", "generator": "struct2hair",
                  "extras": {"n_strands": strands.n_strands, "unit": "metre", "up": "+Y"}},
        "scene": 0,
        "scenes": [{"name": "struct2hair"}],
    }
    if nodes:  # glTF arrays have at least one item: an empty scene has no "nodes" at all
        document["scenes"][0]["nodes"] = list(range(len(nodes)))
        document["nodes"] = nodes
    if meshes:
        # One material per mesh present (the validator flags unused ones).
        used = [mesh["name"] for mesh in meshes]
        materials = [m for m in materials if m["name"] in used]
        for mesh in meshes:
            mesh["primitives"][0]["material"] = used.index(mesh["name"])
        document.update(meshes=meshes, materials=materials, accessors=accessors,
                        bufferViews=buffer_views, buffers=[{"byteLength": offset}])
    json_chunk = _pad4(json.dumps(document, separators=(",", ":")).encode("utf-8"), b" ")
    chunks = struct.pack("<II", len(json_chunk), _GLB_JSON) + json_chunk
    if meshes:
        bin_chunk = b"".join(blobs)
        chunks += struct.pack("<II", len(bin_chunk), _GLB_BIN) + bin_chunk
    return struct.pack("<III", _GLB_MAGIC, 2, 12 + len(chunks)) + chunks


def _glb_chunks(buf: bytes) -> tuple[dict, bytes]:
    n_bytes = len(buf)
    if n_bytes < 20:
        raise FormatError(f".glb file too short: {n_bytes} bytes")
    magic, version, length = struct.unpack_from("<III", buf, 0)
    if magic != _GLB_MAGIC:
        raise FormatError(f".glb magic is {buf[:4]!r} at byte offset 0, expected b'glTF'")
    if version != 2:
        raise FormatError(f".glb container version {version} at byte offset 4; only 2 is read")
    if length > n_bytes:
        raise FormatError(f".glb header declares {length} bytes but the file has {n_bytes}")
    json_len, json_type = struct.unpack_from("<II", buf, 12)
    if json_type != _GLB_JSON:
        raise FormatError(f".glb first chunk at byte offset 12 is type {json_type:#x}, not JSON")
    if 20 + json_len > length:
        raise FormatError(f".glb JSON chunk of {json_len} bytes at byte offset 12 runs past "
                          f"the end of the file ({length} bytes)")
    try:
        document = json.loads(buf[20:20 + json_len].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(f".glb JSON chunk is not valid JSON: {exc}") from exc
    if not isinstance(document, dict):
        raise FormatError(".glb JSON chunk is not a JSON object")
    pos = 20 + json_len + (-json_len % 4)
    binary = b""
    if pos + 8 <= length:
        bin_len, bin_type = struct.unpack_from("<II", buf, pos)
        if bin_type == _GLB_BIN:
            if pos + 8 + bin_len > length:
                raise FormatError(f".glb BIN chunk of {bin_len} bytes at byte offset {pos} runs "
                                  f"past the end of the file ({length} bytes)")
            binary = buf[pos + 8:pos + 8 + bin_len]
    return document, binary


def _gltf_accessor(document: dict, binary: bytes, index, allowed_types: tuple[str, ...]):
    """An accessor's data as a (count, width) array, bounds-checked against its buffer."""
    try:
        accessor = document["accessors"][index]
        component = accessor["componentType"]
        kind = accessor["type"]
        count = int(accessor["count"])
        dtype = np.dtype(_GLTF_COMPONENTS[component])
        if kind not in allowed_types:
            raise FormatError(f".glb accessor {index} has type {kind}, expected "
                              f"{' or '.join(allowed_types)}")
        width = _GLTF_WIDTH[kind]
        view = document["bufferViews"][accessor["bufferView"]]
        if view.get("buffer", 0) != 0 or "uri" in document["buffers"][0]:
            raise FormatError(".glb refers to an external buffer; only the embedded BIN "
                              "chunk is read")
        start = int(view.get("byteOffset", 0)) + int(accessor.get("byteOffset", 0))
        view_end = int(view.get("byteOffset", 0)) + int(view["byteLength"])
        element = dtype.itemsize * width
        stride = int(view.get("byteStride", element))
    except FormatError:
        raise
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise FormatError(f".glb accessor {index} is incomplete or invalid ({exc!r})") from exc
    if count < 0 or stride < element or start < 0:
        raise FormatError(f".glb accessor {index} has a negative count or bad stride")
    if count and (start + (count - 1) * stride + element > min(view_end, len(binary))):
        raise FormatError(
            f".glb accessor {index} needs {count} × {stride} bytes from byte offset {start} of "
            f"the BIN chunk, which holds only {len(binary)} bytes"
        )
    if count == 0:
        return np.zeros((0, width), dtype)
    raw = np.frombuffer(binary, dtype=np.uint8, count=(count - 1) * stride + element,
                        offset=start)
    rows = np.lib.stride_tricks.as_strided(raw, shape=(count, element), strides=(stride, 1))
    return np.ascontiguousarray(rows).view(dtype).reshape(count, width)


def _strands_from_segments(points: np.ndarray, pairs: np.ndarray) -> Strands:
    """Chain line segments into strands: a strand continues while a segment starts at
    the vertex where the previous one ended; a degenerate pair (i, i) is one point."""
    if pairs.shape[0] == 0:
        return Strands.empty(3)
    a, b = pairs[:, 0], pairs[:, 1]
    starts = np.ones(a.size, dtype=bool)
    starts[1:] = a[1:] != b[:-1]
    emit = np.stack([starts, a != b], axis=1)
    vertex = pairs[emit]
    strand_of = np.repeat(np.cumsum(starts) - 1, emit.sum(axis=1))
    counts = np.bincount(strand_of, minlength=int(starts.sum()))
    return Strands(points[vertex], np.concatenate([[0], np.cumsum(counts)]))


def _decode_glb(buf: bytes, return_head: bool = False):
    try:
        return _decode_glb_document(buf, return_head)
    except (KeyError, TypeError, IndexError, ValueError, AttributeError, OverflowError) as exc:
        if isinstance(exc, FormatError):
            raise
        # Hostile JSON (wrong types where objects or numbers belong): one clear error.
        raise FormatError(f".glb JSON has an invalid structure ({type(exc).__name__}: "
                          f"{exc})") from exc


def _decode_glb_document(buf: bytes, return_head: bool):
    document, binary = _glb_chunks(buf)
    parts: list[Strands] = []
    head = None
    meshes = document.get("meshes", [])
    if not isinstance(meshes, list):
        raise FormatError(".glb 'meshes' is not a list")
    for m, mesh in enumerate(meshes):
        try:
            primitives = list(mesh["primitives"])
        except (KeyError, TypeError) as exc:
            raise FormatError(f".glb mesh {m} has no primitives list") from exc
        for primitive in primitives:
            if not isinstance(primitive, dict) or "POSITION" not in primitive.get(
                    "attributes", {}):
                raise FormatError(f".glb mesh {m} has a primitive without POSITION")
            mode = primitive.get("mode", _GLTF_TRIANGLES)
            if mode not in (_GLTF_LINES, _GLTF_LINE_STRIP, _GLTF_TRIANGLES):
                continue
            points = _gltf_accessor(document, binary, primitive["attributes"]["POSITION"],
                                    ("VEC3",)).astype(np.float32)
            if not np.isfinite(points).all():
                raise FormatError(f".glb mesh {m} POSITION contains NaN or infinite values")
            if "indices" in primitive:
                idx = _gltf_accessor(document, binary, primitive["indices"],
                                     ("SCALAR",)).reshape(-1).astype(np.int64)
                if idx.size and (idx.min() < 0 or idx.max() >= points.shape[0]):
                    raise FormatError(f".glb mesh {m} indices reach past its "
                                      f"{points.shape[0]} vertices")
            else:
                idx = np.arange(points.shape[0])
            if mode == _GLTF_LINES:
                if idx.size % 2:
                    raise FormatError(f".glb mesh {m}: LINES with an odd index count {idx.size}")
                parts.append(_strands_from_segments(points, idx.reshape(-1, 2)))
            elif mode == _GLTF_LINE_STRIP:
                if idx.size:
                    parts.append(Strands(points[idx], [0, idx.size]))
            elif return_head and head is None and idx.size >= 3:
                head = (points.astype(np.float64), idx[: idx.size // 3 * 3].reshape(-1, 3))
    strands = Strands.concat(parts) if parts else Strands.empty(3)
    return (strands, head) if return_head else strands


def read_glb(path, return_head: bool = False):
    """Read the strands (LINES / LINE_STRIP primitives) of a binary glTF 2.0 file.

    Strands are rebuilt from the line index pairs: consecutive segments sharing a
    vertex (``(a, b), (b, c)``) continue a strand, and the degenerate pair ``(i, i)``
    that :func:`write_glb` uses for a one-point strand is one point.  Node transforms
    are not applied (files written by :func:`write_glb` have none); TRIANGLES
    primitives are the head.

    Parameters
    ----------
    path : str or Path
        The ``.glb`` file.
    return_head : bool, optional
        Also return the first TRIANGLES mesh as ``(vertices, faces)`` (or ``None``).

    Returns
    -------
    Strands or (Strands, tuple or None)

    Raises
    ------
    FormatError
        On a wrong magic or version, chunk or accessor sizes that exceed the file,
        external buffers, indices out of range, or NaN positions.
    """
    return _decode_glb(_read_bytes(path), return_head)


def write_glb(path, strands: Strands, *, head=None) -> None:
    """Write strands (and optionally the head mesh) as a binary glTF 2.0 ``.glb``.

    The strands are one mesh primitive of mode LINES (1): a ``POSITION`` accessor
    (``float32`` VEC3 with ``min``/``max``) and ``uint32`` index pairs, one pair per
    segment.  The head, when given, is a second node whose primitive is TRIANGLES with
    ``POSITION``, ``NORMAL`` and ``uint32`` indices.  Units are metres and +Y is up, as
    glTF requires, so the file opens unchanged in three.js (``GLTFLoader``), Blender or
    any viewer; no extension is used.  With zero strands (and no head) the file holds an
    empty scene, since glTF forbids empty accessors.

    Parameters
    ----------
    path : str or Path
        Output file.
    strands : Strands
        3-D strands in the head frame.
    head : Head or (vertices, faces), optional
        Head mesh to include.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> s = Strands.from_list([[[0, 0, 0], [0, 0.1, 0], [0, 0.2, 0.05]]])
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.glb"
    >>> write_glb(p, s); read_glb(p) == s
    True
    """
    Path(path).write_bytes(_encode_glb(strands, head))


# ====================================================================== .obj
def _encode_obj(strands: Strands) -> bytes:
    _check_strands(strands)
    n = strands.n_points
    lines = [f"# struct2hair hair: {strands.n_strands} strands, {n} points, metres, +Y up\n"]
    if n:
        lines.append(("v %.9g %.9g %.9g\n" * n) % tuple(strands.points.ravel().tolist()))
    ids = (np.arange(n) + 1).astype(str)
    for piece in np.split(ids, strands.offsets[1:-1]) if strands.n_strands else []:
        lines.append("l " + " ".join(piece.tolist()) + "\n")
    return "".join(lines).encode("ascii")


def _decode_obj(buf: bytes) -> Strands:
    """Vectorised parse of the common case (plain ``v x y z`` and ``l i j …`` records);
    anything else (negative or ``i/t`` indices, extra coordinates, errors) goes to the
    line-by-line reader, which handles every case and names the offending line."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # np.fromstring warns (and stops) at a bad token
        try:
            strands = _decode_obj_vectorised(buf)
        except (ValueError, DeprecationWarning):
            strands = None
    return strands if strands is not None else _decode_obj_lines(buf)


def _decode_obj_vectorised(buf: bytes) -> Strands | None:
    buf = buf if buf.endswith(b"\n") else buf + b"\n"
    data = np.frombuffer(buf, dtype=np.uint8)
    ends = np.flatnonzero(data == 10)  # the '\n' closing each line
    starts = np.concatenate([[0], ends[:-1] + 1])
    keyword = data[starts]
    separated = (ends - starts >= 2) & np.isin(data[np.minimum(starts + 1, ends)], (32, 9))
    vertex_line = separated & (keyword == ord("v"))
    polyline = separated & (keyword == ord("l"))
    n_vertices = int(vertex_line.sum())
    if n_vertices == 0 or not polyline.any():
        return None

    def record_text(lines: np.ndarray, key: bytes) -> bytes | None:
        """The selected lines without their keyword, newlines kept: one slice per run of
        consecutive selected lines (a writer emits few runs; many mean an odd file)."""
        change = np.flatnonzero(np.diff(np.concatenate([[0], lines.astype(np.int8), [0]])))
        first, stop = change[::2], change[1::2]
        if first.size > 64:
            return None
        blocks = [buf[starts[i]:ends[j - 1] + 1] for i, j in zip(first, stop, strict=True)]
        text = b"".join(blocks)
        for sep in (b" ", b"\t"):  # drop the keyword of every line
            text = text.replace(b"\n" + key + sep, b"\n  ")
        return b"  " + text[2:] if text[:1] == key else text

    vertex_text = record_text(vertex_line, b"v")
    index_text = record_text(polyline, b"l")
    if vertex_text is None or index_text is None:
        return None
    coordinates = np.fromstring(vertex_text, dtype=np.float64, sep=" ")
    if coordinates.size != 3 * n_vertices or not np.isfinite(coordinates).all():
        return None
    if b"/" in index_text or b"-" in index_text:
        return None
    indices = np.fromstring(index_text, dtype=np.int64, sep=" ")
    counts = np.array([len(r.split()) for r in index_text.split(b"\n")[:-1]], dtype=np.int64)
    if (counts.size != polyline.sum() or indices.size != counts.sum() or counts.min() < 1
            or indices.min() < 1 or indices.max() > n_vertices):
        return None
    vertices = coordinates.reshape(-1, 3)
    return Strands(vertices[indices - 1], np.concatenate([[0], np.cumsum(counts)]))


def _decode_obj_lines(buf: bytes) -> Strands:
    try:
        text = buf.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FormatError(f".obj is not UTF-8 text (byte offset {exc.start})") from exc
    vertex_tokens: list[str] = []
    vertex_lines = 0
    polylines: list[tuple[int, int, list[str]]] = []  # (line number, vertices so far, ids)
    for number, line in enumerate(text.splitlines(), start=1):
        if line.startswith(("v ", "v\t")):
            tokens = line.split()
            if len(tokens) < 4:
                raise FormatError(f".obj line {number}: vertex needs 3 coordinates: {line!r}")
            vertex_tokens.extend(tokens[1:4])
            vertex_lines += 1
        elif line.startswith(("l ", "l\t")):
            polylines.append((number, vertex_lines, line.split()[1:]))
    try:
        vertices = np.array(vertex_tokens, dtype=np.float64).reshape(-1, 3)
    except ValueError as exc:
        raise FormatError(f".obj has a vertex coordinate that is not a number ({exc})") from exc
    if not np.isfinite(vertices).all():
        bad = int(np.flatnonzero(~np.isfinite(vertices).all(axis=1))[0])
        raise FormatError(f".obj vertex {bad + 1} has a NaN or infinite coordinate")
    indices: list[np.ndarray] = []
    for number, seen, ids in polylines:
        try:
            # "l v/vt" references: keep the vertex part.
            idx = np.array([token.split("/", 1)[0] for token in ids], dtype=np.int64)
        except ValueError as exc:
            raise FormatError(f".obj line {number}: polyline index is not an integer") from exc
        if idx.size == 0:
            raise FormatError(f".obj line {number}: polyline without vertices")
        if np.any(idx == 0):
            raise FormatError(f".obj line {number}: vertex index 0 (OBJ indices start at 1)")
        idx = np.where(idx < 0, seen + idx, idx - 1)  # negative: relative to vertices so far
        if idx.min() < 0 or idx.max() >= vertices.shape[0]:
            raise FormatError(f".obj line {number}: vertex index out of range "
                              f"1..{vertices.shape[0]}")
        indices.append(idx)
    if not indices:
        return Strands.empty(3)
    counts = np.array([i.size for i in indices])
    return Strands(vertices[np.concatenate(indices)], np.concatenate([[0], np.cumsum(counts)]))


def read_obj(path) -> Strands:
    """Read Wavefront ``.obj`` polylines: ``v x y z`` vertices and ``l i j k …`` records.

    Each ``l`` record is one strand, its first index the root.  Indices are 1-based;
    negative indices count back from the last vertex defined before the record;
    ``i/t`` references keep the vertex part.  Faces, normals, texture coordinates,
    groups and comments are ignored (and so are vertices no ``l`` record uses).

    Parameters
    ----------
    path : str or Path
        The ``.obj`` file.

    Returns
    -------
    Strands

    Raises
    ------
    FormatError
        On non-numeric or non-finite coordinates, or indices of 0 or out of range
        (the message names the line).
    """
    return _decode_obj(_read_bytes(path))


def write_obj(path, strands: Strands) -> None:
    """Write strands as ``.obj`` polylines (one ``l`` record per strand, see
    :func:`read_obj`); coordinates keep ``float32`` precision (9 digits).

    A one-point strand is written as ``l i`` (one index), which :func:`read_obj` reads
    back; other OBJ readers may drop it.
    """
    Path(path).write_bytes(_encode_obj(strands))


# ====================================================================== USD
def _encode_usd_file(path: Path, strands: Strands, head=None,
                     width: float = DEFAULT_HAIR_WIDTH) -> None:
    from pxr import Gf, Usd, UsdGeom, Vt

    _check_strands(strands)
    head_mesh = head_arrays(head)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/Hairstyle")
    stage.SetDefaultPrim(root.GetPrim())
    curves = UsdGeom.BasisCurves.Define(stage, "/Hairstyle/Hair")
    curves.CreateTypeAttr(UsdGeom.Tokens.linear)
    curves.CreateBasisAttr(UsdGeom.Tokens.bezier)  # ignored for linear curves
    curves.CreateWrapAttr(UsdGeom.Tokens.nonperiodic)
    curves.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(strands.counts.astype(np.int32)))
    curves.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(strands.points.astype(np.float32)))
    curves.CreateWidthsAttr(Vt.FloatArray([float(width)]))
    curves.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    curves.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*DEFAULT_HAIR_COLOR)]))
    if strands.n_points:
        lo, hi = strands.points.min(axis=0), strands.points.max(axis=0)
        curves.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*(lo - width / 2).tolist()),
                                               Gf.Vec3f(*(hi + width / 2).tolist())]))
    if head_mesh is not None:
        vertices, faces = head_mesh
        mesh = UsdGeom.Mesh.Define(stage, "/Hairstyle/Head")
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(vertices))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(
            np.full(faces.shape[0], 3, np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
            faces.reshape(-1).astype(np.int32)))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*vertices.min(axis=0).tolist()),
                                             Gf.Vec3f(*vertices.max(axis=0).tolist())]))
    fmt = "usda" if path.suffix.lower() == ".usda" else "usdc"
    if not stage.GetRootLayer().Export(str(path), args={"format": fmt}):
        raise FormatError(f"could not write USD file {path}")


def _decode_usd_file(path: Path, return_head: bool = False):
    from pxr import Tf

    try:
        return _decode_usd_stage(path, return_head)
    except Tf.ErrorException as exc:
        raise FormatError(f"{path.name} is not a readable USD file: {_first_line(exc)}") from exc


def _decode_usd_stage(path: Path, return_head: bool):
    from pxr import Sdf, Tf, Usd, UsdGeom

    try:
        # Anonymous copy: a re-written file is never served from USD's layer registry.
        layer = Sdf.Layer.OpenAsAnonymous(str(path))
    except Tf.ErrorException as exc:
        raise FormatError(f"{path.name} is not a readable USD file: {_first_line(exc)}") from exc
    if layer is None:
        raise FormatError(f"{path.name} is not a readable USD file")
    stage = Usd.Stage.Open(layer)
    meters = UsdGeom.GetStageMetersPerUnit(stage)
    if not np.isfinite(meters) or meters <= 0:
        raise FormatError(f"{path.name}: metersPerUnit is {meters}")
    # Convert a Z-up stage to our +Y-up head frame: (x, y, z) -> (x, z, -y).
    z_up = UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    to_head = np.eye(4)
    if z_up:
        to_head[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    to_head[:3, :3] *= meters
    cache = UsdGeom.XformCache()
    parts: list[Strands] = []
    head = None
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.BasisCurves) or (return_head and head is None
                                             and prim.IsA(UsdGeom.Mesh)):
            points = _usd_array(prim.GetAttribute("points"), 3, prim)
            # USD row vectors: p_world = p_local @ M; then ours: M_head @ p.
            world = np.array(cache.GetLocalToWorldTransform(prim), dtype=np.float64)
            transform = world @ to_head.T
            if not np.allclose(transform, np.eye(4), rtol=0, atol=1e-12):
                points = _row_affine(points, transform)
            if prim.IsA(UsdGeom.BasisCurves):
                counts = _usd_array(prim.GetAttribute("curveVertexCounts"), 1, prim)
                counts = counts.reshape(-1).astype(np.int64)
                if np.any(counts < 0) or counts.sum() != len(points):
                    raise FormatError(
                        f"{path.name} {prim.GetPath()}: curveVertexCounts sum to "
                        f"{int(counts.sum())} but there are {len(points)} points")
                counts = counts[counts > 0]
                parts.append(_strands_or_format_error(
                    points, np.concatenate([[0], np.cumsum(counts)]),
                    f"{path.name} {prim.GetPath()}"))
            else:
                fvc = _usd_array(prim.GetAttribute("faceVertexCounts"), 1, prim).reshape(-1)
                fvi = _usd_array(prim.GetAttribute("faceVertexIndices"), 1, prim).reshape(-1)
                if fvc.size and np.all(fvc == 3) and fvi.size == 3 * fvc.size:
                    head = (points, fvi.astype(np.int64).reshape(-1, 3))
    strands = Strands.concat(parts) if parts else Strands.empty(3)
    return (strands, head) if return_head else strands


def _row_affine(points: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``[p, 1] @ m`` for a 4×4 row-vector matrix, column by column (a BLAS call on a tall
    (N, 4) array spends more time starting threads than computing)."""
    out = np.empty_like(points, dtype=np.float64)
    for j in range(3):
        out[:, j] = (points[:, 0] * m[0, j] + points[:, 1] * m[1, j] + points[:, 2] * m[2, j]
                     + m[3, j])
    return out


def _usd_array(attribute, width: int, prim) -> np.ndarray:
    value = attribute.Get() if attribute else None
    if value is None:
        return np.zeros((0, width)) if width > 1 else np.zeros(0)
    arr = np.asarray(value, dtype=np.float64)
    if width > 1 and (arr.ndim != 2 or arr.shape[1] != width):
        arr = arr.reshape(-1, width)
    if not np.isfinite(arr).all():
        raise FormatError(f"{prim.GetPath()} {attribute.GetName()} contains NaN or infinite "
                          "values")
    return arr


def _first_line(exc: Exception) -> str:
    """The human part of a USD error ("Error in '<function>' at line … : 'message'")."""
    text = str(exc).strip()
    if " : '" in text:
        text = text.rsplit(" : '", 1)[1].rstrip("'")
    return text.splitlines()[0] if text else type(exc).__name__


def read_usd(path, return_head: bool = False):
    """Read the ``BasisCurves`` of a USD stage (``.usda`` text or ``.usdc`` binary).

    All ``BasisCurves`` prims are read (their ``points`` split by
    ``curveVertexCounts``), transformed to world space, then to the head frame: scaled
    by the stage's ``metersPerUnit`` and rotated to +Y up if the stage is Z-up.  Curves
    with 0 vertices are skipped.  Widths and curve type are not returned.

    Parameters
    ----------
    path : str or Path
        The ``.usda`` / ``.usdc`` / ``.usd`` file.
    return_head : bool, optional
        Also return the first all-triangle ``Mesh`` as ``(vertices, faces)`` (or None).

    Returns
    -------
    Strands or (Strands, tuple or None)

    Raises
    ------
    FormatError
        If USD cannot parse the file, counts disagree with the points, or values are NaN.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file", str(path))
    return _decode_usd_file(path, return_head)


def write_usd(path, strands: Strands, *, head=None, width: float = DEFAULT_HAIR_WIDTH) -> None:
    """Write strands as a USD ``BasisCurves`` prim (``.usda`` text, ``.usdc`` binary).

    The stage has ``upAxis = "Y"``, ``metersPerUnit = 1`` and default prim
    ``/Hairstyle``; the strands are ``/Hairstyle/Hair`` (type ``linear``, non-periodic,
    ``curveVertexCounts``, ``points``, one constant ``widths`` value, ``extent`` and a
    hair ``displayColor``); the head, when given, is the triangle ``Mesh``
    ``/Hairstyle/Head``.

    Parameters
    ----------
    path : str or Path
        Output file; ``.usda`` writes text, ``.usdc`` / ``.usd`` the binary crate format.
    strands : Strands
        3-D strands in the head frame.
    head : Head or (vertices, faces), optional
    width : float, optional
        Strand width in metres.
    """
    if not np.isfinite(width) or width <= 0:
        raise InputError(f"width must be a positive number of metres, got {width}")
    _encode_usd_file(Path(path), strands, head, width)


# ====================================================================== JSON stroke lists
# The ``strokes`` of the HSD (3-D, metres) and sketch (2-D, pixels) JSON documents:
# one list of points per stroke, root first.  Shared by :mod:`struct2hair.hsd` and
# :mod:`struct2hair.sketch`, which add their own document fields around them.
_AXES = {2: "[u, v]", 3: "[x, y, z]"}


def _json_document(data, name: str, fmt: str, version: int, *, article: str = "a") -> dict:
    """The decoded object of a versioned struct2hair JSON document, header checked.

    Parameters
    ----------
    data : dict or str or bytes
        The document, decoded or as JSON text.
    name : str
        How error messages name the document, e.g. ``"sketch"``.
    fmt, version : str, int
        The ``"format"`` and ``"version"`` the document must declare.
    article : str
        ``"a"`` or ``"an"``, whichever goes before ``name``.

    Raises
    ------
    FormatError
        If ``data`` is not JSON, not an object, or of another format or version.
    """
    if isinstance(data, (str, bytes, bytearray)):
        try:
            data = json.loads(data)
        except (ValueError, UnicodeDecodeError) as exc:
            raise FormatError(f"{name} is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise FormatError(f"{name} must be a JSON object, got {type(data).__name__}")
    if data.get("format") != fmt:
        raise FormatError(f"not {article} {name} document: 'format' is "
                          f"{data.get('format')!r}, expected {fmt!r}")
    if data.get("version") != version:
        raise FormatError(f"unsupported {name} version {data.get('version')!r} "
                          f"(this build reads version {version})")
    return data


def _strokes_to_json(strands: Strands, decimals: int) -> list:
    """``strands`` as a list of ``[[c, ...], ...]`` point lists, rounded to ``decimals``."""
    if len(strands) == 0:
        return []
    points = np.round(strands.points.astype(np.float64), decimals)
    return [s.tolist() for s in np.split(points, strands.offsets[1:-1])]


def _strokes_from_json(raw, dim: int, what: str, item: str, max_points: int) -> Strands:
    """Validate a JSON list of strokes and build the ``dim``-D :class:`Strands`.

    Parameters
    ----------
    raw : object
        The decoded JSON value: a list of non-empty lists of ``dim`` finite numbers.
    dim : {2, 3}
        Coordinates per point.
    what : str
        How error messages name the whole list, e.g. ``"HSD 'strokes'"``.
    item : str
        How error messages name one stroke (its index follows), e.g. ``"HSD stroke"``.
    max_points : int
        Refuse lists with more points than this (before converting them).

    Raises
    ------
    FormatError
        If ``raw`` is not such a list.
    """
    axes = _AXES[dim]
    if not isinstance(raw, list):
        raise FormatError(f"{what} must be a list of strokes (lists of {axes} points)")
    arrays, total = [], 0
    for i, stroke in enumerate(raw):
        if not isinstance(stroke, list) or not stroke:
            raise FormatError(f"{item} {i} must be a non-empty list of {axes} points")
        total += len(stroke)
        if total > max_points:
            raise FormatError(f"{what} has more than {max_points} points")
        try:
            arr = np.asarray(stroke, dtype=np.float64)
        except (TypeError, ValueError):
            raise FormatError(f"{item} {i} has non-numeric or ragged points") from None
        if arr.ndim != 2 or arr.shape[1] != dim:
            raise FormatError(f"{item} {i} must be a list of {axes} points, "
                              f"got an array of shape {arr.shape}")
        if not np.isfinite(arr).all():
            raise FormatError(f"{item} {i} has NaN or infinite coordinates")
        arrays.append(arr)
    return Strands.from_list(arrays, dim=dim) if arrays else Strands.empty(dim)


def _jsonable(value, *, finite: bool = True):
    """``value`` with numpy scalars and arrays turned into plain JSON values.

    Parameters
    ----------
    value : object
        Nested dicts (keys become ``str``), lists, tuples, arrays and scalars.
    finite : bool
        Write NaN and infinite floats as ``null`` (strict JSON); with False they stay
        floats (``json`` writes them as ``NaN`` / ``Infinity`` and reads them back).
    """
    if isinstance(value, dict):
        return {str(k): _jsonable(v, finite=finite) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, finite=finite) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist(), finite=finite)
    if isinstance(value, np.generic):
        value = value.item()
    if finite and isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# ====================================================================== dispatch
_WRITERS: dict[str, Callable] = {
    ".data": lambda strands, head: _encode_data(strands),
    ".hair": lambda strands, head: _encode_hair(strands),
    ".glb": lambda strands, head: _encode_glb(strands, head),
    ".obj": lambda strands, head: _encode_obj(strands),
}
_READERS: dict[str, Callable[[bytes], Strands]] = {
    ".data": _decode_data,
    ".hair": lambda buf: _decode_hair(buf)[0],
    ".glb": _decode_glb,
    ".obj": _decode_obj,
}
#: Formats that can hold the head mesh next to the strands.
HEAD_FORMATS = (".glb", ".usda", ".usdc", ".usd")


def read_strands(path) -> Strands:
    """Read a hair file, the format chosen by its extension (see :data:`FORMATS`).

    Parameters
    ----------
    path : str or Path
        ``.data``, ``.hair``, ``.glb``, ``.obj``, ``.usda``, ``.usdc`` (or ``.usd``).

    Returns
    -------
    Strands
        3-D strands in the file's unit (metres for every file this package writes).

    Raises
    ------
    FormatError
        On an unknown extension (code ``unknown_format``) or a malformed file.
    FileNotFoundError
        If the file does not exist.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> s = Strands.from_list([[[0, 0, 0], [0, 1, 0]]])
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> all(write_strands(d / f"a{e}", s) or read_strands(d / f"a{e}") == s for e in FORMATS)
    True
    """
    ext = _path_format(path)
    if ext in (".usda", ".usdc"):
        return read_usd(path)
    return _READERS[ext](_read_bytes(path))


def write_strands(path, strands: Strands, *, head=None) -> None:
    """Write a hair file, the format chosen by the extension of ``path``.

    Parameters
    ----------
    path : str or Path
        Output file (see :data:`FORMATS`).
    strands : Strands
        3-D strands in the head frame (metres).
    head : Head or (vertices, faces), optional
        Included in ``.glb`` and ``.usd*`` files; ignored by the other formats.
    """
    ext = _path_format(path)
    if ext in (".usda", ".usdc"):
        write_usd(path, strands, head=head)
    else:
        Path(path).write_bytes(_WRITERS[ext](strands, head))


def strands_to_bytes(strands: Strands, fmt: str, head=None) -> bytes:
    """Encode strands in memory (for serving results); ``fmt`` like ``"glb"`` or ``".glb"``.

    Examples
    --------
    >>> s = Strands.from_list([[[0, 0, 0], [0, 1, 0]]])
    >>> strands_from_bytes(strands_to_bytes(s, "hair"), "hair") == s
    True
    """
    ext = _normalise_format(fmt)
    if ext in (".usda", ".usdc"):
        with tempfile.TemporaryDirectory(prefix="struct2hair-") as tmp:
            target = Path(tmp) / f"hair{ext}"
            write_usd(target, strands, head=head)
            return target.read_bytes()
    return _WRITERS[ext](strands, head)


def strands_from_bytes(data: bytes, fmt: str) -> Strands:
    """Decode strands from an in-memory file of format ``fmt`` (see :func:`read_strands`)."""
    ext = _normalise_format(fmt)
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise InputError(f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if ext in (".usda", ".usdc"):
        with tempfile.TemporaryDirectory(prefix="struct2hair-") as tmp:
            source = Path(tmp) / f"hair{ext}"
            source.write_bytes(data)
            return read_usd(source)
    return _READERS[ext](data)


# ====================================================================== conversion
def load_head_dir(head_dir):
    """The head of a directory: :func:`struct2hair.head.load_head` when it has roots, else
    its ``head.obj`` / ``head_model.obj`` mesh as ``(vertices, faces)``.

    Parameters
    ----------
    head_dir : str or Path

    Returns
    -------
    Head or (ndarray, ndarray)

    Raises
    ------
    InputError
        If it is not a directory or has no head mesh.
    """
    from .head import _head_mesh_path, load_head

    head_dir = Path(head_dir)
    mesh_path = _head_mesh_path(head_dir, "head directory")
    if any((head_dir / n).is_file() for n in ("roots.npy", "roots10k.obj")):
        return load_head(head_dir)
    # A bare mesh (no roots or landmarks) is enough to draw or embed the head.
    return _read_obj_triangles(mesh_path.read_bytes(), mesh_path.name)


def _read_obj_triangles(buf: bytes, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (file order) and fan-triangulated faces of an OBJ mesh."""
    text = buf.decode("utf-8", errors="replace")
    vertices: list[str] = []
    triangles: list[tuple[int, int, int]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        if line.startswith(("v ", "v\t")):
            vertices.extend(line.split()[1:4])
        elif line.startswith("f "):
            try:
                ids = [int(t.split("/", 1)[0]) for t in line.split()[1:]]
            except ValueError as exc:
                raise FormatError(f"{name} line {number}: face index is not an integer") from exc
            seen = len(vertices) // 3
            ids = [i - 1 if i > 0 else seen + i for i in ids]
            triangles.extend((ids[0], ids[k], ids[k + 1]) for k in range(1, len(ids) - 1))
    try:
        v = np.array(vertices, dtype=np.float64).reshape(-1, 3)
    except ValueError as exc:
        raise FormatError(f"{name}: a vertex line is malformed ({exc})") from exc
    f = np.array(triangles, dtype=np.int64).reshape(-1, 3)
    try:
        return head_arrays((v, f))
    except InputError as exc:
        raise FormatError(f"{name}: {exc.message}") from exc


def convert_file(source, target, *, head_dir=None, head=None) -> Strands:
    """Convert a hair file to another format, both chosen by extension.

    A head mesh found in ``source`` (``.glb``/``.usd*``) is carried over to a ``target``
    that can hold one; ``head_dir`` (a head directory, see ``struct2hair.head.load_head``)
    or ``head`` replaces it.

    Parameters
    ----------
    source, target : str or Path
        Input and output hair files.
    head_dir : str or Path, optional
        Directory of the head mesh to include in ``.glb`` / ``.usd*`` output.
    head : Head or (vertices, faces), optional
        Head mesh to include (takes precedence over ``head_dir``).

    Returns
    -------
    Strands
        The strands converted.
    """
    source, target = Path(source), Path(target)
    src_ext = _path_format(source)
    dst_ext = _path_format(target)
    if not source.is_file():
        raise FileNotFoundError(2, "No such file", str(source))
    if head is None and head_dir is not None:
        head = load_head_dir(head_dir)
    if src_ext == ".glb":
        strands, found = read_glb(source, return_head=True)
    elif src_ext in (".usda", ".usdc"):
        strands, found = read_usd(source, return_head=True)
    else:
        strands, found = read_strands(source), None
    if head is None and dst_ext in HEAD_FORMATS:
        head = found
    write_strands(target, strands, head=head if dst_ext in HEAD_FORMATS else None)
    return strands
