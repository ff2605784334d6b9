"""What mesh import returns and raises: canonical meshes, model records, input errors, repair modes."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh

from scenegrasp.config import ScenegraspError
from scenegrasp.objects.canonical import MeshError
from scenegrasp.objects.remesh import RepairReport

SUPPORTED_SUFFIXES: tuple[str, ...] = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")

RepairMode = bool | Literal["hull", "winding", "manifold", "meshfix"]

_REPAIR_MODES = (True, False, "hull", "winding", "manifold", "meshfix")

_REPAIR_HINT = "repair must be True, False, 'winding', 'manifold', 'meshfix' or 'hull'"


def is_repair_mode(repair: object) -> bool:
    """Whether ``repair`` is one of :data:`RepairMode` (``1`` is not ``True``)."""
    return any(repair is m or (isinstance(m, str) and repair == m) for m in _REPAIR_MODES)


# Relative mismatch between a REAL model's mesh bbox diagonal and the norm of its .txt bbox
# dimensions above which a warning is logged (the NOCS maps are defined with the .txt norm).
REAL_BBOX_MISMATCH_TOL = 1e-2

_AXES: dict[str, np.ndarray] = {
    "x": np.array([1.0, 0.0, 0.0]),
    "y": np.array([0.0, 1.0, 0.0]),
    "z": np.array([0.0, 0.0, 1.0]),
}


_NOCS_SPLITS: tuple[str, ...] = ("train", "val", "real_train", "real_test")

_EXPECTED_LAYOUT = (
    "expected an obj_models root containing train/<synset>/<model_id>/model.obj, "
    "val/<synset>/<model_id>/model.obj, real_train/<name>.obj (+ <name>.txt) and/or "
    "real_test/<name>.obj (+ <name>.txt)"
)


_AXIS_NAME = re.compile(r"^([+-]?)([xyz])$")

_SIMPLE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


class MeshInputError(ScenegraspError, MeshError):
    """A mesh file, or an argument of :func:`import_mesh`, that cannot be used: the one-line
    message names the file (and the argument). A :class:`MeshError` (so a ``ValueError``) too."""


class MeshFileNotFoundError(ScenegraspError, FileNotFoundError):
    """A mesh file that does not exist (the message names it); a ``FileNotFoundError`` too."""


@dataclass
class CanonicalMesh:
    """A mesh in the canonical object frame with where it came from.

    Attributes:
        mesh: watertight (unless imported with ``repair=False``) mesh, centred at the origin with
            unit bounding-box diagonal, y up.
        category: category name (``"bottle"``, ..., or ``"distractor"``).
        instance_id: ShapeNet model id, REAL model name, or the file stem for user meshes.
        source: path of the file it was read from.
        original_scale: bounding-box diagonal of the (axis-remapped, repaired) mesh before
            canonicalising, in the file's units. ``canonical * original_scale`` + a translation
            gives back the file geometry.
        nocs_bbox: shape (3,), the REAL model's bbox dimensions from its ``.txt`` in metres;
            ``None`` for everything else.
        repair: what the repair did (method, distance to the source surface, volume,
            concavity); ``None`` when imported with ``repair=False``.
    """

    mesh: trimesh.Trimesh
    category: str
    instance_id: str
    source: str
    original_scale: float
    nocs_bbox: np.ndarray | None = None
    repair: RepairReport | None = None

    @property
    def metric_scale(self) -> float | None:
        """Metric size (bbox diagonal, metres) of a REAL instance: ``norm(nocs_bbox)``, else None."""
        if self.nocs_bbox is None:
            return None
        return float(np.linalg.norm(self.nocs_bbox))


@dataclass(frozen=True)
class ModelRecord:
    """One model found in an obj_models root (nothing is loaded yet).

    Attributes:
        split: ``"train"``, ``"val"``, ``"real_train"``, ``"real_test"`` (or another split folder).
        category: category name.
        synset: synset folder (``"distractor"`` for our distractors); ``None`` for REAL models.
        model_id: ShapeNet model id, or the REAL model name (file stem).
        mesh_path: path of the ``.obj``.
        bbox_path: REAL only: path of the ``.txt`` if it exists, else ``None``.
        bbox_dims: REAL only: the bbox dimensions (metres) if the ``.txt`` exists and parses.
    """

    split: str
    category: str
    synset: str | None
    model_id: str
    mesh_path: Path
    bbox_path: Path | None = None
    bbox_dims: tuple[float, float, float] | None = None

    @property
    def is_real(self) -> bool:
        """True for models of the REAL part (``real_*`` splits)."""
        return self.synset is None
