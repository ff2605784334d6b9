"""The broken-mesh benchmark: procedural objects broken the ways real meshes are, repaired, and
compared with the intact original (``scenegrasp bench repair``).

The procedural objects are watertight and labelled, so every repair has a known answer. Each
breakage of :mod:`scenegrasp.objects.breakage` makes a broken copy of a canonical mesh.

The repaired copy is compared with the original: surface distance (fraction of the diagonal),
volume and concavity, and, labelled at the original's scale, the graspable fraction and the
per-point label agreement (each repaired point takes the label of its nearest original point).
Each category also gets a row ``original, relabelled``: the intact original labelled again with
another seed and compared the same way, the labeller's own noise and so the ceiling of the
agreement a repair can reach.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from scenegrasp.objects.breakage import BREAKAGES, break_mesh
from scenegrasp.objects.canonical import MeshError
from scenegrasp.objects.remesh import RemeshConfig, concavity, remesh, surface_distance, timed

__all__ = [
    "BREAKAGES",
    "RepairCase",
    "break_mesh",
    "case_table",
    "run_bench_repair",
    "run_case",
    "self_agreement",
    "summary_table",
]

log = logging.getLogger(__name__)

#: the method name of :func:`self_agreement`'s rows
SELF = "original, relabelled"


@dataclass(frozen=True)
class RepairCase:
    """One broken mesh repaired by one method, against its original.

    ``ok`` is False when the repair raised; ``error`` says why and the figures are NaN.
    """

    category: str
    breakage: str
    method: str
    ok: bool
    error: str
    watertight_before: bool
    surface_distance: float
    volume_ratio: float
    concavity_original: float
    concavity: float
    graspable_original: float
    graspable: float
    label_agreement: float
    seconds: float

    def row(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _labels(labeller: Any, mesh: trimesh.Trimesh, scale: float, seed: int) -> Any:
    return labeller.label_scale(labeller.prepare(mesh, seed=seed), scale)


def _agreement(truth: Any, labels: Any, tree: cKDTree) -> float:
    """Share of ``labels``' points whose success equals that of the nearest ``truth`` point
    (``tree`` is built on ``truth.points``)."""
    _, nearest = tree.query(labels.points)
    return float(np.mean(labels.success == truth.success[nearest]))


def run_case(
    original: trimesh.Trimesh,
    category: str,
    breakage: str,
    methods: Sequence[str],
    scale: float,
    labeller: Any,
    seed: int = 0,
    config: RemeshConfig | None = None,
) -> list[RepairCase]:
    """Break ``original``, repair it with each method, label both at ``scale``, compare."""
    broken = break_mesh(original, breakage, seed)
    truth = _labels(labeller, original, scale, seed)
    tree = cKDTree(truth.points)
    base = dict(category=category, breakage=breakage, watertight_before=bool(broken.is_watertight),
                concavity_original=concavity(original), graspable_original=truth.graspable_fraction)  # fmt: skip
    cases = []
    for method in methods:
        cfg = RemeshConfig(**{**(config.__dict__ if config else {}), "method": method})
        try:
            repaired, seconds = timed(functools.partial(remesh, broken, cfg))
            labels = _labels(labeller, repaired, scale, seed)
        except (MeshError, ValueError, RuntimeError) as exc:
            nan = float("nan")
            cases.append(RepairCase(**base, method=method, ok=False, error=str(exc)[:200],
                                    surface_distance=nan, volume_ratio=nan, concavity=nan,
                                    graspable=nan, label_agreement=nan, seconds=nan))  # fmt: skip
            continue
        agreement = _agreement(truth, labels, tree)
        cases.append(RepairCase(
            **base, method=method, ok=True, error="",
            surface_distance=surface_distance(original, repaired),  # the diagonal is 1
            volume_ratio=float(repaired.volume / original.volume), concavity=concavity(repaired),
            graspable=labels.graspable_fraction, label_agreement=agreement, seconds=seconds,
        ))  # fmt: skip
    return cases


def self_agreement(
    original: trimesh.Trimesh, category: str, scale: float, labeller: Any, seed: int = 0
) -> RepairCase:
    """The intact original labelled again with another seed, compared like a repair: the
    labeller's own noise (point sampling, approach draws), the ceiling of label agreement."""
    truth = _labels(labeller, original, scale, seed)
    again, seconds = timed(functools.partial(_labels, labeller, original, scale, seed + 1))
    return RepairCase(
        category=category, breakage="none", method=SELF, ok=True, error="",
        watertight_before=True, surface_distance=0.0, volume_ratio=1.0,
        concavity_original=concavity(original), concavity=concavity(original),
        graspable_original=truth.graspable_fraction, graspable=again.graspable_fraction,
        label_agreement=_agreement(truth, again, cKDTree(truth.points)), seconds=seconds,
    )  # fmt: skip


# --------------------------------------------------------------------------------------------
# scenegrasp bench repair
# --------------------------------------------------------------------------------------------


