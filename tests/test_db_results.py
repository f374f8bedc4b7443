"""The stored form of a job's result, decoded in the data layer (not in the routers)."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np

from db.results import result_hair_color, result_strands, strands_to_npz
from struct2hair.strands import Strands


def test_result_strands_round_trip_the_stored_blob():
    strands = Strands.from_list([np.arange(9, dtype=np.float32).reshape(3, 3),
                                 np.ones((2, 3), np.float32)])
    back = result_strands(SimpleNamespace(strands_npz=strands_to_npz(strands)))
    np.testing.assert_array_equal(back.points, strands.points)
    np.testing.assert_array_equal(back.offsets, strands.offsets)


def test_result_hair_color_reads_the_hsd_meta_and_tolerates_its_absence():
    def result(hsd_json, **extra):
        return SimpleNamespace(hsd_json=hsd_json, **extra)

    meta = json.dumps({"strokes": [], "meta": {"hair_color": "#6a4e3a"}})
    assert result_hair_color(result(meta)) == "#6a4e3a"
    assert result_hair_color(result(meta, hair_color="#101010")) == "#101010"  # column first
    assert result_hair_color(result(json.dumps({"strokes": []}))) is None
    assert result_hair_color(result(json.dumps({"meta": None}))) is None
    assert result_hair_color(result(json.dumps({"meta": {"hair_color": [1, 2, 3]}}))) is None
    assert result_hair_color(result("not json")) is None
    assert result_hair_color(result(None)) is None
