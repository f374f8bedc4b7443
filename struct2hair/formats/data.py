"""USC-HairSalon ``.data`` hairstyles (the CHS database's input format)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError
from ..strands import Strands
from ._core import (
    Codec,
    check_strands,
    read_bytes,
    register,
    reject_options,
    strands_or_format_error,
)

__all__ = ["read_data", "write_data"]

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
    return strands_or_format_error(points, offsets, ".data")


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
    check_strands(strands)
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
    return _decode_data(read_bytes(path))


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



def _encode(strands, *, head=None, color=None, **options) -> bytes:
    reject_options(".data", options)  # no head, no colour: the format has no room for them
    return _encode_data(strands)


CODEC = register(Codec(".data", "application/octet-stream", _encode, _decode_data))