def summary_table(cases: Sequence[RepairCase]) -> str:
    """Markdown: one row per method over every case (and the labeller against itself)."""
    from scenegrasp.utils.markdown import markdown_table

    rows = []
    for method in sorted({c.method for c in cases}):
        mine = [c for c in cases if c.method == method]
        ok = [c for c in mine if c.ok]
        dist = np.array([c.surface_distance for c in ok])
        rel = np.array([abs(c.graspable - c.graspable_original) / max(c.graspable_original, 1e-9)
                        for c in ok])  # fmt: skip
        agree = np.array([c.label_agreement for c in ok])
        rows.append([
            method, f"{len(ok)} / {len(mine)}",
            f"{100 * np.median(dist):.2f} / {100 * dist.max():.2f}" if ok else "-",
            f"{np.mean(dist <= 0.01):.0%}" if ok else "-",
            f"{np.mean(rel <= 0.25):.0%}" if ok else "-",
            f"{np.median(agree):.3f} / {agree.min():.3f}" if ok else "-",
            f"{np.mean(agree >= 0.9):.0%}" if ok else "-",
            f"{np.median([c.seconds for c in ok]):.1f}" if ok else "-",
        ])  # fmt: skip
    columns = ["method", "closed", "distance % diag (median / max)", "distance <= 1 %",
               "graspable within 25 %", "label agreement (median / min)", "agreement >= 0.90",
               "seconds (median)"]  # fmt: skip
    return markdown_table(columns, rows)


def case_table(cases: Sequence[RepairCase]) -> str:
    """Markdown: every case."""
    from scenegrasp.utils.markdown import markdown_table

    columns = ["category", "breakage", "method", "distance % diag", "volume ratio",
               "concavity (orig -> repaired)", "graspable (orig -> repaired)", "label agreement"]  # fmt: skip
    rows = [[c.category, c.breakage, c.method,
             f"{100 * c.surface_distance:.2f}" if c.ok else f"failed: {c.error[:60]}",
             f"{c.volume_ratio:.2f}", f"{c.concavity_original:.2f} -> {c.concavity:.2f}",
             f"{c.graspable_original:.3f} -> {c.graspable:.3f}", f"{c.label_agreement:.3f}"]
            for c in cases]  # fmt: skip
    return markdown_table(columns, rows)


def run_bench_repair(cfg: Any) -> list[Any]:
    """Every category x breakage x method (``conf/bench_repair.yaml``); writes
    ``repair_summary.md``, ``repair_cases.md`` and ``repair_cases.json`` to the run folder and
    returns one record per case and figure."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from scenegrasp.config import ConfigError
    from scenegrasp.grasps.labeller import DenseGraspLabeller, LabellerConfig
    from scenegrasp.objects.categories import get_category
    from scenegrasp.objects.procedural import generate_object
    from scenegrasp.utils.bench import BenchRecord, machine_settings
    from scenegrasp.utils.io import to_jsonable, write_json_atomic, write_text_atomic

    def node(key: str) -> dict[str, Any]:
        value = OmegaConf.to_container(cfg[key], resolve=True)
        if not isinstance(value, dict):
            raise ConfigError(f"config node {key!r} must be a mapping, got {value!r}")
        return {str(k): v for k, v in value.items()}

    labeller = DenseGraspLabeller(LabellerConfig(**node("labeller")))
    remesh_cfg = RemeshConfig(**node("remesh"))
    breakages = list(cfg.breakages)
    unknown = sorted(set(breakages) - set(BREAKAGES))
    if unknown:
        raise ConfigError(f"breakages {unknown} unknown; choose from {sorted(BREAKAGES)}")
    methods = list(cfg.methods)
    for method in methods:
        RemeshConfig(**{**remesh_cfg.__dict__, "method": method})  # a typo fails before work
    cases: list[RepairCase] = []
    for name in cfg.categories:
        category = get_category(str(name))
        lo, hi = category.scale_range
        scale = lo + float(cfg.scale_quantile) * (hi - lo)
        original = generate_object(category.name, int(cfg.seed))
        cases.append(self_agreement(original, category.name, scale, labeller, int(cfg.seed)))
        for breakage in breakages:
            new = run_case(original, category.name, breakage, methods, scale, labeller,
                           seed=int(cfg.seed), config=remesh_cfg)  # fmt: skip
            for c in new:
                log.info("%s %s %s: %s", c.category, c.breakage, c.method,
                         f"distance {100 * c.surface_distance:.2f} %, agreement "
                         f"{c.label_agreement:.3f}" if c.ok else f"failed: {c.error}")  # fmt: skip
            cases.extend(new)
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    summary = summary_table(cases)
    write_text_atomic(run_dir / "repair_summary.md", summary + "\n")
    write_text_atomic(run_dir / "repair_cases.md", case_table(cases) + "\n")
    write_json_atomic(run_dir / "repair_cases.json",
                      to_jsonable([c.row() for c in cases], nonfinite_to_text=True))  # fmt: skip
    print(summary)
    base = {**machine_settings(), "voxel": remesh_cfg.voxel, "min_wall": remesh_cfg.min_wall}
    records = []
    for c in cases:
        settings = {**base, "category": c.category, "breakage": c.breakage, "method": c.method}
        records.append(BenchRecord("repair/closed", bool(c.ok), "", settings))
        if c.ok:
            records += [
                BenchRecord("repair/surface_distance", c.surface_distance, "diag", settings),
                BenchRecord("repair/graspable", c.graspable, "", settings),
                BenchRecord("repair/graspable_original", c.graspable_original, "", settings),
                BenchRecord("repair/label_agreement", c.label_agreement, "", settings),
                BenchRecord("repair/seconds", c.seconds, "s", settings),
            ]
    return records
