"""Binary glTF 2.0 (``.glb``) strands: exact ``float32`` LINES, or a compact asset for
real-time engines (simplified, 16-bit quantised positions, optional meshopt).

:class:`GlbBuilder` assembles any ``.glb`` from numpy arrays (the hair-card writer in
:mod:`struct2hair.cards` uses it too); :func:`write_glb` / :func:`read_glb` are the
strand codec.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError
from ..strands import Strands
from ..vectors import vertex_normals
from ._core import (
    DEFAULT_HAIR_COLOR,
    Codec,
    along_strand,
    check_strands,
    head_arrays,
    read_bytes,
    register,
    reject_options,
    segment_pairs,
)
from .color import linear_to_srgb, parse_color, srgb_to_linear
from .decimate import DEFAULT_TOLERANCE, decimate_strands

__all__ = ["read_glb", "write_glb", "GlbBuilder", "gltfpack_command", "meshopt_compress"]

_GLB_MAGIC, _GLB_JSON, _GLB_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942
_GLTF_BYTE, _GLTF_UBYTE, _GLTF_SHORT, _GLTF_USHORT, _GLTF_UINT, _GLTF_FLOAT = (
    5120, 5121, 5122, 5123, 5125, 5126)
_GLTF_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_GLTF_NORMALISE = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_GLTF_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
_GLTF_LINES, _GLTF_LINE_STRIP, _GLTF_TRIANGLES = 1, 3, 4
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_QUANTIZATION = "KHR_mesh_quantization"
_MESHOPT = "EXT_meshopt_compression"
_HEAD_COLOR = [0.8, 0.7, 0.62, 1.0]
_MAX_UINT16_VERTICES = 65535  # 65535 itself is the primitive-restart value: keep clear


def _pad4(data: bytes, fill: bytes) -> bytes:
    return data + fill * (-len(data) % 4)


class GlbBuilder:
    """Collects buffers, accessors, materials, meshes and nodes, then packs one ``.glb``.

    Every array goes into the single embedded BIN buffer, 4-byte aligned; POSITION
    accessors get their ``min`` / ``max`` (glTF requires them).  Extensions are
    declared in ``extensionsUsed`` (and ``extensionsRequired`` when asked) as they are
    used.

    Examples
    --------
    >>> b = GlbBuilder()
    >>> pos = b.accessor(np.zeros((3, 3), np.float32), "VEC3", bounds=True)
    >>> mesh = b.mesh("tri", [{"attributes": {"POSITION": pos}, "mode": 4}])
    >>> _ = b.node("tri", mesh=mesh)
    >>> b.to_bytes()[:4]
    b'glTF'
    """

    def __init__(self, extras: dict | None = None):
        self._blobs: list[bytes] = []
        self._offset = 0
        self.document: dict = {
            "asset": {"version": "2.0", "generator": "struct2hair"},
            "scene": 0,
            "scenes": [{"name": "struct2hair"}],
        }
        if extras:
            self.document["asset"]["extras"] = extras
        self._used: list[str] = []
        self._required: list[str] = []

    def _append(self, key: str, item: dict) -> int:
        self.document.setdefault(key, []).append(item)
        return len(self.document[key]) - 1

    def use_extension(self, name: str, required: bool = False) -> None:
        """Declare an extension in ``extensionsUsed`` (and ``extensionsRequired``)."""
        if name not in self._used:
            self._used.append(name)
        if required and name not in self._required:
            self._required.append(name)

    def buffer_view(self, data: bytes, target: int | None = None,
                    stride: int | None = None) -> int:
        """A buffer view over ``data`` (appended to the BIN chunk, 4-byte aligned)."""
        view = {"buffer": 0, "byteOffset": self._offset, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        if stride is not None:
            view["byteStride"] = stride
        self._blobs.append(_pad4(data, b"\0"))
        self._offset += len(self._blobs[-1])
        return self._append("bufferViews", view)

    def accessor(self, array: np.ndarray, kind: str, *, normalized: bool = False,
                 bounds: bool = False, indices: bool = False) -> int:
        """An accessor of ``array`` (N, width) or (N,), its component type from the dtype.

        Vertex attributes whose rows are not a multiple of 4 bytes (e.g. ``int16`` VEC3)
        are padded to a 4-byte ``byteStride``, as glTF requires of vertex data.
        """
        array = np.asarray(array)
        component = {np.dtype(v).str.lstrip("<|"): k for k, v in _GLTF_COMPONENTS.items()}[
            array.dtype.str.lstrip("<|")]
        count = int(array.shape[0])
        width = _GLTF_WIDTH[kind]
        little = array.dtype.newbyteorder("<")
        rows = np.ascontiguousarray(array.reshape(count, width)).astype(little)
        stride = None
        if not indices and rows.strides[0] % 4:
            stride = rows.strides[0] + (-rows.strides[0] % 4)
            padded = np.zeros((count, stride), np.uint8)
            padded[:, :rows.strides[0]] = rows.view(np.uint8).reshape(count, -1)
            data = padded.tobytes()
        else:
            data = rows.tobytes()
        view = self.buffer_view(data, _ELEMENT_ARRAY_BUFFER if indices else _ARRAY_BUFFER,
                                stride)
        item = {"bufferView": view, "componentType": component, "count": count, "type": kind}
        if normalized:
            item["normalized"] = True
        if bounds:
            lo, hi = rows.min(axis=0), rows.max(axis=0)
            cast = float if array.dtype.kind == "f" else int
            item["min"] = [cast(x) for x in lo]
            item["max"] = [cast(x) for x in hi]
        return self._append("accessors", item)

    def image_png(self, png: bytes, name: str) -> int:
        """An embedded PNG image and the texture (with a repeat-free sampler) using it."""
        view = self.buffer_view(png)
        image = self._append("images", {"name": name, "bufferView": view,
                                        "mimeType": "image/png"})
        if "samplers" not in self.document:
            # Linear filtering with mipmaps; clamp so the card edges do not bleed.
            self._append("samplers", {"magFilter": 9729, "minFilter": 9987,
                                      "wrapS": 33071, "wrapT": 33071})
        return self._append("textures", {"sampler": 0, "source": image})

    def material(self, item: dict) -> int:
        return self._append("materials", item)

    def mesh(self, name: str, primitives: list[dict], extras: dict | None = None) -> int:
        item = {"name": name, "primitives": primitives}
        if extras:
            item["extras"] = extras
        return self._append("meshes", item)

    def node(self, name: str, *, mesh: int | None = None, translation=None, scale=None,
             children: list[int] | None = None, root: bool = True,
             extras: dict | None = None, extensions: dict | None = None) -> int:
        item: dict = {"name": name}
        if mesh is not None:
            item["mesh"] = mesh
        if translation is not None:
            item["translation"] = [float(x) for x in translation]
        if scale is not None:
            item["scale"] = [float(x) for x in scale]
        if children:
            item["children"] = children
        if extras:
            item["extras"] = extras
        if extensions:
            item["extensions"] = extensions
        index = self._append("nodes", item)
        if root:
            self.document["scenes"][0].setdefault("nodes", []).append(index)
        return index

    def to_bytes(self) -> bytes:
        """The ``.glb`` container: header, JSON chunk, BIN chunk (when there is data)."""
        document = dict(self.document)
        if self._used:
            document["extensionsUsed"] = list(self._used)
        if self._required:
            document["extensionsRequired"] = list(self._required)
        if self._blobs:
            document["buffers"] = [{"byteLength": self._offset}]
        json_chunk = _pad4(json.dumps(document, separators=(",", ":")).encode("utf-8"), b" ")
        chunks = struct.pack("<II", len(json_chunk), _GLB_JSON) + json_chunk
        if self._blobs:
            bin_chunk = b"".join(self._blobs)
            chunks += struct.pack("<II", len(bin_chunk), _GLB_BIN) + bin_chunk
        return struct.pack("<III", _GLB_MAGIC, 2, 12 + len(chunks)) + chunks


def hair_material(color=None, tip_color=None, *, name: str = "hair") -> tuple[dict, tuple | None]:
    """The PBR hair material and, with a ``tip_color``, the linear (root, tip) colours
    the per-vertex ``COLOR_0`` must blend between.

    glTF multiplies ``baseColorFactor`` by ``COLOR_0``: the factor is the brighter of
    root and tip per channel, and ``COLOR_0`` (≤ 1) scales it down to the exact colour.
    """
    root = (srgb_to_linear(color) if color is not None else np.asarray(DEFAULT_HAIR_COLOR))
    tip = parse_color(tip_color, "tip_color")
    blend = None
    factor = root
    if tip is not None:
        tip_linear = srgb_to_linear(tip)
        factor = np.maximum(root, tip_linear)
        blend = (root, tip_linear, factor)
    material = {"name": name, "pbrMetallicRoughness": {
        "baseColorFactor": [*(float(c) for c in factor), 1.0], "metallicFactor": 0.0,
        "roughnessFactor": 0.6}}
    return material, blend


def _vertex_colors(strands: Strands, blend) -> np.ndarray:
    """Normalised ``uint8`` VEC4 ``COLOR_0`` blending root into tip (divided by the factor)."""
    root, tip, factor = blend
    t = along_strand(strands)[:, None]
    rgb = (root[None] * (1 - t) + tip[None] * t) / np.where(factor > 0, factor, 1.0)[None]
    rgba = np.ones((strands.n_points, 4))
    rgba[:, :3] = np.clip(rgb, 0, 1)
    return np.rint(rgba * 255).astype(np.uint8)


def quantize_positions(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``int16`` positions and the node ``translation`` / ``scale`` that restore metres.

    ``points ≈ translation + scale * q`` with ``q`` in [-32767, 32767] spanning the
    bounding box; the error is at most half a step, ``extent / 65534 / 2`` per axis.
    """
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2
    scale = np.maximum((hi - lo) / 2 / 32767.0, 1e-12)
    q = np.rint((points - centre) / scale)
    return np.clip(q, -32767, 32767).astype(np.int16), centre, scale




