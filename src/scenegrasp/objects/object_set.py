"""Read a generated object set: canonical meshes in the NOCS ``obj_models`` layout plus labels.

Layout of an object-set root (written by ``scenegrasp generate objects``)::

    obj_models/<split>/<synset>/<instance_id>/model.obj        canonical, watertight mesh
    grasp_labels/<split>/<synset>/<instance_id>/scale_<k>.npz  GraspLabels at the k-th scale
    manifest.json, config.yaml

Meshes are read through :class:`~scenegrasp.objects.mesh_io.NocsObjModels`, so the same code
reads the real NOCS ``obj_models`` (which simply has no ``grasp_labels``).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.objects.mesh_io import CanonicalMesh, ModelRecord, NocsObjModels

_SCALE_FILE = re.compile(r"scale_(\d+)\.npz$")


@dataclass(frozen=True)
class ObjectItem:
    """One instance of an object set: its mesh record and its label files (scale order)."""

    record: ModelRecord
    label_paths: tuple[Path, ...]

    @property
    def category(self) -> str:
        return self.record.category

    @property
    def instance_id(self) -> str:
        return self.record.model_id


class ObjectSet:
    """An object-set root; see the module docstring for the layout."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"object-set root not found: {self.root}")
        self.models = NocsObjModels(self.root / "obj_models")

    def __repr__(self) -> str:
        return f"ObjectSet({str(self.root)!r})"

    def splits(self) -> list[str]:
        return self.models.splits()

    @property
    def config_hash(self) -> str | None:
        """The generating config's hash from ``manifest.json`` (None for a root without one, e.g.
        the real NOCS ``obj_models``): what derived data (scenes) records to notice a rebuilt set."""
        path = self.root / "manifest.json"
        if not path.is_file():
            return None
        try:
            value = json.loads(path.read_text()).get("config_hash")
        except (OSError, ValueError, AttributeError):
            return None
        return str(value) if value is not None else None

    def items(self, split: str, category: str | None = None) -> list[ObjectItem]:
        """Instances of ``split`` (optionally one category), sorted by category then id."""
        out = []
        for rec in self.models.instances(split, category):
            folder = self.root / "grasp_labels" / split / (rec.synset or "") / rec.model_id
            out.append(ObjectItem(rec, label_files(folder)))
        return sorted(out, key=lambda it: (it.category, it.instance_id))

    def load_mesh(self, item: ObjectItem) -> CanonicalMesh:
        return self.models.load(item.record)

    @staticmethod
    def load_labels(item: ObjectItem, index: int) -> GraspLabels:
        """Labels at the ``index``-th scale of the item (IndexError names the instance)."""
        if not -len(item.label_paths) <= index < len(item.label_paths):
            raise IndexError(
                f"{item.instance_id} has {len(item.label_paths)} label files, no index {index}"
            )
        return GraspLabels.load(item.label_paths[index])


def label_files(folder: Path) -> tuple[Path, ...]:
    """``scale_<k>.npz`` files of one instance folder in order of k (empty if none)."""
    if not folder.is_dir():
        return ()
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _SCALE_FILE.search(p.name))]
    return tuple(p for _, p in sorted(found))
