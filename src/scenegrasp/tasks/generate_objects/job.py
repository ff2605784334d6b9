"""`scenegrasp generate objects`: plan, resume, run the workers, write the manifest and the preview."""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing as mp
import multiprocessing.connection
import sys
from pathlib import Path
from typing import Any

from omegaconf import DictConfig
from tqdm import tqdm

from scenegrasp.config import ConfigError, ScenegraspError
from scenegrasp.tasks.generate_objects.backend import Backend, default_backend
from scenegrasp.tasks.generate_objects.manifest import (
    _clear_instance,
    _load_previous,
    _Manifest,
    _remove_stray_temp_files,
    _verify_item,
)
from scenegrasp.tasks.generate_objects.plan import (
    InstanceTask,
    _node,
    hashed_config,
    plan_instances,
)
from scenegrasp.tasks.generate_objects.preview import _preview_writer, _write_preview
from scenegrasp.tasks.generate_objects.workers import _run_isolated, _run_pool, _run_serial
from scenegrasp.utils.io import (
    stable_hash,
    write_resolved_config,
)
from scenegrasp.utils.jobs import out_dir_lock, thread_limits, worker_count

log = logging.getLogger(__name__)


class DatasetGenerationError(ScenegraspError):
    """Some instances failed; everything else was written. ``failures`` lists their items."""

    def __init__(self, message: str, out_dir: Path, failures: list[dict[str, Any]]) -> None:
        super().__init__(message)
        self.out_dir = out_dir
        self.failures = failures


def generate_object_set(cfg: DictConfig, backend: Backend | None = None) -> Path:
    """Generate (or resume) the object set described by ``cfg``; returns ``out_dir``.

    Args:
        cfg: the composed ``generate_objects`` config (``out_dir``, ``objects``, ``labeller``,
            ``workers``, ``start_method``, ``threads_per_worker``, ``overwrite``,
            ``label_distractors``, ``preview``).
        backend: generator/writer/labeller to use; default :func:`default_backend`.

    Returns:
        the absolute output folder.

    Raises:
        ConfigError: invalid settings, an out_dir holding another config's set (without
            ``overwrite``), a foreign out_dir, or one in use by another job.
        DatasetGenerationError: some instances failed (all others were written; the manifest
            records the errors).
    """
    out_dir = Path(str(cfg.out_dir)).expanduser().resolve()
    hashed = hashed_config(cfg)
    config_hash = stable_hash(hashed)
    tasks = plan_instances(hashed["objects"], hashed["label_distractors"])
    workers = worker_count(cfg.get("workers"))
    start_method = cfg.get("start_method", "spawn")
    if start_method not in mp.get_all_start_methods():
        raise ConfigError(
            f"start_method {start_method!r} is not available here; use one of "
            f"{', '.join(mp.get_all_start_methods())}"
        )
    preview = _node(cfg, "preview") if "preview" in cfg else {}
    preview_writer = _preview_writer() if preview and preview.get("enabled") else None
    backend = backend or default_backend()
    tasks = [dataclasses.replace(t, meta={"config_hash": config_hash}) for t in tasks]

    out_dir.mkdir(parents=True, exist_ok=True)
    with out_dir_lock(out_dir):
        previous = _load_previous(out_dir, config_hash, hashed, bool(cfg.get("overwrite", False)))
        manifest = _Manifest(out_dir, config_hash, hashed, tasks)
        write_resolved_config(cfg, out_dir / "config.yaml")
        stray = _remove_stray_temp_files(out_dir)
        if stray:
            log.info("removed %d temp file(s) left by an interrupted run", stray)

        todo = []
        for task in tasks:
            item = previous.get(task.instance_id)
            if item is not None and _verify_item(out_dir, item, task):
                manifest.add(item)
            else:
                _clear_instance(out_dir, task)
                todo.append(task)
        manifest.write()
        log.info(
            "object set %s: %d instances (%d done, %d to make), config hash %s, workers: %s",
            out_dir, len(tasks), len(tasks) - len(todo), len(todo), config_hash, workers or "0 (in-process)",
        )  # fmt: skip

        _generate(todo, out_dir, cfg, backend, manifest, workers, start_method)
        # a worker killed mid-write (a crash breaks the pool) leaves its temp file behind
        stray = _remove_stray_temp_files(out_dir)
        if stray:
            log.info("removed %d temp file(s) of workers that died while writing", stray)

        summary = manifest.summary()
        if preview_writer is not None and summary["ok"]:
            try:
                path = _write_preview(out_dir, manifest, preview, preview_writer)
                if path is not None:
                    log.info("preview written to %s", path)
            except Exception as exc:  # a figure must not cost the data
                log.error("preview failed (the data set is fine): %s: %s", type(exc).__name__, exc)
        manifest.write()

    failures = [it for it in manifest.items.values() if it["status"] != "ok"]
    if failures:
        lines = [f"  {it['instance_id']}: {it['error']}" for it in failures[:10]]
        more = f"\n  ... and {len(failures) - 10} more" if len(failures) > 10 else ""
        raise DatasetGenerationError(
            f"{len(failures)} of {len(tasks)} instances failed (see {manifest.path}); "
            f"rerun the same command to retry them:\n" + "\n".join(lines) + more,
            out_dir,
            failures,
        )
    rebuilt = [it["instance_id"] for it in manifest.items.values()
               if it.get("build_seed", it["seed"]) != it["seed"]]  # fmt: skip
    if rebuilt:
        log.warning("%d instance(s) built from a derived seed (manifest build_seed): %s",
                    len(rebuilt), ", ".join(rebuilt))  # fmt: skip
    log.info("object set complete: %d instances in %s", len(tasks), out_dir)
    return out_dir


def _generate(
    todo: list[InstanceTask],
    out_dir: Path,
    cfg: DictConfig,
    backend: Backend,
    manifest: _Manifest,
    workers: int,
    start_method: str,
) -> None:
    if not todo:
        return
    interactive = sys.stderr.isatty()
    bar = tqdm(
        total=len(todo), desc="objects", unit="obj", disable=not interactive, dynamic_ncols=True
    )
    done = 0

    def on_result(item: dict[str, Any]) -> None:
        nonlocal done
        done += 1
        manifest.add(item)
        manifest.write()
        bar.update(1)
        if item["status"] == "ok":
            frac = item["graspable_fraction"]
            text = f"graspable {frac:.0%}" if frac is not None else "mesh only"
            log.log(
                logging.DEBUG if interactive else logging.INFO,
                "[%d/%d] %s ok in %.1f s (%s)", done, len(todo), item["instance_id"],
                item["seconds"], text,
            )  # fmt: skip
        else:
            log.error("[%d/%d] %s failed: %s", done, len(todo), item["instance_id"], item["error"])

    labeller_cfg = _node(cfg, "labeller")
    init_args = (backend, labeller_cfg, str(out_dir))
    try:
        if workers == 0:
            _run_serial(todo, init_args, on_result)
            return
        ctx = mp.get_context(start_method)
        n = min(workers, len(todo))
        with thread_limits(cfg.get("threads_per_worker")):
            left = _run_pool(todo, n, ctx, init_args, on_result)
            if left:
                log.warning(
                    "a worker process died; running the %d remaining instance(s) one process "
                    "each so that only the culprit fails",
                    len(left),
                )
                _run_isolated(left, min(n, len(left)), ctx, init_args, on_result)
    finally:
        bar.close()
