"""Wavefront ``.obj``: strands as line records, and the one OBJ triangle-mesh reader."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..strands import Strands
from ._core import Codec, check_strands, read_bytes, register, reject_options, segment_pairs

__all__ = ["read_obj", "write_obj", "read_obj_triangles"]


def _encode_obj(strands: Strands, polylines: bool = False) -> bytes:
    check_strands(strands)
    n = strands.n_points
    lines = [f"# struct2hair hair: {strands.n_strands} strands, {n} points, metres, +Y up\n"]
    if n:
        lines.append(("v %.9g %.9g %.9g\n" * n) % tuple(strands.points.ravel().tolist()))
    if not strands.n_strands:
        return "".join(lines).encode("ascii")
    if polylines:
        ids = (np.arange(n) + 1).astype(str)
        for piece in np.split(ids, strands.offsets[1:-1]):
            lines.append("l " + " ".join(piece.tolist()) + "\n")
    else:
        # One 2-vertex record per segment: Blender's importer keeps only the first
        # segment of a longer `l` record; 2-vertex records sharing vertices chain up.
        pairs = segment_pairs(strands) + 1
        lines.append(("l %d %d\n" * len(pairs)) % tuple(pairs.ravel().tolist()))
    return "".join(lines).encode("ascii")


def _chain_records(indices: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Join consecutive ``l`` records that continue each other (a record starting at the
    vertex where the previous one ended) into one strand; ``l i i`` is one point."""
    counts = np.asarray(counts, dtype=np.int64)
    ends = np.cumsum(counts)
    starts = ends - counts
    first, last = indices[starts], indices[ends - 1]
    degenerate = (counts == 2) & (first == last)
    joins = np.zeros(counts.size, dtype=bool)
    joins[1:] = (first[1:] == last[:-1]) & ~degenerate[1:] & ~degenerate[:-1]
    drop = np.zeros(indices.size, dtype=bool)
    drop[starts[joins]] = True  # the shared vertex, already emitted by the previous record
    drop[starts[degenerate] + 1] = True
    strand_of = np.cumsum(~joins) - 1
    kept = counts - joins - degenerate
    new_counts = np.bincount(strand_of, weights=kept, minlength=int(strand_of[-1]) + 1)
    return indices[~drop], new_counts.astype(np.int64)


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
    indices, counts = _chain_records(indices - 1, counts)
    return Strands(vertices[indices], np.concatenate([[0], np.cumsum(counts)]))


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
    flat, counts = _chain_records(np.concatenate(indices), [i.size for i in indices])
    return Strands(vertices[flat], np.concatenate([[0], np.cumsum(counts)]))


def read_obj(path) -> Strands:
    """Read Wavefront ``.obj`` polylines: ``v x y z`` vertices and ``l i j …`` records.

    A strand is a run of consecutive ``l`` records that continue each other (each
    starting at the vertex where the previous one ended), so both one record per strand
    (``l 1 2 3 …``) and the 2-vertex records :func:`write_obj` writes (``l 1 2``,
    ``l 2 3``, …) read back whole; ``l i i`` is a one-point strand.  The first index is
    the root.  Indices are 1-based; negative indices count back from the last vertex
    defined before the record; ``i/t`` references keep the vertex part.  Faces,
    normals, texture coordinates, groups and comments are ignored (and so are vertices
    no ``l`` record uses).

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
    return _decode_obj(read_bytes(path))


def write_obj(path, strands: Strands, *, polylines: bool = False) -> None:
    """Write strands as ``.obj`` lines; coordinates keep ``float32`` precision (9 digits).

    Each segment is a 2-vertex ``l`` record (``l 1 2``, ``l 2 3``, …), consecutive along
    the strand and sharing its vertices, so a 100-point strand is 100 vertices and 99
    edges.  Blender 3.4's OBJ importer keeps only the first segment of a longer ``l``
    record; a 2-vertex record is one edge in every importer.  A one-point strand is
    ``l i i``.  ``polylines=True`` writes one ``l`` record per strand instead (smaller;
    read whole by :func:`read_obj` and by importers that keep long records).
    """
    Path(path).write_bytes(_encode_obj(strands, polylines))


def read_obj_triangles(source, name: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (file order, no merging) and fan-triangulated faces of an OBJ mesh.

    The one OBJ mesh reader: :func:`struct2hair.head.load_head` and
    :func:`struct2hair.formats.load_head_dir` use it, so a head file means the same
    mesh everywhere.

    Parameters
    ----------
    source : str, Path or bytes
        The ``.obj`` file or its bytes.
    name : str, optional
        How error messages name the file (default: its file name).

    Returns
    -------
    vertices : ndarray (V, 3) float64
    faces : ndarray (F, 3) int64
        Polygons fanned into triangles; negative indices are relative to the vertices
        read so far.

    Raises
    ------
    FormatError
        On a malformed ``v`` or ``f`` line (named by line number), no vertices or no
        faces, an index out of range, or NaN coordinates.
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        buf, name = bytes(source), name or "OBJ mesh"
    else:
        path = Path(source)
        try:
            buf = path.read_bytes()
        except OSError as exc:
            raise FormatError(f"cannot read {path}: {exc}") from exc
        name = name or path.name
    verts, faces = [], []
    for lineno, line in enumerate(buf.decode("utf-8", errors="replace").splitlines(), 1):
        if line.startswith(("v ", "v\t")):
            parts = line.split()
            if len(parts) < 4:
                raise FormatError(f"{name}:{lineno}: vertex needs 3 coordinates")
            try:
                verts.append([float(x) for x in parts[1:4]])
            except ValueError:
                raise FormatError(f"{name}:{lineno}: bad vertex line {line!r}") from None
        elif line.startswith(("f ", "f\t")):
            try:
                idx = [int(t.split("/")[0]) for t in line.split()[1:]]
            except ValueError:
                raise FormatError(f"{name}:{lineno}: bad face line {line!r}") from None
            if len(idx) < 3:
                raise FormatError(f"{name}:{lineno}: a face needs 3 vertices")
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    if not verts or not faces:
        raise FormatError(f"{name} has no vertices or no faces")
    v = np.asarray(verts, np.float64)
    f = np.asarray(faces, np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise FormatError(f"{name}: a face refers to a vertex that does not exist")
    if not np.isfinite(v).all():
        raise FormatError(f"{name}: vertex coordinates contain NaN or infinity")
    return v, f


def _encode(strands, *, head=None, color=None, polylines: bool = False, **options) -> bytes:
    reject_options(".obj", options)  # OBJ lines have no material: the colour is not kept
    return _encode_obj(strands, polylines)


CODEC = register(Codec(".obj", "model/obj", _encode, _decode_obj))
