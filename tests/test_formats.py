"""Hair file formats: round trips, independent readers, malformed input, ``convert``."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from struct2hair import formats
from struct2hair.cli import main
from struct2hair.errors import FormatError, InputError
from struct2hair.strands import Strands

EXACT = (".data", ".hair", ".glb", ".usdc", ".usda")  # bit-exact float32 round trips


def _random_strands(seed: int = 0, n: int = 7) -> Strands:
    rng = np.random.default_rng(seed)
    counts = rng.integers(2, 12, size=n)
    counts[2] = 1  # a one-point strand in the middle
    return Strands.from_list([rng.normal(scale=0.1, size=(c, 3)) for c in counts])


def _tetra():
    vertices = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return vertices, faces


@pytest.mark.parametrize("ext", formats.FORMATS)
def test_round_trip_random_one_point_and_empty(tmp_path, ext):
    strands = _random_strands()
    formats.write_strands(tmp_path / f"a{ext}", strands)
    back = formats.read_strands(tmp_path / f"a{ext}")
    assert back.counts.tolist() == strands.counts.tolist()
    if ext in EXACT:
        assert back == strands
    else:  # .obj: 9 significant digits reproduce float32 exactly as well
        assert np.array_equal(back.points, strands.points)
    formats.write_strands(tmp_path / f"e{ext}", Strands.empty())
    assert formats.read_strands(tmp_path / f"e{ext}").n_strands == 0
    single = Strands.from_list([[[0.01, 0.02, 0.03]]])
    formats.write_strands(tmp_path / f"s{ext}", single)
    assert formats.read_strands(tmp_path / f"s{ext}") == single


@pytest.mark.parametrize("ext", formats.FORMATS)
def test_bytes_round_trip_matches_file(tmp_path, ext):
    strands = _random_strands(1)
    data = formats.strands_to_bytes(strands, ext.lstrip("."))
    assert formats.strands_from_bytes(data, ext) .allclose(strands, atol=0)
    formats.write_strands(tmp_path / f"a{ext}", strands)
    if ext != ".usdc":  # the crate format embeds no path but may order tokens freely
        assert (tmp_path / f"a{ext}").read_bytes() == data


def test_data_layout_and_zero_vertex_strands_skipped():
    blob = struct.pack("<i", 3) + struct.pack("<i", 1) + struct.pack("<3f", 1, 2, 3)
    blob += struct.pack("<i", 0)  # an empty strand: skipped
    blob += struct.pack("<i", 2) + struct.pack("<6f", 0, 0, 0, 0, 1, 0)
    strands = formats.strands_from_bytes(blob, "data")
    assert strands.counts.tolist() == [1, 2]
    assert strands.points.tolist() == [[1, 2, 3], [0, 0, 0], [0, 1, 0]]
    expected = (struct.pack("<ii3f", 2, 1, 1, 2, 3)
                + struct.pack("<i6f", 2, 0, 0, 0, 0, 1, 0))
    assert formats.strands_to_bytes(strands, "data") == expected


def test_data_reads_10k_strands(tmp_path):
    rng = np.random.default_rng(3)
    strands = Strands.from_array(rng.normal(size=(10_000, 100, 3)).astype(np.float32))
    formats.write_data(tmp_path / "big.data", strands)
    assert (tmp_path / "big.data").stat().st_size == 4 + 10_000 * 4 + 10_000 * 100 * 12
    assert formats.read_data(tmp_path / "big.data") == strands


#: Malformed .data input and what its error says.
_DATA_MALFORMED = [
    (b"\x01\x00", "too short"),
    (struct.pack("<i", -1), "negative"),
    (struct.pack("<i", 2**31 - 1), "room for at most"),
    (struct.pack("<ii", 1, -5), "negative vertex count"),
    (struct.pack("<ii", 1, 2**30) + b"\0" * 12, "truncated"),
    (struct.pack("<ii3f", 2, 1, 0, 0, 0), "truncated"),
    (struct.pack("<ii3fi", 1, 1, 0, 0, 0, 7), "trailing"),
    (struct.pack("<ii3f", 1, 1, 0, float("nan"), 0), "NaN"),
    (struct.pack("<ii3f", 1, 1, 0, float("inf"), 0), "NaN or infinite"),
    (struct.pack("<ii3f", 1, 1, 0, 0, 0)[:-1], "multiple of 4"),
]


def test_hair_attributes_round_trip(tmp_path):
    strands = _random_strands(2)
    n = strands.n_points
    thickness = np.linspace(1e-4, 5e-5, n, dtype=np.float32)
    color = np.random.default_rng(0).random((n, 3)).astype(np.float32)
    formats.write_hair(tmp_path / "a.hair", strands, thickness=thickness, color=color,
                       transparency=0.25, info="test hair")
    back, attrs = formats.read_hair(tmp_path / "a.hair", return_attributes=True)
    assert back == strands
    assert np.array_equal(attrs["thickness"], thickness)
    assert np.array_equal(attrs["color"], color)
    assert "transparency" not in attrs and attrs["default_transparency"] == 0.25
    assert attrs["info"] == "test hair"
    raw = (tmp_path / "a.hair").read_bytes()
    signature, hairs, points, flags = struct.unpack_from("<4sIII", raw)
    assert (signature, hairs, points, flags) == (b"HAIR", len(strands), n, 1 | 2 | 4 | 16)
    assert len(raw) == 128 + 2 * hairs + 12 * n + 4 * n + 12 * n


def test_hair_reads_default_segments_and_all_arrays():
    # Two hairs of 3 points, no segments array, every optional array present.
    header = struct.pack("<4sIIIIff3f88s", b"HAIR", 2, 6, 2 | 4 | 8 | 16, 2, 1.0, 0.5,
                         0.1, 0.2, 0.3, b"x")
    pts = np.arange(18, dtype="<f4")
    blob = (header + pts.tobytes() + np.full(6, 2, "<f4").tobytes()
            + np.full(6, 0.75, "<f4").tobytes() + np.ones(18, "<f4").tobytes())
    strands, attrs = formats.hair._decode_hair(blob)
    assert strands.counts.tolist() == [3, 3]
    assert np.array_equal(strands.points.ravel(), pts)
    assert attrs["thickness"].tolist() == [2] * 6
    assert attrs["transparency"].tolist() == [0.75] * 6
    assert attrs["color"].shape == (6, 3)
    assert attrs["default_color"] == pytest.approx((0.1, 0.2, 0.3))


def _hair_header(hairs, points, flags=3, signature=b"HAIR"):
    return struct.pack("<4sIIIIff3f88s", signature, hairs, points, flags, 0, 1, 0, 0, 0, 0, b"")


#: Malformed .hair input and what its error says.
_HAIR_MALFORMED = [
    (b"HAIR" + b"\0" * 20, "too short"),
    (_hair_header(1, 2, signature=b"HAIX") + b"\0" * 26, "signature"),
    (_hair_header(1, 2, flags=1) + b"\0" * 2, "no points"),
    (_hair_header(2**32 - 1, 2**32 - 1) + b"\0" * 64, "needing"),
    (_hair_header(1, 3) + struct.pack("<H", 1) + b"\0" * 36, "imply 2 points"),
    (_hair_header(1, 1) + struct.pack("<H3f", 0, 0, float("nan"), 0), "NaN"),
]


def test_hair_rejects_too_long_strand(tmp_path):
    long = Strands.from_list([np.zeros((65_537, 3))])
    with pytest.raises(InputError, match="65536"):
        formats.write_hair(tmp_path / "a.hair", long)
    ok = Strands.from_list([np.zeros((65_536, 3))])
    assert formats.strands_from_bytes(formats.strands_to_bytes(ok, "hair"), "hair") == ok


def test_glb_read_by_pygltflib_and_trimesh(tmp_path):
    import pygltflib
    import trimesh

    strands = _random_strands(4)
    vertices, faces = _tetra()
    formats.write_glb(tmp_path / "a.glb", strands, head=(vertices, faces))
    gltf = pygltflib.GLTF2().load(str(tmp_path / "a.glb"))
    blob = gltf.binary_blob()
    hair, head = gltf.meshes[0].primitives[0], gltf.meshes[1].primitives[0]
    assert (hair.mode, head.mode) == (pygltflib.LINES, pygltflib.TRIANGLES)
    assert gltf.extensionsUsed == [] and gltf.asset.version == "2.0"

    def accessor(i, dtype, width):
        acc = gltf.accessors[i]
        view = gltf.bufferViews[acc.bufferView]
        assert view.byteOffset % 4 == 0
        components = {"SCALAR": 1, "VEC3": 3}[acc.type]
        return np.frombuffer(blob, dtype, count=acc.count * components,
                             offset=view.byteOffset + (acc.byteOffset or 0)).reshape(-1, width)

    pos = gltf.accessors[hair.attributes.POSITION]
    assert pos.componentType == pygltflib.FLOAT and pos.type == "VEC3"
    assert np.allclose(pos.min, strands.points.min(0))
    assert np.allclose(pos.max, strands.points.max(0))
    assert np.array_equal(accessor(hair.attributes.POSITION, "<f4", 3), strands.points)
    pairs = accessor(hair.indices, "<u4", 2)
    assert gltf.accessors[hair.indices].componentType == pygltflib.UNSIGNED_INT
    assert pairs.shape[0] == int(np.maximum(strands.counts - 1, 1).sum())
    assert np.allclose(accessor(head.attributes.POSITION, "<f4", 3), vertices)
    assert np.array_equal(accessor(head.indices, "<u4", 3), faces)

    scene = trimesh.load(tmp_path / "a.glb")
    meshes = {type(g).__name__: g for g in scene.geometry.values()}
    assert np.allclose(meshes["Trimesh"].vertices, vertices)
    assert meshes["Path3D"].vertices.shape[0] == strands.n_points
    back, head_back = formats.read_glb(tmp_path / "a.glb", return_head=True)
    assert back == strands
    assert np.array_equal(head_back[1], faces)


def test_glb_chunks_are_aligned(tmp_path):
    formats.write_glb(tmp_path / "a.glb", _random_strands(5))
    raw = (tmp_path / "a.glb").read_bytes()
    magic, version, length = struct.unpack_from("<III", raw)
    json_len, json_type = struct.unpack_from("<II", raw, 12)
    assert (magic, version, length) == (0x46546C67, 2, len(raw))
    assert json_len % 4 == 0 and json_type == 0x4E4F534A
    bin_len, bin_type = struct.unpack_from("<II", raw, 20 + json_len)
    assert bin_len % 4 == 0 and bin_type == 0x004E4942 and 28 + json_len + bin_len == len(raw)


def test_glb_reads_line_strip_and_unindexed_lines():
    # A hand-made glTF: 4 points; an unindexed LINES primitive and a LINE_STRIP one.
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], "<f4")
    doc = {"asset": {"version": "2.0"}, "buffers": [{"byteLength": 48}],
           "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "mode": 1},
                                      {"attributes": {"POSITION": 0}, "mode": 3}]}]}
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text
    body += struct.pack("<II", 48, 0x004E4942) + pts.tobytes()
    blob = struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body
    strands = formats.strands_from_bytes(blob, "glb")
    assert strands.counts.tolist() == [2, 2, 4]
    assert np.array_equal(strands[2], pts)


def _glb_with(mutate) -> bytes:
    data = bytearray(formats.strands_to_bytes(_random_strands(6), "glb"))
    return bytes(mutate(data))


def _bad_json(data):
    json_len = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + json_len])
    doc["accessors"][0]["count"] = 10**9
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    rest = data[20 + json_len:]
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + rest
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


@pytest.mark.parametrize("mutate, needle", [
    (lambda d: d[:10], "too short"),
    (lambda d: b"gLTF" + d[4:], "magic"),
    (lambda d: d[:4] + struct.pack("<I", 1) + d[8:], "version"),
    (lambda d: d[:-8], "declares"),
    (lambda d: d[:20] + b"}" + d[21:], "not valid JSON"),
    (_bad_json, "needs 1000000000"),
])
def test_glb_malformed(mutate, needle):
    with pytest.raises(FormatError, match=needle):
        formats.strands_from_bytes(_glb_with(mutate), "glb")


def test_obj_reader_accepts_negative_indices_and_ignores_the_rest():
    text = b"""# comment