def _chunks_by_vertices(counts: np.ndarray, limit: int) -> list[tuple[int, int]]:
    """Runs of whole strands [first, stop) with at most ``limit`` points each."""
    runs, first, total = [], 0, 0
    for i, c in enumerate(counts.tolist()):
        if total + c > limit and i > first:
            runs.append((first, i))
            first, total = i, 0
        total += c
    if first < counts.size:
        runs.append((first, counts.size))
    return runs


def _add_head(builder: GlbBuilder, head_mesh) -> None:
    vertices, faces = head_mesh
    position = builder.accessor(vertices.astype("<f4"), "VEC3", bounds=True)
    # Area-weighted normals so three.js shades the head smoothly; +Y where no face.
    shading = vertex_normals(vertices, faces, fallback=(0.0, 1.0, 0.0)).astype("<f4")
    normal = builder.accessor(shading, "VEC3")
    indices = builder.accessor(faces.reshape(-1).astype("<u4"), "SCALAR", indices=True)
    material = builder.material({"name": "head", "pbrMetallicRoughness": {
        "baseColorFactor": list(_HEAD_COLOR), "metallicFactor": 0.0, "roughnessFactor": 0.9}})
    mesh = builder.mesh("head", [{"attributes": {"POSITION": position, "NORMAL": normal},
                                  "indices": indices, "mode": _GLTF_TRIANGLES,
                                  "material": material}])
    builder.node("head", mesh=mesh)


