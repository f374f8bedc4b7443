"""The stored form of a job's strands: an npz blob (``points`` float32, ``offsets`` int64).

Workers write it (:func:`strands_to_npz`); the API reads it to produce every download
format (:func:`strands_from_npz`), so the codec lives here, beside the table that holds it.
"""

from __future__ import annotations

import io

import numpy as np

__all__ = ["strands_to_npz", "strands_from_npz"]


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
