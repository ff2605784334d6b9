"""The stage-2 diagnostics of training runs side by side, from their csv/metrics.csv.

For each run: the last validation epoch's median pose errors at the ground-truth cells and at
the decoded peaks, detection recall / precision (10 px) and the pose mAP, and once the constant
guess fitted on the same validation objects (``const_*``, identical across runs on one split).
The validation mAP (in %) boxes every detection as a cube of its scale, so its IoU figures are
only indicative; Table I of ``scenegrasp eval`` uses the decoded shapes' boxes.

    python experiments/stage2_diagnostics.py outputs/stage2_pose_study/* > table.md
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

COLUMNS = (
    ("step", "steps", "{:.0f}"),
    ("{src}_t_x_cm", "x (cm)", "{:.1f}"),
    ("{src}_t_y_cm", "y (cm)", "{:.1f}"),
    ("{src}_t_z_cm", "z (cm)", "{:.1f}"),
    ("{src}_rot_sym_deg", "rot. sym. (deg)", "{:.1f}"),
    ("{src}_rot_nonsym_deg", "rot. non-sym. (deg)", "{:.1f}"),
    ("{src}_scale_rel", "scale rel. err.", "{:.3f}"),
    ("{src}_class_acc", "class acc.", "{:.2f}"),
    ("{src}_embedding_l1", "embedding L1", "{:.4f}"),
)
TAIL = (
    ("det_recall", "det. recall", "{:.2f}"),
    ("det_precision", "det. precision", "{:.2f}"),
    ("det_class_recall", "det. recall, right class", "{:.2f}"),
    ("iou25", "val IoU25 (cubes)", "{:.1f}"),
    ("10deg10cm", "val 10°10cm", "{:.1f}"),
)


def last_validation(run: Path) -> dict[str, str]:
    """The last row of ``run``'s metrics.csv that has validation diagnostics."""
    with open(run / "csv" / "metrics.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("val/gtcell_t_x_cm")]
    if not rows:
        raise SystemExit(f"{run}: no validation diagnostics in csv/metrics.csv")
    return rows[-1]


def cell(row: dict[str, str], key: str, fmt: str) -> str:
    value = row.get(key if key == "step" else f"val/{key}", "")
    if value in ("", "nan"):
        return "-"
    number = float(value)
    return "-" if number != number else fmt.format(number)


def table(runs: list[Path]) -> str:
    head = ["run", "read at", *(c[1] for c in COLUMNS), *(c[1] for c in TAIL)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    last = {}
    for run in runs:
        row = last_validation(run)
        last[run] = row
        for src, label in (("gtcell", "GT cell"), ("peak", "decoded peak")):
            values = [cell(row, key.format(src=src), fmt) for key, _, fmt in COLUMNS]
            tail = (
                [cell(row, key, fmt) for key, _, fmt in TAIL] if src == "peak" else [""] * len(TAIL)
            )
            lines.append(f"| {run.name} | {label} | " + " | ".join(values + tail) + " |")
    row = last[runs[-1]]
    const = [cell(row, key.format(src="const"), fmt) for key, _, fmt in COLUMNS[1:]]
    lines.append("| constant guess | - | - | " + " | ".join(const + [""] * len(TAIL)) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    paths = [Path(p) for p in sys.argv[1:]]
    if not paths:
        raise SystemExit(__doc__)
    print(table(paths))
