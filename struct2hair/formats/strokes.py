"""The ``strokes`` of struct2hair's JSON documents, and their shared header check.

The HSD (:mod:`struct2hair.hsd`, 3-D, metres) and the sketch
(:mod:`struct2hair.sketch`, 2-D, pixels) documents both store one list of points per
stroke, root first, inside a ``{"format": ..., "version": ...}`` object; these helpers
read and write that part the same way for both.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from ..errors import FormatError
from ..strands import Strands

__all__ = ["json_document", "strokes_to_json", "strokes_from_json", "jsonable", "json_default"]

_AXES = {2: "[u, v]", 3: "[x, y, z]"}


def json_document(data, name: str, fmt: str, version: int, *, article: str = "a") -> dict:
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


def strokes_to_json(strands: Strands, decimals: int) -> list:
    """``strands`` as a list of ``[[c, ...], ...]`` point lists, rounded to ``decimals``."""
    if len(strands) == 0:
        return []
    points = np.round(strands.points.astype(np.float64), decimals)
    return [s.tolist() for s in np.split(points, strands.offsets[1:-1])]


def strokes_from_json(raw, dim: int, what: str, item: str, max_points: int) -> Strands:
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


def json_default(value):
    """``json.dumps(..., default=json_default)``: numpy scalars/arrays and paths as JSON.

    Parameters
    ----------
    value : object
        What :mod:`json` could not serialise itself.

    Returns
    -------
    object
        A plain Python value (``item()`` of a numpy scalar, ``tolist()`` of an array, the
        string of a path).

    Raises
    ------
    TypeError
        For anything else, as :mod:`json` expects: a value is never written as its
        ``str()`` by accident.
    """
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def jsonable(value, *, finite: bool = True):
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
        return {str(k): jsonable(v, finite=finite) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v, finite=finite) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist(), finite=finite)
    if isinstance(value, np.generic):
        value = value.item()
    if finite and isinstance(value, float) and not math.isfinite(value):
        return None
    return value

