"""The paper's tables (Markdown and CSV, our numbers beside the paper's) and its plots (PNG).

Table I: NOCS pose/detection mAP; Table II: Chamfer per category (cm); Table III: grasp success
at 10-50 % coverage (analytic, and physics when run). The paper's numbers are on NOCS REAL-test
(REFERENCE section 8), so they orient; they are not comparable with our synthetic test split.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from scenegrasp.objects.categories import CATEGORY_NAMES
from scenegrasp.utils.io import atomic_path, write_text_atomic
from scenegrasp.utils.markdown import markdown_table

__all__ = ["PAPER", "grasp_table", "pose_table", "shape_table", "write_plots", "write_tables"]

POSE_KEYS = ("iou25", "iou50", "iou75", "5deg2cm", "5deg5cm", "5deg10cm", "10deg2cm",
             "10deg5cm", "10deg10cm")  # fmt: skip
POSE_HEADERS = ("IoU25", "IoU50", "IoU75", "5°2cm", "5°5cm", "5°10cm", "10°2cm", "10°5cm",
                "10°10cm")  # fmt: skip
COVERAGE_LEVELS = (10, 20, 30, 40, 50)

#: REFERENCE section 8 (NOCS REAL-test). Missing columns are None.
PAPER: dict[str, Any] = {
    "pose": {
        "NOCS": {"iou25": 84.8, "iou50": 78.0, "5deg5cm": 10.0, "5deg10cm": 9.8,
                 "10deg5cm": 25.2, "10deg10cm": 25.8},
        "CenterSnap": {"iou25": 83.5, "iou50": 80.2, "5deg5cm": 27.2, "5deg10cm": 29.2,
                       "10deg5cm": 58.8, "10deg10cm": 64.4},
        "SceneGrasp": {"iou25": 79.7, "iou50": 76.2, "5deg5cm": 18.4, "5deg10cm": 22.5,
                       "10deg5cm": 37.5, "10deg10cm": 54.9},
    },
    "chamfer_cm": {"bottle": 0.19, "bowl": 0.09, "camera": 0.41, "can": 0.09, "laptop": 0.13,
                   "mug": 0.17},
    "success_at": {10: 92.3, 20: 89.7, 30: 87.3, 40: 84.2, 50: 78.3},
}  # fmt: skip


def _fmt(value: Any, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.{digits}f}"


def pose_table(pose: Mapping[str, Any], method: str) -> tuple[list[str], list[list[str]]]:
    """Table I rows: ours (mean and per class), then the paper's methods."""
    headers = ["method", *POSE_HEADERS]
    rows = [[f"**{method}** (mean)", *[_fmt(pose.get(k)) for k in POSE_KEYS]]]
    for name in pose.get("classes", []):
        rows.append([f"{method}: {name}", *[_fmt(pose.get(f"{k}/{name}")) for k in POSE_KEYS]])
    for paper_method, values in PAPER["pose"].items():
        rows.append([f"paper: {paper_method}", *[_fmt(values.get(k)) for k in POSE_KEYS]])
    return headers, rows


def shape_table(shape: Mapping[str, Any], method: str) -> tuple[list[str], list[list[str]]]:
    """Table II rows: Chamfer (cm, Euclidean at metric scale) per category, ours and the paper's."""
    headers = ["method", *CATEGORY_NAMES, "mean"]
    ours = [_fmt(shape.get(f"chamfer_cm/{c}"), 2) for c in CATEGORY_NAMES]
    paper = [_fmt(PAPER["chamfer_cm"][c], 2) for c in CATEGORY_NAMES]
    squared = [_fmt(1e3 * shape.get(f"chamfer/{c}", math.nan), 2) for c in CATEGORY_NAMES]
    matched = [str(int(shape.get(f"shape_matched/{c}", 0))) for c in CATEGORY_NAMES]
    return headers, [
        [f"**{method}** (cm)", *ours, _fmt(shape.get("chamfer_cm/mean"), 2)],
        [f"{method}: squared, canonical (x1e-3)", *squared,
         _fmt(1e3 * shape.get("chamfer/mean", math.nan), 2)],
        [f"{method}: objects scored", *matched, str(sum(int(m) for m in matched))],
        ["paper: SceneGrasp (cm)", *paper, _fmt(float(np.mean(list(PAPER["chamfer_cm"].values()))), 2)],
    ]  # fmt: skip


