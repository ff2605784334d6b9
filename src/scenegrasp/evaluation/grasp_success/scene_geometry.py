"""The ground-truth scene a grasp is checked against: posed object meshes, SDFs, rays and the table."""

from __future__ import annotations

import logging
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh

from scenegrasp.geometry.camera import backproject
from scenegrasp.geometry.sdf import SDFGrid
from scenegrasp.geometry.transforms import similarity_matrix
from scenegrasp.grasps.collision import CollisionWorld
from scenegrasp.gripper import PandaGripper
from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame, NocsInstance
from scenegrasp.objects.canonical import MeshError, repair_mesh

logger = logging.getLogger(__name__)

TableMode = Literal["auto", "frame", "fit", "none"]
MeshFor = Callable[[NocsInstance], "trimesh.Trimesh | None"]


class ObjectGeometryCache:
    """Canonical collision meshes and distance grids per model (LRU), shared across frames.

    A mesh that is not watertight is repaired (:func:`~scenegrasp.objects.canonical.repair_mesh`);
    one that cannot be is replaced by its convex hull for the collision test (logged; the closing
    rays still use the original surface).
    """

    def __init__(self, resolution: int = 64, maxsize: int = 256) -> None:
        self.resolution = resolution
        self.maxsize = maxsize
        self._items: OrderedDict[Hashable, tuple[SDFGrid, bool]] = OrderedDict()

    def grid(self, key: Hashable, mesh: trimesh.Trimesh) -> tuple[SDFGrid, bool]:
        """(canonical grid, whether it is the convex hull's) of the model ``key``."""
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        solid, approximate = _collision_mesh(mesh, str(key))
        item = (SDFGrid.from_mesh(solid, resolution=self.resolution), approximate)
        self._items[key] = item
        while len(self._items) > self.maxsize:
            self._items.popitem(last=False)
        return item


def _collision_mesh(mesh: trimesh.Trimesh, name: str) -> tuple[trimesh.Trimesh, bool]:
    if mesh.is_watertight and mesh.volume > 0:
        return mesh, False
    try:
        return repair_mesh(mesh, name), False
    except MeshError as exc:
        logger.warning("%s; its convex hull stands in for it in the collision test", exc)
        return repair_mesh(mesh.convex_hull, f"{name} (convex hull)"), True


@dataclass
class SceneObject:
    """One ground-truth object in the camera frame.

    Attributes:
        inst_id: its instance id; category: its category name.
        mesh: the posed surface (camera frame, metres), used by the closing rays.
        sdf: its metric distance grid in the object's own (rigid) frame.
        pose: (4, 4) rigid object frame -> camera (``[R, t]``; the scale is in ``sdf``).
        approximate: the grid is that of the convex hull (mesh could not be made watertight).
        local: the metric mesh in the object's own frame (``mesh`` = ``pose`` applied to it);
            None: recomputed from ``mesh`` by :meth:`local_mesh`.
    """

    inst_id: int
    category: str
    mesh: trimesh.Trimesh
    sdf: SDFGrid
    pose: np.ndarray
    approximate: bool = False
    local: trimesh.Trimesh | None = None

    def local_mesh(self) -> trimesh.Trimesh:
        """The metric mesh in the object's own frame (what the physics check simulates)."""
        if self.local is not None:
            return self.local
        inv = np.linalg.inv(self.pose)
        return trimesh.Trimesh(
            self.mesh.vertices @ inv[:3, :3].T + inv[:3, 3], self.mesh.faces, process=False
        )

    @classmethod
    def from_mesh(
        cls,
        inst_id: int,
        category: str,
        mesh: trimesh.Trimesh,
        pose: np.ndarray | None = None,
        sdf_resolution: int = 64,
    ) -> SceneObject:
        """An object from a metric mesh in its own frame, placed by the rigid (4, 4) ``pose``."""
        pose = np.eye(4) if pose is None else np.asarray(pose, dtype=np.float64)
        solid, approximate = _collision_mesh(mesh, f"object {inst_id}")
        posed = mesh.copy()
        posed.apply_transform(pose)
        grid = SDFGrid.from_mesh(solid, resolution=sdf_resolution)
        return cls(inst_id, category, posed, grid, pose, approximate, mesh)