o hair
v 0 0 0
v 1 0 0
vn 0 1 0
v 1 1 0 1.0
f 1 2 3
l -3 -2 -1
v 5 5 5
l 4/1 1
g other
"""
    strands = formats.strands_from_bytes(text, "obj")
    assert strands.counts.tolist() == [3, 2]
    assert strands[0].tolist() == [[0, 0, 0], [1, 0, 0], [1, 1, 0]]
    assert strands[1].tolist() == [[5, 5, 5], [0, 0, 0]]


#: Malformed .obj input and what its error says.
_OBJ_MALFORMED = [
    (b"v 0 0 0\nl 1 2\n", "line 2: vertex index out of range"),
    (b"v 0 0 0\nl 0\n", "index 0"),
    (b"v 0 0\n", "3 coordinates"),
    (b"v 0 nan 0\nl 1\n", "NaN"),
    (b"v 0 x 0\nl 1\n", "not a number"),
    (b"v 0 0 0\nl 1 a\n", "not an integer"),
    (b"\xff\xfe", "UTF-8"),
]


def test_usd_layout_and_head(tmp_path):
    from pxr import Usd, UsdGeom

    strands = _random_strands(7)
    formats.write_usd(tmp_path / "a.usda", strands, head=_tetra(), width=1e-4)
    stage = Usd.Stage.Open(str(tmp_path / "a.usda"))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    curves = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Hairstyle/Hair"))
    assert curves.GetTypeAttr().Get() == UsdGeom.Tokens.linear
    assert list(curves.GetCurveVertexCountsAttr().Get()) == strands.counts.tolist()
    assert np.allclose(np.array(curves.GetPointsAttr().Get()), strands.points)
    assert curves.GetWidthsInterpolation() == UsdGeom.Tokens.constant
    assert list(curves.GetWidthsAttr().Get()) == pytest.approx([1e-4])
    back, head = formats.read_usd(tmp_path / "a.usda", return_head=True)
    assert back == strands
    assert np.allclose(head[0], _tetra()[0]) and np.array_equal(head[1], _tetra()[1])


def test_usd_z_up_centimetres_converted(tmp_path):
    from pxr import Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(str(tmp_path / "z.usda"))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    curves = UsdGeom.BasisCurves.Define(stage, "/c")
    curves.CreateCurveVertexCountsAttr(Vt.IntArray([2]))
    curves.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.array([[0, 0, 0], [0, 0, 10]], "f4")))
    stage.GetRootLayer().Save()
    strands = formats.read_usd(tmp_path / "z.usda")
    assert np.allclose(strands[0], [[0, 0, 0], [0, 0.1, 0]])  # 10 cm up along +Y


#: Malformed .usda input and what its error says.
_USD_MALFORMED = [
    (b"#usda 1.0\ndef BasisCurves \"c\"\n{\n int[] curveVertexCounts = [3]\n"
     b" point3f[] points = [(0,0,0)]\n}\n", "sum to 3"),
    (b"#usda 1.0\ndef BasisCurves \"c\"\n{\n int[] curveVertexCounts = [1]\n"
     b" point3f[] points = [(0,nan,0)]\n}\n", "NaN"),
    (b"#usda 1.0\ndef BasisCurves \"c\" { int[] curveVertexCounts = [1\n", "not a readable"),
    (b"not usd at all", "not a readable"),
]


@pytest.mark.parametrize("fmt, blob, needle", [
    (fmt, blob, needle)
    for fmt, cases in ((".data", _DATA_MALFORMED), ("hair", _HAIR_MALFORMED),
                       ("obj", _OBJ_MALFORMED), ("usda", _USD_MALFORMED))
    for blob, needle in cases])
def test_malformed_input_is_refused_with_a_clear_error(fmt, blob, needle):
    with pytest.raises(FormatError, match=needle):
        formats.strands_from_bytes(blob, fmt)


def test_unknown_extension_and_bad_strands(tmp_path):
    with pytest.raises(FormatError, match="unknown hair file format") as info:
        formats.write_strands(tmp_path / "a.ply", _random_strands())
    assert info.value.code == "unknown_format"
    with pytest.raises(FormatError, match="no extension"):
        formats.read_strands(tmp_path / "noext")
    with pytest.raises(InputError, match="3-D"):
        formats.strands_to_bytes(Strands.from_list([[[0, 0], [1, 1]]]), "data")
    with pytest.raises(InputError, match="head faces"):
        formats.strands_to_bytes(_random_strands(), "glb", head=(np.zeros((3, 3)), [[0, 1, 5]]))
    assert formats.CONTENT_TYPES[".glb"] == "model/gltf-binary"
    assert set(formats.CONTENT_TYPES) == set(formats.FORMATS)


def test_convert_cli_every_pair(tmp_path, capsys):
    strands = _random_strands(8)
    formats.write_data(tmp_path / "in.data", strands)
    previous = tmp_path / "in.data"
    for ext in (".hair", ".glb", ".obj", ".usdc", ".usda", ".data"):
        target = tmp_path / f"out{ext}"
        assert main(["convert", str(previous), str(target)]) == 0
        assert formats.read_strands(target) == strands
        previous = target
    assert "7 strands" in capsys.readouterr().out


def test_convert_cli_keeps_head_and_reports_bad_files(tmp_path, capsys):
    formats.write_glb(tmp_path / "a.glb", _random_strands(9), head=_tetra())
    assert main(["convert", str(tmp_path / "a.glb"), str(tmp_path / "b.usdc")]) == 0
    _, head = formats.read_usd(tmp_path / "b.usdc", return_head=True)
    assert head is not None and np.array_equal(head[1], _tetra()[1])

    (tmp_path / "bad.data").write_bytes(struct.pack("<ii", 5, 3))
    assert main(["convert", str(tmp_path / "bad.data"), str(tmp_path / "o.glb")]) == 2
    err = capsys.readouterr().err
    assert "error[invalid_file]" in err and ".data" in err
    assert not (tmp_path / "o.glb").exists()
    assert main(["convert", str(tmp_path / "missing.data"), str(tmp_path / "o.glb")]) == 2
    assert main(["convert", str(tmp_path / "a.glb"), str(tmp_path / "o.xyz")]) == 2
    assert "unknown_format" in capsys.readouterr().err


def _write_head_dir(folder, vertices, faces):
    folder.mkdir()
    lines = [f"v {x} {y} {z}" for x, y, z in vertices]
    lines += ["f " + " ".join(f"{i + 1}//{i + 1}" for i in face) for face in faces]
    (folder / "head.obj").write_text("\n".join(lines) + "\n")
    return folder


def test_convert_cli_with_head_dir(tmp_path, capsys):
    vertices, faces = _tetra()
    head_dir = _write_head_dir(tmp_path / "head", vertices, faces)
    formats.write_obj(tmp_path / "a.obj", _random_strands(10))
    assert main(["convert", str(tmp_path / "a.obj"), str(tmp_path / "b.glb"),
                 "--head", str(head_dir)]) == 0
    strands, head = formats.read_glb(tmp_path / "b.glb", return_head=True)
    assert strands == _random_strands(10)
    assert np.allclose(head[0], vertices) and np.array_equal(head[1], faces)
    assert main(["convert", str(tmp_path / "a.obj"), str(tmp_path / "b.glb"),
                 "--head", str(tmp_path / "nowhere")]) == 2
    assert main(["convert", str(tmp_path / "b.glb"), str(tmp_path / "c.hair"),
                 "--head", str(head_dir)]) == 0
    assert "cannot hold a mesh" in capsys.readouterr().err


@pytest.mark.parametrize("ext", [".data", ".hair", ".glb", ".obj"])
def test_corrupted_files_raise_format_error_only(ext):
    from hypothesis import given, settings
    from hypothesis import strategies as st

    valid = formats.strands_to_bytes(_random_strands(11, n=4), ext, head=None)

    @settings(max_examples=60, deadline=None, derandomize=True)
    @given(st.integers(0, len(valid)), st.lists(st.tuples(st.integers(0, len(valid) - 1),
                                                          st.integers(0, 255)), max_size=4))
    def check(cut, flips):
        data = bytearray(valid[:cut])
        for pos, value in flips:
            if pos < len(data):
                data[pos] = value
        try:
            strands = formats.strands_from_bytes(bytes(data), ext)
        except FormatError:
            return
        assert isinstance(strands, Strands) and np.isfinite(strands.points).all()

    check()


def test_obj_vectorised_reader_agrees_with_line_reader():
    strands = _random_strands(12)
    ours = formats.strands_to_bytes(strands, "obj")
    assert formats.obj._decode_obj_vectorised(ours) == strands  # the fast path takes our files
    mixed = b"""# two vertex blocks, faces and normals between them\r