def _encode_glb(strands: Strands, head=None, color=None, tip_color=None, *,
                compact: bool = False, tolerance: float | None = None,
                n_strands: int | None = None, n_points: int | None = None,
                meshopt: bool = False) -> bytes:
    check_strands(strands)
    head_mesh = head_arrays(head)
    color = parse_color(color)
    if strands.n_points >= 2**32:
        raise InputError("too many points for glTF uint32 indices")
    original = strands
    if compact or n_strands is not None or n_points is not None:
        strands = decimate_strands(strands, n_strands=n_strands, n_points=n_points,
                                   tolerance=(DEFAULT_TOLERANCE if tolerance is None
                                              else tolerance) if compact else tolerance)
    extras = {"n_strands": strands.n_strands, "unit": "metre", "up": "+Y"}
    if color is not None:
        extras["hair_color"] = "#" + "".join(f"{int(round(c * 255)):02x}" for c in color)
    if strands is not original:
        extras.update(n_points=strands.n_points, source_points=original.n_points)
    builder = GlbBuilder(extras)
    if strands.n_strands:  # glTF forbids empty accessors: zero strands -> no hair mesh
        material, blend = hair_material(color, tip_color)
        material_index = builder.material(material)
        colors = _vertex_colors(strands, blend) if blend is not None else None
        primitives = []
        translation = scale = None
        if compact:
            # KHR_mesh_quantization: int16 positions, the node's TRS maps them to metres;
            # strands split into primitives of < 65,536 vertices for uint16 indices.
            builder.use_extension(_QUANTIZATION, required=True)
            q, translation, scale = quantize_positions(strands.points.astype(np.float64))
            for first, stop in _chunks_by_vertices(strands.counts, _MAX_UINT16_VERTICES):
                part = strands.subset(np.arange(first, stop))
                lo, hi = strands.offsets[first], strands.offsets[stop]
                attributes = {"POSITION": builder.accessor(q[lo:hi], "VEC3", bounds=True)}
                if colors is not None:
                    attributes["COLOR_0"] = builder.accessor(colors[lo:hi], "VEC4",
                                                             normalized=True)
                index = builder.accessor(segment_pairs(part).reshape(-1).astype("<u2"),
                                         "SCALAR", indices=True)
                primitives.append({"attributes": attributes, "indices": index,
                                   "mode": _GLTF_LINES, "material": material_index})
        else:
            attributes = {"POSITION": builder.accessor(strands.points.astype("<f4"), "VEC3",
                                                       bounds=True)}
            if colors is not None:
                attributes["COLOR_0"] = builder.accessor(colors, "VEC4", normalized=True)
            index = builder.accessor(segment_pairs(strands).reshape(-1).astype("<u4"),
                                     "SCALAR", indices=True)
            primitives.append({"attributes": attributes, "indices": index,
                               "mode": _GLTF_LINES, "material": material_index})
        mesh = builder.mesh("hair", primitives)
        builder.node("hair", mesh=mesh, translation=translation, scale=scale)
    if head_mesh is not None:
        _add_head(builder, head_mesh)
    data = builder.to_bytes()
    return meshopt_compress(data) if meshopt else data