class _RayScene:
    """One embree scene over all objects' triangles; first hits (float32 inside embree)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        from embreex.mesh_construction import TriangleMesh
        from embreex.rtcore_scene import EmbreeScene

        self._scene = EmbreeScene(robust=True)  # no rays slip through shared edges
        TriangleMesh(
            self._scene,
            np.ascontiguousarray(vertices, dtype=np.float32),
            np.ascontiguousarray(faces, dtype=np.int32),
        )

    def first_hits(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, ...]:
        """(N, 3) rays -> (N,) triangle index (-1 = miss) and (N,) distance along the ray."""
        out = self._scene.run(
            np.ascontiguousarray(origins, dtype=np.float32),
            np.ascontiguousarray(directions, dtype=np.float32),
            output=1,
        )
        tri = np.asarray(out["primID"], dtype=np.int64)
        return tri, np.where(tri >= 0, np.asarray(out["tfar"], dtype=np.float64), np.inf)


def _soup(objects: Sequence[SceneObject]) -> tuple[np.ndarray, np.ndarray]:
    """All objects' triangles as one soup: (V, 3) vertices and (F, 3) faces, objects in order."""
    offsets = np.cumsum([0] + [len(o.mesh.vertices) for o in objects[:-1]])
    vertices = np.concatenate([o.mesh.vertices for o in objects])
    faces = np.concatenate([o.mesh.faces + k for o, k in zip(objects, offsets)])
    return vertices, faces


