"""Read meshes from disk and bring them into the NOCS canonical frame.

Three entry points:

* :func:`load_mesh` reads one geometry file (.obj, .ply, .stl, .glb, .gltf, .off) into a plain
  :class:`trimesh.Trimesh` (scenes are flattened with their transforms; textures, materials and
  UVs are dropped, so vertices split only for texture seams are merged again).
* :func:`import_mesh` turns any user mesh of a known category into a :class:`CanonicalMesh`:
  axis remapping (user up axis -> +y, optional front axis -> +z), repair, canonicalisation
  (centred, unit bounding-box diagonal, REFERENCE section 2).
* :class:`NocsObjModels` reads the NOCS ``obj_models`` layout (REFERENCE section 2)::

      root/train/<synset>/<model_id>/model.obj      ShapeNet part (CAMERA), already unit diagonal
      root/val/<synset>/<model_id>/model.obj
      root/real_train/<name>.obj + <name>.txt       REAL part; txt = bbox dimensions in metres
      root/real_test/<name>.obj  + <name>.txt

  Our own generated object set is written in the same synset layout with
  :func:`write_obj_models_model`; distractors use the literal synset folder ``distractor``.
"""

from __future__ import annotations

import logging
import os
import re
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh

from scenegrasp.config import ScenegraspError
from scenegrasp.objects.canonical import MeshError, canonicalize, repair_mesh
from scenegrasp.objects.categories import (
    DISTRACTOR,
    SYNSET_TO_CATEGORY,
    Category,
    get_category,
)
from scenegrasp.objects.remesh import RemeshConfig, RepairReport, remesh, repair_report
from scenegrasp.utils.io import write_text_atomic

logger = logging.getLogger(__name__)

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


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------


class MeshInputError(ScenegraspError, MeshError):
    """A mesh file, or an argument of :func:`import_mesh`, that cannot be used: the one-line
    message names the file (and the argument). A :class:`MeshError` (so a ``ValueError``) too."""


class MeshFileNotFoundError(ScenegraspError, FileNotFoundError):
    """A mesh file that does not exist (the message names it); a ``FileNotFoundError`` too."""


# --------------------------------------------------------------------------------------------
# Data records
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Loading single files
# --------------------------------------------------------------------------------------------


def _check_supported(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise MeshInputError(
            f"{path}: unsupported mesh format {path.suffix or '(no suffix)'!r}; "
            f"supported formats are: {', '.join(SUPPORTED_SUFFIXES)}"
        )
    return suffix


def _triangle_meshes(loaded: object) -> list[trimesh.Trimesh]:
    """The triangle meshes in a trimesh load result, scene transforms applied."""
    if isinstance(loaded, trimesh.Scene):
        parts: Iterable[object] = loaded.dump()
    else:
        parts = [loaded]
    return [p for p in parts if isinstance(p, trimesh.Trimesh) and len(p.faces) > 0]


def load_mesh(path: str | os.PathLike[str]) -> trimesh.Trimesh:
    """Read a mesh file into one plain triangle mesh.

    Supports :data:`SUPPORTED_SUFFIXES`. A file holding a scene (glb/gltf/multi-object obj) is
    flattened into one mesh with every node's transform applied. Only geometry is kept: textures,
    materials, UVs and normals are dropped and coincident vertices are merged.

    Returns:
        mesh with vertices (V, 3) float64 and faces (F, 3) int64, F >= 1.

    Raises:
        MeshFileNotFoundError: ``path`` does not exist (a ``FileNotFoundError``).
        MeshInputError: the suffix is not supported (the message lists the supported ones), or
            the file is empty, unreadable, corrupt, holds no triangles or non-finite vertices
            (a ``MeshError``, so a ``ValueError``). Every message names the file.
    """
    path = Path(path)
    if not path.exists():
        raise MeshFileNotFoundError(f"mesh file not found: {path} (check the path)")
    if not path.is_file():
        raise MeshInputError(f"{path}: not a regular file")
    suffix = _check_supported(path)
    if path.stat().st_size == 0:
        raise MeshInputError(f"{path}: file is empty (0 bytes): export the mesh again")
    try:
        loaded = trimesh.load(str(path), file_type=suffix[1:], process=False)
    except Exception as exc:  # trimesh raises many different types for bad files
        reason = " ".join(f"{type(exc).__name__}: {exc}".split())  # one line
        raise MeshInputError(
            f"{path}: could not read mesh ({reason}): the file is corrupt or not a {suffix} file; "
            "export the mesh again"
        ) from exc
    parts = _triangle_meshes(loaded)
    if not parts:
        raise MeshInputError(
            f"{path}: file holds no triangle faces (empty, corrupt or a point cloud): export the "
            "mesh with its faces"
        )
    vertices = np.concatenate([np.asarray(p.vertices, dtype=np.float64) for p in parts])
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    faces = np.concatenate(
        [np.asarray(p.faces, dtype=np.int64) + o for p, o in zip(parts, offsets)]
    )
    if not np.all(np.isfinite(vertices)):
        raise MeshInputError(
            f"{path}: mesh has non-finite (NaN or inf) vertex coordinates: fix or re-export it"
        )
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise MeshInputError(
            f"{path}: faces refer to vertices the file does not have: the file is corrupt; "
            "export the mesh again"
        )
    # process=True merges the vertices that texture seams had split.
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=True)


