"""The benchmark convention: records, the JSON format, the table, timing helpers."""

from __future__ import annotations

import json
import math

import pytest

from scenegrasp.utils.bench import (
    BenchRecord,
    format_table,
    machine_settings,
    print_table,
    read_json,
    records_from_dict,
    summarize_times,
    time_calls,
    unit_from_key,
    write_json,
)


def _records() -> list[BenchRecord]:
    return [
        BenchRecord("labeller/prepare_s", 1.23456, "s", {"category": "mug", "n_points": 2048}),
        BenchRecord("labeller/label_scale_s", 0.5, "s", {"category": "mug", "n_points": 2048}),
        BenchRecord(
            "labeller/graspable_fraction", 0.41, "1", {"category": "bowl", "n_points": 2048}
        ),
    ]


def test_json_is_a_list_of_flat_objects(tmp_path):
    path = write_json(_records(), tmp_path / "sub" / "bench.json")
    data = json.loads(path.read_text())
    assert isinstance(data, list) and len(data) == 3
    assert data[0] == {
        "name": "labeller/prepare_s",
        "value": 1.23456,
        "unit": "s",
        "category": "mug",
        "n_points": 2048,
    }
    assert list(data[0])[:3] == ["name", "value", "unit"]
    assert [p.name for p in path.parent.iterdir()] == ["bench.json"]  # no temp file left


def test_json_round_trip_and_nan(tmp_path):
    records = [*_records(), BenchRecord("broken", math.nan, "s")]
    path = write_json(records, tmp_path / "b.json")
    assert json.loads(path.read_text())[-1]["value"] is None  # JSON has no NaN
    back = read_json(path)
    assert [r.name for r in back] == [r.name for r in records]
    assert back[0].settings == records[0].settings
    assert math.isnan(back[-1].value)


def test_record_validation():
    with pytest.raises(ValueError, match="reserved"):
        BenchRecord("x", 1.0, "s", {"unit": "ms"})
    with pytest.raises(ValueError, match="number"):
        BenchRecord("x", "fast", "s")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="non-empty"):
        BenchRecord("", 1.0)


def test_table_is_aligned_and_shares_common_settings(capsys):
    print_table(_records())
    lines = capsys.readouterr().out.rstrip("\n").split("\n")
    header, rule, *rows = lines
    assert header.split()[:3] == ["name", "value", "unit"]
    body = rows[:3]
    # values are right-aligned: they all end in the same column
    ends = {line.index(v) + len(v) for line, v in zip(body, ["1.235", "0.5", "0.41"])}
    assert len(ends) == 1
    # n_points is the same everywhere: printed once under the table, not on every row
    assert "n_points" not in "".join(body)
    assert rows[-1] == "settings: n_points=2048"
    assert "category=mug" in body[0] and "category=bowl" in body[2]
    assert set(rule.replace(" ", "")) == {"-"}


def test_empty_table():
    assert "no benchmark records" in format_table([])


def test_records_from_dict_units_settings_and_nesting():
    results = {
        "prepare_s": 1.5,
        "per_point_ms": {"value": 0.7, "unit": "ms"},
        "graspable_fraction": 0.4,
        "n_points": 2048,
        "scale": 0.2,
        "note": "cold cache",
        "phases": {"sdf_s": 0.1, "rays_s": 0.2},
    }
    records = records_from_dict(
        results, {"category": "mug"}, prefix="labeller", setting_keys=("n_points", "scale")
    )
    by_name = {r.name: r for r in records}
    assert set(by_name) == {
        "labeller/prepare_s",
        "labeller/per_point_ms",
        "labeller/graspable_fraction",
        "labeller/phases/sdf_s",
        "labeller/phases/rays_s",
    }
    assert by_name["labeller/prepare_s"].unit == "s"
    assert by_name["labeller/per_point_ms"].unit == "ms"
    assert by_name["labeller/graspable_fraction"].unit == "1"
    for r in records:
        assert r.settings["category"] == "mug"
        assert r.settings["n_points"] == 2048 and r.settings["scale"] == 0.2
        assert r.settings["labeller/note"] == "cold cache"


def test_unit_from_key():
    assert unit_from_key("total_s") == "s"
    assert unit_from_key("decode_ms") == "ms"
    assert unit_from_key("end_to_end_fps") == "fps"
    assert unit_from_key("count") == ""


def test_time_calls_and_summary():
    calls = []
    times = time_calls(lambda: calls.append(1), repeats=3, warmup=2)
    assert len(times) == 3 and len(calls) == 5 and all(t >= 0 for t in times)
    records = summarize_times("decode", [0.001, 0.003, 0.002], unit="ms", batch=4)
    by_name = {r.name: r for r in records}
    assert by_name["decode_median"].value == pytest.approx(2.0)
    assert by_name["decode_min"].value == pytest.approx(1.0)
    assert by_name["decode_max"].value == pytest.approx(3.0)
    assert by_name["decode_median"].unit == "ms"
    assert by_name["decode_median"].settings == {"batch": 4, "repeats": 3}
    with pytest.raises(ValueError):
        time_calls(lambda: None, repeats=0)
    with pytest.raises(ValueError):
        summarize_times("x", [])


def test_machine_settings_are_json():
    settings = machine_settings()
    json.dumps(settings)
    assert settings["cpus_available"] >= 1
