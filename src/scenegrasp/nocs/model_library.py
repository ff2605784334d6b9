"""The meshes of a NOCS root's objects (obj_models), loaded once and shared by its frames."""

from __future__ import annotations

import functools
import logging
from typing import Any

import numpy as np
import trimesh

from scenegrasp.nocs.frame import NocsInstance
from scenegrasp.objects.mesh_io import ModelRecord, NocsObjModels

logger = logging.getLogger(__name__)


class ModelLibrary:
    """The obj_models of a root, looked up by instance, with cached meshes and extents.

    Args:
        obj_models: the reader of the obj_models folder.
        cache_size: how many canonical meshes the LRU cache keeps.
    """

    def __init__(self, obj_models: NocsObjModels, cache_size: int = 64) -> None:
        self.obj_models = obj_models
        self.cache_size = cache_size
        self._records: dict[tuple[str | None, str], ModelRecord] | None = None
        self._extents: dict[ModelRecord, np.ndarray | None] = {}
        self.mesh = functools.lru_cache(maxsize=cache_size)(self._load_mesh)

    # The LRU wrapper cannot be pickled (DataLoader workers started with "spawn" pickle the
    # dataset): it is left out and rebuilt empty.
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["mesh"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.mesh = functools.lru_cache(maxsize=self.cache_size)(self._load_mesh)

    def _index(self) -> dict[tuple[str | None, str], ModelRecord]:
        if self._records is None:
            records: dict[tuple[str | None, str], ModelRecord] = {}
            for split in self.obj_models.splits():
                for rec in self.obj_models.instances(split):
                    records.setdefault((rec.synset, rec.model_id), rec)
            self._records = records
        return self._records

    def record(self, inst: NocsInstance) -> ModelRecord | None:
        """The model of an instance (synset + model id, or the REAL name), or ``None``."""
        return self._index().get((inst.synset, inst.model_id))

    def _load_mesh(self, record: ModelRecord) -> trimesh.Trimesh:
        # No repair: ShapeNet meshes are often open, and sampling/extents need no volume.
        return self.obj_models.load(record, repair=False).mesh

    def extents(self, record: ModelRecord) -> np.ndarray | None:
        """(3,) canonical (unit-diagonal) tight-box extents of a model; ``None`` (logged once)
        when its mesh cannot be read."""
        if record not in self._extents:
            try:
                ext = np.asarray(self.mesh(record).extents, dtype=np.float64)
            except (OSError, ValueError) as exc:  # MeshError is a ValueError
                logger.warning("%s; sizes of its instances come from the NOCS maps", exc)
                ext = None
            self._extents[record] = ext
        ext = self._extents[record]
        return None if ext is None else ext.copy()

    @staticmethod
    def real_scale_size(record: ModelRecord) -> tuple[float, np.ndarray] | None:
        """REAL model: (metric scale = norm(bbox dims), size = dims / norm); else ``None``."""
        if record.bbox_dims is None:
            return None
        dims = np.asarray(record.bbox_dims, dtype=np.float64)
        norm = float(np.linalg.norm(dims))
        return norm, dims / norm
