"""The benchmark convention: every ``scenegrasp bench <name>`` reports a list of records.

A :class:`BenchRecord` is one measured number: ``name`` (what was measured, ``snake_case`` with
the statistic last, e.g. ``label_per_point_median``), ``value``, ``unit`` (``s``, ``ms``,
``points/s``, ``fps``, ``MiB``, ...) and the settings it was measured under (category, scale,
number of points, workers, machine). Benchmarks *report* what they measured; they never assert
a timing, because timings depend on the machine.

Outputs: :func:`print_table` (an aligned table for people) and :func:`write_json` (a JSON list of
flat objects ``{"name": ..., "value": ..., "unit": ..., <settings>...}``, written atomically, for
scripts and result tables under ``experiments/``). :func:`read_json` reads that format back.
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from scenegrasp.utils.io import read_json as _read_json
from scenegrasp.utils.io import write_json_atomic

RESERVED_KEYS: frozenset[str] = frozenset({"name", "value", "unit"})

# Key-name suffix -> unit, for benchmark functions that return plain {key: number} dicts.
_UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_ms", "ms"),
    ("_us", "us"),
    ("_ns", "ns"),
    ("_seconds", "s"),
    ("_sec", "s"),
    ("_s", "s"),
    ("_fps", "fps"),
    ("_hz", "Hz"),
    ("_mib", "MiB"),
    ("_mb", "MB"),
    ("_per_s", "1/s"),
    ("_fraction", "1"),
    ("_percent", "%"),
)


@dataclass
class BenchRecord:
    """One measured value with its unit and the settings it was measured under.

    Attributes:
        name: what was measured, e.g. ``"label_seconds_median"``.
        value: the number (a float; ``int`` and ``bool`` are accepted and kept).
        unit: its unit, e.g. ``"s"``; ``""`` for a plain count.
        settings: JSON-serialisable settings (str, int, float, bool, None or lists of them); they
            become extra fields of the record's JSON object, so they may not be called ``name``,
            ``value`` or ``unit``.
    """

    name: str
    value: float
    unit: str = ""
    settings: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"benchmark record name must be a non-empty string, got {self.name!r}")
        if isinstance(self.value, bool) or not isinstance(self.value, int | float):
            try:
                self.value = float(self.value)  # numpy scalars
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"benchmark record {self.name!r}: value must be a number, got {self.value!r}"
                ) from exc
        clash = RESERVED_KEYS & set(self.settings)
        if clash:
            raise ValueError(
                f"benchmark record {self.name!r}: settings may not be named {sorted(clash)} "
                "(reserved for the record itself)"
            )

    def to_dict(self) -> dict[str, Any]:
        """The flat JSON object: name, value, unit, then the settings."""
        value: Any = self.value
        if isinstance(value, float) and not math.isfinite(value):
            value = None  # JSON has no NaN/inf
        return {"name": self.name, "value": value, "unit": self.unit, **self.settings}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BenchRecord:
        """Inverse of :meth:`to_dict` (a ``None`` value reads back as NaN)."""
        missing = RESERVED_KEYS - set(data)
        if missing:
            raise ValueError(f"benchmark record {dict(data)!r} lacks keys {sorted(missing)}")
        value = data["value"]
        settings = {k: v for k, v in data.items() if k not in RESERVED_KEYS}
        return cls(
            name=data["name"],
            value=math.nan if value is None else value,
            unit=data["unit"],
            settings=settings,
        )


def unit_from_key(key: str) -> str:
    """Guess a unit from a key's suffix (``label_ms`` -> ``ms``); ``""`` when there is none."""
    lower = key.lower()
    for suffix, unit in _UNIT_SUFFIXES:
        if lower.endswith(suffix):
            return unit
    return ""


def records_from_dict(
    results: Mapping[str, Any],
    settings: Mapping[str, Any] | None = None,
    prefix: str = "",
    setting_keys: Iterable[str] = (),
) -> list[BenchRecord]:
    """Turn a benchmark function's result dict into records.

    Accepted values per key: a number (unit from the key's suffix, see :func:`unit_from_key`), a
    ``{"value": v, "unit": u}`` mapping, or a nested mapping of those (names joined with ``/``).
    Strings, lists and ``None`` are not measurements: they are added to every record's settings.

    Args:
        results: e.g. ``{"total_s": 3.1, "per_point_ms": {"value": 1.5, "unit": "ms"}}``.
        settings: settings added to every record.
        prefix: prepended to every name (``prefix + "/" + key``).
        setting_keys: top-level keys of ``results`` that are settings, not measurements, even
            though they are numbers (``n_points``, ``repeats``, ``scale``).
    """
    common = dict(settings or {})
    setting_keys = set(setting_keys)
    common.update({k: v for k, v in results.items() if k in setting_keys})
    results = {k: v for k, v in results.items() if k not in setting_keys}
    numbers: list[tuple[str, Any, str]] = []

    def visit(mapping: Mapping[str, Any], stem: str) -> None:
        for key, value in mapping.items():
            name = f"{stem}/{key}" if stem else str(key)
            if isinstance(value, Mapping) and "value" in value:
                numbers.append((name, value["value"], str(value.get("unit", unit_from_key(key)))))
            elif isinstance(value, Mapping):
                visit(value, name)
            elif isinstance(value, bool) or value is None or isinstance(value, str | list | tuple):
                common.setdefault(name, list(value) if isinstance(value, tuple) else value)
            else:
                numbers.append((name, value, unit_from_key(key)))

    visit(results, prefix)
    return [BenchRecord(name, value, unit, dict(common)) for name, value, unit in numbers]


