"""The object-set batch job: procedural meshes x metric scales x dense grasp labels, in parallel.

``generate_object_set(cfg)`` (``scenegrasp generate objects``) makes, for every category in
``cfg.objects.categories`` and every split, ``cfg.objects.instances[split]`` instances (plus
``cfg.objects.distractors[split]`` distractors), each at ``cfg.objects.scales_per_instance``
metric scales, and writes under ``cfg.out_dir``::

    obj_models/<split>/<synset>/<instance_id>/model.obj        canonical mesh (NOCS layout;
                                                               distractors: synset "distractor")
    grasp_labels/<split>/<synset>/<instance_id>/scale_<k>.npz  GraspLabels, k = 0..S-1 ascending
    manifest.json                                              see below
    config.yaml                                                the resolved config
    preview.png                                                object grid (preview.enabled)

Instance ids are ``f"{category}_{split}_{index:04d}"``; an instance's seed is
``zlib.crc32(f"{base_seed}/{instance_id}")``: it drives the shape (``generate_object``), its
scales (``sample_scales`` on a stream derived from the seed) and the labeller. The same config
gives the same files on every machine, whatever the number of workers.

``manifest.json`` (format version :data:`MANIFEST_FORMAT_VERSION`) holds the config hash, the
hashed part of the config, a summary and one item per finished instance (category, synset,
split, instance id, seed, shape parameters, scales, files relative to ``out_dir``, graspable
fraction, seconds, status ``ok``/``error`` and the error). It is rewritten atomically after
every finished instance. An instance whose shape does not build from its seed is rebuilt from
up to :data:`BUILD_RETRIES` seeds derived from it (:func:`build_seed`); its item records the
``build_seed`` used and the ``build_failures`` before it, and only when every attempt fails is
it an error.

Resuming: a rerun into the same ``out_dir`` keeps instances whose manifest item is ``ok`` and
whose files all exist and load, and redoes everything else (after a kill, a crash or a failure)
from a clean instance folder. A rerun with a config whose hash differs is refused unless
``overwrite=true``, which deletes the previous set first. Only settings that change the files
are hashed (``objects``, ``labeller``, ``label_distractors``), not ``workers`` or ``preview``.

Each instance is one task (all its scales together: the labeller reuses per-instance work, such
as the signed-distance grid, across scales) run in worker processes of a ``spawn`` context
(``fork`` is unsafe once embree/pybullet threads exist). A failing instance is recorded with its
error and the job goes on; a worker process that dies (segfault, out of memory) fails only its
own instance. The job ends with :class:`DatasetGenerationError` (exit status 1 from the CLI)
if any instance failed.
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing as mp
import multiprocessing.connection
import shutil
import sys
import time
import traceback
import zlib
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import trimesh
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

import scenegrasp
from scenegrasp.config import ConfigError, ScenegraspError
from scenegrasp.objects.categories import (
    CATEGORIES,
    DISTRACTOR,
    get_category,
    sample_scales,
)
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.utils.io import (
    read_json,
    stable_hash,
    write_json_atomic,
    write_resolved_config,
)
from scenegrasp.utils.jobs import out_dir_lock, thread_limits, utc_now, worker_count
from scenegrasp.utils.worker_lifetime import (
    ParentWatch,
    end_with_parent,
    parent_watch,
    with_parent_watch,
)

log = logging.getLogger(__name__)

MANIFEST_FORMAT_VERSION = 1
MANIFEST_KIND = "scenegrasp.object_set"
MANIFEST_NAME = "manifest.json"
SPLITS: tuple[str, ...] = ("train", "val", "test")
SCALE_DISTRIBUTIONS: tuple[str, ...] = ("uniform", "stratified", "loguniform")
# The scales are drawn from np.random.default_rng([seed, SCALE_STREAM]): derived from the
# instance seed, but not the same stream as the one the shape generator draws from.
SCALE_STREAM = 1
# An instance whose shape cannot be built is rebuilt from derived seeds (build_seed) this many
# times before it counts as failed; its scales and labeller seed stay those of its own seed.
BUILD_RETRIES = 3


class DatasetGenerationError(ScenegraspError):
    """Some instances failed; everything else was written. ``failures`` lists their items."""

    def __init__(self, message: str, out_dir: Path, failures: list[dict[str, Any]]) -> None:
        super().__init__(message)
        self.out_dir = out_dir
        self.failures = failures


class Labeller(Protocol):
    """What the job needs of a labeller (``scenegrasp.grasps.labeller.DenseGraspLabeller``)."""

    def label(
        self, mesh: trimesh.Trimesh, scales: Sequence[float], seed: int, meta: dict[str, Any]
    ) -> list[GraspLabels]: ...


@dataclass(frozen=True)
class Backend:
    """The functions the job calls; swapped for small fakes in tests.

    All four must be picklable (module-level functions), as they travel to worker processes.

    Attributes:
        generate_object: ``(category, seed) -> canonical watertight mesh``.
        sample_parameters: ``(category, seed) -> JSON-serialisable shape parameters``.
        write_mesh: ``(obj_models_root, split, synset, model_id, mesh) -> path`` (atomic).
        make_labeller: ``(labeller config dict) -> Labeller``; called once per worker process.
        import_mesh: ``(path, category, up_axis, repair, instance_id=) -> CanonicalMesh``
            for user meshes (:func:`~scenegrasp.objects.mesh_io.import_mesh`; ``None``: that).
    """

    generate_object: Callable[[str, int], trimesh.Trimesh]
    sample_parameters: Callable[[str, int], dict[str, Any]]
    write_mesh: Callable[[Path, str, str, str, trimesh.Trimesh], Path]
    make_labeller: Callable[[dict[str, Any]], Labeller]
    import_mesh: Callable[..., Any] | None = None


def make_dense_labeller(config: dict[str, Any]) -> Labeller:
    """``DenseGraspLabeller(LabellerConfig(**config))`` (the default ``make_labeller``)."""
    from scenegrasp.grasps.labeller import DenseGraspLabeller, LabellerConfig

    return DenseGraspLabeller(LabellerConfig(**config))


def default_backend() -> Backend:
    """The real generator, OBJ writer and dense labeller.

    Raises:
        ConfigError: one of them cannot be imported (named in the message).
    """
    try:
        import scenegrasp.grasps.labeller  # noqa: F401  (fail here, not in every worker)
        from scenegrasp.objects.mesh_io import import_mesh, write_obj_models_model
        from scenegrasp.objects.procedural import generate_object, sample_parameters
    except ImportError as exc:
        raise ConfigError(
            f"the object-set job needs the procedural generator, mesh writer and labeller, "
            f"but importing them failed: {exc}"
        ) from exc
    return Backend(
        generate_object=generate_object,
        sample_parameters=sample_parameters,
        write_mesh=write_obj_models_model,
        make_labeller=make_dense_labeller,
        import_mesh=import_mesh,
    )


# --------------------------------------------------------------------------------------------
# Planning
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InstanceTask:
    """One instance to make: its mesh and the labels at all its scales."""

    category: str
    synset: str
    split: str
    index: int
    instance_id: str
    seed: int
    scales: tuple[float, ...]
    distractor: bool
    label: bool
    meta: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)
    source: str | None = None  # a user mesh file (objects.meshes); None: procedural
    up_axis: str = "y"
    repair: bool | str = True

    @property
    def mesh_relpath(self) -> str:
        return f"obj_models/{self.split}/{self.synset}/{self.instance_id}/model.obj"

    @property
    def labels_reldir(self) -> str:
        return f"grasp_labels/{self.split}/{self.synset}/{self.instance_id}"

    @property
    def label_relpaths(self) -> list[str]:
        if not self.label:
            return []
        return [f"{self.labels_reldir}/scale_{k}.npz" for k in range(len(self.scales))]


def instance_id(category: str, split: str, index: int) -> str:
    """``f"{category}_{split}_{index:04d}"``."""
    return f"{category}_{split}_{index:04d}"


def instance_seed(base_seed: int, instance: str) -> int:
    """``zlib.crc32(f"{base_seed}/{instance}")``: stable across processes, machines, versions."""
    return zlib.crc32(f"{base_seed}/{instance}".encode())


def build_seed(seed: int, attempt: int) -> int:
    """The shape seed of build attempt ``attempt`` (0: the instance's own seed)."""
    return seed if attempt == 0 else zlib.crc32(f"{seed}/retry{attempt}".encode())


def instance_scales(category: str, seed: int, n: int, distribution: str) -> tuple[float, ...]:
    """The ``n`` metric scales of an instance (ascending), drawn from its seed."""
    rng = np.random.default_rng([seed, SCALE_STREAM])
    scales = np.sort(sample_scales(category, n, rng, distribution))
    return tuple(float(s) for s in scales)


def _int_counts(node: Any, what: str) -> dict[str, int]:
    if not isinstance(node, Mapping):
        raise ConfigError(f"{what} must map each split ({', '.join(SPLITS)}) to a count")
    unknown = set(node) - set(SPLITS)
    if unknown:
        raise ConfigError(f"{what} has unknown splits {sorted(unknown)}; use {', '.join(SPLITS)}")
    counts = {}
    for split in SPLITS:
        value = node.get(split, 0)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ConfigError(f"{what}.{split} must be a non-negative integer, got {value!r}")
        counts[split] = value
    return counts


def plan_instances(objects: Mapping[str, Any], label_distractors: bool) -> list[InstanceTask]:
    """Every instance of the object set, in a fixed order (split, category, index).

    Args:
        objects: the ``objects`` config node as a plain mapping.
        label_distractors: whether distractors get grasp labels too.

    Raises:
        ConfigError: unknown/duplicate categories, bad counts or an unknown scale distribution.
    """
    categories = list(objects.get("categories") or [])
    if not categories:
        raise ConfigError("objects.categories is empty: name at least one category")
    names = []
    for name in categories:
        if not isinstance(name, str) or name.strip().lower() not in CATEGORIES:
            raise ConfigError(
                f"objects.categories: unknown category {name!r}; valid: {', '.join(CATEGORIES)} "
                "(distractors are set with objects.distractors)"
            )
        names.append(name.strip().lower())
    if len(set(names)) != len(names):
        raise ConfigError(f"objects.categories lists a category twice: {names}")
    instances = _int_counts(objects.get("instances"), "objects.instances")
    distractors = _int_counts(objects.get("distractors") or {}, "objects.distractors")
    n_scales = objects.get("scales_per_instance")
    if isinstance(n_scales, bool) or not isinstance(n_scales, int) or n_scales < 1:
        raise ConfigError(
            f"objects.scales_per_instance must be a positive integer, got {n_scales!r}"
        )
    distribution = objects.get("scale_distribution", "stratified")
    if distribution not in SCALE_DISTRIBUTIONS:
        raise ConfigError(
            f"objects.scale_distribution must be one of {', '.join(SCALE_DISTRIBUTIONS)}, "
            f"got {distribution!r}"
        )
    base_seed = objects.get("base_seed", 0)
    if isinstance(base_seed, bool) or not isinstance(base_seed, int):
        raise ConfigError(f"objects.base_seed must be an integer, got {base_seed!r}")

    tasks = []
    for split in SPLITS:
        groups = [(get_category(n), instances[split], False) for n in names]
        groups.append((DISTRACTOR, distractors[split], True))
        for cat, count, is_distractor in groups:
            for index in range(count):
                iid = instance_id(cat.name, split, index)
                seed = instance_seed(base_seed, iid)
                tasks.append(
                    InstanceTask(
                        category=cat.name,
                        synset=cat.synset,
                        split=split,
                        index=index,
                        instance_id=iid,
                        seed=seed,
                        scales=instance_scales(cat.name, seed, n_scales, distribution),
                        distractor=is_distractor,
                        label=(not is_distractor) or label_distractors,
                    )
                )
    if objects.get("meshes") is not None:
        tasks += _plan_user_meshes(objects["meshes"], tasks, base_seed, n_scales, distribution)
    return tasks


def _plan_user_meshes(
    node: Mapping[str, Any],
    planned: Sequence[InstanceTask],
    base_seed: int,
    n_scales: int,
    distribution: str,
) -> list[InstanceTask]:
    """One task per mesh of ``objects.meshes`` (:mod:`scenegrasp.objects.mesh_sources`); ids
    ``<category>_<split>_<file stem>``, indices after the procedural instances'."""
    from scenegrasp.objects.mesh_io import is_repair_mode
    from scenegrasp.objects.mesh_sources import find_mesh_entries

    repair = node.get("repair", True)
    if not is_repair_mode(repair):
        raise ConfigError(f"objects.meshes.repair must be true, false, winding, manifold, "
                          f"meshfix or hull, got {repair!r}")  # fmt: skip
    taken = {t.instance_id for t in planned}
    counts: dict[tuple[str, str], int] = {}
    for t in planned:
        counts[(t.category, t.split)] = counts.get((t.category, t.split), 0) + 1
    tasks = []
    for entry in find_mesh_entries(node):
        iid, n = f"{entry.category}_{entry.split}_{entry.name}", 1
        while iid in taken:
            n += 1
            iid = f"{entry.category}_{entry.split}_{entry.name}-{n}"
        taken.add(iid)
        index = counts.get((entry.category, entry.split), 0)
        counts[(entry.category, entry.split)] = index + 1
        seed = instance_seed(base_seed, iid)
        if entry.scale is not None:
            scales: tuple[float, ...] = (entry.scale,)
        elif entry.scale_range is not None:
            lo, hi = entry.scale_range
            rng = np.random.default_rng([seed, SCALE_STREAM])
            edges = np.linspace(lo, hi, n_scales + 1)
            scales = tuple(
                float(x) for x in edges[:-1] + rng.uniform(size=n_scales) * np.diff(edges)
            )
        else:
            scales = instance_scales(entry.category, seed, n_scales, distribution)
        cat = get_category(entry.category)
        tasks.append(InstanceTask(
            category=cat.name, synset=cat.synset, split=entry.split, index=index,
            instance_id=iid, seed=seed, scales=scales, distractor=False, label=True,
            source=str(entry.path), up_axis=entry.up_axis, repair=repair,
        ))  # fmt: skip
    return tasks


def _node(cfg: DictConfig, key: str) -> Any:
    if key not in cfg:
        raise ConfigError(f"the config has no {key!r} section")
    value = cfg[key]
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value


def hashed_config(cfg: DictConfig) -> dict[str, Any]:
    """The part of the config that decides the files (what the config hash is taken over)."""
    objects = _node(cfg, "objects")
    if isinstance(objects, dict) and objects.get("meshes") is None:
        objects.pop("meshes", None)  # sets made before user meshes existed keep their hash
    labeller = _node(cfg, "labeller")
    if isinstance(labeller, dict) and not labeller.get("sdf_cells_per_wall"):
        # sets made before the wall-following field existed keep their hash
        labeller.pop("sdf_cells_per_wall", None)
        labeller.pop("sdf_resolution_max", None)
    return {
        "manifest_format_version": MANIFEST_FORMAT_VERSION,
        "objects": objects,
        "labeller": labeller,
        "label_distractors": bool(cfg.get("label_distractors", False)),
    }


def _diff_keys(old: Any, new: Any, prefix: str = "") -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new), key=str):
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in old or key not in new:
                out.append(name)
            else:
                out += _diff_keys(old[key], new[key], name)
        return out
    return [] if old == new else [prefix or "(root)"]


