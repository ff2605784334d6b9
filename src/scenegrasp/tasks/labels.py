"""CLI tasks of the grasp package: ``scenegrasp bench labeller`` and ``scenegrasp check labels``.

Thin adapters from a Hydra config to the package's functions; see ``conf/bench_labeller.yaml``
and ``conf/check_labels.yaml``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from scenegrasp.config import ConfigError
from scenegrasp.utils.bench import BenchRecord, machine_settings
from scenegrasp.utils.io import write_resolved_config

__all__ = ["run_bench_labeller", "run_check_labels"]

log = logging.getLogger(__name__)


def _node(cfg: DictConfig, key: str) -> dict[str, Any]:
    value = OmegaConf.to_container(cfg[key], resolve=True)
    if not isinstance(value, dict):
        raise ConfigError(f"config node {key!r} must be a mapping, got {value!r}")
    return {str(k): v for k, v in value.items()}


def run_bench_labeller(cfg: DictConfig) -> list[BenchRecord]:
    """Time the labeller on one procedural object per category.

    The scale is ``cfg.scale`` or, when that is null, ``scale_quantile`` of the way through the
    category's range. The collision test dominates the per-scale cost, and it only runs on points
    that pass the contact, width and load tests: ``collision_tested_points`` reports that
    workload next to the timings.

    Records per category (and ``all``: the median over categories): ``prepare_s`` (sampling,
    inward rays and distance field: once per object), ``label_scale_s`` (one more scale of the
    same object), ``cold_object_scale_s`` (both) and ``amortised_object_scale_s`` (one scale's
    share when an object is labelled at ``scales_per_instance`` scales, as the batch job does).
    """
    from scenegrasp.grasps.labeller import LabellerConfig, benchmark_labeller
    from scenegrasp.objects.categories import get_category
    from scenegrasp.objects.procedural import generate_object

    labeller_cfg = LabellerConfig(**_node(cfg, "labeller"))
    categories = [get_category(c).name for c in cfg.categories]
    n_scales = int(cfg.scales_per_instance)
    if n_scales < 1:
        raise ConfigError(f"scales_per_instance must be >= 1, got {n_scales}")
    base = {
        "n_points": labeller_cfg.n_points,
        "n_approaches": labeller_cfg.n_approaches,
        "sdf_resolution": labeller_cfg.sdf_resolution,
        "repeats": int(cfg.repeats),
        "pin_one_core": bool(cfg.pin_one_core),
        "scales_per_instance": n_scales,
        **machine_settings(),
    }
    records: list[BenchRecord] = []
    per_key: dict[str, list[float]] = {}
    for cat in categories:
        lo, hi = get_category(cat).scale_range
        quantile = float(cfg.scale_quantile)
        if not 0.0 <= quantile <= 1.0:
            raise ConfigError(f"scale_quantile must be in [0, 1], got {quantile}")
        scale = float(cfg.scale) if cfg.get("scale") is not None else lo + quantile * (hi - lo)
        mesh = generate_object(cat, int(cfg.seed))
        res = benchmark_labeller(
            mesh, scale, labeller_cfg, int(cfg.repeats), pin_one_core=bool(cfg.pin_one_core)
        )
        res["amortised_object_scale_s"] = res["label_scale_s"] + res["prepare_s"] / n_scales
        settings = {**base, "category": cat, "scale": scale, "faces": len(mesh.faces)}
        for key in (
            "prepare_s",
            "label_scale_s",
            "cold_object_scale_s",
            "amortised_object_scale_s",
            "graspable_fraction",
            "collision_tested_points",
        ):
            unit = "s" if key.endswith("_s") else ""
            records.append(BenchRecord(f"labeller/{key}", float(res[key]), unit, settings))
            per_key.setdefault(key, []).append(float(res[key]))
        log.info(
            "%s: %.3f s per extra scale, %.3f s cold",
            cat,
            res["label_scale_s"],
            res["cold_object_scale_s"],
        )
    for key, values in per_key.items():
        unit = "s" if key.endswith("_s") else ""
        settings = {**base, "category": "all (median)"}
        records.append(BenchRecord(f"labeller/{key}", float(np.median(values)), unit, settings))
    return records


def run_check_labels(cfg: DictConfig) -> list[dict[str, Any]]:
    """Physics check of an object set's labels; writes physics_check.{md,json} to ``out_dir``."""
    from scenegrasp.grasps.physics import PhysicsConfig
    from scenegrasp.grasps.physics_validation import (
        format_markdown,
        validate_labels_in_physics,
        write_report,
    )

    root = Path(str(cfg.root))
    if not (root / "obj_models").is_dir():
        raise ConfigError(
            f"root={root} is not an object set (no obj_models/ inside); make one with "
            "`scenegrasp generate objects` and pass its out_dir as root=..."
        )
    physics = _node(cfg, "physics")
    for key in ("gravity_direction", "mass_range"):
        if key in physics:
            physics[key] = tuple(physics[key])
    rows = validate_labels_in_physics(
        root,
        split=str(cfg.split),
        positives_per_category=int(cfg.positives_per_category),
        negatives_per_category=int(cfg.negatives_per_category),
        grasps_per_task=int(cfg.grasps_per_task),
        workers=int(cfg.workers),
        seed=int(cfg.seed),
        config=PhysicsConfig(**physics),
        categories=list(cfg.categories) if cfg.get("categories") else None,
    )
    out_dir = Path(str(cfg.out_dir))
    md, js = write_report(rows, out_dir)
    write_resolved_config(cfg, out_dir / "config.yaml")  # beside the results, wherever they go
    print(format_markdown(rows))
    log.info("wrote %s and %s", md, js)
    return rows
