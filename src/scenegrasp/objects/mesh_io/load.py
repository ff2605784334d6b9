"""One geometry file into a plain trimesh, and the user's axes into the canonical ones."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import trimesh

from scenegrasp.objects.mesh_io.records import (
    _AXES,
    _AXIS_NAME,
    SUPPORTED_SUFFIXES,
    MeshFileNotFoundError,
    MeshInputError,
)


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
