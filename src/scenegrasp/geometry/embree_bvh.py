"""The project's one embree ray-casting core (through embreex): a BVH over triangle meshes with
first hits and occlusion queries, in float32, robust traversal."""

from __future__ import annotations

import collections
import hashlib
from collections.abc import Sequence

import numpy as np
import trimesh

__all__ = ["EmbreeBVH", "require_embree"]

# embreex copies a mesh into embree element by element through Python indexing: a row of a
# 2-D face array costs a view and three numpy scalars, while a tuple in a 1-D object array costs
# about a fifth of that. The tuples of each (canonical, unchanging) object mesh are made once.
_FACE_ROWS_CACHE: collections.OrderedDict[bytes, np.ndarray] = collections.OrderedDict()
_FACE_ROWS_CACHE_SIZE = 64  # meshes (~0.7 MB per 10k faces)


def _face_rows(faces: np.ndarray) -> np.ndarray:
    """(F, 3) int vertex indices -> (F,) object array of ``(v0, v1, v2)`` int tuples (cached by
    content; read-only)."""
    faces = np.ascontiguousarray(faces)
    key = hashlib.blake2b(faces.tobytes(), digest_size=16, person=faces.dtype.str.encode())
    key.update(np.asarray(faces.shape, dtype=np.int64).tobytes())
    digest = key.digest()
    rows = _FACE_ROWS_CACHE.get(digest)
    if rows is not None:
        _FACE_ROWS_CACHE.move_to_end(digest)
        return rows
    ints = list(range(int(faces.max(initial=0)) + 1))  # one int object per index value
    columns = [map(ints.__getitem__, column) for column in faces.T.tolist()]
    rows = np.fromiter(zip(*columns), dtype=object, count=len(faces))
    rows.flags.writeable = False
    _FACE_ROWS_CACHE[digest] = rows
    if len(_FACE_ROWS_CACHE) > _FACE_ROWS_CACHE_SIZE:
        _FACE_ROWS_CACHE.popitem(last=False)
    return rows


class EmbreeBVH:
    """One embree scene over triangle meshes: first hits and occlusion queries (float32).

    Mesh ``k`` of the list is embree geometry ``k`` (``geomID``); ``primID`` is a face index
    within it.
    """

    def __init__(self, meshes: Sequence[tuple[np.ndarray, np.ndarray]]) -> None:
        from embreex.mesh_construction import TriangleMesh
        from embreex.rtcore_scene import EmbreeScene

        # Robust (watertight) traversal: no rays slip through the edges shared by two triangles.
        self._scene = EmbreeScene(robust=True)
        for vertices, faces in meshes:
            vertices = np.ascontiguousarray(vertices, dtype=np.float32)
            try:
                TriangleMesh(self._scene, vertices, _face_rows(faces))
            except (TypeError, ValueError):  # an embreex that types its index buffer
                TriangleMesh(self._scene, vertices, np.ascontiguousarray(faces, dtype=np.int32))

    def first_hits(
        self, origins: np.ndarray, directions: np.ndarray, tfar: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """(N, 3) float32 rays -> dict of (N,) ``geomID``, ``primID`` int32 (-1 = miss),
        ``tfar`` float32 (ray parameter of the hit), ``u, v`` float32 barycentrics and (N, 3)
        ``Ng`` float32 geometric (unnormalised, 0 at misses) normals.

        ``tfar`` (N,) float32, optional: only hits up to it count (a miss keeps it); the returned
        ``tfar`` is that array, overwritten.
        """
        return self._scene.run(origins, directions, dists=tfar, output=1)

    def occluded(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """(N, 3) float32 origins, one (3,) direction -> (N,) bool, something lies along the
        (infinite) ray."""
        if not len(origins):
            return np.zeros(0, dtype=bool)
        # embreex reuses a single-row direction array for every ray (no (N, 3) copy).
        one = np.asarray(direction, dtype=np.float32).reshape(1, 3)
        return self._scene.run(origins, one, query="OCCLUDED") != -1


def require_embree(what: str = "scene rendering") -> None:
    if not trimesh.ray.has_embree:
        raise RuntimeError(
            f"{what} needs embree: install the 'embreex' package (trimesh.ray.has_embree is False)"
        )
