"""``scenegrasp generate scenes``: a NOCS-layout dataset of synthetic table-top scenes, in parallel.

Output root (the layout :class:`~scenegrasp.nocs.root.NocsRoot` reads, flavour ``ours``)::

    <out_dir>/<split>/<scene:05d>/<view:04d>_{color,depth,depth_clean,mask,coord}.png
    <out_dir>/<split>/<scene:05d>/<view:04d>_meta.txt, _label.json, _grasps.npz
    <out_dir>/<split>/<scene:05d>/scene.json     written last: the scene is complete
    <out_dir>/obj_models/<split>/<synset>/<model_id>/model.obj   (hard links to the object set)
    <out_dir>/manifest.json, config.yaml, contact_sheet.png

Scene ``k`` of split ``s`` is drawn from generators seeded by ``(seed, crc32("s/k"))``: the same
on any worker, in any order, so a resumed or re-sharded run writes the same frames. Scenes of a
split draw objects from the object set's split of ``object_splits[s]`` (by default the same name:
test scenes hold held-out instances only).

Resume: every file is written atomically and ``scene.json`` last, so after a kill a rerun of
the same command skips the complete scenes and redoes the rest (a scene folder without
``scene.json`` is cleared first). A rerun with a different config is refused, naming the keys
that differ, unless ``overwrite=true``. Two jobs on one ``out_dir`` are refused (lock file).
A scene that fails is recorded in the manifest with its error; the others go on, and the job
ends with an error listing the failures.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import shutil
import time
import traceback
import zlib
from collections.abc import Iterable, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

import scenegrasp
from scenegrasp.config import ConfigError, ScenegraspError
from scenegrasp.nocs.io import write_frame
from scenegrasp.objects.object_set import ObjectSet
from scenegrasp.scenes.layout import ObjectPool
from scenegrasp.scenes.synthesize import SceneConfig, SceneSynthesizer
from scenegrasp.utils.io import read_json, stable_hash, write_json_atomic, write_resolved_config
from scenegrasp.utils.jobs import changed_keys, out_dir_lock, thread_limits, utc_now, worker_count
from scenegrasp.utils.worker_lifetime import with_parent_watch

__all__ = [
    "FORMAT_VERSION",
    "MANIFEST_KIND",
    "MANIFEST_NAME",
    "SCENE_MARKER",
    "SceneGenerationError",
    "SceneTask",
    "generate_scenes",
    "link_obj_models",
    "plan_scenes",
    "run_generate_scenes",
]

log = logging.getLogger(__name__)

MANIFEST_KIND = "scenegrasp.scenes"
MANIFEST_NAME = "manifest.json"
SCENE_MARKER = "scene.json"
FORMAT_VERSION = 1


class SceneGenerationError(ScenegraspError):
    """Some scenes failed; the manifest lists them with their errors."""


@dataclass(frozen=True)
class SceneTask:
    split: str
    index: int
    object_split: str

    @property
    def name(self) -> str:
        return f"{self.index:05d}"

    @property
    def key(self) -> int:
        return zlib.crc32(f"{self.split}/{self.index}".encode())

    @property
    def reldir(self) -> str:
        return f"{self.split}/{self.name}"


def plan_scenes(splits: Mapping[str, Any], object_splits: Mapping[str, Any]) -> list[SceneTask]:
    """Every scene of the dataset, in a fixed order (split order as given, then index)."""
    tasks: list[SceneTask] = []
    for split, count in splits.items():
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise ConfigError(f"splits.{split} must be a number of scenes >= 0, got {count!r}")
        obj_split = str((object_splits or {}).get(split, split))
        tasks.extend(SceneTask(str(split), i, obj_split) for i in range(count))
    if not tasks:
        raise ConfigError("splits asks for no scenes at all")
    return tasks


# --------------------------------------------------------------------------------------------
# Worker side
# --------------------------------------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def _init_worker(objects_root: str, scene_node: dict[str, Any], seed: int, out_dir: str) -> None:
    _WORKER.clear()
    _WORKER.update(objects_root=objects_root, config=SceneConfig.from_mapping(scene_node),
                   seed=seed, out_dir=Path(out_dir), synths={})  # fmt: skip


def _synthesizer(object_split: str) -> SceneSynthesizer:
    synths = _WORKER["synths"]
    if object_split not in synths:
        pool = ObjectPool(ObjectSet(_WORKER["objects_root"]), object_split,
                          _WORKER["config"].layout.categories)  # fmt: skip
        synths[object_split] = SceneSynthesizer(pool, _WORKER["config"], _WORKER["seed"])
    return synths[object_split]


def _run_scene(task: SceneTask) -> dict[str, Any]:
    """Make and write one scene; returns its manifest entry (errors are caught and reported)."""
    out_dir: Path = _WORKER["out_dir"]
    folder = out_dir / task.reldir
    t0 = time.perf_counter()
    try:
        if folder.exists():
            shutil.rmtree(folder)  # an incomplete scene of an interrupted run
        synth = _synthesizer(task.object_split)
        frames = []
        for view, synth_frame in enumerate(synth.frames(task.key, task.name, task.split)):
            frame = synth_frame.frame
            if not frame.instances:
                raise ScenegraspError(f"scene {task.reldir}: no object could be placed")
            t_write = time.perf_counter()
            prefix = folder / f"{view:04d}"
            write_frame(frame, prefix)
            synth_frame.grasps.save(f"{prefix}_grasps.npz")
            timings = {**synth_frame.timings, "write": time.perf_counter() - t_write}
            frames.append({
                "view": view,
                "instances": len(frame.instances),
                "categories": [inst.category for inst in frame.instances],
                "grasps": len(synth_frame.grasps.poses),
                "seconds": {k: round(v, 5) for k, v in timings.items()},
            })  # fmt: skip
        entry = {"scene": task.reldir, "status": "ok", "frames": frames,
                 "seconds": round(time.perf_counter() - t0, 4)}  # fmt: skip
        write_json_atomic(folder / SCENE_MARKER, entry)
        return entry
    except Exception as exc:  # reported in the manifest; the job goes on
        return {"scene": task.reldir, "status": "failed", "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(limit=8),
                "seconds": round(time.perf_counter() - t0, 4)}  # fmt: skip


# --------------------------------------------------------------------------------------------
# Job side
# --------------------------------------------------------------------------------------------


def _hashed_config(cfg: DictConfig, object_set: ObjectSet) -> dict[str, Any]:
    """The part of the config that decides the output (not workers, paths of logs, ...). The
    object set's own hash is part of it: a set rebuilt in place (new labels) makes the old scenes
    stale, so resuming them is refused instead of mixing two labellings."""
    node = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(node, dict)
    return {"format_version": FORMAT_VERSION, "scenes": node.get("scenes"),
            "seed": node.get("seed"),
            "objects_root": str(Path(str(node["objects_root"])).resolve()),
            "objects_config_hash": object_set.config_hash}  # fmt: skip


def _check_previous(
    out_dir: Path, config_hash: str, hashed: dict[str, Any], overwrite: bool
) -> None:
    path = out_dir / MANIFEST_NAME
    if not path.exists():
        return
    try:
        old = read_json(path)
    except (OSError, ValueError):
        old = {}
    if old.get("config_hash") == config_hash:
        return
    if not overwrite:
        keys = changed_keys(old.get("config", {}), hashed) or ["(unreadable manifest)"]
        raise ConfigError(
            f"{out_dir} holds scenes made with another config (differs in {', '.join(keys)}); "
            "pass overwrite=true to replace them, or choose another out_dir"
        )
    log.warning("overwrite=true: deleting the scenes in %s made with another config", out_dir)
    for child in out_dir.iterdir():
        if child.name != ".lock":
            shutil.rmtree(child) if child.is_dir() else child.unlink()


def _is_done(out_dir: Path, task: SceneTask) -> bool:
    marker = out_dir / task.reldir / SCENE_MARKER
    try:
        return read_json(marker).get("status") == "ok"
    except (OSError, ValueError):
        return False


def link_obj_models(objects_root: Path, out_dir: Path, object_splits: Iterable[str]) -> int:
    """Hard-link (copy where links fail) the object set's meshes into ``out_dir/obj_models``."""
    n = 0
    for split in sorted(set(object_splits)):
        src_root = objects_root / "obj_models" / split
        if not src_root.is_dir():
            raise ConfigError(f"object set {objects_root} has no obj_models/{split}")
        for src in src_root.rglob("*"):
            if not src.is_file():
                continue
            dst = out_dir / "obj_models" / src.relative_to(objects_root / "obj_models")
            if dst.exists():
                continue
            dst.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(src, dst)
            except OSError:
                shutil.copy2(src, dst)
            n += 1
    return n


