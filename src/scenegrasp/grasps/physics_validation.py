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
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.objects.mesh_io import load_mesh
from scenegrasp.objects.object_set import ObjectItem, ObjectSet
from scenegrasp.utils.io import write_json_atomic, write_text_atomic
from scenegrasp.utils.worker_lifetime import with_parent_watch


@dataclass(frozen=True)
class _Task:
    category: str
    instance_id: str
    mesh_path: str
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
    """Draw each category's sample uniformly from all its labelled points (every instance and
    scale), without replacement, then cut it into tasks of at most ``grasps_per_task`` grasps.

    A category with fewer labelled positives (or negatives) than asked gives all it has.
    """
    if grasps_per_task < 1:
        raise ValueError("grasps_per_task must be >= 1")
    if positives_per_category < 0 or negatives_per_category < 0:
        raise ValueError("positives_per_category and negatives_per_category must be >= 0")
    rng = np.random.default_rng(seed)
    pools: dict[str, list[tuple[ObjectItem, Path, int, int]]] = defaultdict(list)
    for item in objects.items(split):
        if categories is not None and item.category not in categories:
            continue
        for path in item.label_paths:
            success = GraspLabels.load(path).success
            pools[item.category].append((item, path, int(success.sum()), int((~success).sum())))
    if not pools:
        raise ValueError(f"no labelled instances in split {split!r} of {objects.root}")
    tasks = []
    for cat, pool in sorted(pools.items()):
        pos = _draw(rng, np.array([p[2] for p in pool]), positives_per_category)
        neg = _draw(rng, np.array([p[3] for p in pool]), negatives_per_category)
        for (item, path, _, _), n_pos, n_neg in zip(pool, pos, neg, strict=True):
            while n_pos > 0 or n_neg > 0:
                take_pos, take_neg = min(n_pos, grasps_per_task), min(n_neg, grasps_per_task)
                tasks.append(
                    _Task(
                        cat,
                        item.instance_id,
                        str(item.record.mesh_path),
                        str(path),
                        take_pos,
                        take_neg,
                        int(rng.integers(2**31)),
                    )
                )
                n_pos, n_neg = n_pos - take_pos, n_neg - take_neg
    return tasks


def _draw(rng: np.random.Generator, available: np.ndarray, n: int) -> np.ndarray:
    """How many of ``n`` draws without replacement fall in each group of ``available`` items."""
    n = min(n, int(available.sum()))
    return rng.multivariate_hypergeometric(available, n) if n else np.zeros_like(available)


_CHECKER: PhysicsGraspChecker | None = None


def _init(config: PhysicsConfig) -> None:
    global _CHECKER
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _CHECKER = PhysicsGraspChecker(config)


def _run(task: _Task) -> tuple[_Task, dict[str, Any]]:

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
    initializer, initargs = with_parent_watch(_init, (config,))
    with ctx.Pool(workers, initializer=initializer, initargs=initargs) as pool:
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


def _percent(rate: float | None) -> str:
    return "-" if rate is None else f"{100 * rate:.1f} %"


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
            f"({_percent(r['positive_hold_rate'])}) | {r['negatives_failed']}/{r['negatives_total']} "
            f"({_percent(r['negative_fail_rate'])}) | {r['instances']} | "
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
