"""The object set's manifest.json: what is done, what a rerun keeps, and clean-up after a kill."""

from __future__ import annotations

import logging
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh

import scenegrasp
from scenegrasp.config import ConfigError
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.utils.io import (
    read_json,
    write_json_atomic,
)
from scenegrasp.utils.jobs import changed_keys, utc_now

log = logging.getLogger(__name__)


if TYPE_CHECKING:
    from scenegrasp.tasks.generate_objects.plan import InstanceTask

MANIFEST_FORMAT_VERSION = 1

MANIFEST_KIND = "scenegrasp.object_set"

MANIFEST_NAME = "manifest.json"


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
    changed = changed_keys(manifest.get("config", {}), hashed)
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
