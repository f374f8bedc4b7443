"""Hair strand file formats: USC-HairSalon ``.data``, cyHair ``.hair``, glTF ``.glb``,
Wavefront ``.obj`` lines and USD ``BasisCurves`` (``.usda`` / ``.usdc``).

One module per codec (:mod:`.data`, :mod:`.hair`, :mod:`.glb`, :mod:`.obj`,
:mod:`.usd`), each registering a :class:`Codec` in the one table :data:`LOADERS`
(trimesh's ``exchange/`` pattern); this module dispatches by extension.  The stroke
lists of the JSON documents are :mod:`.strokes`, the colour parser :mod:`.color`,
the strand simplification of the compact assets :mod:`.decimate`.

Every reader validates the declared counts against the size of the data *before*
allocating anything, so a truncated or hostile file raises :class:`FormatError` (with
the byte offset or line number of the problem) instead of crashing, hanging or
allocating gigabytes.  Binary layouts are parsed with one ``np.frombuffer`` over the
payload; only the ``.data`` per-strand count headers need a (cheap) walk.

All formats store 3-D strands in the head frame (metres, +Y up, +Z out of the face);
the first point of each strand is its root.  Every writer takes an optional sRGB
``color`` (``'#rrggbb'`` or three floats in [0, 1]) and stores it, linear, where the
format can.  See ``docs/formats.md`` for the byte layouts and what each conversion
keeps.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import FormatError, InputError
from ..strands import Strands
from . import data as _data  # noqa: F401  (importing a codec module registers it)
from . import glb as _glb  # noqa: F401
from . import hair as _hair  # noqa: F401
from . import obj as _obj  # noqa: F401
from . import usd as _usd  # noqa: F401
from ._core import (
    DEFAULT_HAIR_COLOR,
    DEFAULT_HAIR_WIDTH,
    DEFAULT_TIP_RATIO,
    LOADERS,
    Codec,
    codec_for,
    head_arrays,
    path_format,
    read_bytes,
    register,
    taper_widths,
)
from .color import color_to_hex, linear_to_srgb, parse_color, srgb_to_linear
from .data import read_data, write_data
from .decimate import DEFAULT_TOLERANCE, decimate_strands, polyline_error, simplify_strands
from .glb import GlbBuilder, meshopt_compress, read_glb, write_glb
from .hair import read_hair, write_hair
from .obj import read_obj, read_obj_triangles, write_obj
from .strokes import json_default, json_document, jsonable, strokes_from_json, strokes_to_json
from .usd import read_usd, write_usd

__all__ = [
    "FORMATS",
    "CONTENT_TYPES",
    "HEAD_FORMATS",
    "LOADERS",
    "Codec",
    "register",
    "read_strands",
    "write_strands",
    "strands_to_bytes",
    "strands_from_bytes",
    "read_color",
    "read_data",
    "write_data",
    "read_hair",
    "write_hair",
    "read_glb",
    "write_glb",
    "read_obj",
    "write_obj",
    "read_obj_triangles",
    "read_usd",
    "write_usd",
    "head_arrays",
    "load_head_dir",
    "convert_file",
    "parse_color",
    "srgb_to_linear",
    "linear_to_srgb",
    "color_to_hex",
    "taper_widths",
    "decimate_strands",
    "simplify_strands",
    "polyline_error",
    "GlbBuilder",
    "meshopt_compress",
    "json_document",
    "jsonable",
    "json_default",
    "strokes_from_json",
    "strokes_to_json",
    "DEFAULT_HAIR_COLOR",
    "DEFAULT_HAIR_WIDTH",
    "DEFAULT_TIP_RATIO",
    "DEFAULT_TOLERANCE",
]

#: File extensions understood by :func:`read_strands` / :func:`write_strands`.
FORMATS: tuple[str, ...] = (".data", ".hair", ".glb", ".obj", ".usda", ".usdc")
assert set(FORMATS) == set(LOADERS), "every codec module is imported above"
#: MIME type to serve each format with.
CONTENT_TYPES: dict[str, str] = {ext: LOADERS[ext].content_type for ext in FORMATS}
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
    codec = codec_for(path, is_path=True)
    if codec.ext in (".usda", ".usdc"):
        return read_usd(path)  # USD opens files itself (and names them in its errors)
    return codec.decode(read_bytes(path))


def write_strands(path, strands: Strands, *, head=None, color=None, **options) -> None:
    """Write a hair file, the format chosen by the extension of ``path``.

    Parameters
    ----------
    path : str or Path
        Output file (see :data:`FORMATS`).
    strands : Strands
        3-D strands in the head frame (metres).
    head : Head or (vertices, faces), optional
        Included in ``.glb`` and ``.usd*`` files; ignored by the other formats.
    color : str or sequence of 3 floats, optional
        sRGB hair colour (``'#rrggbb'`` or floats in [0, 1]): glTF ``baseColorFactor``,
        cyHair default colour, USD ``displayColor`` (all stored linear); ``.data`` and
        ``.obj`` have no place for it.
    **options
        Format options: ``.glb`` ``tip_color``, ``compact``, ``tolerance``,
        ``n_strands``, ``n_points``, ``meshopt`` (see :func:`write_glb`); ``.hair``
        ``tip_color``, ``width``, ``tip_ratio``; ``.usd*`` ``width``, ``tip_ratio``;
        ``.obj`` ``polylines``.  ``.hair`` and ``.usd*`` taper the strand width from
        ``DEFAULT_HAIR_WIDTH`` at the root to ``DEFAULT_TIP_RATIO`` of it at the tip.

    Raises
    ------
    InputError
        On a malformed colour or an option the format does not take.
    """
    Path(path).write_bytes(strands_to_bytes(strands, path_format(path), head, color=color,
                                            **options))


def strands_to_bytes(strands: Strands, fmt: str, head=None, *, color=None, **options) -> bytes:
    """Encode strands in memory (for serving results); ``fmt`` like ``"glb"`` or ``".glb"``.

    ``color`` and ``options`` as for :func:`write_strands`.

    Examples
    --------
    >>> s = Strands.from_list([[[0, 0, 0], [0, 1, 0]]])
    >>> strands_from_bytes(strands_to_bytes(s, "hair"), "hair") == s
    True
    """
    codec = codec_for(fmt)
    rgb = parse_color(color)
    head = head if codec.holds_head else None
    return codec.encode(strands, head=head, color=rgb, **options)


def strands_from_bytes(data: bytes, fmt: str) -> Strands:
    """Decode strands from an in-memory file of format ``fmt`` (see :func:`read_strands`)."""
    codec = codec_for(fmt)
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise InputError(f"expected bytes, got {type(data).__name__}")
    return codec.decode(bytes(data))


def read_color(path) -> tuple[float, float, float] | None:
    """The sRGB hair colour a file stores (floats in [0, 1]), or None where the format
    has no colour (``.data``, ``.obj``).

    glTF: the strands' material ``baseColorFactor``; cyHair: the mean per-point colour,
    else the default colour; USD: the curves' ``displayColor``.  All three are stored
    linear and returned as sRGB, the space :func:`write_strands` takes.
    """
    codec = codec_for(path, is_path=True)
    if codec.read_color is None:
        return None
    return codec.read_color(read_bytes(path))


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
    from ..head import _head_mesh_path, load_head

    head_dir = Path(head_dir)
    mesh_path = _head_mesh_path(head_dir, "head directory")
    if any((head_dir / n).is_file() for n in ("roots.npy", "roots10k.obj")):
        return load_head(head_dir)
    # A bare mesh (no roots or landmarks) is enough to draw or embed the head.
    vertices, faces = read_obj_triangles(mesh_path)
    try:
        return head_arrays((vertices, faces))
    except InputError as exc:
        raise FormatError(f"{mesh_path.name}: {exc.message}") from exc


def convert_file(source, target, *, head_dir=None, head=None, color=None,
                 **options) -> Strands:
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
    color : str or sequence of 3 floats, optional
        sRGB hair colour of the target.
    **options
        Writer options (see :func:`write_strands`).

    Returns
    -------
    Strands
        The strands converted.
    """
    source, target = Path(source), Path(target)
    src = codec_for(source, is_path=True)
    dst = codec_for(target, is_path=True)
    if not source.is_file():
        raise FileNotFoundError(2, "No such file", str(source))
    if head is None and head_dir is not None:
        head = load_head_dir(head_dir)
    buf = read_bytes(source)
    if src.holds_head:
        strands, found = src.decode_with_head(buf)
    else:
        strands, found = src.decode(buf), None
    if head is None and dst.holds_head:
        head = found
    write_strands(target, strands, head=head if dst.holds_head else None, color=color,
                  **options)
    return strands

