"""Analytic grasp success against the ground-truth scene, and success rate vs coverage.

This is the grasp table of the paper (REFERENCE section 6; paper Table III). Everything is in the
camera frame, in metres; grasp poses follow :func:`scenegrasp.gripper.grasp_pose` (``x`` = closing
direction ``b``, ``z`` = approach ``a``, origin at the gripper base, pad centres at
``(+-w/2, 0, d0)``).

**Scene** (:class:`SceneGeometry`): the ground-truth objects (their canonical meshes at the GT
poses, ``p_cam = t + R (s p_can)``) and the table, the half-space ``n . x < d`` of
``frame.extra["table_plane"]`` (our frames) or of a RANSAC fit to the background depth (REAL), or
none.

**Success of one grasp** (:func:`check_grasps`), with ``w_o = min(w + open_margin, w_max)``:

1. *collision free*: the hand's boxes (:meth:`~scenegrasp.gripper.PandaGripper.collision_boxes`)
   opened to ``w_o`` overlap neither the table nor any object. Objects are signed distance grids
   (:class:`~scenegrasp.geometry.sdf.SDFGrid`, ``sdf_resolution`` cells along the longest side,
   cached per model) tested by :func:`~scenegrasp.grasps.collision.boxes_collide`. The test is
   exact up to the grid's interpolation error (half a cell near edges and thin walls; exact on
   flat faces) and conservative by the leaf radius ``collision_tolerance``: a box closer than that
   to a surface counts as touching it. No clearance is added by default (``clearance=0``) and no
   approach path (``approach_backoff=0``): the protocol checks the open hand at the grasp pose.
2. *contact*: the two pads close along the closing line (``y = 0, z = d0``). The pad at ``-x``
   starts at ``x = -w_o/2`` and moves along ``+b``, the other from ``+w_o/2`` along ``-b``; each
   travels at most ``w_o/2`` (to the centre, where the fingers meet). The first surface each pad
   meets is found by one embree ray per pad over all objects' triangles. Contact: both pads meet
   a surface within their travel, and it is the same object.
3. *in cone*: the contact line joins the two contacts and, on one line, points along ``+b``
   from the ``-x`` contact. It lies in the friction cone of a contact when the inward surface
   normal there (the hit triangle's, negated) makes an angle ``<= atan(mu)`` with the line
   pointing into the object: ``-n_L . b >= cos(atan(mu))`` and ``n_R . b >= cos(atan(mu))``.

``success = collision_free & contact & in_cone``. The grasp's object is the one both pads touch
(``inst_id``, -1 if none); for per-category numbers a grasp without contact is *assigned* to the
object one pad touches, else to the object nearest to the pads' midpoint (signed distance).

**Coverage** (:func:`coverage`): a ground-truth grasp is covered by a set of predictions when the
gripper base (pose translation) of one of them lies within ``radius`` (2 cm, inclusive) of its
gripper base; translation only, KD-trees. Per GT grasp we keep the highest score among the
predictions within reach (its *cover score*): it is covered at threshold ``tau`` exactly when its
cover score is ``>= tau``, so one pass gives the coverage at every threshold.

**Curve** (:func:`success_coverage_curve`): the thresholds are the distinct predicted scores,
highest first; at each, the kept predictions are those scoring ``>= tau``; success rate = kept
successful / kept, coverage = covered GT grasps / GT grasps.

**Pooling** (:class:`GraspSuccessCoverage`): over all frames of a split every predicted and every
ground-truth grasp counts once (micro average, one global threshold sweep). The paper does not
say; pooling makes frames with more grasps weigh more, as a per-grasp success rate does, and
keeps the curve defined where a per-frame average would have frames without kept predictions.
Per category: predictions by the category of the object they are assigned to, GT grasps by the
category of their object; a GT grasp may be covered by a prediction assigned elsewhere (coverage
is a matter of base positions only).

**Summaries**: :func:`success_at_coverage` interpolates the success rate linearly between the last
curve point with coverage below the level and the first point at or above it (the first point
itself when it is already above the level); a level the curve never reaches gives NaN.
:func:`curve_area` integrates success over coverage, by the trapezoid rule on the raw curve (not
its monotone envelope: the envelope credits operating points that no single threshold reaches),
from coverage 0 (the first point's success held constant down to 0) to the largest coverage
reached. Its maximum is 1 (every prediction succeeds and every GT grasp is covered);
``mean_success = area / max_coverage`` is the average success over the coverage range reached.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from scenegrasp.geometry.camera import backproject
from scenegrasp.geometry.sdf import SDFGrid
from scenegrasp.geometry.transforms import similarity_matrix
from scenegrasp.grasps.collision import CollisionWorld, boxes_collide
from scenegrasp.gripper import PandaGripper
from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame, NocsInstance
from scenegrasp.objects.canonical import MeshError, repair_mesh
from scenegrasp.scenes.grasps import SceneGrasps

__all__ = [
    "COVERAGE_LEVELS",
    "GraspCheck",
    "GraspEvalResult",
    "GraspSet",
    "GraspSuccessCoverage",
    "ObjectGeometryCache",
    "SceneGeometry",
    "SceneObject",
    "ScoredGrasps",
    "SuccessCoverageCurve",
    "bench_grasp_check",
    "bench_scene",
    "check_grasps",
    "coverage",
    "curve_area",
    "evaluate_pooled",
    "fit_table_plane",
    "posed_object",
    "random_surface_grasps",
    "success_at_coverage",
    "success_coverage_curve",
]

logger = logging.getLogger(__name__)

COVERAGE_LEVELS: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5)
_COLLISION_CHUNK = 4096  # grasps per box-test pass
TableMode = Literal["auto", "frame", "fit", "none"]
MeshFor = Callable[[NocsInstance], "trimesh.Trimesh | None"]


# --------------------------------------------------------------------------------------------
# scene geometry
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# the analytic check
# --------------------------------------------------------------------------------------------


@dataclass
class GraspCheck:
    """Per-grasp outcome of :func:`check_grasps`; every array has length G.

    Attributes:
        collision_free, contact, in_cone, success: the three tests and their conjunction.
        inst_id: the object both pads touch (-1: none).
        assigned_inst: ``inst_id``, else the object one pad touches, else the object nearest to
            the pads' midpoint (-1 only in a scene without objects).
        contacts: (G, 2, 3) the two pads' first hits (NaN where a pad meets nothing in reach).
        seconds: wall time of the check.
    """

    collision_free: np.ndarray
    contact: np.ndarray
    in_cone: np.ndarray
    success: np.ndarray
    inst_id: np.ndarray
    assigned_inst: np.ndarray
    contacts: np.ndarray
    seconds: float = 0.0

    def __len__(self) -> int:
        return len(self.success)

    @property
    def success_rate(self) -> float:
        return float(self.success.mean()) if len(self) else float("nan")


def check_grasps(
    geometry: SceneGeometry,
    poses: np.ndarray,
    widths: np.ndarray | float,
    *,
    open_margin: float = 0.02,
    friction: float = 0.5,
    clearance: float = 0.0,
    approach_backoff: float = 0.0,
    collision_tolerance: float = 1e-3,
) -> GraspCheck:
    """Check grasps against the ground truth (module docstring: collision, contact, cone).

    Args:
        geometry: the scene.
        poses: (G, 4, 4) grasp poses in the camera frame.
        widths: (G,) or scalar predicted widths (m); the hand opens to
            ``min(width + open_margin, w_max)``.
        friction: mu of the cone test.
        clearance: extra distance the open hand must keep from obstacles (0 = touching is free).
        approach_backoff: also check the straight approach path this far back along ``-a``.
        collision_tolerance: leaf radius of the box test (its conservativeness).

    Returns:
        a :class:`GraspCheck`.
    """
    t0 = time.perf_counter()
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses must be (G, 4, 4), got {poses.shape}")
    n = len(poses)
    widths = np.broadcast_to(np.asarray(widths, dtype=np.float64), (n,))
    if not np.all(np.isfinite(widths)) or np.any(widths < 0):
        raise ValueError("widths must be finite and >= 0")
    if friction < 0 or open_margin < 0:
        raise ValueError("friction and open_margin must be >= 0")
    grip = geometry.gripper
    open_w = np.minimum(widths + open_margin, grip.max_width)

    boxes = grip.collision_boxes(open_w, backoff=approach_backoff)
    collides = np.zeros(n, dtype=bool)
    # in chunks: one breadth-first pass over 20k grasps' leaves runs 3x slower per grasp (memory)
    for s in range(0, n, _COLLISION_CHUNK):
        part = slice(s, s + _COLLISION_CHUNK)
        collides[part] = boxes_collide(geometry.world, poses[part], boxes[part],
                                       margin=clearance, min_radius=collision_tolerance)  # fmt: skip

    b, a = poses[:, :3, 0], poses[:, :3, 2]
    middle = poses[:, :3, 3] + grip.d0 * a  # midpoint of the pads
    half = (open_w / 2.0)[:, None]
    # rows 0..G-1: the pad at -x closing along +b; rows G..2G-1: the pad at +x along -b
    origins = np.concatenate([middle - half * b, middle + half * b])
    directions = np.concatenate([b, -b])
    owner, dist, normal = geometry.first_hits(origins, directions)
    owner = np.where(dist <= np.concatenate([half[:, 0], half[:, 0]]) + 1e-9, owner, -1)
    (own_l, own_r), (n_l, n_r) = owner.reshape(2, n), normal.reshape(2, n, 3)
    contact = (own_l >= 0) & (own_l == own_r)
    cos_cone = np.cos(np.arctan(friction))
    in_cone = (
        contact
        & (-np.einsum("ij,ij->i", n_l, b) >= cos_cone)
        & (np.einsum("ij,ij->i", n_r, b) >= cos_cone)
    )
    ids = geometry.inst_ids
    inst = np.where(contact, ids[np.maximum(own_l, 0)] if len(ids) else -1, -1)

    travel = np.where(owner >= 0, dist, np.nan)[:, None]
    contacts = (origins + travel * directions).reshape(2, n, 3)
    return GraspCheck(
        collision_free=~collides,
        contact=contact,
        in_cone=in_cone,
        success=~collides & contact & in_cone,
        inst_id=inst.astype(np.int64),
        assigned_inst=_assign(geometry, inst, own_l, own_r, middle),
        contacts=np.swapaxes(contacts, 0, 1),
        seconds=time.perf_counter() - t0,
    )


def _assign(
    geometry: SceneGeometry,
    inst: np.ndarray,
    own_l: np.ndarray,
    own_r: np.ndarray,
    middle: np.ndarray,
) -> np.ndarray:
    """(G,) the contacted object, else one pad's, else the nearest object's inst id."""
    ids = geometry.inst_ids
    if not len(ids):
        return np.full(len(inst), -1, dtype=np.int64)
    one = np.where(own_l >= 0, own_l, own_r)
    out = np.where(inst >= 0, inst, np.where(one >= 0, ids[np.maximum(one, 0)], -1))
    rest = np.nonzero(out < 0)[0]
    if len(rest):
        out[rest] = ids[np.argmin(geometry.object_distances(middle[rest]), axis=1)]
    return out.astype(np.int64)


# --------------------------------------------------------------------------------------------
# coverage and the success-coverage curve
# --------------------------------------------------------------------------------------------


def coverage(
    pred_poses: np.ndarray,
    pred_scores: np.ndarray,
    gt_poses: np.ndarray,
    radius: float = 0.02,
    chunk: int = 4096,
) -> np.ndarray:
    """Cover score of each ground-truth grasp: the best score of a prediction within reach.

    Args:
        pred_poses: (P, 4, 4) predicted grasp poses; pred_scores: (P,) their scores.
        gt_poses: (N, 4, 4) ground-truth grasp poses (same frame).
        radius: a prediction covers a GT grasp when their gripper bases (translations) are at
            most this far apart.
        chunk: GT grasps per KD-tree query (bounds the memory of the pair list).

    Returns:
        (N,) the highest score among the predictions within ``radius`` (``-inf`` if none): the GT
        grasp is covered at threshold ``tau`` iff this is ``>= tau``.
    """
    pred = np.asarray(pred_poses, dtype=np.float64).reshape(-1, 4, 4)[:, :3, 3]
    scores = np.asarray(pred_scores, dtype=np.float64).reshape(-1)
    gt = np.asarray(gt_poses, dtype=np.float64).reshape(-1, 4, 4)[:, :3, 3]
    if len(pred) != len(scores):
        raise ValueError(f"{len(pred)} predicted poses but {len(scores)} scores")
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius}")
    out = np.full(len(gt), -np.inf)
    if not len(gt) or not len(pred):
        return out
    pred_tree = cKDTree(pred)
    for start in range(0, len(gt), chunk):
        part = cKDTree(gt[start : start + chunk])
        pairs = part.sparse_distance_matrix(pred_tree, radius, output_type="ndarray")
        np.maximum.at(out, pairs["i"] + start, scores[pairs["j"]])
    return out


@dataclass(frozen=True)
class SuccessCoverageCurve:
    """Success rate and coverage as the score threshold sweeps down; arrays of length K.

    Attributes:
        thresholds: the distinct predicted scores, descending; point k keeps scores >= it.
        success: kept successful / kept.  coverage: covered GT / all GT (NaN without GT).
        n_kept, n_success, n_covered: the counts behind them.
        n_ground_truth: number of GT grasps.
    """

    thresholds: np.ndarray
    success: np.ndarray
    coverage: np.ndarray
    n_kept: np.ndarray
    n_success: np.ndarray
    n_covered: np.ndarray
    n_ground_truth: int

    def __len__(self) -> int:
        return len(self.thresholds)

    @property
    def max_coverage(self) -> float:
        return float(self.coverage[-1]) if len(self) else float("nan")


def success_coverage_curve(
    pred_scores: np.ndarray, pred_success: np.ndarray, gt_cover_scores: np.ndarray
) -> SuccessCoverageCurve:
    """The curve of pooled predictions (P,) scores and success bools, and GT (N,) cover scores."""
    scores = np.asarray(pred_scores, dtype=np.float64).reshape(-1)
    success = np.asarray(pred_success, dtype=bool).reshape(-1)
    cover = np.sort(np.asarray(gt_cover_scores, dtype=np.float64).reshape(-1))
    if len(scores) != len(success):
        raise ValueError(f"{len(scores)} scores but {len(success)} success flags")
    if np.isnan(scores).any():
        raise ValueError("predicted scores contain NaN")
    order = np.argsort(-scores, kind="stable")
    neg = -scores[order]  # ascending
    thresholds = -np.unique(neg)  # descending distinct scores
    n_kept = np.searchsorted(neg, -thresholds, side="right")
    cum = np.concatenate([[0], np.cumsum(success[order])])
    n_success = cum[n_kept]
    n_covered = len(cover) - np.searchsorted(cover, thresholds, side="left")
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = n_covered / len(cover) if len(cover) else np.full(len(thresholds), np.nan)
    return SuccessCoverageCurve(
        thresholds=thresholds,
        success=n_success / np.maximum(n_kept, 1),
        coverage=np.asarray(cov, dtype=np.float64),
        n_kept=n_kept,
        n_success=n_success,
        n_covered=n_covered,
        n_ground_truth=len(cover),
    )


def success_at_coverage(
    curve: SuccessCoverageCurve, levels: Sequence[float] = COVERAGE_LEVELS
) -> dict[float, float]:
    """Success rate at each coverage level, interpolated on the curve (NaN where not reached).

    Between the last point with coverage below the level and the first at or above it, linearly
    in coverage; the first point itself when its coverage is already at or above the level.
    """
    out: dict[float, float] = {}
    cov, suc = curve.coverage, curve.success
    for level in levels:
        reached = np.nonzero(cov >= level - 1e-12)[0] if len(curve) else np.zeros(0, int)
        if not len(reached):
            out[float(level)] = float("nan")
            continue
        k = int(reached[0])
        if k == 0 or cov[k] <= level:
            out[float(level)] = float(suc[k])
            continue
        w = (level - cov[k - 1]) / (cov[k] - cov[k - 1])
        out[float(level)] = float(suc[k - 1] + w * (suc[k] - suc[k - 1]))
    return out


def curve_area(curve: SuccessCoverageCurve) -> float:
    """Success integrated over coverage from 0 to the coverage reached (trapezoid, raw curve)."""
    if not len(curve) or np.isnan(curve.coverage).any():
        return float("nan")
    cov = np.concatenate([[0.0], curve.coverage])
    suc = np.concatenate([[curve.success[0]], curve.success])
    return float(np.sum(np.diff(cov) * (suc[1:] + suc[:-1]) / 2.0))


# --------------------------------------------------------------------------------------------
# accumulation over frames
# --------------------------------------------------------------------------------------------


class ScoredGrasps(Protocol):
    """What :meth:`GraspSuccessCoverage.update` reads from predictions (camera frame)."""

    @property
    def poses(self) -> np.ndarray: ...  # (P, 4, 4)

    @property
    def widths(self) -> np.ndarray: ...  # (P,)

    @property
    def scores(self) -> np.ndarray: ...  # (P,)


@dataclass
class GraspSet:
    """A plain set of scored grasps: (P, 4, 4) poses, (P,) widths, (P,) scores."""

    poses: np.ndarray
    widths: np.ndarray
    scores: np.ndarray


@dataclass
class GraspEvalResult:
    """The grasp table of one split (and, in ``per_category``, of each category)."""

    curve: SuccessCoverageCurve
    area: float
    max_coverage: float
    mean_success: float
    success_at: dict[float, float]
    n_predictions: int
    n_ground_truth: int
    n_frames: int
    per_category: dict[str, GraspEvalResult] = field(default_factory=dict)

    def metrics(self, prefix: str = "grasp") -> dict[str, float]:
        """Flat ``{prefix/name: value}`` (and ``prefix/<category>/name``) for logs and tables."""
        out = {f"{prefix}/success_at_{round(100 * k)}": v for k, v in self.success_at.items()}
        out.update({f"{prefix}/auc": self.area, f"{prefix}/max_coverage": self.max_coverage,
                    f"{prefix}/mean_success": self.mean_success,
                    f"{prefix}/n_predictions": float(self.n_predictions),
                    f"{prefix}/n_ground_truth": float(self.n_ground_truth)})  # fmt: skip
        for cat, res in self.per_category.items():
            out.update(res.metrics(f"{prefix}/{cat}"))
        return out


def evaluate_pooled(
    pred_scores: np.ndarray,
    pred_success: np.ndarray,
    gt_cover_scores: np.ndarray,
    levels: Sequence[float] = COVERAGE_LEVELS,
    n_frames: int = 1,
) -> GraspEvalResult:
    """Curve and summaries of pooled predictions and GT cover scores (no per-category split)."""
    curve = success_coverage_curve(pred_scores, pred_success, gt_cover_scores)
    area, top = curve_area(curve), curve.max_coverage
    return GraspEvalResult(
        curve=curve,
        area=area,
        max_coverage=top,
        mean_success=area / top if top > 0 else float("nan"),
        success_at=success_at_coverage(curve, levels),
        n_predictions=len(np.asarray(pred_scores).reshape(-1)),
        n_ground_truth=curve.n_ground_truth,
        n_frames=n_frames,
    )


class GraspSuccessCoverage:
    """Accumulates frames (``update``) and computes the pooled grasp table (``compute``).

    Args:
        mesh_for: instance -> canonical mesh, used when ``update`` gets no geometry.
        radius: coverage radius (m); open_margin, friction: of :func:`check_grasps`.
        levels: coverage levels of the table.
        table: how a frame's table is found when the geometry is built here.
        sdf_resolution: distance grid cells (longest side) of the models (cached across frames).
        check_kwargs: further arguments of :func:`check_grasps`.
    """

    def __init__(
        self,
        mesh_for: MeshFor | None = None,
        *,
        radius: float = 0.02,
        open_margin: float = 0.02,
        friction: float = 0.5,
        levels: Sequence[float] = COVERAGE_LEVELS,
        table: TableMode = "auto",
        sdf_resolution: int = 64,
        check_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.mesh_for = mesh_for
        self.radius, self.open_margin, self.friction = radius, open_margin, friction
        self.levels = tuple(levels)
        self.table: TableMode = table
        self.cache = ObjectGeometryCache(sdf_resolution)
        self.check_kwargs = dict(check_kwargs or {})
        self.reset()

    def reset(self) -> None:
        self._pred_scores: list[np.ndarray] = []
        self._pred_success: list[np.ndarray] = []
        self._pred_category: list[np.ndarray] = []
        self._gt_cover: list[np.ndarray] = []
        self._gt_category: list[np.ndarray] = []
        self.n_frames = 0

    def geometry(self, frame: NocsFrame) -> SceneGeometry:
        if self.mesh_for is None:
            raise ValueError("pass a SceneGeometry to update() or mesh_for= to the evaluator")
        return SceneGeometry.from_frame(frame, self.mesh_for, table=self.table, cache=self.cache)

    def update(
        self,
        frame: NocsFrame,
        geometry: SceneGeometry | None,
        pred: ScoredGrasps,
        gt: SceneGrasps,
    ) -> GraspCheck:
        """Check one frame's predictions (camera frame) and record them with its GT grasps."""
        geometry = geometry if geometry is not None else self.geometry(frame)
        scores = np.asarray(pred.scores, dtype=np.float64).reshape(-1)
        check = check_grasps(geometry, np.asarray(pred.poses).reshape(-1, 4, 4), pred.widths,
                             open_margin=self.open_margin, friction=self.friction,
                             **self.check_kwargs)  # fmt: skip
        if len(scores) != len(check):
            raise ValueError(f"{len(check)} predicted poses but {len(scores)} scores")
        categories = {i.inst_id: i.category for i in frame.instances}
        self._pred_scores.append(scores)
        self._pred_success.append(check.success)
        self._pred_category.append(_categories(check.assigned_inst, categories))
        self._gt_cover.append(coverage(pred.poses, scores, gt.poses, self.radius))
        self._gt_category.append(_categories(gt.inst_ids, categories))
        self.n_frames += 1
        return check

    def compute(self) -> GraspEvalResult:
        """The pooled table over all frames so far, with one per category."""
        scores, success = _cat(self._pred_scores), _cat(self._pred_success).astype(bool)
        cover, pcat, gcat = _cat(self._gt_cover), _cat(self._pred_category), _cat(self._gt_category)
        result = evaluate_pooled(scores, success, cover, self.levels, self.n_frames)
        for name in sorted((set(gcat.tolist()) | set(pcat.tolist())) - {""}):
            p, g = pcat == name, gcat == name
            result.per_category[name] = evaluate_pooled(
                scores[p], success[p], cover[g], self.levels, self.n_frames
            )
        return result