# --------------------------------------------------------------------------------------------
# Workers
# --------------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# Out-dir bookkeeping
# --------------------------------------------------------------------------------------------


def _verify_item(out_dir: Path, item: Mapping[str, Any], task: InstanceTask) -> bool:
    """True if the item finished, and its mesh and every label file exist and load."""
    if item.get("status") != "ok" or not item.get("files"):
        return False
    mesh_path = out_dir / task.mesh_relpath
    try:
        mesh = trimesh.load(mesh_path, force="mesh", process=False)
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            return False
        for k, rel in enumerate(task.label_relpaths):
            scale = task.scales[k]
            if not np.isclose(GraspLabels.load(out_dir / rel).scale, scale, rtol=1e-9, atol=0.0):
                return False
    except Exception:  # missing, truncated, corrupt: redo
        return False
    return list(item["files"].get("labels") or []) == task.label_relpaths


def _clear_instance(out_dir: Path, task: InstanceTask) -> None:
    """Remove whatever a killed or failed earlier attempt left of this instance."""
    for rel in (str(Path(task.mesh_relpath).parent), task.labels_reldir):
        folder = out_dir / rel
        if folder.is_dir():
            shutil.rmtree(folder)


def _remove_stray_temp_files(out_dir: Path) -> int:
    """Delete temp files of interrupted atomic writes; returns how many.

    Inside obj_models/ and grasp_labels/ every hidden file is one (our writers name their temp
    files ``.<name>.<random>...``); in out_dir itself only those of our own outputs.
    """
    count = 0
    for top in ("obj_models", "grasp_labels"):
        root = out_dir / top
        if root.is_dir():
            for path in root.rglob(".*"):
                if path.is_file():
                    path.unlink(missing_ok=True)
                    count += 1
    for stem in ("manifest", "config", "preview"):
        for path in out_dir.glob(f".{stem}.*"):
            if path.is_file():
                path.unlink(missing_ok=True)
                count += 1
    return count


