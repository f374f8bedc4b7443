"""The formats package: public names, codec table, colour, compact glTF, OBJ lines."""

import numpy as np
import pytest

from struct2hair import formats
from struct2hair.errors import FormatError, InputError
from struct2hair.strands import Strands

# Every name `from struct2hair.formats import ...` offered before it became a package.
OLD_PUBLIC = ["FORMATS", "CONTENT_TYPES", "HEAD_FORMATS", "read_strands", "write_strands",
              "strands_to_bytes", "strands_from_bytes", "read_data", "write_data", "read_hair",
              "write_hair", "read_glb", "write_glb", "read_obj", "write_obj", "read_usd",
              "write_usd", "head_arrays", "load_head_dir", "convert_file"]


def _wavy(n_strands=40, n_points=100, seed=0) -> Strands:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n_points)[:, None]
    out = []
    for _ in range(n_strands):
        root = rng.normal(0, 0.05, 3) + [0, 0.1, 0]
        phase, amp = rng.uniform(0, 6), rng.uniform(0.002, 0.01)
        out.append(root + np.hstack([amp * np.sin(20 * t + phase), -0.25 * t,
                                     amp * np.cos(17 * t + phase)]))
    return Strands.from_list(out)


def test_every_old_public_name_still_imports():
    for name in OLD_PUBLIC:
        assert name in formats.__all__
        exec(f"from struct2hair.formats import {name}", {})  # noqa: S102
    assert formats.FORMATS == (".data", ".hair", ".glb", ".obj", ".usda", ".usdc")


def test_codec_table_has_one_codec_per_format():
    assert set(formats.LOADERS) == set(formats.FORMATS)
    for ext, codec in formats.LOADERS.items():
        assert codec.ext == ext and codec.content_type == formats.CONTENT_TYPES[ext]
    assert {e for e, c in formats.LOADERS.items() if c.holds_head} == {".glb", ".usda", ".usdc"}


def test_stroke_json_is_public_and_used_by_hsd_and_sketch():
    from struct2hair import hsd, sketch
    from struct2hair.formats import strokes

    assert hsd.strokes_to_json is strokes.strokes_to_json
    assert sketch.strokes_from_json is strokes.strokes_from_json


@pytest.mark.parametrize("color, expected", [
    ("#ff8000", (1.0, 128 / 255, 0.0)), ("00ff00", (0.0, 1.0, 0.0)),
    ((0.2, 0.3, 0.4), (0.2, 0.3, 0.4)), (None, None)])
def test_parse_color(color, expected):
    assert formats.parse_color(color) == pytest.approx(expected) if expected else \
        formats.parse_color(color) is None


@pytest.mark.parametrize("bad", ["#ff80", "red", (255, 128, 0), (0.1, 0.2), (np.nan, 0, 0), 3])
def test_parse_color_refuses(bad):
    with pytest.raises(InputError, match="color"):
        formats.parse_color(bad)


@pytest.mark.parametrize("ext", [".glb", ".hair", ".usda", ".usdc"])
def test_color_round_trips(tmp_path, ext):
    strands = _wavy(5, 10)
    path = tmp_path / f"a{ext}"
    formats.write_strands(path, strands, color="#c8a050")
    assert formats.read_color(path) == pytest.approx((200 / 255, 160 / 255, 80 / 255), abs=1e-5)
    assert formats.read_strands(path) == strands  # geometry unchanged by the colour


def test_color_is_linear_in_gltf_and_usd(tmp_path):
    from pxr import Usd, UsdGeom

    strands = _wavy(3, 5)
    formats.write_strands(tmp_path / "a.glb", strands, color=(0.5, 0.5, 0.5))
    document, _ = formats.glb._glb_chunks((tmp_path / "a.glb").read_bytes())
    factor = document["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"]
    assert factor[:3] == pytest.approx([0.21404] * 3, abs=1e-4)  # sRGB 0.5 in linear light
    formats.write_strands(tmp_path / "a.usda", strands, color=(0.5, 0.5, 0.5))
    stage = Usd.Stage.Open(str(tmp_path / "a.usda"))
    prim = stage.GetPrimAtPath("/Hairstyle/Hair")
    assert list(UsdGeom.BasisCurves(prim).GetDisplayColorAttr().Get()[0]) == pytest.approx(
        [0.21404] * 3, abs=1e-4)
    formats.write_strands(tmp_path / "a.obj", strands, color="#ffffff")  # no place for it
    assert formats.read_color(tmp_path / "a.obj") is None


