"""Independent check of an object set's grasp labels in physics, per category.

Samples labelled positives and negatives across the instances and scales of each category, runs
them through :class:`~scenegrasp.grasps.physics.PhysicsGraspChecker` (close, lift, shake) in
parallel worker processes and reports the share of positives that hold and of negatives that
fail. The geometric labeller and the simulator share nothing but the gripper's dimensions, so
agreement between them is evidence that the labels mean what they say.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections import Counter, defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from scenegrasp.grasps.physics import PhysicsConfig, PhysicsGraspChecker, check_labels
from scenegrasp.objects.object_set import ObjectItem, ObjectSet
from scenegrasp.utils.io import write_json_atomic, write_text_atomic


@dataclass(frozen=True)
class _Task:
    category: str
    instance_id: str
    mesh_path: str
    root: str
    split: str
    label_path: str
    n_positive: int
    n_negative: int
    seed: int


def plan_tasks(
    objects: ObjectSet,
    split: str,
    positives_per_category: int,
    negatives_per_category: int,
    grasps_per_task: int,
    seed: int,
    categories: Sequence[str] | None = None,
) -> list[_Task]:
    """Spread each category's sample over its labelled instances and scales, round robin."""
    if grasps_per_task < 1:
        raise ValueError("grasps_per_task must be >= 1")
    rng = np.random.default_rng(seed)
    by_cat: dict[str, list[ObjectItem]] = defaultdict(list)
    for item in objects.items(split):
        if item.label_paths and (categories is None or item.category in categories):
            by_cat[item.category].append(item)
    if not by_cat:
        raise ValueError(f"no labelled instances in split {split!r} of {objects.root}")
    tasks = []
    for cat, items in sorted(by_cat.items()):
        pos_left, neg_left = positives_per_category, negatives_per_category
        order = rng.permutation(len(items))
        k = 0
        while pos_left > 0 or neg_left > 0:
            item = items[order[k % len(items)]]
            label_path = item.label_paths[rng.integers(len(item.label_paths))]
            n_pos, n_neg = min(pos_left, grasps_per_task), min(neg_left, grasps_per_task)
            tasks.append(
                _Task(
                    cat,
                    item.instance_id,
                    str(item.record.mesh_path),
                    str(objects.root),
                    split,
                    str(label_path),
                    n_pos,
                    n_neg,
                    int(rng.integers(2**31)),
                )
            )
            pos_left, neg_left, k = pos_left - n_pos, neg_left - n_neg, k + 1
    return tasks


_CHECKER: PhysicsGraspChecker | None = None


def _init(config: PhysicsConfig) -> None:
    global _CHECKER
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _CHECKER = PhysicsGraspChecker(config)


def _run(task: _Task) -> tuple[_Task, dict[str, Any]]:
    from scenegrasp.grasps.labels import GraspLabels
    from scenegrasp.objects.mesh_io import load_mesh

    assert _CHECKER is not None, "worker not initialised"
    mesh = load_mesh(task.mesh_path)
    labels = GraspLabels.load(task.label_path)
    result = check_labels(
        mesh,
        labels,
        task.n_positive,
        task.n_negative,
        np.random.default_rng(task.seed),
        checker=_CHECKER,
    )
    return task, result


def _results(
    tasks: list[_Task], config: PhysicsConfig, workers: int
) -> Iterator[tuple[_Task, dict]]:
    if workers <= 1:
        _init(config)
        yield from map(_run, tasks)
        return
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers, initializer=_init, initargs=(config,)) as pool:
        yield from pool.imap_unordered(_run, tasks)


def validate_labels_in_physics(
    root: str | os.PathLike[str],
    split: str = "train",
    positives_per_category: int = 50,
    negatives_per_category: int = 50,
    grasps_per_task: int = 10,
    workers: int = 2,
    seed: int = 0,
    config: PhysicsConfig | None = None,
    categories: Sequence[str] | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Run the physics check on a sample of the labels; one row per category plus ``all``.

    Row keys: ``category``, ``positives_held``, ``positives_total``, ``positive_hold_rate``,
    ``negatives_failed``, ``negatives_total``, ``negative_fail_rate``, ``positive_reasons``,
    ``negative_reasons`` (outcome reason -> count), ``instances`` (distinct instances used).
    """
    objects = ObjectSet(root)
    tasks = plan_tasks(
        objects,
        split,
        positives_per_category,
        negatives_per_category,
        grasps_per_task,
        seed,
        categories,
    )
    config = config or PhysicsConfig()
    sums: dict[str, Counter] = defaultdict(Counter)
    reasons: dict[str, dict[str, Counter]] = defaultdict(
        lambda: {"positive": Counter(), "negative": Counter()}
    )
    instances: dict[str, set[str]] = defaultdict(set)
    bar = tqdm(total=len(tasks), desc="physics check", unit="task", disable=not progress)
    for task, res in _results(tasks, config, workers):
        for cat in (task.category, "all"):
            for key in ("positives_held", "positives_total", "negatives_failed", "negatives_total"):
                sums[cat][key] += res[key]
            reasons[cat]["positive"].update(res["positive_reasons"])
            reasons[cat]["negative"].update(res["negative_reasons"])
            instances[cat].add(task.instance_id)
        bar.update()
    bar.close()
    rows = []
    for cat in [*sorted(c for c in sums if c != "all"), "all"]:
        s = sums[cat]
        rows.append(
            {
                "category": cat,
                "positives_held": s["positives_held"],
                "positives_total": s["positives_total"],
                "positive_hold_rate": _rate(s["positives_held"], s["positives_total"]),
                "negatives_failed": s["negatives_failed"],
                "negatives_total": s["negatives_total"],
                "negative_fail_rate": _rate(s["negatives_failed"], s["negatives_total"]),
                "positive_reasons": dict(reasons[cat]["positive"]),
                "negative_reasons": dict(reasons[cat]["negative"]),
                "instances": len(instances[cat]),
            }
        )
    return rows


def _rate(num: int, den: int) -> float | None:
    return float(num) / den if den else None


def format_markdown(rows: list[dict[str, Any]]) -> str:
    """The per-category table as Markdown."""
    lines = [
        "| category | positives held | negatives failed | instances | positive failures | negative holds |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        pos_fail = {k: v for k, v in r["positive_reasons"].items() if k != "held"}
        neg_held = r["negative_reasons"].get("held", 0)
        lines.append(
            f"| {r['category']} | {r['positives_held']}/{r['positives_total']} "
            f"({100 * r['positive_hold_rate']:.1f} %) | {r['negatives_failed']}/{r['negatives_total']} "
            f"({100 * r['negative_fail_rate']:.1f} %) | {r['instances']} | "
            f"{', '.join(f'{k} {v}' for k, v in sorted(pos_fail.items())) or '-'} | {neg_held} |"
        )
    return "\n".join(lines) + "\n"


def write_report(rows: list[dict[str, Any]], out_dir: Path) -> tuple[Path, Path]:
    """Write ``physics_check.md`` and ``physics_check.json`` atomically into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    md, js = out_dir / "physics_check.md", out_dir / "physics_check.json"
    write_text_atomic(md, format_markdown(rows))
    write_json_atomic(js, rows)
    return md, js