def gltfpack_command() -> list[str] | None:
    """The command that runs ``gltfpack`` (``$STRUCT2HAIR_GLTFPACK``, a ``gltfpack`` on
    ``PATH``, or the npm package ``scripts/setup`` installs under ``tools/``), or None."""
    env = os.environ.get("STRUCT2HAIR_GLTFPACK")
    if env:
        return env.split()
    local = Path(__file__).resolve().parents[2] / "tools" / "node_modules" / "gltfpack" / "cli.js"
    node = shutil.which("node")
    if local.is_file() and node:
        return [node, str(local)]
    found = shutil.which("gltfpack")
    return [found] if found else None


def meshopt_compress(glb: bytes, *, timeout: float = 120.0) -> bytes:
    """``glb`` with its buffers compressed by ``gltfpack -c`` (``EXT_meshopt_compression``).

    gltfpack keeps the quantisation, nodes, materials and extras (``-noq -kn -km -ke``)
    and only adds the meshopt filters, so decoded geometry is the input's.

    Raises
    ------
    InputError
        If gltfpack is not installed (run ``scripts/setup``) or fails.

    References
    ----------
    A. Kapoulkine, meshoptimizer / gltfpack, https://github.com/zeux/meshoptimizer
    """
    command = gltfpack_command()
    if command is None:
        raise InputError("meshopt compression needs gltfpack: run scripts/setup (npm "
                         "package under tools/) or set STRUCT2HAIR_GLTFPACK",
                         code="gltfpack_missing")
    with tempfile.TemporaryDirectory(prefix="struct2hair-") as tmp:
        source, target = Path(tmp) / "in.glb", Path(tmp) / "out.glb"
        source.write_bytes(glb)
        done = subprocess.run([*command, "-i", str(source), "-o", str(target), "-c",
                               "-noq", "-kn", "-km", "-ke"],
                              capture_output=True, text=True, timeout=timeout, check=False)
        if done.returncode != 0 or not target.is_file():
            raise InputError(f"gltfpack failed: {(done.stderr or done.stdout).strip()[:300]}")
        return target.read_bytes()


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



def _node_matrix(node: dict) -> np.ndarray:
    """Local 4×4 (column-vector) transform of a glTF node: ``matrix`` or T·R·S."""
    if "matrix" in node:
        m = np.asarray(node["matrix"], dtype=np.float64)
        if m.shape != (16,) or not np.isfinite(m).all():
            raise FormatError(".glb node matrix is not 16 finite numbers")
        return m.reshape(4, 4).T  # glTF stores column-major
    t = np.asarray(node.get("translation", [0, 0, 0]), dtype=np.float64)
    x, y, z, w = np.asarray(node.get("rotation", [0, 0, 0, 1]), dtype=np.float64)
    s = np.asarray(node.get("scale", [1, 1, 1]), dtype=np.float64)
    if t.shape != (3,) or s.shape != (3,) or not np.isfinite([*t, x, y, z, w, *s]).all():
        raise FormatError(".glb node translation / rotation / scale is malformed")
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