def test_tip_color_gives_root_to_tip_vertex_colours(tmp_path):
    strands = _wavy(4, 11)
    formats.write_glb(tmp_path / "a.glb", strands, color="#402010", tip_color="#c08040")
    document, binary = formats.glb._glb_chunks((tmp_path / "a.glb").read_bytes())
    primitive = document["meshes"][0]["primitives"][0]
    rgba = formats.glb._gltf_accessor(document, binary, primitive["attributes"]["COLOR_0"],
                                      ("VEC4",)).astype(float) / 255
    factor = np.array(document["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"][:3])
    linear = rgba[:, :3] * factor
    srgb = formats.linear_to_srgb(linear)
    assert srgb[0] == pytest.approx(np.array([0x40, 0x20, 0x10]) / 255, abs=3e-3)
    assert srgb[10] == pytest.approx(np.array([0xc0, 0x80, 0x40]) / 255, abs=3e-3)
    assert np.all(np.diff(srgb[:11, 0]) > 0)  # brighter along the strand
    formats.write_strands(tmp_path / "a.hair", strands, color="#402010", tip_color="#c08040")
    _, attrs = formats.read_hair(tmp_path / "a.hair", return_attributes=True)
    assert attrs["color"].shape == (strands.n_points, 3)
    assert formats.linear_to_srgb(attrs["color"][10]) == pytest.approx(
        np.array([0xc0, 0x80, 0x40]) / 255, abs=1e-3)


def test_writers_taper_the_width(tmp_path):
    from pxr import Usd, UsdGeom

    strands = _wavy(3, 10)
    formats.write_strands(tmp_path / "a.hair", strands)
    _, attrs = formats.read_hair(tmp_path / "a.hair", return_attributes=True)
    first = attrs["thickness"][:10]
    assert first[0] == pytest.approx(formats.DEFAULT_HAIR_WIDTH)
    assert first[-1] == pytest.approx(formats.DEFAULT_HAIR_WIDTH * formats.DEFAULT_TIP_RATIO)
    assert np.all(np.diff(first) < 0)
    formats.write_strands(tmp_path / "a.usda", strands)
    stage = Usd.Stage.Open(str(tmp_path / "a.usda"))
    curves = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Hairstyle/Hair"))
    assert curves.GetWidthsInterpolation() == UsdGeom.Tokens.vertex
    assert np.asarray(curves.GetWidthsAttr().Get()) == pytest.approx(attrs["thickness"])


def test_unknown_writer_option_is_an_error(tmp_path):
    with pytest.raises(InputError, match="option"):
        formats.write_strands(tmp_path / "a.data", _wavy(2, 3), compact=True)
    with pytest.raises(InputError, match="option"):
        formats.write_strands(tmp_path / "a.glb", _wavy(2, 3), bogus=1)


# --- compact glTF ---
def _hairstyle(n_strands=600):
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle

    return generate_hairstyle("shoulder_length", standard_head(n_roots=1000), seed=0,
                              n_strands=n_strands)[0]


def test_compact_glb_within_half_a_millimetre_and_much_smaller(tmp_path):
    strands = _hairstyle()
    exact = formats.strands_to_bytes(strands, "glb")
    compact = formats.strands_to_bytes(strands, "glb", compact=True)
    (tmp_path / "compact.glb").write_bytes(compact)
    back = formats.read_glb(tmp_path / "compact.glb")
    assert back.n_strands == strands.n_strands
    assert np.allclose(back.roots, strands.roots, atol=1e-5)  # roots kept, 16-bit steps
    assert formats.polyline_error(strands, back) <= 5e-4
    assert len(compact) < len(exact) / 5
    document, _ = formats.glb._glb_chunks(compact)
    assert "KHR_mesh_quantization" in document["extensionsRequired"]
    position = document["accessors"][document["meshes"][0]["primitives"][0]["attributes"][
        "POSITION"]]
    assert position["componentType"] == 5122  # int16


def test_simplify_keeps_every_point_within_tolerance():
    strands = _wavy(20, 100)
    for tolerance in (1e-4, 5e-4, 2e-3):
        simple = formats.simplify_strands(strands, tolerance)
        assert simple.n_points < strands.n_points
        assert np.array_equal(simple.roots, strands.roots)
        assert np.array_equal(simple.tips, strands.tips)
        assert formats.polyline_error(strands, simple) <= tolerance + 1e-9


def test_decimation_options(tmp_path):
    strands = _wavy(50, 100)
    formats.write_glb(tmp_path / "d.glb", strands, compact=True, n_strands=20, n_points=30)
    back = formats.read_glb(tmp_path / "d.glb")
    assert back.n_strands == 20 and back.counts.max() <= 30
    with pytest.raises(InputError, match="n_points"):
        formats.decimate_strands(strands, n_points=1)


