"""Where an object set's user meshes come from (``objects.meshes`` of ``generate objects``).

Three layouts of a folder ``root``:

* ``folders``: one sub-folder per category (name or NOCS synset), meshes inside, optionally
  under split folders::

      root/<category>/<name>.obj                  split drawn from a hash of the path
      root/<split>/<category>/<name>.obj          split given (train, val, test)

* ``csv``: ``root/meshes.csv`` with a header and the columns ``path`` (relative to ``root``),
  ``category``, and optionally ``split``, ``up_axis``, ``scale`` (one metric scale, metres)
  or ``scale_min`` and ``scale_max`` (a range the instance's scales are drawn from);
* ``nocs``: a NOCS ``obj_models`` root (:class:`~scenegrasp.objects.mesh_io.NocsObjModels`):
  ``train``/``val`` ShapeNet parts and the scanned ``real_train``/``real_test`` models, whose
  bbox ``.txt`` gives their one metric scale (they go to the train and test splits).

:func:`find_mesh_entries` lists the entries; the object-set job repairs, canonicalises and
labels each as an instance, beside (or instead of) the procedural ones.
"""

from __future__ import annotations

import csv
import re
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scenegrasp.config import ConfigError
from scenegrasp.objects.categories import CATEGORIES, get_category

__all__ = ["LAYOUTS", "MeshEntry", "find_mesh_entries"]

LAYOUTS = ("folders", "csv", "nocs")
SPLITS = ("train", "val", "test")
_NOCS_SPLITS = {"train": "train", "val": "val", "real_train": "train", "real_test": "test"}
_DEFAULT_FRACTIONS = {"train": 0.8, "val": 0.1, "test": 0.1}


@dataclass(frozen=True)
class MeshEntry:
    """One user mesh to make an instance of.

    Attributes:
        path: the mesh file.
        category: category name.
        split: ``train``, ``val`` or ``test``.
        name: a short id from the file (made unique per category and split by the planner).
        up_axis: the file's up axis (``y``, ``-z``, ...).
        scale: its one metric scale (m), or ``None``.
        scale_range: ``(min, max)`` to draw its scales from, or ``None`` (the category's).
    """

    path: Path
    category: str
    split: str
    name: str
    up_axis: str = "y"
    scale: float | None = None
    scale_range: tuple[float, float] | None = None


def _mesh_suffixes() -> tuple[str, ...]:
    from scenegrasp.objects.mesh_io import SUPPORTED_SUFFIXES

    return SUPPORTED_SUFFIXES


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "-", text).strip("-") or "mesh"


def _category(name: str, where: str) -> str:
    try:
        return get_category(name).name
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _hashed_split(relpath: str, fractions: Mapping[str, float]) -> str:
    """A stable split for a path: the same file lands in the same split on every machine."""
    u = zlib.crc32(relpath.encode()) / 2**32
    edge = 0.0
    for split in SPLITS:
        edge += fractions[split]
        if u < edge:
            return split
    return SPLITS[-1]


def _fractions(node: Any) -> dict[str, float]:
    values = dict(_DEFAULT_FRACTIONS if node is None else node)
    if set(values) - set(SPLITS):
        raise ConfigError(
            f"objects.meshes.split_fractions: unknown splits {sorted(set(values) - set(SPLITS))}"
        )
    values = {s: float(values.get(s, 0.0)) for s in SPLITS}
    if min(values.values()) < 0 or abs(sum(values.values()) - 1.0) > 1e-6:
        raise ConfigError(f"objects.meshes.split_fractions must be >= 0 and sum to 1, got {values}")
    return values


def _folder_entries(root: Path, up_axis: str, fractions: Mapping[str, float]) -> list[MeshEntry]:
    suffixes = _mesh_suffixes()
    split_dirs = [root / s for s in SPLITS if (root / s).is_dir()]
    groups = [(d.name, d) for d in split_dirs] if split_dirs else [(None, root)]
    entries = []
    for split, base in groups:
        for folder in sorted(p for p in base.iterdir() if p.is_dir()):
            category = _category(folder.name, f"objects.meshes folder {folder}")
            for path in sorted(p for p in folder.rglob("*") if p.suffix.lower() in suffixes):
                rel = path.relative_to(root).as_posix()
                entries.append(MeshEntry(path, category, split or _hashed_split(rel, fractions),
                                         _slug(path.stem), up_axis))  # fmt: skip
    return entries


