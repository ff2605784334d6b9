"""Dense geometric grasp labelling of one object at many metric scales (REFERENCE sections 4, 7).

For every sampled surface point ``p`` with outward normal ``n``:

1. closing direction ``b = -n``; a ray from just inside ``p`` along ``b`` (embree) finds the
   opposite contact ``q`` where it leaves the solid; the width is ``|q - p|``;
2. antipodal test: the outward normal at ``q`` lies inside the friction cone around ``b``
   (``n_q . b >= cos(atan(mu))``); the cone at ``p`` holds by construction;
3. width test: ``width <= w_max - max_width_margin``;
4. static load test: the grasp must hold the object's weight (``object_density`` x volume,
   clamped to ``mass_range``) against gravity. A pair of flat pads squeezed with
   ``grasp_force`` resists a moment about the closing axis by torsional friction,
   ``2 * (2/3) * mu * F * a``, and a moment about the other axes by shifting pressure within the
   pads, ``2 * F * a`` (``a`` = half the pad size). The weight's moment about the grasp centre,
   times ``moment_safety_factor``, plus the moment that turning the hand at
   ``angular_acceleration`` takes (``m r^2 alpha``, the object as a point mass at its centre of
   mass ``r`` away), must stay within both: a heavy object held far from its centre of mass
   twists out of the fingers when it is carried;
5. ``n_approaches`` approach directions ``a`` evenly spaced in the plane perpendicular to ``b``;
   for each, the hand opened to ``min(width + open_margin, w_max)`` plus its straight approach path
   (``approach_backoff`` back along ``-a``: the boxes' exact swept volume) is tested for collision
   with the object and any other obstacles (:class:`~scenegrasp.grasps.collision.CollisionWorld`,
   e.g. a table) through signed distance fields;
6. ``gs = 1`` when some approach is free; ``a`` is the centre of the longest circular run of free
   angles. Ties, and a fully free circle, go to the preferred direction: with
   ``approach_preference="top_down"`` (default) the hand coming down along ``-up``, leaning
   slightly along ``up x b`` to break the tie between two opposite side approaches the same way
   all around the object (for a baseline within 15 deg of vertical: towards the centroid); with
   ``"centroid"`` the direction pointing most towards the object's centroid.

``support_plane`` (default on) adds the table the object stands on, the half-space below its
lowest point along ``up``, to the collision world of step 5. Scenes stand objects on their base,
and without it only half of the labelled positives of the upright test-scene objects stayed
free there (70 % with it; the rest are blocked by neighbours); and the top-down tie-break makes the approach a smooth field over the surface (the
centroid rule flips at the centroid's height), which a decoder can learn.

Steps 1-2 and the distance field are scale-invariant and done once per object in canonical units
(:meth:`DenseGraspLabeller.prepare`); only steps 3-6 run per scale. That is why the labels depend
on scale as the paper's Fig. 3 shows: a wide part is graspable on a small bottle and not on a
large one (and a heavy large object only near its centre of mass).

Gravity points along ``-up`` of the object frame (canonical objects stand on their base, y up);
scenes pass their own ``up``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import trimesh

from scenegrasp.config import ConfigError
from scenegrasp.geometry.sdf import SDFGrid
from scenegrasp.grasps.collision import CollisionWorld, boxes_collide
from scenegrasp.gripper import PandaGripper, grasp_pose
from scenegrasp.objects.canonical import MeshError
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.utils.fields import require_bool, require_choice, require_numbers

_PREFERENCES = ("top_down", "centroid")


@dataclass(frozen=True)
class LabellerConfig:
    """Labeller settings (Hydra group ``labeller``). Lengths are metres unless noted."""

    n_points: int = 2048  # surface points labelled per object-scale
    n_approaches: int = 16  # approach angles tried around each baseline
    friction: float = 0.5  # mu of the antipodal friction-cone test
    open_margin: float = 0.02  # the hand opens to width + open_margin (capped at w_max)
    max_width_margin: float = 0.005  # widths above w_max - this are rejected
    approach_backoff: float = 0.05  # length of the straight approach path checked
    clearance: float = 0.002  # clearance required between the open hand and obstacles
    collision_tolerance: float = 0.001  # leaf radius of the adaptive box test
    sdf_resolution: int = 96  # distance-field cells along the longest side
    # > 0: at least this many cells across the object's thin walls (the 5th percentile of its
    # antipodal widths), up to sdf_resolution_max along the longest side; 0: off
    sdf_cells_per_wall: float = 0.0
    sdf_resolution_max: int = 256
    ray_offset: float = 1e-5  # ray origin offset inside the surface, x bbox diagonal
    grasp_force: float = 40.0  # N, squeeze force of each finger (static load test)
    object_density: float = 500.0  # kg/m^3 of the closed volume (household objects, mostly hollow)
    mass_range: tuple[float, float] = (0.05, 1.0)  # kg, clamp of volume x density
    moment_safety_factor: float = 1.5  # margin on the weight's moment
    angular_acceleration: float = 10.0  # rad/s^2 the hand may turn at while carrying the object
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)  # object frame; gravity along -up
    support_plane: bool = True  # the table under the object's base blocks approaches (step 5)
    approach_preference: str = "top_down"  # tie-break of step 6: "top_down" or "centroid"

    def __post_init__(self) -> None:
        require_numbers(self, "labeller", ("n_points", "n_approaches"), integer=True, minimum=1)
        lengths = ("friction", "open_margin", "max_width_margin", "approach_backoff", "clearance",
                   "angular_acceleration")  # fmt: skip
        require_numbers(self, "labeller", lengths, minimum=0)
        positive = ("collision_tolerance", "grasp_force", "object_density", "moment_safety_factor")
        require_numbers(self, "labeller", positive, above=0)
        require_numbers(self, "labeller", ("ray_offset", "sdf_cells_per_wall"), minimum=0)
        require_numbers(self, "labeller", ("sdf_resolution", "sdf_resolution_max"), integer=True,
                        minimum=4)  # fmt: skip
        require_bool(self, "labeller", ("support_plane",))
        require_choice(self, "labeller", "approach_preference", _PREFERENCES)
        # Hydra hands lists over; keep the dataclass hashable and comparable
        object.__setattr__(self, "mass_range", tuple(float(v) for v in self.mass_range))
        object.__setattr__(self, "up", tuple(float(v) for v in self.up))
        lo, hi = self.mass_range
        if not 0 < lo <= hi:
            raise ConfigError(f"labeller.mass_range must be 0 < min <= max, got {self.mass_range}")
        if len(self.up) != 3 or not np.isfinite(self.up).all() or np.linalg.norm(self.up) < 1e-9:
            raise ConfigError(f"labeller.up must be a finite non-zero 3-vector, got {self.up}")


@dataclass
class PreparedObject:
    """Scale-invariant work for one mesh: samples, opposite contacts, distance field.

    Arrays are in the mesh's own units and frame; N = number of sampled points.
    """

    mesh: trimesh.Trimesh
    sdf: SDFGrid
    points: np.ndarray  # (N, 3)
    normals: np.ndarray  # (N, 3) outward
    has_contact: np.ndarray  # (N,) bool: the inward ray found an exit point
    unit_width: np.ndarray  # (N,) |q - p| in mesh units (0 without contact)
    antipodal: np.ndarray  # (N,) bool: friction-cone test at q passed
    centroid: np.ndarray  # (3,) centre of mass (uniform density)
    volume: float  # enclosed volume, mesh units cubed
    seconds: dict[str, float] = field(default_factory=dict)


class DenseGraspLabeller:
    """Labels meshes with dense, scale-dependent parallel-jaw grasps.

    ``labeller.label(mesh, scales, seed)`` returns one :class:`GraspLabels` per scale; the metric
    object is ``scale * mesh`` (scaled about the mesh origin, which for canonical meshes is the
    bounding-box centre).
    """

    def __init__(
        self, config: LabellerConfig | None = None, gripper: PandaGripper | None = None
    ) -> None:
        self.config = config or LabellerConfig()
        self.gripper = gripper or PandaGripper()

    def prepare(self, mesh: trimesh.Trimesh, seed: int) -> PreparedObject:
        """Sample points, cast the inward rays and build the distance field (once per mesh)."""
        _check_mesh(mesh)
        cfg = self.config
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        points, face_idx = trimesh.sample.sample_surface(mesh, cfg.n_points, seed=seed)
        normals = mesh.face_normals[face_idx]
        timings["sample"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        diag = float(np.linalg.norm(mesh.extents))
        origins = points - cfg.ray_offset * diag * normals
        tri, ray, loc = mesh.ray.intersects_id(
            origins, -normals, multiple_hits=False, return_locations=True
        )
        has_contact = np.zeros(len(points), dtype=bool)
        has_contact[ray] = True
        unit_width = np.zeros(len(points))
        unit_width[ray] = np.linalg.norm(loc - points[ray], axis=1)
        cos_cone = np.cos(np.arctan(cfg.friction))
        antipodal = np.zeros(len(points), dtype=bool)
        # outward normal at the exit point q must point along b = -n_p, within the cone
        antipodal[ray] = np.einsum("ij,ij->i", mesh.face_normals[tri], -normals[ray]) >= cos_cone
        timings["rays"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        resolution = self.sdf_resolution_for(mesh, unit_width[antipodal & has_contact])
        sdf = SDFGrid.from_mesh(mesh, resolution=resolution, seed=seed)
        timings["sdf"] = time.perf_counter() - t0
        return PreparedObject(
            mesh=mesh,
            sdf=sdf,
            points=points,
            normals=normals,
            has_contact=has_contact,
            unit_width=unit_width,
            antipodal=antipodal & has_contact,
            centroid=np.asarray(mesh.center_mass, dtype=np.float64),
            volume=float(mesh.volume),
            seconds=timings,
        )

    def sdf_resolution_for(self, mesh: trimesh.Trimesh, antipodal_widths: np.ndarray) -> int:
        """Cells along the longest side of the collision field: ``sdf_resolution``, raised so a
        wall as thin as the 5th percentile of the (K,) antipodal widths (mesh units) spans
        ``sdf_cells_per_wall`` cells, at most ``sdf_resolution_max``. A field with cells as
        wide as a wall fuses it, and every approach around it collides
        (experiments/repair_thin_wall_sdf.py)."""
        cfg = self.config
        widths = np.asarray(antipodal_widths, dtype=np.float64)
        widths = widths[widths > 0]
        if cfg.sdf_cells_per_wall <= 0 or len(widths) == 0:
            return cfg.sdf_resolution
        thin = float(np.quantile(widths, 0.05))
        need = int(np.ceil(cfg.sdf_cells_per_wall * float(mesh.extents.max()) / thin))
        return int(
            min(max(cfg.sdf_resolution, need), max(cfg.sdf_resolution_max, cfg.sdf_resolution))
        )

    def label_scale(
        self,
        prepared: PreparedObject,
        scale: float,
        obstacles: CollisionWorld | None = None,
        meta: dict[str, Any] | None = None,
    ) -> GraspLabels:
        """Labels of the prepared object scaled by ``scale``.

        Args:
            prepared: output of :meth:`prepare`.
            scale: metric size factor (> 0); the object is ``scale * mesh``.
            obstacles: other geometry in the scaled object's frame (table, other objects).
            meta: extra JSON-serialisable entries for the label file.
        """
        if not np.isfinite(scale) or scale <= 0:
            raise ValueError(f"scale must be a positive number of metres, got {scale}")
        cfg, grip = self.config, self.gripper
        n = len(prepared.points)
        width = prepared.unit_width * scale
        baseline = -prepared.normals
        candidate = (
            prepared.antipodal & (width > 0) & (width <= grip.max_width - cfg.max_width_margin)
        )
        candidate &= self.holds_weight(prepared, scale, baseline, width)
        free = np.zeros((n, cfg.n_approaches), dtype=bool)
        e1, e2 = _perpendicular_basis(baseline)
        angles = 2.0 * np.pi * np.arange(cfg.n_approaches) / cfg.n_approaches

        idx = np.nonzero(candidate)[0]
        if len(idx):
            grid = prepared.sdf.scaled(scale)
            world = CollisionWorld().add_grid(grid)
            if cfg.support_plane:
                up = self.up
                world.add_plane(tuple(up), scale * float((prepared.mesh.vertices @ up).min()))
            if obstacles is not None:
                world.grids.extend(obstacles.grids)
                world.planes.extend(obstacles.planes)
            k = cfg.n_approaches
            approach = (
                np.cos(angles)[None, :, None] * e1[idx, None, :]
                + np.sin(angles)[None, :, None] * e2[idx, None, :]
            ).reshape(-1, 3)
            contact = np.repeat(prepared.points[idx] * scale, k, axis=0)
            w = np.repeat(width[idx], k)
            poses = grasp_pose(contact, approach, np.repeat(baseline[idx], k, axis=0), w)
            hit = open_hand_collides(world, poses, w, cfg, grip)
            free[idx] = ~hit.reshape(len(idx), k)

        success = np.asarray(free.any(axis=1))
        theta = _best_angles(free, angles, e1, e2, baseline, self._preferred(prepared))
        approach_out = np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2
        approach_out[~success] = 0.0
        in_range = prepared.has_contact & (width <= grip.max_width)
        width_bin = np.where(in_range, grip.width_to_bin(width), -1)
        return GraspLabels(
            points=prepared.points,
            normals=prepared.normals,
            success=success,
            approach=approach_out,
            baseline=baseline,
            width=np.where(prepared.has_contact, width, 0.0),
            width_bin=width_bin,
            free_angles=free.sum(axis=1),
            scale=float(scale),
            meta={
                "labeller": asdict(cfg),
                "mass_kg": self.object_mass(prepared, scale),
                "collision_tested_points": len(idx),
                **(meta or {}),
            },
        )

    @property
    def up(self) -> np.ndarray:
        """(3,) unit up vector of the object frame."""
        up = np.asarray(self.config.up, dtype=np.float64)
        return up / np.linalg.norm(up)

    def _preferred(self, prepared: PreparedObject) -> np.ndarray:
        """(N, 3) approach direction each point's tie-break leans to (step 6)."""
        to_centroid = prepared.centroid - prepared.points
        if self.config.approach_preference == "centroid":
            return to_centroid
        # Where the hand cannot come from above, two opposite side approaches often tie (the two
        # tangents at a tall can's mid-height); a small lean along up x b picks the same one of
        # them all around the object, so the label stays a smooth field and not a coin flip.
        baseline = -prepared.normals
        down = -self.up + 0.1 * np.cross(self.up, baseline)
        # a baseline within ~15 deg of vertical leaves no usable downward component
        along_b = np.abs(baseline @ self.up)[:, None]
        return np.where(along_b < 0.96, down, to_centroid)

    def object_mass(self, prepared: PreparedObject, scale: float) -> float:
        """Mass (kg) assumed for the object at ``scale``: density x volume, clamped."""
        lo, hi = self.config.mass_range
        return float(np.clip(self.config.object_density * prepared.volume * scale**3, lo, hi))

    def holds_weight(
        self, prepared: PreparedObject, scale: float, baseline: np.ndarray, width: np.ndarray
    ) -> np.ndarray:
        """(N,) bool: the pads can hold the object's weight at each point's grasp (step 4)."""
        cfg = self.config
        half_pad = self.gripper.pad_size / 2.0
        up = self.up
        mass = self.object_mass(prepared, scale)
        centre = prepared.points * scale + 0.5 * width[:, None] * baseline
        lever = prepared.centroid * scale - centre
        moment = np.cross(lever, -9.81 * mass * up) * cfg.moment_safety_factor
        along_b = np.sum(moment * baseline, axis=1)
        tipping = np.linalg.norm(moment - along_b[:, None] * baseline, axis=1)
        # turning about any axis: charged to both components (worst case)
        inertial = mass * np.sum(lever**2, axis=1) * cfg.angular_acceleration
        torsion_limit = 2.0 * (2.0 / 3.0) * cfg.friction * cfg.grasp_force * half_pad
        tipping_limit = 2.0 * cfg.grasp_force * half_pad
        return (np.abs(along_b) + inertial <= torsion_limit) & (tipping + inertial <= tipping_limit)

    def label(
        self,
        mesh: trimesh.Trimesh,
        scales: Sequence[float],
        seed: int = 0,
        meta: dict[str, Any] | None = None,
        obstacles: CollisionWorld | None = None,
    ) -> list[GraspLabels]:
        """Label ``mesh`` at each metric scale; one :class:`GraspLabels` per scale, in order."""
        scales = [float(s) for s in scales]
        bad = [s for s in scales if not np.isfinite(s) or s <= 0]
        if bad:
            raise ValueError(f"scales must be positive numbers of metres, got {bad}")
        prepared = self.prepare(mesh, seed)
        return [self.label_scale(prepared, s, obstacles, meta) for s in scales]