def _mesh_transforms(document: dict) -> dict[int, np.ndarray]:
    """World transform of every mesh instanced by the default scene (first instance)."""
    nodes = document.get("nodes", [])
    if not isinstance(nodes, list):
        raise FormatError(".glb 'nodes' is not a list")
    scenes = document.get("scenes") or [{"nodes": list(range(len(nodes)))}]
    roots = scenes[int(document.get("scene", 0))].get("nodes", [])
    found: dict[int, np.ndarray] = {}
    stack = [(int(i), np.eye(4), 0) for i in roots]
    while stack:
        index, parent, depth = stack.pop()
        if depth > 64 or not 0 <= index < len(nodes):
            raise FormatError(f".glb node {index} is out of range or nested too deep")
        node = nodes[index]
        world = parent @ _node_matrix(node)
        if "mesh" in node:
            found.setdefault(int(node["mesh"]), world)
        stack.extend((int(c), world, depth + 1) for c in node.get("children", []))
    return found


def _decode_glb(buf: bytes, return_head: bool = False):
    try:
        return _decode_glb_document(buf, return_head)
    except (KeyError, TypeError, IndexError, ValueError, AttributeError, OverflowError) as exc:
        if isinstance(exc, FormatError):
            raise
        # Hostile JSON (wrong types where objects or numbers belong): one clear error.
        raise FormatError(f".glb JSON has an invalid structure ({type(exc).__name__}: "
                          f"{exc})") from exc


def _positions(document: dict, binary: bytes, index) -> np.ndarray:
    """POSITION accessor as float64 (dequantised: normalised integers scaled to [-1, 1])."""
    points = _gltf_accessor(document, binary, index, ("VEC3",))
    accessor = document["accessors"][index]
    if accessor.get("normalized") and accessor["componentType"] in _GLTF_NORMALISE:
        scale = _GLTF_NORMALISE[accessor["componentType"]]
        points = np.maximum(points.astype(np.float64) / scale, -1.0)
    return points.astype(np.float64)


def _decode_glb_document(buf: bytes, return_head: bool):
    document, binary = _glb_chunks(buf)
    if _MESHOPT in (document.get("extensionsRequired") or []):
        raise FormatError(".glb uses EXT_meshopt_compression, which this reader does not "
                          "decode; load it in an engine (three.js MeshoptDecoder) or write "
                          "it without meshopt", code="unsupported_extension")
    parts: list[Strands] = []
    head = None
    meshes = document.get("meshes", [])
    if not isinstance(meshes, list):
        raise FormatError(".glb 'meshes' is not a list")
    transforms = _mesh_transforms(document) if meshes else {}
    for m, mesh in enumerate(meshes):
        try:
            primitives = list(mesh["primitives"])
        except (KeyError, TypeError) as exc:
            raise FormatError(f".glb mesh {m} has no primitives list") from exc
        world = transforms.get(m, np.eye(4))
        moved = not np.allclose(world, np.eye(4), rtol=0, atol=0)
        for primitive in primitives:
            if not isinstance(primitive, dict) or "POSITION" not in primitive.get(
                    "attributes", {}):
                raise FormatError(f".glb mesh {m} has a primitive without POSITION")
            mode = primitive.get("mode", _GLTF_TRIANGLES)
            if mode not in (_GLTF_LINES, _GLTF_LINE_STRIP, _GLTF_TRIANGLES):
                continue
            points = _positions(document, binary, primitive["attributes"]["POSITION"])
            if moved:
                points = points @ world[:3, :3].T + world[:3, 3]
            points = points.astype(np.float32)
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