def _delete_object_set(out_dir: Path) -> None:
    for name in ("obj_models", "grasp_labels"):
        if (out_dir / name).is_dir():
            shutil.rmtree(out_dir / name)
    for name in (MANIFEST_NAME, "config.yaml", "preview.png"):
        (out_dir / name).unlink(missing_ok=True)


def _load_previous(
    out_dir: Path, config_hash: str, hashed: dict[str, Any], overwrite: bool
) -> dict[str, dict[str, Any]]:
    """The finished items of an earlier run into ``out_dir`` (after the config-hash check)."""
    manifest_path = out_dir / MANIFEST_NAME
    if not manifest_path.exists():
        leftovers = [n for n in ("obj_models", "grasp_labels") if (out_dir / n).exists()]
        if leftovers:
            raise ConfigError(
                f"{out_dir} has {' and '.join(leftovers)}/ but no {MANIFEST_NAME}: it is not a "
                "scenegrasp object set (perhaps NOCS data); choose another out_dir, or delete "
                "those folders yourself"
            )
        return {}
    try:
        manifest = read_json(manifest_path)
    except ValueError as exc:
        if not overwrite:
            raise ConfigError(f"{exc}; rerun with overwrite=true to start over") from exc
        manifest = {}
    if manifest and manifest.get("kind") != MANIFEST_KIND:
        raise ConfigError(
            f"{manifest_path} is not a scenegrasp object-set manifest (kind "
            f"{manifest.get('kind')!r}); choose another out_dir"
        )
    if overwrite:
        log.warning(
            "overwrite=true: deleting the object set in %s and starting over (to resume an "
            "interrupted run later, rerun without overwrite=true)",
            out_dir,
        )
        _delete_object_set(out_dir)
        return {}
    if manifest.get("config_hash") == config_hash:
        return {item["instance_id"]: item for item in manifest.get("items", [])}
    changed = _diff_keys(manifest.get("config", {}), hashed)
    raise ConfigError(
        f"{out_dir} holds an object set made with another config (config hash "
        f"{manifest.get('config_hash')} there, {config_hash} now; changed: "
        f"{', '.join(changed[:8]) or 'unknown'}{' ...' if len(changed) > 8 else ''}). "
        "Use another out_dir, or overwrite=true to delete it and start over"
    )