def _categories(inst_ids: np.ndarray, categories: dict[int, str]) -> np.ndarray:
    return np.array([categories.get(int(i), "") for i in np.asarray(inst_ids)], dtype=object)


def _cat(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0)


# --------------------------------------------------------------------------------------------
# benchmark
# --------------------------------------------------------------------------------------------


def bench_scene(seed: int = 0, sdf_resolution: int = 64) -> SceneGeometry:
    """A typical table-top scene: five procedural objects (about 28k faces) on a table."""
    from scenegrasp.objects.procedural import generate_object
    from scenegrasp.scenes.synthesize import table_plane

    rng = np.random.default_rng(seed)
    cache = ObjectGeometryCache(sdf_resolution)
    objects = []
    cats = ("bottle", "can", "mug", "camera", "laptop")
    scales = (0.25, 0.2, 0.15, 0.2, 0.3)
    spots = ((-0.2, -0.1), (0.0, -0.15), (0.2, -0.05), (-0.1, 0.15), (0.15, 0.2))
    for k, (cat, s, (x, y)) in enumerate(zip(cats, scales, spots), start=1):
        mesh = generate_object(cat, seed + k)
        rot = _yaw(rng.uniform(0, 2 * np.pi)) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])
        lowest = float(np.min((s * mesh.vertices @ rot.T)[:, 2]))
        inst = NocsInstance(k, _class_id(cat), f"{cat}_{seed}", "bench", rot,
                            np.array([x, y, -lowest]), s)  # fmt: skip
        objects.append(posed_object(inst, mesh, cache))
    return SceneGeometry(objects, table_plane(np.eye(4)))  # world = camera frame here


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _class_id(category: str) -> int:
    from scenegrasp.objects.categories import get_category

    return get_category(category).nocs_id