# --------------------------------------------------------------------------------------------
# Axis remapping
# --------------------------------------------------------------------------------------------


def _parse_axis(axis: str, what: str) -> np.ndarray:
    match = _AXIS_NAME.match(axis.strip().lower()) if isinstance(axis, str) else None
    if match is not None:
        sign = -1.0 if match.group(1) == "-" else 1.0
        return sign * _AXES[match.group(2)]
    raise ValueError(
        f"invalid {what} {axis!r}; use one of x, y, z, -x, -y, -z (optionally with a '+')"
    )


def axis_rotation(up_axis: str = "y", front_axis: str | None = None) -> np.ndarray:
    """Rotation taking the file's ``up_axis`` to +y and (if given) ``front_axis`` to +z.

    Without ``front_axis`` the smallest rotation taking up to +y is used (identity for ``"y"``,
    180 degrees about x for ``"-y"``, else 90 degrees about ``up x y``).

    Returns:
        (3, 3) proper rotation matrix with entries in {-1, 0, 1}; apply as ``R @ p``.

    Raises:
        ValueError: an axis name is invalid, or the front axis is parallel to the up axis.
    """
    up = _parse_axis(up_axis, "up_axis")
    if front_axis is not None:
        front = _parse_axis(front_axis, "front_axis")
        if abs(float(up @ front)) > 0.5:
            raise ValueError(
                f"front_axis {front_axis!r} is parallel to up_axis {up_axis!r}; "
                "they must be perpendicular"
            )
        # R maps up -> e_y, front -> e_z, so up x front -> e_y x e_z = e_x; rows are the preimages.
        return np.stack([np.cross(up, front), up, front])
    y = _AXES["y"]
    cos = float(up @ y)
    if cos > 0.5:
        return np.eye(3)
    if cos < -0.5:
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(up, y)  # unit, since up is perpendicular to y
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + kx + kx @ kx * (1.0 - cos)  # Rodrigues with sin = 1, cos = 0


# --------------------------------------------------------------------------------------------
# Repair + canonicalisation
# --------------------------------------------------------------------------------------------


def _repair(
    mesh: trimesh.Trimesh, repair: RepairMode, name: str
) -> tuple[trimesh.Trimesh, RepairReport | None]:
    """Apply the requested repair policy (see :func:`import_mesh`); the result and its report."""
    if repair is False:
        if len(mesh.faces) == 0:
            raise MeshError(f"{name}: mesh has no faces")
        return mesh, None
    if not is_repair_mode(repair):
        raise ValueError(f"{_REPAIR_HINT}, got {repair!r}")
    start = time.perf_counter()
    try:
        out, method = repair_mesh(mesh, name), "clean"
    except MeshError as exc:
        if repair == "hull":
            logger.warning(
                "%s: %s; replacing it by its convex hull (repair='hull'): concavities such as a "
                "bowl's or mug's inside are lost",
                name,
                exc,
            )
            try:
                out = repair_mesh(trimesh.convex.convex_hull(mesh), f"{name} (convex hull)")
            except Exception as hull_exc:
                raise MeshError(
                    f"{name}: not watertight and its convex hull failed "
                    f"({type(hull_exc).__name__}: {hull_exc})"
                ) from hull_exc
            method = "hull"
        else:
            method = "winding" if repair is True else str(repair)
            try:
                out = remesh(mesh, RemeshConfig(method=method))
            except MeshError as remesh_exc:
                raise MeshError(
                    f"{name}: mesh is not watertight and remeshing ({method}) failed: "
                    f"{remesh_exc}; try another repair ('winding', 'manifold', 'meshfix') or "
                    "repair='hull'"
                ) from remesh_exc
    report = repair_report(mesh, out, method, time.perf_counter() - start)
    logger.info("%s: %s", name, report.summary())
    return out, report


