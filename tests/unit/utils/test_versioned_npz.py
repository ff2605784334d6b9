"""The one writer and reader of the project's versioned ``.npz`` records."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scenegrasp.utils.versioned_npz import META_KEY, read_versioned_npz, write_versioned_npz


def test_arrays_and_meta_round_trip_compressed_or_not(tmp_path):
    arrays = {"points": np.arange(12, dtype=np.float32).reshape(4, 3), "scale": np.float64(0.25)}
    for compress in (True, False):
        path = write_versioned_npz(tmp_path / f"r{compress}.npz", arrays, {"format_version": 3,
                                   "note": "x"}, compress=compress)  # fmt: skip
        data, meta = read_versioned_npz(path, "test file", ["points", "scale"], 3)
        np.testing.assert_array_equal(data["points"], arrays["points"])
        assert data["points"].dtype == np.float32 and float(data["scale"]) == 0.25
        assert meta == {"format_version": 3, "note": "x"} and META_KEY not in data
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rFalse.npz", "rTrue.npz"]  # no temps


def test_bad_records_are_refused_with_the_file_named(tmp_path):
    path = write_versioned_npz(tmp_path / "r.npz", {"a": np.zeros(2)}, {"format_version": 1})
    with pytest.raises(ValueError, match=r"test file .*r\.npz lacks \['b'\]; regenerate it"):
        read_versioned_npz(path, "test file", ["a", "b"], 1, hint="regenerate it")
    with pytest.raises(
        ValueError, match=r"r\.npz has format version 1; this scenegrasp reads version 2"
    ):
        read_versioned_npz(path, "test file", ["a"], 2)
    assert read_versioned_npz(path, "test file", ["a"], None)[1]["format_version"] == 1
    with pytest.raises(FileNotFoundError, match=r"test file not found: .*none\.npz"):
        read_versioned_npz(tmp_path / "none.npz", "test file", [], 1)
    (tmp_path / "text.npz").write_text("not an archive")
    with pytest.raises(ValueError, match=r"text\.npz is not a readable \.npz \(corrupt"):
        read_versioned_npz(tmp_path / "text.npz", "test file", [], 1)
    np.savez(tmp_path / "list_meta.npz", a=np.zeros(1), meta=np.array(json.dumps([1, 2])))
    with pytest.raises(ValueError, match="not a JSON object"):
        read_versioned_npz(tmp_path / "list_meta.npz", "test file", ["a"], None)


def test_the_writer_refuses_what_it_could_not_read_back(tmp_path):
    with pytest.raises(ValueError, match="reserved"):
        write_versioned_npz(tmp_path / "r.npz", {META_KEY: np.zeros(1)}, {})
    with pytest.raises(ValueError, match="not JSON-serialisable"):
        write_versioned_npz(tmp_path / "r.npz", {"a": np.zeros(1)}, {"x": float("nan")})
    assert not list(tmp_path.iterdir())