def random_surface_grasps(
    geometry: SceneGeometry, n: int, rng: np.random.Generator, noise: float = 0.2
) -> tuple[np.ndarray, np.ndarray]:
    """(n, 4, 4) poses and (n,) widths of plausible predictions: contacts on the objects' surface,
    baseline along the inward normal plus ``noise``, approach from above with a random tilt,
    width to the opposite side
    (clipped to w_max) jittered by up to 1 cm."""
    from scenegrasp.gripper import grasp_pose

    mesh = trimesh.Trimesh(*_soup(geometry.objects), process=False)
    points, faces = trimesh.sample.sample_surface(mesh, n, seed=rng)
    b = -mesh.face_normals[faces] + noise * rng.normal(size=(n, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    # approach from above (against the table normal), tilted at random: table grasps' typical
    up = geometry.table[:3] if geometry.table is not None else np.array([0.0, 0.0, 1.0])
    a = -up + rng.normal(size=(n, 3))
    a -= np.sum(a * b, axis=1, keepdims=True) * b
    _, dist, _ = geometry.first_hits(points + 1e-5 * b, b)
    w = np.clip(np.where(np.isfinite(dist), dist, 0.08) + rng.uniform(-0.01, 0.01, n), 0, 0.08)
    return grasp_pose(points, a, b, w), w


def bench_grasp_check(n_grasps: int = 20000, repeats: int = 3, seed: int = 0) -> dict[str, Any]:
    """Time :func:`check_grasps` on :func:`bench_scene` (5 objects, about 28k faces).

    Two workloads of ``n_grasps`` each: ``random``, plausible predictions
    (:func:`random_surface_grasps`; most collide, and colliding grasps leave the box test early),
    and ``free``, the collision-free ones among them repeated to ``n_grasps`` (the box test's worst
    case: every box is refined down to the surface). Median of ``repeats`` runs each.
    """
    geometry = bench_scene(seed)
    poses, widths = random_surface_grasps(geometry, n_grasps, np.random.default_rng(seed))
    out: dict[str, Any] = {"n_grasps": n_grasps, "n_objects": len(geometry.objects),
                           "n_faces": geometry.n_faces}  # fmt: skip
    first = check_grasps(geometry, poses, widths)
    workloads = [("random", np.arange(n_grasps))]
    if first.collision_free.any():
        workloads.append(("free", np.resize(np.nonzero(first.collision_free)[0], n_grasps)))
    for name, sel in workloads:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            check = check_grasps(geometry, poses[sel], widths[sel])
            times.append(time.perf_counter() - t0)
        median = float(np.median(times))
        out[f"{name}_seconds_median"] = median
        out[f"{name}_grasps_per_s"] = n_grasps / median
        out[f"{name}_collision_free_fraction"] = float(check.collision_free.mean())
        out[f"{name}_success_fraction"] = float(check.success.mean())
    return out
