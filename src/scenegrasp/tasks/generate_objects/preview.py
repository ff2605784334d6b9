"""The object grid of a finished set (preview.png)."""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import trimesh

from scenegrasp.config import ConfigError
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.tasks.generate_objects.manifest import _Manifest

log = logging.getLogger(__name__)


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
