"""to_jsonable: numpy values as plain JSON, non-finite floats only converted when asked."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from scenegrasp.utils.io import to_jsonable, write_json_atomic


def test_numpy_values_nested_in_containers_become_plain_python():
    value = {"R": np.eye(2), 3: (np.float32(0.5), [np.int64(7)]), "s": "x"}
    out = to_jsonable(value)
    assert out == {"R": [[1.0, 0.0], [0.0, 1.0]], "3": [0.5, [7]], "s": "x"}
    assert type(out["3"][1][0]) is int and json.loads(json.dumps(out)) == out


def test_non_finite_floats_are_kept_unless_asked(tmp_path):
    value = {"a": [math.nan, np.float64(math.inf), -math.inf, 1.0]}
    kept = to_jsonable(value)
    assert math.isnan(kept["a"][0]) and kept["a"][1] == math.inf
    with pytest.raises(ValueError):  # write_json_atomic refuses what JSON cannot hold
        write_json_atomic(tmp_path / "x.json", kept)
    assert to_jsonable(value, nonfinite_to_text=True) == {"a": [None, "inf", "-inf", 1.0]}
    assert to_jsonable(np.array([np.nan]), nonfinite_to_text=True) == [None]
