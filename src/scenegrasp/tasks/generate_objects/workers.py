"""One instance per task in worker processes: build, write, label; a dying worker fails only its own instance."""

from __future__ import annotations

import logging
import multiprocessing as mp
import multiprocessing.connection
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from scenegrasp.tasks.generate_objects.backend import Backend, Labeller
from scenegrasp.tasks.generate_objects.plan import (
    BUILD_RETRIES,
    InstanceTask,
    build_seed,
)
from scenegrasp.utils.worker_lifetime import (
    ParentWatch,
    end_with_parent,
    parent_watch,
    with_parent_watch,
)

log = logging.getLogger(__name__)


_WORKER: dict[str, Any] = {}


def _init_worker(backend: Backend, labeller_cfg: dict[str, Any], out_dir: str) -> None:
    _WORKER.clear()
    _WORKER.update(backend=backend, labeller_cfg=labeller_cfg, out_dir=Path(out_dir), labeller=None)


def _labeller() -> Labeller:
    if _WORKER["labeller"] is None:
        _WORKER["labeller"] = _WORKER["backend"].make_labeller(dict(_WORKER["labeller_cfg"]))
    return _WORKER["labeller"]


def _item_header(task: InstanceTask) -> dict[str, Any]:
    return {
        "category": task.category,
        "synset": task.synset,
        "split": task.split,
        "index": task.index,
        "instance_id": task.instance_id,
        "distractor": task.distractor,
        "seed": task.seed,
        "scales": list(task.scales),
        "labelled": task.label,
        "source": task.source,
    }


def _run_instance(task: InstanceTask) -> dict[str, Any]:
    """Make one instance's files; never raises for the instance's own errors (they are returned)."""
    backend: Backend = _WORKER["backend"]
    out_dir: Path = _WORKER["out_dir"]
    item = _item_header(task)
    start = time.perf_counter()
    try:
        mesh = _build_shape(backend, task, item)
        backend.write_mesh(out_dir / "obj_models", task.split, task.synset, task.instance_id, mesh)
        files: dict[str, Any] = {"mesh": task.mesh_relpath, "labels": []}
        fractions: list[float] = []
        if task.label:
            meta = {**task.meta, **{k: item[k] for k in ("category", "split", "instance_id")}}
            meta.update(synset=task.synset, seed=task.seed)
            labels = _labeller().label(mesh, list(task.scales), seed=task.seed, meta=meta)
            if len(labels) != len(task.scales):
                raise RuntimeError(
                    f"labeller returned {len(labels)} label sets for {len(task.scales)} scales"
                )
            for rel, lab, scale in zip(task.label_relpaths, labels, task.scales, strict=True):
                if not np.isclose(lab.scale, scale, rtol=1e-9, atol=0.0):
                    raise RuntimeError(f"labeller returned scale {lab.scale} for scale {scale}")
                lab.save(out_dir / rel)
                files["labels"].append(rel)
                fractions.append(lab.graspable_fraction)
        item.update(
            files=files,
            graspable_fraction=float(np.mean(fractions)) if fractions else None,
            graspable_fraction_per_scale=fractions,
            status="ok",
            error=None,
        )
    except (Exception, SystemExit) as exc:  # recorded in the manifest; the job goes on
        item.setdefault("parameters", None)
        item.update(
            files=None,
            graspable_fraction=None,
            status="error",
            error=f"{type(exc).__name__}: {exc}",
            traceback=traceback.format_exc(limit=-6),
        )
    item["seconds"] = round(time.perf_counter() - start, 4)
    return item


def _build_shape(backend: Backend, task: InstanceTask, item: dict[str, Any]) -> trimesh.Trimesh:
    """The instance's mesh from its seed, or from the first derived seed that builds.

    Records ``build_seed`` (the seed the shape was made from), its ``parameters`` and the
    ``build_failures`` of the seeds before it in ``item``; raises the last error when every
    attempt fails.
    """
    failures: list[dict[str, Any]] = []
    item["build_failures"] = failures
    if task.source is not None:
        from scenegrasp.objects.mesh_io import import_mesh

        importer: Callable[..., Any] = backend.import_mesh or import_mesh
        canonical = importer(task.source, task.category, task.up_axis, None, task.repair,
                             instance_id=task.instance_id)  # fmt: skip
        report = canonical.repair.as_dict() if canonical.repair is not None else None
        item.update(build_seed=task.seed, parameters={"source": task.source, "repair": report})
        return canonical.mesh
    for attempt in range(BUILD_RETRIES + 1):
        seed = build_seed(task.seed, attempt)
        try:
            params = backend.sample_parameters(task.category, seed)
            mesh = backend.generate_object(task.category, seed)
        except Exception as exc:
            failures.append({"seed": seed, "error": f"{type(exc).__name__}: {exc}"})
            if attempt == BUILD_RETRIES:
                raise
            log.warning("%s: seed %d did not build (%s); retrying with a derived seed",
                        task.instance_id, seed, exc)  # fmt: skip
            continue
        item.update(build_seed=seed, parameters=params)
        return mesh
    raise AssertionError("unreachable")