v 0 0 0\r
v\t1 0 0\r
vn 0 1 0\r
f 1 2 3\r
v 0 1 0\r
l 1 2 3\r
o next\r
v 2 2 2\r
l 4 1\r
l 2"""
    fast = formats.obj._decode_obj_vectorised(mixed)
    assert fast is not None and fast == formats.obj._decode_obj_lines(mixed)
    assert fast.counts.tolist() == [3, 2, 1] and fast[1].tolist() == [[2, 2, 2], [0, 0, 0]]
    for odd in (b"v 0 0 0 1\nl 1\n", b"v 0 0 0\nl -1\n", b"v 0 0 0\nl 1/1\n"):
        assert formats.obj._decode_obj_vectorised(odd) is None  # left to the line reader
        assert formats.strands_from_bytes(odd, "obj").points.tolist() == [[0, 0, 0]]


def test_json_default_writes_numpy_and_paths_and_refuses_the_rest():
    from pathlib import Path

    from struct2hair.formats import json_default

    text = json.dumps({"f": np.float32(1.5), "i": np.int64(3), "a": np.arange(3),
                       "p": Path("x") / "y"}, default=json_default)
    assert json.loads(text) == {"f": 1.5, "i": 3, "a": [0, 1, 2], "p": str(Path("x") / "y")}
    with pytest.raises(TypeError, match="not JSON serialisable: object"):
        json.dumps({"o": object()}, default=json_default)
