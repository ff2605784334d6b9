"""When the Chamfer gate opened in each stage-1 run of an ablation sweep (experiments/README.md, ablations).

    python experiments/gate_opening.py outputs/ablations/small/stage1 [--json out.json]

For every run folder below the given one (``<ablation>/seed<k>/``, or ``<ablation>/``), from
its ``csv/metrics.csv``: the first logged step at which any item of the batch passed the gate
(``train/gate_fraction`` > 0), the first at which half of it did (>= 0.5; None: never), the
total step count and the last logged fraction.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from scenegrasp.training.loggers import read_metrics_csv
from scenegrasp.utils.io import write_json_atomic

KEY = "train/gate_fraction"


def gate_opening(csv_path: Path) -> dict[str, Any]:
    """The gate's opening steps of one run (see the module docstring)."""
    points = [(int(r["step"]), float(r[KEY])) for r in read_metrics_csv(csv_path) if r.get(KEY)]
    if not points:
        raise ValueError(f"{csv_path}: no {KEY} logged (not a stage-1 run?)")
    return {
        "first_open_step": next((s for s, f in points if f > 0), None),
        "half_open_step": next((s for s, f in points if f >= 0.5), None),
        "last_step": points[-1][0],
        "last_fraction": points[-1][1],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sweep_dir", type=Path, help="a stage-1 sweep folder, e.g. <runs>/stage1")
    p.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = p.parse_args(argv)
    found = sorted(args.sweep_dir.glob("**/csv/metrics.csv"))
    if not found:
        print(f"{args.sweep_dir}: no run folders with csv/metrics.csv", file=sys.stderr)
        return 2
    result = {}
    for path in found:
        run = path.parent.parent.relative_to(args.sweep_dir).as_posix()
        result[run] = gate_opening(path)
        r = result[run]
        print(f"{run}: first open at step {r['first_open_step']}, half open at "
              f"{r['half_open_step']}, {r['last_fraction']:.3g} at step {r['last_step']}")  # fmt: skip
    if args.json:
        write_json_atomic(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
