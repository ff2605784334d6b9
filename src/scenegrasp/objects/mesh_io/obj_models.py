"""The NOCS obj_models layout: reading ShapeNet and REAL models, writing ours."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import trimesh

from scenegrasp.objects.canonical import MeshError
from scenegrasp.objects.categories import (
    DISTRACTOR,
    SYNSET_TO_CATEGORY,
    Category,
    get_category,
)
from scenegrasp.objects.mesh_io.importer import _canonical_from_mesh
from scenegrasp.objects.mesh_io.load import load_mesh
from scenegrasp.objects.mesh_io.records import (
    _EXPECTED_LAYOUT,
    _NOCS_SPLITS,
    _SIMPLE_NAME,
    REAL_BBOX_MISMATCH_TOL,
    CanonicalMesh,
    ModelRecord,
    RepairMode,
)
from scenegrasp.utils.io import write_text_atomic

logger = logging.getLogger(__name__)


def read_bbox_dims(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a NOCS REAL ``<name>.txt``: three bbox dimensions in metres, any whitespace layout.

    Returns:
        shape (3,) float64, all positive.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: it does not hold exactly three positive finite numbers.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"REAL bbox file not found: {path}")
    text = path.read_text(errors="replace")
    tokens = text.replace(",", " ").split()
    try:
        values = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"{path}: bbox file must hold 3 numbers, got {text.strip()!r}") from exc
    if values.shape != (3,) or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise ValueError(
            f"{path}: bbox file must hold 3 positive bbox dimensions (metres), got {text.strip()!r}"
        )
    return values


def _category_from_real_name(name: str) -> Category | None:
    """Category of a REAL model from its name prefix: ``mug_daniel_norm`` / ``mug2_scan_norm``."""
    token = name.split("_", 1)[0].lower()
    for key in (token, token.rstrip("0123456789")):
        if not key:
            continue
        try:
            cat = get_category(key)
        except ValueError:
            continue
        if cat is not DISTRACTOR:
            return cat
    return None


def _synset_category(synset: str) -> Category | None:
    if synset == DISTRACTOR.synset:
        return DISTRACTOR
    return SYNSET_TO_CATEGORY.get(synset)


class NocsObjModels:
    """Reader for a NOCS ``obj_models`` root (or our generated set in the same layout).

    ``root`` may also be the parent folder of ``obj_models``. Split folders named ``real_*`` are
    read as the REAL layout (``<name>.obj`` + ``<name>.txt``), every other split folder as the
    synset layout (``<synset>/<model_id>/model.obj``).

    Raises:
        FileNotFoundError: ``root`` is missing or holds no split folder; the message describes
            the expected layout.
    """

    def __init__(self, root: str | os.PathLike[str]) -> None:
        root = Path(root)
        if not root.is_dir():
            raise FileNotFoundError(f"obj_models root not found: {root}; {_EXPECTED_LAYOUT}")
        names = {p.name for p in root.iterdir()}
        if (root / "obj_models").is_dir() and not names.intersection(_NOCS_SPLITS):
            root = root / "obj_models"  # the parent of obj_models was given
        if not self._split_dirs(root):
            raise FileNotFoundError(
                f"obj_models root {root} holds no split folders; {_EXPECTED_LAYOUT}"
            )
        self.root = root

    @staticmethod
    def _split_dirs(root: Path) -> list[str]:
        names = [p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")]
        known = [s for s in _NOCS_SPLITS if s in names]
        return known + sorted(n for n in names if n not in _NOCS_SPLITS)

    def __repr__(self) -> str:
        return f"NocsObjModels({str(self.root)!r})"

    def splits(self) -> list[str]:
        """Split folders present: the NOCS ones in NOCS order, then any others sorted."""
        return self._split_dirs(self.root)

    def instances(self, split: str, category: str | None = None) -> list[ModelRecord]:
        """Models of one split, optionally of one category (name or synset), sorted by id.

        Unknown synset folders and REAL names without a known category prefix are skipped with
        a logged warning. REAL models whose ``.txt`` is missing or malformed are listed (with
        ``bbox_dims=None``) and fail in :meth:`load`.

        Raises:
            ValueError: ``split`` is not present, or ``category`` is unknown.
        """
        present = self.splits()
        if split not in present:
            raise ValueError(
                f"split {split!r} not found in {self.root}; present splits: {', '.join(present)}"
            )
        wanted = get_category(category).name if category is not None else None
        split_dir = self.root / split
        if split.startswith("real_"):
            records = self._real_instances(split, split_dir)
        else:
            records = self._synset_instances(split, split_dir)
        if wanted is not None:
            records = [r for r in records if r.category == wanted]
        return records

    def _synset_instances(self, split: str, split_dir: Path) -> list[ModelRecord]:
        records: list[ModelRecord] = []
        for synset_dir in sorted(p for p in split_dir.iterdir() if p.is_dir()):
            if synset_dir.name.startswith("."):
                continue
            cat = _synset_category(synset_dir.name)
            if cat is None:
                logger.warning(
                    "%s: unknown synset %r, skipped (known: %s, %s)",
                    synset_dir,
                    synset_dir.name,
                    ", ".join(SYNSET_TO_CATEGORY),
                    DISTRACTOR.synset,
                )
                continue
            for model_dir in sorted(p for p in synset_dir.iterdir() if p.is_dir()):
                mesh_path = model_dir / "model.obj"
                if not mesh_path.is_file():
                    logger.warning("%s: no model.obj, skipped", model_dir)
                    continue
                records.append(
                    ModelRecord(
                        split=split,
                        category=cat.name,
                        synset=synset_dir.name,
                        model_id=model_dir.name,
                        mesh_path=mesh_path,
                    )
                )
        return records

    def _real_instances(self, split: str, split_dir: Path) -> list[ModelRecord]:
        records: list[ModelRecord] = []
        for mesh_path in sorted(split_dir.glob("*.obj")):
            name = mesh_path.stem
            cat = _category_from_real_name(name)
            if cat is None:
                logger.warning(
                    "%s: name %r does not start with a known category, skipped", mesh_path, name
                )
                continue
            txt = mesh_path.with_suffix(".txt")
            bbox_path = txt if txt.is_file() else None
            dims: tuple[float, float, float] | None = None
            if bbox_path is not None:
                try:
                    d = read_bbox_dims(bbox_path)
                    dims = (float(d[0]), float(d[1]), float(d[2]))
                except ValueError as exc:
                    logger.warning("%s (the model fails when loaded)", exc)
            records.append(
                ModelRecord(
                    split=split,
                    category=cat.name,
                    synset=None,
                    model_id=name,
                    mesh_path=mesh_path,
                    bbox_path=bbox_path,
                    bbox_dims=dims,
                )
            )
        return records

    def load(self, record: ModelRecord, repair: RepairMode = True) -> CanonicalMesh:
        """Load one model into the canonical frame (see :func:`import_mesh` for ``repair``).

        Synset-layout models are canonicalised defensively (NOCS ships them unit diagonal) and
        their diagonal is recorded in ``original_scale``. REAL models: the NOCS canonical model
        is ``vertices / norm(bbox dims)``; it is centred and rescaled to unit diagonal
        defensively (identical when the ``.txt`` matches the mesh, a warning is logged when the
        two disagree by more than :data:`REAL_BBOX_MISMATCH_TOL`). ``nocs_bbox`` holds the
        dimensions and ``metric_scale`` their norm, the instance's metric size in metres.

        Raises:
            FileNotFoundError: a REAL model's ``.txt`` (or any mesh file) is missing.
            ValueError: a REAL ``.txt`` is malformed.
            MeshError: the mesh is unreadable, or no repair closes it.
        """
        cat = get_category(record.category)
        if not record.is_real:
            return _canonical_from_mesh(
                load_mesh(record.mesh_path),
                cat,
                name=str(record.mesh_path),
                instance_id=record.model_id,
                repair=repair,
            )
        if record.bbox_dims is not None:
            dims = np.asarray(record.bbox_dims, dtype=np.float64)
        else:
            bbox_path = record.bbox_path or record.mesh_path.with_suffix(".txt")
            if not bbox_path.is_file():
                raise FileNotFoundError(
                    f"{record.mesh_path}: REAL model has no bbox file {bbox_path} "
                    "(NOCS real_* models need <name>.txt with the 3 bbox dimensions in metres)"
                )
            dims = read_bbox_dims(bbox_path)
        result = _canonical_from_mesh(
            load_mesh(record.mesh_path),
            cat,
            name=str(record.mesh_path),
            instance_id=record.model_id,
            repair=repair,
        )
        norm = float(np.linalg.norm(dims))
        mismatch = abs(result.original_scale / norm - 1.0)
        if mismatch > REAL_BBOX_MISMATCH_TOL:
            logger.warning(
                "%s: mesh bbox diagonal %.6g differs from the bbox file's norm %.6g by %.1f%%; "
                "the mesh was canonicalised by its own bbox",
                record.mesh_path,
                result.original_scale,
                norm,
                100.0 * mismatch,
            )
        result.nocs_bbox = dims
        return result


def _check_simple_name(value: str, what: str) -> None:
    if not isinstance(value, str) or not _SIMPLE_NAME.match(value):
        raise ValueError(
            f"invalid {what} {value!r}: use letters, digits, '.', '_' or '-' "
            "(no path separators, not starting with '.')"
        )


def write_obj_models_model(
    root: str | os.PathLike[str],
    split: str,
    synset: str,
    model_id: str,
    mesh: trimesh.Trimesh,
) -> Path:
    """Write ``root/split/<synset>/model_id/model.obj`` atomically (temp file + ``os.replace``).

    Args:
        root: obj_models root (created if missing).
        split: split folder, e.g. ``"train"``; ``real_*`` is refused (that layout has no synsets).
        synset: synset id, or a category name which is mapped to its synset
            (``"distractor"`` stays ``"distractor"``).
        model_id: model folder name.
        mesh: geometry to write, normally already canonical (vertices (V, 3), faces (F, 3));
            only vertices and faces are written.

    Returns:
        path of the written ``model.obj``.

    Raises:
        ValueError: invalid names, unknown synset/category, or a ``real_*`` split.
        MeshError: the mesh has no faces or non-finite vertices.
    """
    _check_simple_name(split, "split")
    if split.startswith("real_"):
        raise ValueError(
            f"split {split!r}: real_* splits use the REAL layout (<name>.obj + <name>.txt), "
            "write_obj_models_model writes the synset layout"
        )
    synset_dir = get_category(synset).synset
    _check_simple_name(model_id, "model_id")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshError(f"{split}/{synset_dir}/{model_id}: mesh to write has no faces")
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f"{split}/{synset_dir}/{model_id}: mesh has non-finite vertices")
    plain = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces, process=False)
    text = trimesh.exchange.obj.export_obj(
        plain, include_normals=False, include_color=False, include_texture=False, digits=10
    )
    return write_text_atomic(Path(root) / split / synset_dir / model_id / "model.obj", text)