def _write_manifest(out_dir: Path, config_hash: str, hashed: dict[str, Any], created: str,
                    entries: dict[str, dict[str, Any]], total: int) -> None:  # fmt: skip
    ok = [e for e in entries.values() if e["status"] == "ok"]
    failed = [e for e in entries.values() if e["status"] != "ok"]
    write_json_atomic(out_dir / MANIFEST_NAME, {
        "kind": MANIFEST_KIND, "format_version": FORMAT_VERSION,
        "scenegrasp_version": scenegrasp.__version__, "config_hash": config_hash,
        "config": hashed, "created": created, "updated": utc_now(),
        "summary": {"scenes": total, "done": len(ok), "failed": len(failed),
                    "frames": sum(len(e["frames"]) for e in ok)},
        "failures": [{k: e[k] for k in ("scene", "error", "traceback")} for e in failed],
    })  # fmt: skip


def _run(tasks: list[SceneTask], workers: int, threads: int | None, start_method: str,
         init_args: tuple[Any, ...], on_result: Any) -> None:  # fmt: skip
    if workers == 0:
        _init_worker(*init_args)
        for task in tasks:
            on_result(_run_scene(task))
        return
    if start_method not in mp.get_all_start_methods():
        raise ConfigError(
            f"start_method must be one of {mp.get_all_start_methods()}, got {start_method!r}"
        )
    ctx = mp.get_context(start_method)
    initializer, initargs = with_parent_watch(_init_worker, init_args)  # workers die with us
    with (
        thread_limits(threads),
        ProcessPoolExecutor(
            max_workers=workers, mp_context=ctx, initializer=initializer, initargs=initargs
        ) as pool,
    ):
        futures = [pool.submit(_run_scene, t) for t in tasks]
        try:
            for future in as_completed(futures):
                on_result(future.result())
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def generate_scenes(cfg: DictConfig) -> Path:
    """Generate (or resume) the scene dataset described by ``cfg``; returns ``out_dir``."""
    objects_root = Path(str(cfg.objects_root))
    if not (objects_root / "obj_models").is_dir():
        raise ConfigError(
            f"objects_root {objects_root} is not an object set (no obj_models/): make one with "
            "`scenegrasp generate objects` or point objects_root at it"
        )
    container = OmegaConf.to_container(cfg.scenes.config, resolve=True)
    if not isinstance(container, dict):
        raise ConfigError(f"scenes.config must be a mapping, got {container!r}")
    scene_node = {str(k): v for k, v in container.items()}
    try:  # config errors now, not in every worker
        scene_config = SceneConfig.from_mapping(scene_node)
    except (ValueError, TypeError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"scenes.config: {' '.join(str(exc).split())}") from exc
    tasks = plan_scenes(cfg.scenes.splits, cfg.scenes.get("object_splits") or {})
    object_set = ObjectSet(objects_root)
    for split in sorted({t.object_split for t in tasks}):
        ObjectPool(object_set, split, scene_config.layout.categories)  # names a missing split
    out_dir = Path(str(cfg.out_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    hashed = _hashed_config(cfg, object_set)
    config_hash = stable_hash(hashed)
    workers = min(worker_count(cfg.get("workers")), len(tasks))

    with out_dir_lock(out_dir):
        _check_previous(out_dir, config_hash, hashed, bool(cfg.get("overwrite", False)))
        write_resolved_config(cfg, out_dir / "config.yaml")
        linked = link_obj_models(objects_root, out_dir, {t.object_split for t in tasks})
        if linked:
            log.info("linked %d object-model files into %s/obj_models", linked, out_dir)
        created = utc_now()
        entries: dict[str, dict[str, Any]] = {}
        todo = []
        for task in tasks:
            if _is_done(out_dir, task):
                entries[task.reldir] = read_json(out_dir / task.reldir / SCENE_MARKER)
            else:
                todo.append(task)
        if len(todo) < len(tasks):
            log.info("resuming: %d of %d scenes already done", len(tasks) - len(todo), len(tasks))
        log.info("generating %d scenes with %d worker(s) into %s", len(todo), workers, out_dir)

        bar = tqdm(total=len(todo), desc="scenes", unit="scene", disable=not todo,
                   mininterval=float(cfg.get("progress_interval", 1.0)))  # fmt: skip

        def on_result(entry: dict[str, Any]) -> None:
            entries[entry["scene"]] = entry
            if entry["status"] != "ok":
                log.error("scene %s failed: %s", entry["scene"], entry["error"])
            bar.update(1)
            _write_manifest(out_dir, config_hash, hashed, created, entries, len(tasks))

        init_args = (str(objects_root), scene_node, int(cfg.seed), str(out_dir))
        try:
            _run(
                todo,
                workers,
                cfg.get("threads_per_worker"),
                str(cfg.get("start_method", "spawn")),
                init_args,
                on_result,
            )
        finally:
            bar.close()
            _write_manifest(out_dir, config_hash, hashed, created, entries, len(tasks))

    failed = [e for e in entries.values() if e["status"] != "ok"]
    if failed:
        names = ", ".join(e["scene"] for e in failed[:5])
        raise SceneGenerationError(
            f"{len(failed)} of {len(tasks)} scenes failed ({names}{', ...' if len(failed) > 5 else ''}); "
            f"errors in {out_dir / MANIFEST_NAME}; a rerun retries them. First: {failed[0]['error']}"
        )
    n_frames = sum(len(e["frames"]) for e in entries.values())
    log.info("%d scenes, %d frames in %s", len(entries), n_frames, out_dir)
    return out_dir


def _sheet_prefixes(out_dir: Path, split: str, n: int) -> list[Path]:
    """The first view of the first ``n`` scenes of ``split`` (any split if that one is empty)."""
    scenes = sorted((out_dir / split).glob("*/" + SCENE_MARKER))
    if not scenes:
        scenes = sorted(out_dir.glob("*/*/" + SCENE_MARKER))
    return [marker.parent / "0000" for marker in scenes[:n]]


def run_generate_scenes(cfg: DictConfig) -> Path:
    """The ``generate scenes`` task: :func:`generate_scenes`, then the contact sheet."""
    out_dir = generate_scenes(cfg)
    sheet = cfg.get("contact_sheet") or {}
    if sheet.get("enabled", True):
        from scenegrasp.scenes.contact_sheet import write_contact_sheet

        prefixes = _sheet_prefixes(out_dir, str(sheet.get("split", "test")),
                                   int(sheet.get("frames", 6)))  # fmt: skip
        if prefixes:
            path = write_contact_sheet(prefixes, out_dir / "contact_sheet.png")
            log.info("contact sheet: %s", path)
    return out_dir
