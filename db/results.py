"""The stored form of a job's strands: an npz blob (``points`` float32, ``offsets`` int64).

Workers write it (:func:`strands_to_npz`); the API reads it to produce every download
format (:func:`strands_from_npz`), so the codec lives here, beside the table that holds it.
"""

from __future__ import annotations

import io
import json

import numpy as np

__all__ = ["result_hair_color", "result_strands", "strands_from_npz", "strands_to_npz"]


def strands_to_npz(strands) -> bytes:
    """Strands as an npz blob (``points`` float32, ``offsets`` int64): the stored result."""
    buffer = io.BytesIO()
    np.savez(buffer, points=strands.points, offsets=strands.offsets)
    return buffer.getvalue()


def strands_from_npz(blob: bytes):
    """The :class:`~struct2hair.strands.Strands` of a blob written by :func:`strands_to_npz`."""
    from struct2hair.strands import Strands

    with np.load(io.BytesIO(blob), allow_pickle=False) as data:
        return Strands(data["points"], data["offsets"])


def result_strands(result):
    """The :class:`~struct2hair.strands.Strands` of a stored job result (a ``JobResult``)."""
    return strands_from_npz(result.strands_npz)


def result_hair_color(result) -> str | None:
    """The sRGB hair colour (``'#rrggbb'``) a stored job result carries, or None.

    Taken from the result's ``hair_color`` attribute when it has one, else from its HSD's
    ``meta.hair_color`` (what the worker writes after estimating the colour); None when
    neither holds a string, so that the exporters use their default colour.
    """
    color = getattr(result, "hair_color", None)
    if color is None:
        try:
            color = (json.loads(result.hsd_json).get("meta") or {}).get("hair_color")
        except (ValueError, TypeError, AttributeError):
            color = None
    return color if isinstance(color, str) else None