def test_compact_glb_splits_primitives_for_uint16_indices(tmp_path):
    strands = Strands.from_array(np.cumsum(np.random.default_rng(1).normal(
        0, 1e-2, (900, 100, 3)), axis=1))  # rough strands: simplification keeps most points
    formats.write_glb(tmp_path / "big.glb", strands, compact=True)
    document, _ = formats.glb._glb_chunks((tmp_path / "big.glb").read_bytes())
    primitives = document["meshes"][0]["primitives"]
    assert len(primitives) > 1
    assert all(document["accessors"][p["attributes"]["POSITION"]]["count"] < 65536
               for p in primitives)
    back = formats.read_glb(tmp_path / "big.glb")
    assert back.n_strands == 900 and formats.polyline_error(strands, back) <= 5e-4


def test_meshopt_glb_is_smaller_and_refused_by_our_reader(tmp_path):
    if formats.glb.gltfpack_command() is None:
        from asset_validators import in_ci

        if in_ci():
            pytest.fail("gltfpack missing under CI (run scripts/setup)")
        pytest.skip("gltfpack is not installed (run scripts/setup)")
    strands = _hairstyle(300)
    compact = formats.strands_to_bytes(strands, "glb", compact=True)
    packed = formats.strands_to_bytes(strands, "glb", compact=True, meshopt=True)
    (tmp_path / "meshopt.glb").write_bytes(packed)  # validated at the end of the session
    assert len(packed) < len(compact)
    with pytest.raises(FormatError, match="EXT_meshopt_compression"):
        formats.read_glb(tmp_path / "meshopt.glb")


# --- OBJ lines ---
def test_obj_reads_back_whole_as_99_edges_per_strand(tmp_path):
    import trimesh

    strands = _wavy(7, 100)
    formats.write_obj(tmp_path / "a.obj", strands)
    text = (tmp_path / "a.obj").read_text()
    records = [line for line in text.splitlines() if line.startswith("l ")]
    assert len(records) == 7 * 99 and all(len(r.split()) == 3 for r in records)
    assert formats.read_obj(tmp_path / "a.obj").allclose(strands, atol=1e-7)
    # trimesh reads every vertex (its OBJ loader keeps no line records); its graph tools
    # on the records' edges find one connected chain of 100 vertices and 99 edges per
    # strand -- what Blender's importer builds from these records (it keeps only the
    # first edge of a longer `l a b c ...` record).
    cloud = trimesh.load(tmp_path / "a.obj")
    assert np.allclose(cloud.vertices, strands.points, atol=1e-7)
    edges = np.array([[int(i) - 1 for i in r.split()[1:]] for r in records])
    components = trimesh.graph.connected_components(edges, min_len=1)
    assert sorted(len(c) for c in components) == [100] * 7
    for component, strand in zip(sorted(components, key=min), range(7), strict=True):
        assert set(component) == set(range(100 * strand, 100 * strand + 100))
        inside = np.isin(edges, component).all(axis=1)
        assert inside.sum() == 99


def test_obj_polylines_option_and_old_files_still_read(tmp_path):
    strands = _wavy(3, 10)
    formats.write_obj(tmp_path / "p.obj", strands, polylines=True)
    assert sum(line.startswith("l ") for line in open(tmp_path / "p.obj")) == 3
    assert formats.read_obj(tmp_path / "p.obj").allclose(strands, atol=1e-7)
    one = Strands.from_list([[[0, 0, 0]], [[1, 0, 0], [1, 1, 0]]])
    formats.write_obj(tmp_path / "one.obj", one)
    assert formats.read_obj(tmp_path / "one.obj") == one


# --- the validators themselves ---
def test_gltf_validator_finds_a_broken_file(tmp_path):
    from asset_validators import gltf_validator_missing, in_ci, validate_glb

    missing = gltf_validator_missing()
    if missing:
        if in_ci():
            pytest.fail(missing)
        pytest.skip(missing)
    good = formats.strands_to_bytes(_wavy(3, 5), "glb", compact=True)
    (tmp_path / "good.glb").write_bytes(good)
    broken = tmp_path.parent / "broken_outside_the_session_check.gltf.bin"
    broken.write_bytes(good.replace(b'"KHR_mesh_quantization"]', b'"KHR_mesh_quantizatioX"]'))
    reports = validate_glb([tmp_path / "good.glb", broken])
    assert (reports[0]["errors"], reports[0]["warnings"]) == (0, 0)
    assert reports[1]["errors"] > 0


def test_usd_validation_finds_a_broken_stage(tmp_path):
    from asset_validators import validate_usd

    formats.write_strands(tmp_path / "a.usda", _wavy(3, 5), head=_tetra_head())
    assert validate_usd(tmp_path / "a.usda") == []
    # No default prim: usd-core's StageMetadataChecker reports an error.
    text = (tmp_path / "a.usda").read_text().replace('defaultPrim = "Hairstyle"', "")
    bad = tmp_path / "bad_outside.usda"  # removed before the session's own check
    bad.write_text(text)
    try:
        assert validate_usd(bad)
    finally:
        bad.unlink()


def _tetra_head():
    v = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], float)
    return v, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
