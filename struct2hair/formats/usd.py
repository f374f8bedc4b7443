"""USD ``BasisCurves`` strands (``.usda`` text, ``.usdc`` binary) with ``widths``,
``primvars:displayColor`` and the head mesh; usd-core is imported on first use."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError
from ..strands import Strands
from ._core import (
    DEFAULT_HAIR_COLOR,
    DEFAULT_HAIR_WIDTH,
    DEFAULT_TIP_RATIO,
    Codec,
    check_strands,
    head_arrays,
    register,
    reject_options,
    strands_or_format_error,
    taper_widths,
)
from .color import linear_to_srgb, parse_color, srgb_to_linear

__all__ = ["read_usd", "write_usd"]


def _encode_usd_file(path: Path, strands: Strands, head=None,
                     width: float = DEFAULT_HAIR_WIDTH, color=None,
                     tip_ratio: float | None = None) -> None:
    from pxr import Gf, Usd, UsdGeom, Vt

    check_strands(strands)
    head_mesh = head_arrays(head)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/Hairstyle")
    stage.SetDefaultPrim(root.GetPrim())
    stage.GetRootLayer().documentation = "struct2hair hairstyle"  # the file's writer
    curves = UsdGeom.BasisCurves.Define(stage, "/Hairstyle/Hair")
    curves.CreateTypeAttr(UsdGeom.Tokens.linear)
    curves.CreateBasisAttr(UsdGeom.Tokens.bezier)  # ignored for linear curves
    curves.CreateWrapAttr(UsdGeom.Tokens.nonperiodic)
    curves.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(strands.counts.astype(np.int32)))
    curves.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(strands.points.astype(np.float32)))
    if tip_ratio is None or tip_ratio == 1:
        curves.CreateWidthsAttr(Vt.FloatArray([float(width)]))
        curves.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    else:  # root->tip taper, one width per point ("vertex" interpolation)
        curves.CreateWidthsAttr(Vt.FloatArray.FromNumpy(taper_widths(strands, width, tip_ratio)))
        curves.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    linear = DEFAULT_HAIR_COLOR if color is None else srgb_to_linear(color)
    curves.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*(float(c) for c in linear))]))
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
                parts.append(strands_or_format_error(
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


def write_usd(path, strands: Strands, *, head=None, width: float = DEFAULT_HAIR_WIDTH,
              color=None, tip_ratio: float | None = None) -> None:
    """Write strands as a USD ``BasisCurves`` prim (``.usda`` text, ``.usdc`` binary).

    The stage has ``upAxis = "Y"``, ``metersPerUnit = 1`` and default prim
    ``/Hairstyle``; the strands are ``/Hairstyle/Hair`` (type ``linear``, non-periodic,
    ``curveVertexCounts``, ``points``, ``widths``, ``extent`` and a constant
    ``primvars:displayColor``, linear RGB); the head, when given, is the triangle
    ``Mesh`` ``/Hairstyle/Head``.

    Parameters
    ----------
    path : str or Path
        Output file; ``.usda`` writes text, ``.usdc`` / ``.usd`` the binary crate format.
    strands : Strands
        3-D strands in the head frame.
    head : Head or (vertices, faces), optional
    width : float, optional
        Strand width in metres (at the root when tapered).
    color : str or sequence of 3 floats, optional
        sRGB hair colour (``'#rrggbb'`` or floats in [0, 1]); default
        ``DEFAULT_HAIR_COLOR``.
    tip_ratio : float, optional
        Taper the widths linearly to ``tip_ratio * width`` at the tips (``vertex``
        interpolation, one width per point); None or 1 writes one constant width.
    """
    if not np.isfinite(width) or width <= 0:
        raise InputError(f"width must be a positive number of metres, got {width}")
    _encode_usd_file(Path(path), strands, head, width, parse_color(color), tip_ratio)


def _usd_bytes(strands, ext: str, *, head=None, color=None, width=DEFAULT_HAIR_WIDTH,
               tip_ratio=DEFAULT_TIP_RATIO, **options) -> bytes:
    reject_options(ext, options)
    with tempfile.TemporaryDirectory(prefix="struct2hair-") as tmp:
        target = Path(tmp) / f"hair{ext}"
        write_usd(target, strands, head=head, width=width, color=color, tip_ratio=tip_ratio)
        return target.read_bytes()


def _from_usd_bytes(buf: bytes, ext: str, return_head: bool = False):
    with tempfile.TemporaryDirectory(prefix="struct2hair-") as tmp:
        source = Path(tmp) / f"hair{ext}"
        source.write_bytes(buf)
        return read_usd(source, return_head)


def _usd_color(buf: bytes, ext: str):
    """sRGB ``displayColor`` of the first ``BasisCurves`` prim (its mean), or None."""
    from pxr import Sdf, Usd, UsdGeom

    with tempfile.TemporaryDirectory(prefix="struct2hair-") as tmp:
        source = Path(tmp) / f"hair{ext}"
        source.write_bytes(buf)
        stage = Usd.Stage.Open(Sdf.Layer.OpenAsAnonymous(str(source)))
        for prim in stage.Traverse():
            if prim.IsA(UsdGeom.BasisCurves):
                value = UsdGeom.BasisCurves(prim).GetDisplayColorAttr().Get()
                if value:
                    linear = np.asarray(value, np.float64).reshape(-1, 3).mean(axis=0)
                    return tuple(float(c) for c in linear_to_srgb(linear))
    return None


for _ext, _mime, _aliases in ((".usda", "model/vnd.usda", ()),
                              (".usdc", "model/vnd.usd", (".usd",))):
    register(Codec(
        _ext, _mime,
        lambda strands, *, _ext=_ext, **kw: _usd_bytes(strands, _ext, **kw),
        lambda buf, _ext=_ext: _from_usd_bytes(buf, _ext),
        decode_with_head=lambda buf, _ext=_ext: _from_usd_bytes(buf, _ext, True),
        read_color=lambda buf, _ext=_ext: _usd_color(buf, _ext),
        aliases=_aliases))