def _read_color(buf: bytes):
    """sRGB colour of the first LINES primitive's material (``baseColorFactor``)."""
    document, _ = _glb_chunks(buf)
    for mesh in document.get("meshes", []):
        for primitive in mesh.get("primitives", []):
            if primitive.get("mode", _GLTF_TRIANGLES) in (_GLTF_LINES, _GLTF_LINE_STRIP) \
                    and "material" in primitive:
                factor = document["materials"][primitive["material"]]["pbrMetallicRoughness"][
                    "baseColorFactor"]
                return tuple(float(c) for c in linear_to_srgb(factor[:3]))
    return None


def read_glb(path, return_head: bool = False):
    """Read the strands (LINES / LINE_STRIP primitives) of a binary glTF 2.0 file.

    Strands are rebuilt from the line index pairs: consecutive segments sharing a
    vertex (``(a, b), (b, c)``) continue a strand, and the degenerate pair ``(i, i)``
    that :func:`write_glb` uses for a one-point strand is one point.  Node transforms
    of the default scene are applied (the compact files keep their 16-bit positions in
    a scaled node, ``KHR_mesh_quantization``); normalised integer positions are
    dequantised; TRIANGLES primitives are the head.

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
        external buffers, indices out of range, NaN positions, or a file that requires
        ``EXT_meshopt_compression`` (code ``unsupported_extension``).
    """
    return _decode_glb(read_bytes(path), return_head)


def write_glb(path, strands: Strands, *, head=None, color=None, tip_color=None,
              compact: bool = False, tolerance: float | None = None,
              n_strands: int | None = None, n_points: int | None = None,
              meshopt: bool = False) -> None:
    """Write strands (and optionally the head mesh) as a binary glTF 2.0 ``.glb``.

    By default the strands are one mesh primitive of mode LINES (1): a ``POSITION``
    accessor (``float32`` VEC3 with ``min``/``max``) and ``uint32`` index pairs, one
    pair per segment — exact, no extension.  With ``compact=True`` the strands are
    first simplified (every dropped point within ``tolerance`` of the kept polyline),
    positions are ``int16`` under a scaled, translated node (``KHR_mesh_quantization``,
    a step of ≈ 6 µm over a head-sized box) and index pairs ``uint16`` in primitives of
    fewer than 65,536 vertices.  The head, when given, is a second node whose primitive
    is TRIANGLES with ``POSITION``, ``NORMAL`` and ``uint32`` indices.  Units are metres
    and +Y is up, as glTF requires.  With zero strands (and no head) the file holds an
    empty scene, since glTF forbids empty accessors.

    Parameters
    ----------
    path : str or Path
        Output file.
    strands : Strands
        3-D strands in the head frame.
    head : Head or (vertices, faces), optional
        Head mesh to include.
    color : str or sequence of 3 floats, optional
        sRGB hair colour (``'#rrggbb'`` or floats in [0, 1]); written linear as the hair
        material's ``baseColorFactor`` (default: ``DEFAULT_HAIR_COLOR``).
    tip_color : str or sequence of 3 floats, optional
        sRGB colour at the tips: adds a per-vertex ``COLOR_0`` blending root into tip.
    compact : bool, optional
        Simplified, quantised strands for real-time engines (see above).
    tolerance : float, optional
        Simplification tolerance in metres (default ``DEFAULT_TOLERANCE`` = 0.3 mm when
        ``compact``; none otherwise).
    n_strands, n_points : int, optional
        Keep a seeded subset of ``n_strands`` strands / resample each to ``n_points``.
    meshopt : bool, optional
        Compress the buffers with gltfpack (``EXT_meshopt_compression``, required by the
        file; engines decode it with meshoptimizer's decoder).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> s = Strands.from_list([[[0, 0, 0], [0, 0.1, 0], [0, 0.2, 0.05]]])
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.glb"
    >>> write_glb(p, s); read_glb(p) == s
    True
    """
    Path(path).write_bytes(_encode_glb(strands, head, color, tip_color, compact=compact,
                                       tolerance=tolerance, n_strands=n_strands,
                                       n_points=n_points, meshopt=meshopt))


def _encode(strands, *, head=None, color=None, **options) -> bytes:
    allowed = {"tip_color", "compact", "tolerance", "n_strands", "n_points", "meshopt"}
    reject_options(".glb", {k: v for k, v in options.items() if k not in allowed})
    return _encode_glb(strands, head, color, **options)


CODEC = register(Codec(".glb", "model/gltf-binary", _encode, _decode_glb,
                       decode_with_head=lambda buf: _decode_glb(buf, True),
                       read_color=_read_color))