def grasp_table(grasps: Mapping[str, Any], physics: Mapping[str, Any] | None,
                method: str) -> tuple[list[str], list[list[str]]]:  # fmt: skip
    """Table III rows: success (%) at 10-50 % coverage, ours (analytic, physics) and the paper's."""
    headers = ["method", *[f"{c} % coverage" for c in COVERAGE_LEVELS], "max coverage", "AUC"]
    row = [f"**{method}** (analytic)"]
    row += [_fmt(100 * grasps.get(f"grasp/success_at_{c}", math.nan)) for c in COVERAGE_LEVELS]
    row += [_fmt(100 * grasps.get("grasp/max_coverage", math.nan)),
            _fmt(grasps.get("grasp/auc", math.nan), 3)]  # fmt: skip
    rows = [row]
    if physics:
        rate = physics.get("all", {}).get("success_rate", math.nan)
        n = physics.get("all", {}).get("total", 0)
        rows.append([f"{method} (physics, top grasps, n={n})", _fmt(100 * rate), *["-"] * 6])
    rows.append(["paper: SceneGrasp (analytic)",
                 *[_fmt(PAPER["success_at"][c]) for c in COVERAGE_LEVELS], "-", "-"])  # fmt: skip
    return headers, rows


def write_tables(out_dir: Path, tables: Mapping[str, tuple[list[str], list[list[str]]]],
                 note: str = "") -> Path:  # fmt: skip
    """``<name>.md`` and ``<name>.csv`` per table, and ``tables.md`` with all of them."""
    parts = []
    for name, (headers, rows) in tables.items():
        md = markdown_table(headers, rows)
        write_text_atomic(out_dir / f"{name}.md", md)
        buf = io.StringIO()
        writer = csv.writer(buf)
        writer.writerow([h.replace("**", "") for h in headers])
        writer.writerows([[c.replace("**", "") for c in r] for r in rows])
        write_text_atomic(out_dir / f"{name}.csv", buf.getvalue())
        parts.append(f"## {name}\n\n{md}")
    return write_text_atomic(out_dir / "tables.md", note + "\n\n".join(parts))


def write_plots(out_dir: Path, pose: Mapping[str, Any], curve: Any) -> list[Path]:
    """``pose_map.png`` (AP against IoU, rotation and translation thresholds, like the paper's
    Fig. 5) and ``success_coverage.png`` (success rate against coverage)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    paths = []
    curves = pose.get("curves") or {}
    if curves:
        fig = Figure(figsize=(12, 3.6), dpi=100)
        for ax, key, label in zip(fig.subplots(1, 3), ("iou", "degree", "cm"),
                                  ("3D IoU threshold", "rotation threshold (deg)",
                                   "translation threshold (cm)")):  # fmt: skip
            entry = curves.get(key) or {}
            x = np.asarray(entry.get("thresholds", []), dtype=float)
            finite = np.isfinite(x)
            for name in pose.get("classes", []):
                ax.plot(x[finite], np.asarray(entry[name])[finite], lw=1, label=name)
            if "mean" in entry:
                ax.plot(x[finite], np.asarray(entry["mean"])[finite], "k", lw=2, label="mean")
            ax.set_xlabel(label)
            ax.set_ylim(0, 101)
            ax.grid(alpha=0.3)
        fig.axes[0].set_ylabel("AP (%)")
        fig.axes[0].legend(fontsize=7)
        fig.tight_layout()
        paths.append(_save(fig, out_dir / "pose_map.png"))
    if curve is not None and len(np.asarray(curve.coverage)):
        fig = Figure(figsize=(4.5, 3.6), dpi=100)
        ax = fig.subplots()
        ax.plot(100 * np.asarray(curve.coverage), 100 * np.asarray(curve.success), "b.-", ms=3)
        ax.plot(list(PAPER["success_at"]), list(PAPER["success_at"].values()), "rs--",
                label="paper (NOCS REAL)")  # fmt: skip
        ax.set_xlabel("coverage (%)")
        ax.set_ylabel("success rate (%)")
        ax.set_xlim(0, 100)
        ax.set_ylim(0, 101)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths.append(_save(fig, out_dir / "success_coverage.png"))
    return paths


def _save(fig: Any, path: Path) -> Path:
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fig.savefig(fh, format="png")
    return path