def _bbox_diagonal(mesh: trimesh.Trimesh) -> float:
    lo, hi = mesh.bounds
    return float(np.linalg.norm(hi - lo))


def import_mesh(
    path: str | os.PathLike[str],
    category: str,
    up_axis: str = "y",
    front_axis: str | None = None,
    repair: RepairMode = True,
    *,
    instance_id: str | None = None,
) -> CanonicalMesh:
    """Load a user mesh of a known category and bring it into the canonical frame.

    Steps: :func:`load_mesh`; rotate with :func:`axis_rotation` so ``up_axis`` becomes +y (and
    ``front_axis``, if given, +z); repair; :func:`canonicalize` (centre, unit bbox diagonal).

    Args:
        path: mesh file, any of :data:`SUPPORTED_SUFFIXES`.
        category: category name or synset (validated with ``get_category``).
        up_axis: the file's up axis: ``"x"``, ``"y"``, ``"z"``, ``"-x"``, ``"-y"``, ``"-z"``.
        front_axis: optional file axis that becomes +z (must be perpendicular to ``up_axis``).
        repair: ``True``: :func:`repair_mesh` (merge, de-duplicate, fill small holes, fix
            winding); a mesh still open is remeshed watertight keeping its shape
            (:mod:`scenegrasp.objects.remesh`, ``winding``). ``"winding"``, ``"manifold"``,
            ``"meshfix"``: the same with that remesher. ``"hull"``: an unrepairable mesh is
            replaced by its convex hull (opt-in only: it erases cavities and handles; a warning
            is logged). ``False``: no repair (the mesh may be open). The result's ``repair``
            reports what was done.
        instance_id: id to record; defaults to the file stem.

    Raises:
        MeshFileNotFoundError: the file does not exist (a ``FileNotFoundError``).
        MeshInputError: (a ``MeshError``, so a ``ValueError``) see :func:`load_mesh`; also an
            unknown category, invalid axes or ``repair`` (checked before the file is read), a
            mesh that no repair closes, or a degenerate one.
            Every message is one line naming the file (and the argument).
    """
    path = Path(path)
    if not isinstance(category, str):
        raise MeshInputError(
            f"{path}: category must be a category name or synset, got {category!r}"
        )
    try:
        cat = get_category(category)
        rotation = axis_rotation(up_axis, front_axis)
    except ValueError as exc:
        raise MeshInputError(f"{path}: {exc}") from None
    if not is_repair_mode(repair):
        raise MeshInputError(f"{path}: {_REPAIR_HINT}, got {repair!r}")
    mesh = load_mesh(path)
    try:
        return _canonical_from_mesh(
            mesh,
            cat,
            name=str(path),
            instance_id=instance_id if instance_id is not None else path.stem,
            repair=repair,
            rotation=rotation,
        )
    except MeshInputError:
        raise
    except MeshError as exc:
        message = " ".join(str(exc).split())
        if str(path) not in message:
            message = f"{path}: {message}"
        raise MeshInputError(message) from exc


def _canonical_from_mesh(
    mesh: trimesh.Trimesh,
    cat: Category,
    name: str,
    instance_id: str,
    repair: RepairMode,
    rotation: np.ndarray | None = None,
) -> CanonicalMesh:
    if rotation is not None and not np.allclose(rotation, np.eye(3)):
        transform = np.eye(4)
        transform[:3, :3] = rotation
        mesh = mesh.copy()
        mesh.apply_transform(transform)  # also flips winding for improper maps (none here)
    mesh, report = _repair(mesh, repair, name)
    scale = _bbox_diagonal(mesh)
    try:
        canonical = canonicalize(mesh)
    except MeshError as exc:
        raise MeshError(f"{name}: {exc}") from exc
    return CanonicalMesh(
        mesh=canonical,
        category=cat.name,
        instance_id=instance_id,
        source=name,
        original_scale=scale,
        repair=report,
    )


# --------------------------------------------------------------------------------------------
# NOCS obj_models layout
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------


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