def _crashed_item(task: InstanceTask, exitcode: int | None, seconds: float) -> dict[str, Any]:
    item = _item_header(task)
    item.update(
        parameters=None,
        files=None,
        graspable_fraction=None,
        status="error",
        error=f"WorkerCrashed: the worker process died (exit code {exitcode}) on this instance",
        seconds=round(seconds, 4),
    )
    return item


def _run_serial(
    tasks: Sequence[InstanceTask], init_args: tuple[Any, ...], on_result: Callable[[dict], None]
) -> None:
    _init_worker(*init_args)
    for task in tasks:
        on_result(_run_instance(task))


def _run_pool(
    tasks: Sequence[InstanceTask],
    workers: int,
    ctx: mp.context.BaseContext,
    init_args: tuple[Any, ...],
    on_result: Callable[[dict], None],
) -> list[InstanceTask]:
    """Run tasks in a process pool; returns the tasks left unfinished if the pool broke."""
    left = {t.instance_id: t for t in tasks}
    initializer, initargs = with_parent_watch(_init_worker, init_args)  # workers die with us
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=initializer, initargs=initargs
    ) as pool:
        futures = {pool.submit(_run_instance, t): t for t in tasks}
        try:
            for future in as_completed(futures):
                task = futures[future]
                try:
                    item = future.result()
                except BrokenProcessPool:
                    break
                except Exception as exc:  # e.g. a result that does not unpickle
                    item = _crashed_item(task, None, 0.0)
                    item["error"] = f"{type(exc).__name__}: {exc}"
                left.pop(task.instance_id)
                on_result(item)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    # results that came in while the pool was breaking
    for future, task in futures.items():
        if (
            task.instance_id in left
            and future.done()
            and not future.cancelled()
            and future.exception() is None
        ):
            left.pop(task.instance_id)
            on_result(future.result())
    return list(left.values())


def _isolated_child(
    conn: Any, init_args: tuple[Any, ...], task: InstanceTask, watch: ParentWatch | None = None
) -> None:
    if watch is not None:
        end_with_parent(*watch)  # a child outliving a killed parent would hold its CPU
    _init_worker(*init_args)
    conn.send(_run_instance(task))
    conn.close()


def _run_isolated(
    tasks: Sequence[InstanceTask],
    workers: int,
    ctx: Any,  # a multiprocessing context (BaseContext lacks Process in the stubs)
    init_args: tuple[Any, ...],
    on_result: Callable[[dict], None],
) -> None:
    """One process per task, ``workers`` at a time: a crash fails only its own instance."""
    queue = list(tasks)
    watch = parent_watch()
    running: dict[Any, tuple[Any, Any, InstanceTask, float]] = {}  # conn -> (proc, conn, ...)
    try:
        while queue or running:
            while queue and len(running) < workers:
                task = queue.pop(0)
                parent, child = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_isolated_child, args=(child, init_args, task, watch))
                proc.start()
                child.close()
                running[parent] = (proc, parent, task, time.perf_counter())
            waitables = [*running, *(r[0].sentinel for r in running.values())]
            ready = set(multiprocessing.connection.wait(waitables))
            for conn, (proc, _, task, started) in list(running.items()):
                if conn not in ready and proc.sentinel not in ready:
                    continue
                item = None
                try:
                    if conn.poll():
                        item = conn.recv()
                except (EOFError, OSError):
                    item = None
                proc.join(timeout=None if item is not None else 30)  # EOF: it is exiting
                if proc.is_alive():
                    proc.terminate()
                    proc.join()
                conn.close()
                del running[conn]
                on_result(item or _crashed_item(task, proc.exitcode, time.perf_counter() - started))
    finally:
        for proc, conn, _, _ in running.values():
            proc.terminate()
            proc.join()
            conn.close()