class _Manifest:
    """The manifest in memory; :meth:`write` rewrites the file atomically."""

    def __init__(
        self, out_dir: Path, config_hash: str, hashed: dict[str, Any], tasks: list[InstanceTask]
    ) -> None:
        self.path = out_dir / MANIFEST_NAME
        self.config_hash = config_hash
        self.hashed = hashed
        self.order = {t.instance_id: i for i, t in enumerate(tasks)}
        self.items: dict[str, dict[str, Any]] = {}
        self.created = utc_now()

    def add(self, item: dict[str, Any]) -> None:
        self.items[item["instance_id"]] = item

    def summary(self) -> dict[str, int]:
        ok = sum(1 for it in self.items.values() if it["status"] == "ok")
        failed = sum(1 for it in self.items.values() if it["status"] != "ok")
        rebuilt = sum(1 for it in self.items.values()
                      if it["status"] == "ok" and it.get("build_seed", it["seed"]) != it["seed"])  # fmt: skip
        return {"planned": len(self.order), "ok": ok, "failed": failed,
                "pending": len(self.order) - ok - failed, "rebuilt_from_derived_seed": rebuilt}  # fmt: skip

    def write(self) -> None:
        items = sorted(self.items.values(), key=lambda it: self.order[it["instance_id"]])
        write_json_atomic(
            self.path,
            {
                "kind": MANIFEST_KIND,
                "format_version": MANIFEST_FORMAT_VERSION,
                "scenegrasp_version": scenegrasp.__version__,
                "config_hash": self.config_hash,
                "config": self.hashed,
                "created": self.created,
                "updated": utc_now(),
                "summary": self.summary(),
                "items": items,
            },
        )