def _float(row: Mapping[str, str], key: str, where: str) -> float | None:
    text = (row.get(key) or "").strip()
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{where}: {key} must be a number in metres, got {text!r}") from None
    if not value > 0:
        raise ConfigError(f"{where}: {key} must be positive, got {value}")
    return value


def _csv_entries(root: Path, up_axis: str, fractions: Mapping[str, float]) -> list[MeshEntry]:
    table = root / "meshes.csv"
    if not table.is_file():
        raise ConfigError(f"objects.meshes: layout csv needs {table} (columns path, category, ...)")
    with open(table, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    entries = []
    for line, row in enumerate(rows, start=2):
        where = f"{table}:{line}"
        missing = [k for k in ("path", "category") if not (row.get(k) or "").strip()]
        if missing:
            raise ConfigError(f"{where}: missing {', '.join(missing)}")
        path = (root / row["path"].strip()).resolve()
        if not path.is_file():
            raise ConfigError(f"{where}: mesh file {path} not found")
        split = (row.get("split") or "").strip() or _hashed_split(row["path"].strip(), fractions)
        if split not in SPLITS:
            raise ConfigError(f"{where}: split must be one of {', '.join(SPLITS)}, got {split!r}")
        lo, hi = _float(row, "scale_min", where), _float(row, "scale_max", where)
        if (lo is None) != (hi is None) or (lo is not None and hi is not None and lo > hi):
            raise ConfigError(f"{where}: give both scale_min <= scale_max, or neither")
        entries.append(MeshEntry(
            path, _category(row["category"], where), split, _slug(path.stem),
            (row.get("up_axis") or "").strip() or up_axis, _float(row, "scale", where),
            None if lo is None or hi is None else (lo, hi)))  # fmt: skip
    return entries


def _nocs_entries(root: Path) -> list[MeshEntry]:
    from scenegrasp.objects.mesh_io import NocsObjModels

    models = NocsObjModels(root)
    entries = []
    for nocs_split in models.splits():
        if nocs_split not in _NOCS_SPLITS:
            continue
        for record in models.instances(nocs_split):
            if record.category not in CATEGORIES:  # distractors are not instances
                continue
            scale = None
            if record.is_real:
                if record.bbox_dims is None:
                    raise ConfigError(
                        f"{record.mesh_path}: REAL model without a readable bbox .txt"
                    )
                scale = float(sum(d * d for d in record.bbox_dims) ** 0.5)
            entries.append(MeshEntry(record.mesh_path, record.category, _NOCS_SPLITS[nocs_split],
                                     _slug(record.model_id), "y", scale))  # fmt: skip
    return entries


def find_mesh_entries(node: Mapping[str, Any]) -> list[MeshEntry]:
    """The meshes of an ``objects.meshes`` node (module docstring), in a fixed order.

    Raises:
        ConfigError: no root, an unknown layout or category folder, a bad CSV row, no meshes.
    """
    known = {"root", "layout", "up_axis", "split_fractions", "repair"}
    unknown = sorted(set(node) - known)
    if unknown:
        raise ConfigError(f"objects.meshes has unknown keys {unknown}; known: {sorted(known)}")
    if not node.get("root"):
        raise ConfigError("objects.meshes.root is not set: the folder of your meshes")
    root = Path(str(node["root"])).expanduser().resolve()
    if not root.is_dir():
        raise ConfigError(f"objects.meshes.root {root} is not a folder")
    layout = node.get("layout", "folders")
    if layout not in LAYOUTS:
        raise ConfigError(
            f"objects.meshes.layout must be one of {', '.join(LAYOUTS)}, got {layout!r}"
        )
    up_axis = str(node.get("up_axis") or "y")
    fractions = _fractions(node.get("split_fractions"))
    if layout == "folders":
        entries = _folder_entries(root, up_axis, fractions)
    elif layout == "csv":
        entries = _csv_entries(root, up_axis, fractions)
    else:
        entries = _nocs_entries(root)
    if not entries:
        raise ConfigError(f"objects.meshes: no meshes found in {root} (layout {layout})")
    return entries