class SceneGeometry:
    """The ground truth a grasp is checked against: objects (camera frame) and an optional table.

    Args:
        objects: the scene's objects.
        table: ``[nx, ny, nz, d]``: the table top ``n . x = d``, solid where ``n . x < d``;
            ``None`` for no table.
        gripper: the hand.
    """

    def __init__(
        self,
        objects: Sequence[SceneObject],
        table: np.ndarray | Sequence[float] | None = None,
        gripper: PandaGripper | None = None,
    ) -> None:
        self.objects = list(objects)
        self.gripper = gripper if gripper is not None else PandaGripper()
        self.table = None if table is None else np.asarray(table, dtype=np.float64).reshape(4)
        self.world = CollisionWorld()
        for obj in self.objects:
            self.world.add_grid(obj.sdf, obj.pose)
        if self.table is not None:
            self.world.add_plane(self.table[:3].tolist(), float(self.table[3]))
        self.inst_ids = np.array([o.inst_id for o in self.objects], dtype=np.int64)
        faces = [len(o.mesh.faces) for o in self.objects]
        self.face_owner = np.repeat(np.arange(len(self.objects)), faces)  # triangle -> object
        self._rays: _RayScene | None = None
        self._face_normals = np.zeros((0, 3))
        if self.objects:
            self._rays = _RayScene(*_soup(self.objects))
            self._face_normals = np.concatenate([o.mesh.face_normals for o in self.objects])

    @property
    def n_faces(self) -> int:
        return len(self.face_owner)

    def category_of(self, inst_id: int) -> str | None:
        for obj in self.objects:
            if obj.inst_id == inst_id:
                return obj.category
        return None

    def first_hits(
        self, origins: np.ndarray, directions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) unit rays -> (N,) object index (-1 = miss), (N,) distance, (N, 3) face normal."""
        n = len(origins)
        if self._rays is None or n == 0:
            return np.full(n, -1), np.full(n, np.inf), np.zeros((n, 3))
        tri, dist = self._rays.first_hits(origins, directions)
        hit = tri >= 0
        owner = np.where(hit, self.face_owner[np.where(hit, tri, 0)], -1)
        normals = np.where(hit[:, None], self._face_normals[np.where(hit, tri, 0)], 0.0)
        return owner, dist, normals

    def object_distances(self, points: np.ndarray) -> np.ndarray:
        """(M, 3) points -> (M, n_objects) signed distance to each object."""
        out = np.empty((len(points), len(self.objects)))
        for k, obj in enumerate(self.objects):
            local = (points - obj.pose[:3, 3]) @ obj.pose[:3, :3]
            out[:, k] = obj.sdf(local)
        return out

    @classmethod
    def from_frame(
        cls,
        frame: NocsFrame,
        mesh_for: MeshFor,
        *,
        table: TableMode = "auto",
        cache: ObjectGeometryCache | None = None,
        sdf_resolution: int = 64,
        gripper: PandaGripper | None = None,
    ) -> SceneGeometry:
        """The ground truth of a frame: every posed instance's canonical mesh at its GT pose.

        Args:
            frame: the frame (instances with poses; distractors count as obstacles).
            mesh_for: instance -> its canonical mesh (unit diagonal), or None when unknown
                (the instance is then left out, with a warning).
            table: ``"frame"``: ``frame.extra["table_plane"]`` or none; ``"fit"``: a RANSAC fit
                to the background depth (:func:`fit_table_plane`); ``"auto"``: the frame's plane
                when present, else the fit, else none (warned); ``"none"``.
            cache: distance grids per model, shared between frames (keyed by synset and model
                id); a fresh one at ``sdf_resolution`` if None.
        """
        cache = cache if cache is not None else ObjectGeometryCache(sdf_resolution)
        objects = []
        for inst in frame.instances:
            if not inst.has_pose:
                logger.warning("frame %s: instance %d has no pose; left out of the grasp check",
                               frame.frame_id, inst.inst_id)  # fmt: skip
                continue
            mesh = mesh_for(inst)
            if mesh is None:
                logger.warning("frame %s: no mesh for instance %d (%s); left out",
                               frame.frame_id, inst.inst_id, inst.model_id)  # fmt: skip
                continue
            objects.append(posed_object(inst, mesh, cache))
        return cls(objects, _frame_table(frame, table), gripper)


def posed_object(
    inst: NocsInstance, canonical: trimesh.Trimesh, cache: ObjectGeometryCache
) -> SceneObject:
    """A posed instance: its mesh in the camera frame and its scaled grid with the rigid pose."""
    assert inst.rotation is not None and inst.translation is not None and inst.scale is not None
    grid, approximate = cache.grid((inst.synset, inst.model_id), canonical)
    pose = similarity_matrix(inst.rotation, inst.translation)
    local = trimesh.Trimesh(inst.scale * np.asarray(canonical.vertices, dtype=np.float64),
                            np.asarray(canonical.faces), process=False)  # fmt: skip
    posed = trimesh.Trimesh(local.vertices @ pose[:3, :3].T + pose[:3, 3], local.faces,
                            process=False)  # fmt: skip
    return SceneObject(inst.inst_id, inst.category, posed, grid.scaled(inst.scale), pose,
                       approximate, local)  # fmt: skip


def _frame_table(frame: NocsFrame, mode: TableMode) -> np.ndarray | None:
    if mode not in ("auto", "frame", "fit", "none"):
        raise ValueError(f"table must be 'auto', 'frame', 'fit' or 'none', got {mode!r}")
    plane = frame.extra.get("table_plane")
    if mode == "none":
        return None
    if mode in ("auto", "frame") and plane is not None:
        return np.asarray(plane, dtype=np.float64).reshape(4)
    if mode == "frame":
        return None
    fitted = fit_table_plane(frame)
    if fitted is None and mode == "fit":
        raise ValueError(f"frame {frame.frame_id}: no table plane could be fitted to the depth")
    if fitted is None:
        logger.warning("frame %s: no table plane found; grasps are checked without a table",
                       frame.frame_id)  # fmt: skip
    return fitted


def fit_table_plane(
    frame: NocsFrame,
    *,
    inlier_distance: float = 0.01,
    iterations: int = 300,
    max_points: int = 20000,
    min_inliers: int = 500,
    max_tilt_deg: float = 35.0,
    seed: int = 0,
) -> np.ndarray | None:
    """RANSAC plane through the background depth pixels, oriented as a table under the objects.

    Hypotheses are planes through 3 random background points. A plane is admissible when the
    camera and every posed object's centre lie on its free side (``n . x > d``), and, when some
    instances have poses, its normal is within ``max_tilt_deg`` of the objects' mean canonical up
    axis (``R[:, 1]``; NOCS objects mostly stand upright). The admissible plane with the most
    inliers (within ``inlier_distance``) is refined by least squares on its inliers.

    Returns:
        (4,) ``[n, d]`` (unit ``n`` pointing up out of the table) or None (fewer than
        ``min_inliers`` inliers, or no admissible plane).
    """
    points = _background_points(frame)
    if len(points) < max(min_inliers, 3):
        return None
    rng = np.random.default_rng(seed)
    if len(points) > max_points:
        points = points[rng.choice(len(points), max_points, replace=False)]
    centres = np.array([i.translation for i in frame.instances if i.has_pose]).reshape(-1, 3)
    ups = np.array([i.rotation[:, 1] for i in frame.instances if i.rotation is not None])
    up = ups.mean(axis=0) if len(ups) else None
    cos_tilt = np.cos(np.radians(max_tilt_deg))

    tri = points[rng.integers(0, len(points), size=(iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-9
    normals, tri = normals[ok] / norm[ok, None], tri[ok]
    offsets = np.einsum("ij,ij->i", normals, tri[:, 0])
    flip = offsets > 0  # the camera (origin) on the free side: n . 0 > d
    normals[flip], offsets[flip] = -normals[flip], -offsets[flip]
    admissible = np.all(centres @ normals.T > offsets, axis=0)
    if up is not None:
        admissible &= normals @ (up / max(np.linalg.norm(up), 1e-12)) >= cos_tilt
    if not admissible.any():
        return None
    normals, offsets = normals[admissible], offsets[admissible]
    counts = (np.abs(points @ normals.T - offsets) <= inlier_distance).sum(axis=0)
    best = int(np.argmax(counts))
    if counts[best] < min_inliers:
        return None
    inliers = points[np.abs(points @ normals[best] - offsets[best]) <= inlier_distance]
    centroid = inliers.mean(axis=0)
    n = np.linalg.svd(inliers - centroid, full_matrices=False)[2][-1]
    n = n if n @ normals[best] > 0 else -n
    return np.append(n, float(n @ centroid))


def _background_points(frame: NocsFrame) -> np.ndarray:
    """(M, 3) camera-frame points of the background pixels with a depth reading."""
    K = frame.intrinsics
    valid = (frame.mask == BACKGROUND_ID) & (frame.depth > 0) & np.isfinite(frame.depth)
    v, u = np.nonzero(valid)
    return backproject(u, v, frame.depth[v, u], K)