def open_hand_collides(
    world: CollisionWorld,
    poses: np.ndarray,
    widths: np.ndarray,
    config: LabellerConfig,
    gripper: PandaGripper,
) -> np.ndarray:
    """(G,) whether the hand, opened to ``widths + open_margin`` at (G, 4, 4) ``poses``, or its
    straight approach path, comes within the labeller's clearance of ``world``."""
    boxes = gripper.collision_boxes(
        np.minimum(widths + config.open_margin, gripper.max_width), backoff=config.approach_backoff
    )
    return boxes_collide(
        world,
        poses,
        boxes,
        margin=config.clearance + world.error_bound,
        min_radius=config.collision_tolerance,
    )


def _check_mesh(mesh: trimesh.Trimesh) -> None:
    if not isinstance(mesh, trimesh.Trimesh):
        raise TypeError(f"expected a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0:
        raise MeshError("cannot label an empty mesh")
    if not mesh.is_watertight:
        raise MeshError(
            "cannot label a mesh that is not watertight (inside/outside is undefined); "
            "repair it first with scenegrasp.objects.canonical.repair_mesh"
        )
    if not mesh.volume > 0:
        raise MeshError(f"mesh has non-positive volume {mesh.volume:g}: inverted or degenerate")


def _perpendicular_basis(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal (e1, e2), each (N, 3), spanning the plane perpendicular to unit vectors b."""
    helper = np.zeros_like(b)
    helper[np.arange(len(b)), np.argmin(np.abs(b), axis=1)] = 1.0
    e1 = np.cross(b, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(b, e1)


def _best_angles(
    free: np.ndarray,
    angles: np.ndarray,
    e1: np.ndarray,
    e2: np.ndarray,
    baseline: np.ndarray,
    preferred: np.ndarray,
) -> np.ndarray:
    """(N,) approach angle per point: the (tested) centre of the longest circular run of free angles.

    Ties (several runs of the longest length, or a fully free circle) go to the direction closest
    to ``preferred`` (N, 3), projected onto the plane perpendicular to the baseline. The
    result is snapped to the nearest tested angle (one of the two middle ones of an even run), so
    every returned approach was itself tested free.
    """
    n, k = free.shape
    step = 2.0 * np.pi / k
    doubled = np.concatenate([free, free], axis=1)
    run = np.zeros((n, 2 * k), dtype=np.int64)
    run[:, 0] = doubled[:, 0]
    for j in range(1, 2 * k):
        run[:, j] = np.where(doubled[:, j], np.minimum(run[:, j - 1] + 1, k), 0)
    length = run.max(axis=1)
    ends = np.arange(2 * k)[None, :]
    centre = angles[0] + (ends - (length[:, None] - 1) / 2.0) * step  # (N, 2K)
    toward = preferred - np.sum(preferred * baseline, axis=1, keepdims=True) * baseline
    target = np.arctan2(np.sum(toward * e2, axis=1), np.sum(toward * e1, axis=1))
    full = length == k
    score = np.where(run == length[:, None], np.cos(centre - target[:, None]), -np.inf)
    theta = centre[np.arange(n), np.argmax(score, axis=1)]
    theta[full] = target[full]
    # Snap to the nearest tested angle: the centre of an even run, or the centroid direction of a
    # fully free circle, was never tested itself and may graze the object (seen: 0.6 mm).
    theta = angles[0] + np.round((theta - angles[0]) / step) * step
    return np.mod(theta, 2.0 * np.pi)


def benchmark_labeller(
    mesh: trimesh.Trimesh,
    scale: float,
    config: LabellerConfig | None = None,
    repeats: int = 5,
    pin_one_core: bool = True,
) -> dict[str, Any]:
    """Time the labeller on one mesh at one scale; medians over ``repeats`` runs.

    Returns seconds for the per-object preparation (sampling, rays, distance field), the
    per-scale labelling, and a cold object-scale (both); plus the graspable fraction. With
    ``pin_one_core`` the process is restricted to one CPU while timing (Linux only).
    """
    if repeats < 1:
        raise ValueError("repeats must be >= 1")
    labeller = DenseGraspLabeller(config)
    restore = None
    if pin_one_core and hasattr(os, "sched_setaffinity"):
        restore = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(restore)})
    try:
        prep_t, label_t, parts = [], [], []
        result = None
        for r in range(repeats):
            t0 = time.perf_counter()
            prepared = labeller.prepare(mesh, seed=r)
            t1 = time.perf_counter()
            result = labeller.label_scale(prepared, scale)
            t2 = time.perf_counter()
            prep_t.append(t1 - t0)
            label_t.append(t2 - t1)
            parts.append(prepared.seconds)
    finally:
        if restore is not None:
            os.sched_setaffinity(0, restore)
    assert result is not None
    return {
        "prepare_s": float(np.median(prep_t)),
        "label_scale_s": float(np.median(label_t)),
        "cold_object_scale_s": float(np.median(np.add(prep_t, label_t))),
        "sdf_s": float(np.median([p["sdf"] for p in parts])),
        "rays_s": float(np.median([p["rays"] for p in parts])),
        "graspable_fraction": result.graspable_fraction,
        # the collision test's workload: points that passed the contact, width and load tests
        "collision_tested_points": int(result.meta["collision_tested_points"]),
        "n_points": labeller.config.n_points,
        "n_approaches": labeller.config.n_approaches,
        "repeats": repeats,
        "scale": float(scale),
    }