# --------------------------------------------------------------------------------------------
# Preview
# --------------------------------------------------------------------------------------------


def _preview_writer() -> Callable[..., Any]:
    try:
        from scenegrasp.vis.object_grid import write_object_grid
    except ImportError as exc:
        raise ConfigError(
            f"preview.enabled=true needs scenegrasp.vis.object_grid.write_object_grid, which "
            f"cannot be imported ({exc}); set preview.enabled=false"
        ) from exc
    return write_object_grid


def _write_preview(
    out_dir: Path, manifest: _Manifest, preview: Mapping[str, Any], writer: Callable[..., Any]
) -> Path | None:
    """Draw up to ``preview.per_category`` labelled instances per category of ``preview.split``."""
    split = preview.get("split", "train")
    per_category = int(preview.get("per_category", 4))
    which = preview.get("scale", "middle")
    if which not in ("smallest", "middle", "largest"):
        raise ConfigError(f"preview.scale must be smallest, middle or largest, got {which!r}")
    counts: dict[str, int] = {}
    items = []
    for item in sorted(manifest.items.values(), key=lambda it: manifest.order[it["instance_id"]]):
        if item["status"] != "ok" or item["split"] != split or not item["files"]["labels"]:
            continue
        if counts.get(item["category"], 0) >= per_category:
            continue
        counts[item["category"]] = counts.get(item["category"], 0) + 1
        labels = item["files"]["labels"]
        k = {"smallest": 0, "largest": len(labels) - 1}.get(which, len(labels) // 2)
        items.append(
            {
                "category": item["category"],
                "instance_id": item["instance_id"],
                "mesh": trimesh.load(out_dir / item["files"]["mesh"], force="mesh", process=False),
                "labels": GraspLabels.load(out_dir / labels[k]),
            }
        )
    if not items:
        log.warning("preview: no labelled instance in split %r, no preview.png written", split)
        return None
    path = out_dir / "preview.png"
    title = f"{out_dir.name} / {split}: {len(items)} instances, {which} scale"
    writer(items, path, columns_per_category=per_category, title=title)
    return path


# --------------------------------------------------------------------------------------------
# The job
# --------------------------------------------------------------------------------------------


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
