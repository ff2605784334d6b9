"""The speed tables of experiments/README.md, regenerated from `scenegrasp bench predict --json` runs.

    python experiments/speed_table.py experiments/results/bench_predict_run1.json \
        experiments/results/bench_predict_run2.json --write experiments/README.md

Each cell is the range over the runs (one value: one run). ``--write`` replaces the block
between ``<!-- speed tables -->`` and ``<!-- /speed tables -->`` in that file; without it the
tables are printed.
"""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

START, END = "<!-- speed tables -->", "<!-- /speed tables -->"
SIZES = ("640x480", "320x240")


def _cell(values: list[float], digits: int = 1) -> str:
    if not values:
        return "-"
    lo, hi = min(values), max(values)
    return f"{lo:.{digits}f}" if len(values) == 1 or round(lo, digits) == round(hi, digits) else (
        f"{lo:.{digits}f}-{hi:.{digits}f}")  # fmt: skip


def tables(runs: list[list[dict[str, Any]]]) -> str:
    by: dict[tuple[Any, ...], list[float]] = defaultdict(list)
    variants: list[tuple[str, str, str]] = []
    gflop: dict[str, float] = {}
    machine: dict[str, Any] = {}
    for records in runs:
        for r in records:
            if r["name"] == "machine/matmul_gflops":
                by[("matmul",)].append(r["value"])
                machine = r
                continue
            if r["name"] == "network/gflop" and r["size"] == "640x480":
                gflop[r["preset"]] = r["value"]
            if "backend" not in r or "k" not in r:
                continue
            variant = (r["preset"], r["backend"], r["precision"])
            if variant not in variants:
                variants.append(variant)
            by[(r["name"], *variant, r["size"], r["k"])].append(r["value"])
    lines = [f"Machine: {machine.get('cpu_model', '?')}, {machine.get('threads')} threads; fp32 "
             f"matmul {_cell(by[('matmul',)], 0)} GFLOP/s (`machine/matmul_gflops`).", "",
             "FPS end to end, one call per frame (`predict/fps`), and the streaming loop's "
             "throughput (`stream/fps`, K = 10):", "",
             "| preset (GFLOP at 640x480) | backend | precision | 640x480 K=1 | K=10 | K=10 / K=1 "
             "| streamed K=10 | 320x240 K=1 | K=10 | K=10 / K=1 | streamed K=10 |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for preset, backend, precision in variants:
        v = (preset, backend, precision)
        cells = []
        for size in SIZES:
            one, ten = by[("predict/fps", *v, size, 1)], by[("predict/fps", *v, size, 10)]
            ratio = [a / b for a, b in zip(one, ten, strict=False)]  # ms ratio = fps inverse
            cells += [_cell(one), _cell(ten), _cell(ratio, 2),
                      _cell(by[("stream/fps", *v, size, 10)])]  # fmt: skip
        lines.append(f"| {preset} ({gflop.get(preset, float('nan')):.2f}) | {backend} | "
                     f"{precision} | " + " | ".join(cells) + " |")  # fmt: skip
    lines += ["", "Stages at 640x480, K = 1 / K = 10, in ms (`stage/*_ms`), and the streaming "
              "loop's latency (`stream/latency_ms_median`, K = 10):", "",
              "| preset | backend | precision | network | peaks | decode | transforms | prepare "
              "| streamed latency |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for v in variants:
        cells = [f"{_cell(by[(f'stage/{s}_ms', *v, '640x480', 1)])} / "
                 f"{_cell(by[(f'stage/{s}_ms', *v, '640x480', 10)])}"
                 for s in ("network", "peaks", "decode", "transforms", "prepare")]  # fmt: skip
        cells.append(_cell(by[("stream/latency_ms_median", *v, "640x480", 10)]))
        lines.append(f"| {' | '.join(v)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    text = tables([json.loads(p.read_text()) for p in args.runs])
    if args.write is None:
        print(text)
        return
    doc = args.write.read_text()
    pattern = re.compile(re.escape(START) + ".*?" + re.escape(END), re.S)
    if not pattern.search(doc):
        raise SystemExit(f"{args.write} has no {START} ... {END} block")
    args.write.write_text(pattern.sub(lambda _: f"{START}\n{text}\n{END}", doc))


if __name__ == "__main__":
    main()
