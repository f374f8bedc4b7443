"""The HSD container: JSON round-trip, file round-trip, malformed input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from struct2hair.errors import FormatError, InputError
from struct2hair.hsd import HSD, HSD_FORMAT, HSD_VERSION
from struct2hair.strands import Strands


def _strokes(rng, n=7):
    return Strands.from_list(
        [np.cumsum(rng.normal(0, 0.01, size=(rng.integers(2, 12), 3)), axis=0) for _ in range(n)]
    )


def _hsd(rng):
    strokes = _strokes(rng)
    prov = [{"source": f"s{i % 3}", "centre": i, "distance": float(i) * 0.5}
            for i in range(len(strokes))]
    meta = {"head": "standard", "camera": [[1.0, 0, 0, 2], [0, -1.0, 0, 3]], "version": 1}
    return HSD(strokes, prov, meta)


def test_json_round_trip_keeps_strokes_to_a_micrometre(rng):
    hsd = _hsd(rng)
    doc = hsd.to_json()
    assert doc["format"] == HSD_FORMAT and doc["version"] == HSD_VERSION
    back = HSD.from_json(json.loads(json.dumps(doc)))
    assert np.array_equal(back.strokes.offsets, hsd.strokes.offsets)
    assert np.max(np.abs(back.strokes.points - hsd.strokes.points)) <= 1e-6
    assert back.provenance == hsd.provenance
    assert back.meta == hsd.meta


def test_json_strokes_are_nested_lists_rounded(rng):
    hsd = _hsd(rng)
    doc = hsd.to_json()
    first = doc["strokes"][0]
    assert len(doc["strokes"]) == len(hsd)
    assert all(len(p) == 3 for p in first)
    assert all(round(c, 6) == c for p in first for c in p)


def test_file_round_trip(tmp_path, rng):
    hsd = _hsd(rng)
    path = hsd.save(tmp_path / "h.json")
    back = HSD.load(path)
    assert back.strokes.allclose(hsd.strokes, atol=1e-6)
    assert back.provenance == hsd.provenance


def test_numpy_values_in_provenance_serialise(rng):
    strokes = _strokes(rng, 2)
    hsd = HSD(strokes, [{"centre": np.int64(3), "distance": np.float32(0.25)},
                        {"centre": 4, "distance": float("inf")}])
    doc = json.loads(json.dumps(hsd.to_json()))
    assert doc["provenance"][0] == {"centre": 3, "distance": 0.25}
    assert doc["provenance"][1]["distance"] is None


def test_empty_hsd_round_trips():
    hsd = HSD(Strands.empty(3))
    back = HSD.from_json(hsd.dumps())
    assert len(back) == 0


@pytest.mark.parametrize(
    "doc, fragment",
    [
        ("not json", "not valid JSON"),
        ([], "JSON object"),
        ({"format": "other", "version": 1, "strokes": []}, "not an HSD"),
        ({"format": HSD_FORMAT, "version": 9, "strokes": []}, "version"),
        ({"format": HSD_FORMAT, "version": 1, "strokes": {}}, "list of strokes"),
        ({"format": HSD_FORMAT, "version": 1, "strokes": [[]]}, "non-empty"),
        ({"format": HSD_FORMAT, "version": 1, "strokes": [[[0, 1]]]}, "shape"),
        ({"format": HSD_FORMAT, "version": 1, "strokes": [[[0, 1, "a"]]]}, "non-numeric"),
        ({"format": HSD_FORMAT, "version": 1, "strokes": [[[0, 1, 2], [0, 1]]]}, "ragged"),
        ({"format": HSD_FORMAT, "version": 1, "strokes": [[[0, 1, float("nan")]]]}, "NaN"),
        ({"format": HSD_FORMAT, "version": 1, "strokes": [[[0, 1, 2]]],
          "provenance": [{}, {}]}, "one entry per stroke"),
        ({"format": HSD_FORMAT, "version": 1, "strokes": [[[0, 1, 2]]],
          "provenance": [3]}, "object"),
        ({"format": HSD_FORMAT, "version": 1, "strokes": [], "meta": [1]}, "meta"),
    ],
)
def test_malformed_json_raises_format_error(doc, fragment):
    with pytest.raises(FormatError, match=fragment) as info:
        HSD.from_json(doc if isinstance(doc, str) else json.dumps(doc))
    assert info.value.code == "invalid_file"


def test_truncated_file_raises_format_error(tmp_path, rng):
    path = _hsd(rng).save(tmp_path / "h.json")
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(FormatError):
        HSD.load(path)


def test_constructor_validates():
    with pytest.raises(InputError, match="3D"):
        HSD(Strands.from_list([[[0, 0], [1, 1]]]))
    with pytest.raises(InputError, match="one provenance entry"):
        HSD(Strands.from_list([[[0, 0, 0], [1, 1, 1]]]), [{}, {}])


def test_hsd_from_chs_is_the_list_of_centres():
    from struct2hair.chs import build_chs_database
    from struct2hair.errors import CHSError
    from struct2hair.hsd import hsd_from_chs

    rng = np.random.default_rng(3)
    items = []
    for name in ("a", "b"):
        roots = rng.normal(size=(60, 3))
        roots = 0.09 * roots / np.linalg.norm(roots, axis=1, keepdims=True)
        t = np.linspace(0, 1, 12)[:, None]
        items.append((name, Strands.from_list([r + 0.1 * t * np.array([0, -1.0, 0])
                                               for r in roots])))
    db = build_chs_database(items, k=5, m=10, seed=0, progress=False)
    hsd = hsd_from_chs(db, "b")
    assert len(hsd) == 5
    idx = np.flatnonzero(db.source == "b")
    assert np.allclose(hsd.strokes.as_array(), db.points[idx])
    assert [p["centre"] for p in hsd.provenance] == idx.tolist()
    assert all(p["source"] == "b" and p["distance"] == 0.0 for p in hsd.provenance)
    assert hsd.meta["chs_version"] == db.version
    back = HSD.from_json(json.dumps(hsd.to_json()))
    assert back.strokes.allclose(hsd.strokes, atol=1e-6)
    with pytest.raises(CHSError, match="not in the CHS database"):
        hsd_from_chs(db, "zzz")
