"""A user mesh of a known category into a canonical, watertight mesh, with a report of its repair."""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import numpy as np
import trimesh

from scenegrasp.objects.canonical import MeshError, canonicalize, repair_mesh
from scenegrasp.objects.categories import (
    Category,
    get_category,
)
from scenegrasp.objects.mesh_io.load import axis_rotation, load_mesh
from scenegrasp.objects.mesh_io.records import (
    _REPAIR_HINT,
    CanonicalMesh,
    MeshInputError,
    RepairMode,
    is_repair_mode,
)
from scenegrasp.objects.remesh import RemeshConfig, RepairReport, remesh, repair_report

logger = logging.getLogger(__name__)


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