def time_calls(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> list[float]:
    """Wall-clock seconds of ``repeats`` calls of ``fn`` after ``warmup`` untimed calls."""
    if repeats < 1:
        raise ValueError(f"repeats must be at least 1, got {repeats}")
    if warmup < 0:
        raise ValueError(f"warmup must be non-negative, got {warmup}")
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def summarize_times(
    name: str, seconds: Sequence[float], unit: str = "s", **settings: Any
) -> list[BenchRecord]:
    """Records ``<name>_median``, ``_mean``, ``_min``, ``_max`` (and ``_std`` for 2+ samples).

    ``unit`` is ``"s"`` or ``"ms"`` (the values are converted); ``repeats`` is added to settings.
    """
    if not seconds:
        raise ValueError(f"{name}: no timings to summarise")
    factor = {"s": 1.0, "ms": 1e3, "us": 1e6}.get(unit)
    if factor is None:
        raise ValueError(f"unit must be 's', 'ms' or 'us', got {unit!r}")
    values = [t * factor for t in seconds]
    settings = {**settings, "repeats": len(values)}
    stats = {
        "median": statistics.median(values),
        "mean": statistics.fmean(values),
        "min": min(values),
        "max": max(values),
    }
    if len(values) > 1:
        stats["std"] = statistics.stdev(values)
    return [BenchRecord(f"{name}_{stat}", v, unit, dict(settings)) for stat, v in stats.items()]


def machine_settings() -> dict[str, Any]:
    """Settings that describe the machine a benchmark ran on (timings mean nothing without them)."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return {
        "machine": platform.node(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_model": cpu_model(),
        "cpus_available": cpus,
        "python": platform.python_version(),
    }


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux; else the platform's processor)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _format_value(value: float) -> str:
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    if not math.isfinite(value):
        return str(value)
    return f"{value:.4g}"


def _format_setting(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list | tuple):
        return "[" + ",".join(_format_setting(v) for v in value) + "]"
    return str(value)


def format_table(records: Iterable[BenchRecord], settings: bool = True) -> str:
    """An aligned text table: name, value (right-aligned), unit, then the settings.

    Settings shared by all records are printed once under the table instead of on every row.
    """
    records = list(records)
    if not records:
        return "(no benchmark records)"
    shared: dict[str, Any] = {}
    if settings:
        first = records[0].settings
        shared = {
            k: v
            for k, v in first.items()
            if all(k in r.settings and r.settings[k] == v for r in records)
        }
    rows = []
    for r in records:
        extra = ""
        if settings:
            extra = " ".join(
                f"{k}={_format_setting(v)}" for k, v in r.settings.items() if k not in shared
            )
        rows.append((r.name, _format_value(r.value), r.unit, extra))
    header = ("name", "value", "unit", "settings" if any(row[3] for row in rows) else "")
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(3)]

    def line(row: tuple[str, str, str, str]) -> str:
        text = f"{row[0]:<{widths[0]}}  {row[1]:>{widths[1]}}  {row[2]:<{widths[2]}}"
        return (text + ("  " + row[3] if row[3] else "")).rstrip()

    out = [line(header), "  ".join("-" * w for w in widths)]
    out += [line(row) for row in rows]
    if shared:
        out.append("")
        out.append("settings: " + " ".join(f"{k}={_format_setting(v)}" for k, v in shared.items()))
    return "\n".join(out)


def print_table(records: Iterable[BenchRecord], file: TextIO | None = None) -> None:
    """Print :func:`format_table` to ``file`` (default stdout)."""
    print(format_table(records), file=file or sys.stdout, flush=True)


def write_json(records: Iterable[BenchRecord], path: str | os.PathLike[str]) -> Path:
    """Write records as a JSON list of flat objects to ``path`` atomically; returns ``path``."""
    return write_json_atomic(path, [r.to_dict() for r in records])


def read_json(path: str | os.PathLike[str]) -> list[BenchRecord]:
    """Read a file written by :func:`write_json`."""
    data = _read_json(path)
    if not isinstance(data, list):
        raise ValueError(f"{path}: a benchmark file holds a JSON list, got {type(data).__name__}")
    return [BenchRecord.from_dict(item) for item in data]
