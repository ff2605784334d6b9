"""Physics check of parallel-jaw grasps in PyBullet (DIRECT mode): close, lift, shake, still held?

This is the independent second evaluator of grasps (REFERENCE section 6): the geometric labeller
(section 7) and the predicted grasps are both checked here against simulated physics.

Scene, per grasp (everything in the *world* frame; gravity along ``config.gravity_direction``,
world ``-z`` by default):

* the object: the mesh at metric scale, placed at ``object_pose``. Dynamic bodies need convex
  collision shapes, so a concave mesh is split into convex hulls with PyBullet's built-in V-HACD
  (cached in memory and, with ``config.cache_dir``, on disk, keyed by a hash of the vertices,
  faces and decomposition settings); a convex mesh is used as is. ``decomposition="convex_hull"``
  replaces the object by its convex hull instead (fast, but fills concavities). Mass =
  volume x density, clamped to ``config.mass_range``; the centre of mass is the mesh's (watertight
  meshes) or that of the hulls.
* a floating Panda hand (URDF written to a temp file): palm box + two prismatic fingers, the boxes
  of :meth:`scenegrasp.gripper.PandaGripper.collision_boxes`, base at the grasp frame's origin,
  pads at ``z = d0``. A ``JOINT_FIXED`` constraint to the world, whose pivot is moved, carries the
  hand; the fingers are velocity-controlled with a force limit (the squeeze force).

Procedure: reset the world; gravity off; hand at the grasp pose opened to
``min(width + open_margin, w_max)``; if the hand penetrates the object by more than
``start_penetration_tol`` -> ``collision_at_start``; close the fingers and let them settle; both
fingers must touch the object, else ``no_contact_after_close``; gravity on; lift the hand by
``lift_height`` against gravity; shake (``shake_cycles`` oscillations of a translation along the
vertical and of rotations about the grasp's x and y axes); hold still. The grasp is ``held`` when
the object still touches both fingers, else ``dropped``.

Every grasp runs in a freshly reset world, so outcomes are deterministic and independent of the
order and batching of grasps. PyBullet combines the friction of two touching bodies by
multiplication: the pad-object friction coefficient is ``pad_friction * object_friction``.
"""

from __future__ import annotations

import hashlib
import math
import multiprocessing as mp
import os
import shutil
import tempfile
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from enum import Enum
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pybullet as pb
import trimesh
from scipy.spatial.transform import Rotation

from scenegrasp.gripper import PandaGripper, grasp_pose
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.utils.io import write_text_atomic
from scenegrasp.utils.worker_lifetime import with_parent_watch

__all__ = [
    "GraspOutcome",
    "GraspResult",
    "PhysicsConfig",
    "PhysicsGraspChecker",
    "PhysicsJob",
    "check_grasps_parallel",
    "check_labels",
    "config_dict",
    "convex_decomposition",
    "hand_urdf",
    "label_grasp_poses",
    "y_up_to_z_up",
]


class GraspResult(str, Enum):
    """Why a grasp ended as it did (the reason code of a :class:`GraspOutcome`)."""

    HELD = "held"
    DROPPED = "dropped"
    NO_CONTACT_AFTER_CLOSE = "no_contact_after_close"
    COLLISION_AT_START = "collision_at_start"


_DECOMPOSITIONS = ("best", "vhacd", "coacd", "convex_hull")


@dataclass(frozen=True)
class PhysicsConfig:
    """Settings of the physics check. Lengths in metres, times in seconds, forces in newtons."""

    # simulation
    time_step: float = 1.0 / 240.0
    sub_steps: int = 0  # PyBullet numSubSteps (0 = one solver step per time step)
    solver_iterations: int = 150  # 50 (PyBullet default) lets grasped objects creep
    gravity: float = 9.81
    gravity_direction: tuple[float, float, float] = (0.0, 0.0, -1.0)  # world frame
    # gripper
    finger_force: float = 40.0  # force limit of each finger motor = squeeze force when closed
    closing_speed: float = 0.1  # finger speed while closing (each finger), m/s
    pad_friction: float = 1.0
    pad_spinning_friction: float = 0.002  # torsional friction of the pads (m)
    hand_mass: float = 0.7  # palm; each finger is 0.05 kg
    hand_max_force: float = 2000.0  # force limit of the constraint that carries the hand
    finger_coupling_force: float = 500.0  # gear constraint keeping the fingers symmetric; 0 = off
    open_margin: float = 0.02  # open to min(width + open_margin, w_max)
    # object
    density: float = 500.0  # kg/m^3
    mass_range: tuple[float, float] = (0.05, 1.0)  # kg, clamp of volume * density
    object_friction: float = 0.8
    # for concave meshes: "best" runs V-HACD and CoACD and keeps the parts with the smaller total
    # volume (the tighter fit: V-HACD keeps thin walls hollow, CoACD keeps gaps between details)
    decomposition: Literal["best", "vhacd", "coacd", "convex_hull"] = "best"
    # fine enough that thin walls (bowls, mug rims) keep a hollow inside: at 50k voxels and
    # concavity 0.0025 most bowl-rim grasps start in collision with a hull that fills the bowl
    vhacd_resolution: int = 400_000
    vhacd_concavity: float = 0.001
    vhacd_max_vertices_per_hull: int = 64
    vhacd_depth: int = 20
    coacd_threshold: float = 0.05  # CoACD concavity threshold (unit-diagonal mesh)
    coacd_mcts_iterations: int = 60
    coacd_mcts_nodes: int = 10
    coacd_preprocess_resolution: int = 40
    cache_dir: str | None = None  # on-disk cache of decompositions; None = in memory only
    # procedure
    close_time: float = 0.6  # max time to close; stops early once both fingers stall
    settle_time: float = 0.15
    lift_height: float = 0.15
    lift_time: float = 0.5
    shake_cycles: int = 3
    shake_frequency: float = 1.5  # Hz
    shake_translation: float = 0.02  # amplitude along the vertical
    shake_rotation: float = 0.2  # rad, amplitude about the grasp x and y axes (90 deg apart)
    hold_time: float = 0.25
    # decisions
    start_penetration_tol: float = 0.001  # deeper hand-object overlap at start = collision
    contact_tol: float = 0.002  # closest distance that still counts as a finger contact
    early_exit: bool = True  # stop a grasp as soon as the object has left both fingers

    def __post_init__(self) -> None:
        if not self.time_step > 0:
            raise ValueError(f"time_step must be positive, got {self.time_step}")
        if self.finger_force <= 0 or self.closing_speed <= 0:
            raise ValueError("finger_force and closing_speed must be positive")
        lo, hi = self.mass_range
        if not 0 < lo <= hi:
            raise ValueError(f"mass_range must satisfy 0 < lo <= hi, got {self.mass_range}")
        if self.decomposition not in _DECOMPOSITIONS:
            raise ValueError(
                f"decomposition must be one of {', '.join(_DECOMPOSITIONS)}, "
                f"got {self.decomposition!r}"
            )
        if np.linalg.norm(self.gravity_direction) < 1e-9:
            raise ValueError("gravity_direction must be a non-zero vector")
        for name in ("close_time", "settle_time", "lift_time", "hold_time", "open_margin"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def up(self) -> np.ndarray:
        """(3,) unit vector against gravity: the lift direction."""
        g = np.asarray(self.gravity_direction, dtype=np.float64)
        return -g / np.linalg.norm(g)


@dataclass(frozen=True)
class GraspOutcome:
    """What happened to one grasp.

    ``translation``/``rotation``: the object's displacement from its initial pose at the end of
    the run (metres / radians, world frame; includes the lift when held); ``displacement``: the
    same translation as a world vector (of the centre of mass). ``slip``: how far the
    object moved relative to the hand between the end of closing and the end (metres; None when
    the run stopped before). ``final_width``: finger opening at the end (m). ``sim_time``:
    simulated seconds.
    """

    result: GraspResult
    translation: float = 0.0
    rotation: float = 0.0
    slip: float | None = None
    final_width: float = 0.0
    sim_time: float = 0.0
    displacement: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def held(self) -> bool:
        return self.result is GraspResult.HELD

    @property
    def reason(self) -> str:
        return self.result.value


@dataclass
class PhysicsJob:
    """One object and its grasps, picklable for :func:`check_grasps_parallel`.

    vertices (V, 3) and faces (F, 3) of the metric mesh; object_pose (4, 4) mesh -> world;
    grasp_poses (G, 4, 4) grasp frame -> world; widths (G,) metres.
    """

    vertices: np.ndarray
    faces: np.ndarray
    object_pose: np.ndarray
    grasp_poses: np.ndarray
    widths: np.ndarray

    @classmethod
    def from_mesh(
        cls,
        mesh: trimesh.Trimesh,
        object_pose: np.ndarray,
        grasp_poses: np.ndarray,
        widths: np.ndarray,
    ) -> PhysicsJob:
        return cls(
            np.asarray(mesh.vertices, dtype=np.float64),
            np.asarray(mesh.faces, dtype=np.int64),
            np.asarray(object_pose, dtype=np.float64),
            np.asarray(grasp_poses, dtype=np.float64),
            np.asarray(widths, dtype=np.float64),
        )

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)


# --------------------------------------------------------------------------------------------
# convex decomposition (cached)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _ObjectModel:
    """Collision model of one mesh: an OBJ of convex hulls (mesh frame) + mass properties."""

    obj_path: str
    n_hulls: int
    volume: float  # m^3
    com: np.ndarray  # (3,) centre of mass, mesh frame


_MEMORY_CACHE: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {}  # key -> (verts, faces)
_MEMORY_CACHE_SIZE = 512  # objects per process
_CACHE_STATS: Counter[str] = Counter()  # "computed", "memory", "disk": for tests and logs


def _decomposition_key(vertices: np.ndarray, faces: np.ndarray, config: PhysicsConfig) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    settings = (
        config.decomposition,
        config.vhacd_resolution,
        config.vhacd_concavity,
        config.vhacd_max_vertices_per_hull,
        config.vhacd_depth,
        config.coacd_threshold,
        config.coacd_mcts_iterations,
        config.coacd_mcts_nodes,
        config.coacd_preprocess_resolution,
    )
    h.update(repr(settings).encode())
    return h.hexdigest()


def _write_hulls_obj(path: Path, hulls: Sequence[tuple[np.ndarray, np.ndarray]]) -> None:
    """Write hulls [(verts (V,3), faces (F,3))] as one OBJ with an ``o`` group each, atomically."""
    lines: list[str] = []
    offset = 1
    for i, (v, f) in enumerate(hulls):
        lines.append(f"o hull_{i}")
        lines.extend(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v)
        lines.extend(f"f {a + offset} {b + offset} {c + offset}" for a, b, c in f)
        offset += len(v)
    write_text_atomic(path, "\n".join(lines) + "\n")


def _read_hulls_obj(path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """Parse an OBJ with one ``o`` group per convex part (V-HACD output or ours)."""
    groups: list[tuple[list[list[float]], list[list[int]]]] = []
    verts: list[list[float]] = []
    vert_group: list[int] = []
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "o" or (parts[0] == "v" and not groups):
            groups.append(([], []))
            if parts[0] == "o":
                continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
            vert_group.append(len(groups) - 1)
            groups[-1][0].append(verts[-1])
        elif parts[0] == "f":
            groups[-1][1].append([int(tok.split("/")[0]) - 1 for tok in parts[1:4]])
    out: list[tuple[np.ndarray, np.ndarray]] = []
    start = 0
    for gv, gf in groups:
        v = np.asarray(gv, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(gf, dtype=np.int64).reshape(-1, 3) - start
        start += len(gv)
        if len(v) >= 4:
            out.append((v, f))
    return out


@contextmanager
def _silence_stdout() -> Iterator[None]:
    """V-HACD prints progress from C++ straight to fd 1: redirect it to /dev/null."""
    try:
        fd = os.dup(1)
    except OSError:  # no usable stdout
        yield
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            try:
                yield
            finally:
                os.dup2(fd, 1)
    finally:
        os.close(fd)


def _run_vhacd(mesh: trimesh.Trimesh, config: PhysicsConfig, client: int) -> list[trimesh.Trimesh]:
    with tempfile.TemporaryDirectory(prefix="scenegrasp_vhacd_") as tmp:
        src, dst, log = (os.path.join(tmp, n) for n in ("in.obj", "out.obj", "log.txt"))
        mesh.export(src)
        with _silence_stdout():
            pb.vhacd(
                src,
                dst,
                log,
                concavity=config.vhacd_concavity,
                resolution=config.vhacd_resolution,
                maxNumVerticesPerCH=config.vhacd_max_vertices_per_hull,
                depth=config.vhacd_depth,
                physicsClientId=client,
            )
        if not os.path.isfile(dst):
            raise RuntimeError(
                "V-HACD produced no output; set PhysicsConfig(decomposition='convex_hull') to "
                "use the convex hull instead"
            )
        parts = _read_hulls_obj(Path(dst))
    hulls = []
    for v, _ in parts:
        try:
            hulls.append(trimesh.convex.convex_hull(v))
        except Exception:  # degenerate (flat) part: skip it
            continue
    if not hulls:
        raise RuntimeError(
            "V-HACD returned no usable convex part; set PhysicsConfig(decomposition="
            "'convex_hull') to use the convex hull instead"
        )
    return hulls


def _run_coacd(mesh: trimesh.Trimesh, config: PhysicsConfig) -> list[trimesh.Trimesh]:
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
        threshold=config.coacd_threshold,
        mcts_iterations=config.coacd_mcts_iterations,
        mcts_nodes=config.coacd_mcts_nodes,
        preprocess_resolution=config.coacd_preprocess_resolution,
        seed=0,
    )
    hulls = []
    for v, _ in parts:
        try:
            hulls.append(trimesh.convex.convex_hull(np.asarray(v)))
        except Exception:  # degenerate (flat) part: skip it
            continue
    if not hulls:
        raise RuntimeError("CoACD returned no usable convex part; try decomposition='vhacd'")
    return hulls


def convex_decomposition(
    mesh: trimesh.Trimesh, config: PhysicsConfig = PhysicsConfig(), client: int | None = None
) -> list[trimesh.Trimesh]:
    """Convex parts of ``mesh`` (same frame and units), as PhysicsGraspChecker simulates them.

    A convex mesh is returned as its own hull; a concave one is decomposed as
    ``config.decomposition`` says: V-HACD, CoACD, the tighter of both (``"best"``), or its
    convex hull (``"convex_hull"``). Results are
    cached in memory per process and, with ``config.cache_dir``, on disk as ``<sha1>.obj``.
    ``client``: a PyBullet client to run V-HACD in (a temporary one when None).
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(vertices) < 4 or len(faces) < 4:
        raise ValueError(f"mesh is degenerate: {len(vertices)} vertices, {len(faces)} faces")
    # Decompose (and cache) the mesh normalised to unit bbox diagonal: one decomposition then
    # serves every metric scale of a canonical object.
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre, diag = (lo + hi) / 2.0, float(np.linalg.norm(hi - lo))
    if diag <= 0:
        raise ValueError("mesh is degenerate: zero bounding-box diagonal")
    unit_vertices = (vertices - centre) / diag
    # rounded so that the same canonical mesh scaled by any factor hits the same entry
    key = _decomposition_key(np.round(unit_vertices, 9), faces, config)

    def to_mesh_frame(parts: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[trimesh.Trimesh]:
        return [trimesh.Trimesh(v * diag + centre, f, process=False) for v, f in parts]

    if key in _MEMORY_CACHE:
        _CACHE_STATS["memory"] += 1
        return to_mesh_frame(list(zip(*_MEMORY_CACHE[key])))
    disk = Path(config.cache_dir) / f"{key}.obj" if config.cache_dir else None
    if disk is not None and disk.is_file():
        _CACHE_STATS["disk"] += 1
        parts = _read_hulls_obj(disk)
    else:
        _CACHE_STATS["computed"] += 1
        unit = trimesh.Trimesh(unit_vertices, faces, process=False)
        if mesh.is_convex or config.decomposition == "convex_hull":
            hulls = [unit.convex_hull]
        else:
            candidates = []
            if config.decomposition in ("best", "vhacd"):
                own = client is None
                cid: int = pb.connect(pb.DIRECT) if client is None else client
                try:
                    candidates.append(_run_vhacd(unit, config, cid))
                finally:
                    if own:
                        pb.disconnect(physicsClientId=cid)
            if config.decomposition in ("best", "coacd"):
                candidates.append(_run_coacd(unit, config))
            hulls = min(candidates, key=lambda parts: sum(h.volume for h in parts))
        parts = [(np.asarray(h.vertices), np.asarray(h.faces)) for h in hulls]
        if disk is not None:
            _write_hulls_obj(disk, parts)
    while len(_MEMORY_CACHE) >= _MEMORY_CACHE_SIZE:  # drop the oldest entries
        _MEMORY_CACHE.pop(next(iter(_MEMORY_CACHE)))
    _MEMORY_CACHE[key] = ([v for v, _ in parts], [f for _, f in parts])
    return to_mesh_frame(parts)


# --------------------------------------------------------------------------------------------
# the hand
# --------------------------------------------------------------------------------------------


def _box_urdf(name: str, mass: float, center: np.ndarray, half: np.ndarray) -> str:
    c = " ".join(f"{x:.6f}" for x in center)
    s = " ".join(f"{2 * x:.6f}" for x in half)
    ix = mass / 3.0 * (half[1] ** 2 + half[2] ** 2)
    iy = mass / 3.0 * (half[0] ** 2 + half[2] ** 2)
    iz = mass / 3.0 * (half[0] ** 2 + half[1] ** 2)
    # inertial frame at the link origin (keeps the constraint and the link frame the same),
    # inertia of the box about that point (parallel-axis term included)
    cx, cy, cz = center
    ix += mass * (cy**2 + cz**2)
    iy += mass * (cx**2 + cz**2)
    iz += mass * (cx**2 + cy**2)
    return f"""  <link name="{name}">
    <inertial><origin xyz="0 0 0"/><mass value="{mass:.6f}"/>
      <inertia ixx="{ix:.9f}" ixy="0" ixz="0" iyy="{iy:.9f}" iyz="0" izz="{iz:.9f}"/></inertial>
    <collision><origin xyz="{c}"/><geometry><box size="{s}"/></geometry></collision>
  </link>
"""


def hand_urdf(gripper: PandaGripper, config: PhysicsConfig) -> str:
    """URDF of the floating hand: palm box (base, frame = grasp frame) + two prismatic fingers.

    Joint ``q`` of a finger is the distance of its inner face from the hand's ``x = 0`` plane
    (opening = q_left + q_right, each in [0, w_max / 2]); the left finger moves along ``-x``.
    """
    boxes = gripper.collision_boxes(0.0)  # (3, 2, 3): palm, finger -x, finger +x
    finger_mass = 0.05
    parts = ['<?xml version="1.0"?>\n<robot name="panda_hand">\n']
    parts.append(_box_urdf("palm", config.hand_mass, boxes[0, 0], boxes[0, 1]))
    for k, (name, axis) in enumerate((("finger_left", "-1 0 0"), ("finger_right", "1 0 0")), 1):
        parts.append(_box_urdf(name, finger_mass, boxes[k, 0], boxes[k, 1]))
        parts.append(
            f"""  <joint name="{name}_joint" type="prismatic">
    <parent link="palm"/><child link="{name}"/><origin xyz="0 0 0"/><axis xyz="{axis}"/>
    <limit lower="0" upper="{gripper.max_width / 2:.6f}" effort="{config.finger_force:.3f}"
           velocity="{max(config.closing_speed, 0.1):.3f}"/>
  </joint>
"""
        )
    parts.append("</robot>\n")
    return "".join(parts)


# --------------------------------------------------------------------------------------------
# the checker
# --------------------------------------------------------------------------------------------


def _pose_to_pb(pose: np.ndarray) -> tuple[list[float], list[float]]:
    """4x4 -> (position, quaternion xyzw) lists."""
    return list(map(float, pose[:3, 3])), list(
        map(float, Rotation.from_matrix(pose[:3, :3]).as_quat())
    )


def _pb_to_pose(pos: Sequence[float], quat: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quat).as_matrix()
    T[:3, 3] = pos
    return T


def _check_rigid(pose: np.ndarray, name: str) -> None:
    R = pose[..., :3, :3]
    eye = np.broadcast_to(np.eye(3), R.shape)
    if not np.allclose(R @ np.swapaxes(R, -1, -2), eye, atol=1e-4) or np.any(np.linalg.det(R) < 0):
        raise ValueError(f"{name} must hold rigid transforms (orthonormal rotation, det +1)")


class PhysicsGraspChecker:
    """Checks grasps by simulation in one PyBullet DIRECT client. Use as a context manager.

    >>> with PhysicsGraspChecker() as checker:  # doctest: +SKIP
    ...     outcomes = checker.check(mesh, np.eye(4), grasp_poses, widths)
    """

    LEFT, RIGHT = 0, 1  # finger link / joint indices of the hand

    def __init__(
        self, config: PhysicsConfig | None = None, gripper: PandaGripper | None = None
    ) -> None:
        self.config = config if config is not None else PhysicsConfig()
        self.gripper = gripper if gripper is not None else PandaGripper()
        self._client = pb.connect(pb.DIRECT)
        if self._client < 0:
            raise RuntimeError("could not connect to PyBullet (DIRECT)")
        self._tmp = tempfile.mkdtemp(prefix="scenegrasp_physics_")
        self._hand_path = os.path.join(self._tmp, "panda_hand.urdf")
        Path(self._hand_path).write_text(hand_urdf(self.gripper, self.config))
        self._models: dict[str, _ObjectModel] = {}

    # -- lifetime ---------------------------------------------------------------------------
    def close(self) -> None:
        if self._client is not None and self._client >= 0:
            try:
                pb.disconnect(physicsClientId=self._client)
            except pb.error:
                pass
            self._client = -1
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> PhysicsGraspChecker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # best effort; close() is the API
        try:
            self.close()
        except Exception:
            pass

    # -- object model -----------------------------------------------------------------------
    def _object_model(self, mesh: trimesh.Trimesh) -> _ObjectModel:
        key = _decomposition_key(mesh.vertices, mesh.faces, self.config)
        model = self._models.get(key)
        if model is not None:
            return model
        hulls = convex_decomposition(mesh, self.config, client=self._client)
        hull_volumes = np.array([max(h.volume, 0.0) for h in hulls])
        if mesh.is_watertight and mesh.volume > 1e-12:
            volume, com = float(mesh.volume), np.asarray(mesh.center_mass, dtype=np.float64)
        elif hull_volumes.sum() > 1e-12:
            volume = float(hull_volumes.sum())  # overlaps of hulls ignored
            centres = np.array([h.center_mass for h in hulls])
            com = hull_volumes @ centres / hull_volumes.sum()
        else:
            raise ValueError("object mesh has no volume (flat or open): cannot simulate it")
        path = Path(self._tmp) / f"{key}.obj"
        _write_hulls_obj(path, [(h.vertices, h.faces) for h in hulls])
        model = _ObjectModel(str(path), len(hulls), volume, com)
        self._models[key] = model
        return model

    def object_mass(self, mesh: trimesh.Trimesh) -> float:
        """Mass (kg) the object gets: volume x density clamped to ``config.mass_range``."""
        lo, hi = self.config.mass_range
        return float(np.clip(self._object_model(mesh).volume * self.config.density, lo, hi))

    # -- public -----------------------------------------------------------------------------
    def check(
        self,
        mesh: trimesh.Trimesh,
        object_pose: np.ndarray,
        grasp_poses: np.ndarray,
        widths: np.ndarray | float,
    ) -> list[GraspOutcome]:
        """Simulate every grasp on the object, each in a freshly reset world.

        Args:
            mesh: the object at metric scale (metres), in its own frame.
            object_pose: (4, 4) mesh frame -> world.
            grasp_poses: (G, 4, 4) or (4, 4) grasp frames -> world (z = approach, x = closing
                direction, origin at the gripper base, see :func:`scenegrasp.gripper.grasp_pose`).
            widths: (G,) or scalar, grasp widths (m); the hand opens to
                ``min(width + open_margin, w_max)``.
        Returns:
            G outcomes, in order.
        """
        if self._client < 0:
            raise RuntimeError("PhysicsGraspChecker is closed")
        if not isinstance(mesh, trimesh.Trimesh):
            raise TypeError(f"mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
        object_pose = np.asarray(object_pose, dtype=np.float64)
        if object_pose.shape != (4, 4):
            raise ValueError(f"object_pose must be (4, 4), got {object_pose.shape}")
        _check_rigid(object_pose, "object_pose")
        poses = np.asarray(grasp_poses, dtype=np.float64)
        if poses.shape == (4, 4):
            poses = poses[None]
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise ValueError(f"grasp_poses must be (G, 4, 4), got {poses.shape}")
        _check_rigid(poses, "grasp_poses")
        w = np.broadcast_to(np.asarray(widths, dtype=np.float64), (len(poses),))
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("widths must be finite and >= 0")
        model = self._object_model(mesh)
        mass = self.object_mass(mesh)
        return [
            self._run_one(model, mass, object_pose, poses[i], float(w[i]))
            for i in range(len(poses))
        ]

    # -- simulation -------------------------------------------------------------------------
    def _setup_world(self, model: _ObjectModel, mass: float, object_pose: np.ndarray) -> int:
        c, cfg = self._client, self.config
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=cfg.time_step,
            numSubSteps=cfg.sub_steps,
            numSolverIterations=cfg.solver_iterations,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        pb.setGravity(0, 0, 0, physicsClientId=c)
        shape = pb.createCollisionShape(
            pb.GEOM_MESH,
            fileName=model.obj_path,
            collisionFramePosition=list(map(float, -model.com)),
            physicsClientId=c,
        )
        if shape < 0:
            raise RuntimeError(f"PyBullet could not load the object's hulls from {model.obj_path}")
        com_world = object_pose[:3, :3] @ model.com + object_pose[:3, 3]
        body_pose = object_pose.copy()
        body_pose[:3, 3] = com_world
        pos, quat = _pose_to_pb(body_pose)
        obj = pb.createMultiBody(
            baseMass=mass,
            baseCollisionShapeIndex=shape,
            basePosition=pos,
            baseOrientation=quat,
            physicsClientId=c,
        )
        pb.changeDynamics(
            obj, -1, lateralFriction=cfg.object_friction, rollingFriction=0.0,
            spinningFriction=0.0, linearDamping=0.0, angularDamping=0.0, physicsClientId=c,
        )  # fmt: skip
        return obj

    def _load_hand(self, pose: np.ndarray, open_width: float) -> tuple[int, int]:
        c, cfg = self._client, self.config
        pos, quat = _pose_to_pb(pose)
        hand = pb.loadURDF(self._hand_path, pos, quat, useFixedBase=False, physicsClientId=c)
        for j in (self.LEFT, self.RIGHT):
            pb.resetJointState(hand, j, open_width / 2.0, physicsClientId=c)
            pb.setJointMotorControl2(
                hand, j, pb.VELOCITY_CONTROL, targetVelocity=0.0, force=cfg.finger_force,
                physicsClientId=c,
            )  # fmt: skip
            pb.changeDynamics(
                hand, j, lateralFriction=cfg.pad_friction,
                spinningFriction=cfg.pad_spinning_friction, physicsClientId=c,
            )  # fmt: skip
        pb.changeDynamics(hand, -1, lateralFriction=cfg.pad_friction, physicsClientId=c)
        if cfg.finger_coupling_force > 0:  # Panda fingers are mechanically coupled (mimic)
            gear = pb.createConstraint(
                hand, self.LEFT, hand, self.RIGHT, pb.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0],
                physicsClientId=c,
            )  # fmt: skip
            pb.changeConstraint(
                gear, gearRatio=-1, maxForce=cfg.finger_coupling_force, physicsClientId=c
            )
        cid = pb.createConstraint(
            hand, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos, childFrameOrientation=quat,
            physicsClientId=c,
        )  # fmt: skip
        pb.changeConstraint(cid, pos, quat, maxForce=cfg.hand_max_force, physicsClientId=c)
        return hand, cid

    def _penetration(self, hand: int, obj: int) -> float:
        """Deepest hand-object overlap (m, >= 0) in the current configuration."""
        pb.performCollisionDetection(physicsClientId=self._client)
        pts = pb.getClosestPoints(hand, obj, 0.0, physicsClientId=self._client)
        return max((-p[8] for p in pts), default=0.0)

    def _finger_contacts(self, hand: int, obj: int) -> tuple[bool, bool]:
        c, tol = self._client, self.config.contact_tol
        return tuple(  # type: ignore[return-value]
            len(pb.getClosestPoints(hand, obj, tol, linkIndexA=j, physicsClientId=c)) > 0
            for j in (self.LEFT, self.RIGHT)
        )

    def _opening(self, hand: int) -> float:
        c = self._client
        return sum(pb.getJointState(hand, j, physicsClientId=c)[0] for j in (self.LEFT, self.RIGHT))

    def _run_one(
        self, model: _ObjectModel, mass: float, object_pose: np.ndarray, pose: np.ndarray,
        width: float,
    ) -> GraspOutcome:  # fmt: skip
        c, cfg, dt = self._client, self.config, self.config.time_step
        obj = self._setup_world(model, mass, object_pose)
        open_width = min(width + cfg.open_margin, self.gripper.max_width)
        hand, cid = self._load_hand(pose, open_width)
        obj_start = _pb_to_pose(*pb.getBasePositionAndOrientation(obj, physicsClientId=c))
        sim_time = 0.0

        def displacement() -> tuple[tuple[float, float, float], float]:
            now = _pb_to_pose(*pb.getBasePositionAndOrientation(obj, physicsClientId=c))
            dR = now[:3, :3] @ obj_start[:3, :3].T
            angle = float(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
            d = now[:3, 3] - obj_start[:3, 3]
            return (float(d[0]), float(d[1]), float(d[2])), angle

        def object_in_hand() -> np.ndarray:
            h = _pb_to_pose(*pb.getBasePositionAndOrientation(hand, physicsClientId=c))
            o = _pb_to_pose(*pb.getBasePositionAndOrientation(obj, physicsClientId=c))
            return np.linalg.inv(h) @ o

        def outcome(result: GraspResult, slip: float | None = None) -> GraspOutcome:
            d, r = displacement()
            return GraspOutcome(
                result, float(np.linalg.norm(d)), r, slip, self._opening(hand), sim_time, d
            )

        if self._penetration(hand, obj) > cfg.start_penetration_tol:
            return outcome(GraspResult.COLLISION_AT_START)

        # close (gravity off), stop once both fingers have stalled
        for j in (self.LEFT, self.RIGHT):
            pb.setJointMotorControl2(
                hand, j, pb.VELOCITY_CONTROL, targetVelocity=-cfg.closing_speed,
                force=cfg.finger_force, physicsClientId=c,
            )  # fmt: skip
        n_close = max(1, round(cfg.close_time / dt))
        check_every = max(1, round(0.02 / dt))
        for k in range(n_close):
            pb.stepSimulation(physicsClientId=c)
            sim_time += dt
            if k % check_every == check_every - 1 and k * dt > 0.05:
                vel = [pb.getJointState(hand, j, physicsClientId=c)[1] for j in (0, 1)]
                if max(abs(v) for v in vel) < 0.05 * cfg.closing_speed:
                    break
        for _ in range(round(cfg.settle_time / dt)):
            pb.stepSimulation(physicsClientId=c)
            sim_time += dt
        if not all(self._finger_contacts(hand, obj)):
            return outcome(GraspResult.NO_CONTACT_AFTER_CLOSE)
        rel0 = object_in_hand()

        # gravity on; lift, shake, hold: move the constraint's pivot along a smooth trajectory
        g = cfg.gravity * np.asarray(cfg.gravity_direction) / np.linalg.norm(cfg.gravity_direction)
        pb.setGravity(*map(float, g), physicsClientId=c)
        up, p0, R0 = cfg.up, pose[:3, 3].copy(), pose[:3, :3].copy()
        n_lift = round(cfg.lift_time / dt)
        n_shake = (
            round(cfg.shake_cycles / cfg.shake_frequency / dt) if cfg.shake_frequency > 0 else 0
        )
        n_hold = round(cfg.hold_time / dt)
        omega = 2 * math.pi * cfg.shake_frequency
        for k in range(n_lift + n_shake + n_hold):
            if k < n_lift:
                s = 0.5 - 0.5 * math.cos(math.pi * (k + 1) / n_lift)
                pos, R = p0 + up * cfg.lift_height * s, R0
            elif k < n_lift + n_shake:
                # smooth envelope (zero value and slope at both ends) x oscillation: vertical
                # translation and a wobble about the hand's own x and y axes (90 deg apart)
                t = (k - n_lift + 1) * dt
                env = math.sin(math.pi * (k - n_lift + 1) / n_shake) ** 2
                osc_s, osc_c = env * math.sin(omega * t), env * math.cos(omega * t)
                pos = p0 + up * (cfg.lift_height + cfg.shake_translation * osc_s)
                rot = [cfg.shake_rotation * osc_s, cfg.shake_rotation * osc_c, 0.0]
                R = R0 @ Rotation.from_rotvec(rot).as_matrix()
            else:
                pos, R = p0 + up * cfg.lift_height, R0
            quat = Rotation.from_matrix(R).as_quat()
            pb.changeConstraint(
                cid, list(map(float, pos)), list(map(float, quat)), maxForce=cfg.hand_max_force,
                physicsClientId=c,
            )  # fmt: skip
            pb.stepSimulation(physicsClientId=c)
            sim_time += dt
            if cfg.early_exit and k % check_every == check_every - 1:
                if not any(self._finger_contacts(hand, obj)):
                    slip = float(np.linalg.norm(object_in_hand()[:3, 3] - rel0[:3, 3]))
                    return outcome(GraspResult.DROPPED, slip)
        slip = float(np.linalg.norm(object_in_hand()[:3, 3] - rel0[:3, 3]))
        held = all(self._finger_contacts(hand, obj))
        return outcome(GraspResult.HELD if held else GraspResult.DROPPED, slip)


# --------------------------------------------------------------------------------------------
# parallel runs
# --------------------------------------------------------------------------------------------

_WORKER: PhysicsGraspChecker | None = None


def _worker_init(config: PhysicsConfig, gripper: PandaGripper) -> None:
    global _WORKER
    _WORKER = PhysicsGraspChecker(config, gripper)


def _worker_run(job: PhysicsJob) -> list[GraspOutcome]:
    if _WORKER is None:
        raise RuntimeError("physics worker process was not initialised")
    return _WORKER.check(job.mesh(), job.object_pose, job.grasp_poses, job.widths)


def check_grasps_parallel(
    jobs: Sequence[PhysicsJob],
    workers: int = 2,
    config: PhysicsConfig | None = None,
    gripper: PandaGripper | None = None,
    start_method: str = "spawn",
) -> list[list[GraspOutcome]]:
    """Run many objects' grasps in a process pool, one PyBullet client per worker process.

    One job (= one object) is the unit of work, so a decomposition is computed once per job and
    worker (set ``config.cache_dir`` to share decompositions between workers and runs). Results
    are in job order and identical to a serial run. ``workers <= 1`` runs in this process.
    ``start_method``: "spawn" (default; safe next to torch / threads) or "fork"/"forkserver";
    with "spawn" a calling script needs the usual ``if __name__ == "__main__":`` guard.
    """
    config = config if config is not None else PhysicsConfig()
    gripper = gripper if gripper is not None else PandaGripper()
    jobs = list(jobs)
    if not jobs:
        return []
    if workers <= 1 or len(jobs) == 1:
        with PhysicsGraspChecker(config, gripper) as checker:
            return [checker.check(j.mesh(), j.object_pose, j.grasp_poses, j.widths) for j in jobs]
    ctx = mp.get_context(start_method)
    initializer, initargs = with_parent_watch(_worker_init, (config, gripper))
    with ctx.Pool(min(workers, len(jobs)), initializer=initializer, initargs=initargs) as pool:
        return pool.map(_worker_run, jobs, chunksize=1)


# --------------------------------------------------------------------------------------------
# checking labels
# --------------------------------------------------------------------------------------------


def y_up_to_z_up() -> np.ndarray:
    """(4, 4) rotation taking the canonical frame (y up, REFERENCE section 2) to a z-up world."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # y -> z, z -> -y
    return T


def _random_perpendicular(b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(N, 3) random unit vectors perpendicular to the unit rows of ``b`` (N, 3)."""
    out = np.empty_like(b)
    for i, bi in enumerate(b):
        while True:
            v = rng.normal(size=3)
            v -= v.dot(bi) * bi
            n = np.linalg.norm(v)
            if n > 1e-6:
                out[i] = v / n
                break
    return out


def label_grasp_poses(
    labels: GraspLabels, indices: np.ndarray, rng: np.random.Generator, w_max: float, d0: float
) -> tuple[np.ndarray, np.ndarray]:
    """Grasp poses (K, 4, 4) in the object's metric canonical frame and widths (K,) of labels.

    Points without a usable approach (zero, or parallel to the baseline) get a random approach
    perpendicular to the baseline; points without a width (no opposite contact) get ``w_max``.
    """
    idx = np.asarray(indices, dtype=np.int64)
    contacts = labels.metric_contacts()[idx]
    b = labels.baseline[idx].astype(np.float64)
    bn = np.linalg.norm(b, axis=1, keepdims=True)
    if np.any(bn < 1e-9):
        raise ValueError("some selected labels have a zero baseline")
    b = b / bn
    a = labels.approach[idx].astype(np.float64)
    a_perp = a - np.sum(a * b, axis=1, keepdims=True) * b
    bad = np.linalg.norm(a_perp, axis=1) < 1e-3
    if np.any(bad):
        a[bad] = _random_perpendicular(b[bad], rng)
    w = labels.width[idx].astype(np.float64)
    w = np.where(w > 1e-6, w, w_max)
    return grasp_pose(contacts, a, b, w, d0=d0), w


def check_labels(
    mesh_canonical: trimesh.Trimesh,
    labels: GraspLabels,
    n_positive: int,
    n_negative: int,
    rng: np.random.Generator,
    config: PhysicsConfig | None = None,
    object_pose: np.ndarray | None = None,
    checker: PhysicsGraspChecker | None = None,
) -> dict[str, Any]:
    """Physics check of a sample of one object-scale's dense labels.

    Samples up to ``n_positive`` points labelled successful and ``n_negative`` labelled not,
    builds their grasps (:func:`label_grasp_poses`) on ``mesh_canonical * labels.scale``, placed at
    ``object_pose`` (default :func:`y_up_to_z_up`: canonical y along world up), and simulates them.

    ``checker``: reuse an open checker (its config wins over ``config``); else one is opened
    and closed here.

    Returns:
        ``positives_held``, ``positives_total``, ``negatives_failed``, ``negatives_total`` (ints),
        ``positive_reasons`` / ``negative_reasons`` (reason code -> count) and ``seconds``.
    """
    if n_positive < 0 or n_negative < 0:
        raise ValueError("n_positive and n_negative must be >= 0")
    own = checker is None
    checker = checker if checker is not None else PhysicsGraspChecker(config)
    gr = checker.gripper
    pose = y_up_to_z_up() if object_pose is None else np.asarray(object_pose, dtype=np.float64)
    mesh = mesh_canonical.copy()
    mesh.apply_scale(labels.scale)
    pos_idx = np.flatnonzero(labels.success)
    neg_idx = np.flatnonzero(~labels.success)
    pos_idx = rng.choice(pos_idx, size=min(n_positive, len(pos_idx)), replace=False)
    neg_idx = rng.choice(neg_idx, size=min(n_negative, len(neg_idx)), replace=False)
    t0 = time.perf_counter()
    results: dict[str, list[GraspOutcome]] = {}
    try:
        for name, idx in (("positive", pos_idx), ("negative", neg_idx)):
            if len(idx) == 0:
                results[name] = []
                continue
            poses, widths = label_grasp_poses(labels, idx, rng, gr.max_width, gr.d0)
            results[name] = checker.check(mesh, pose, pose @ poses, widths)
    finally:
        if own:
            checker.close()
    pos, neg = results["positive"], results["negative"]
    return {
        "positives_held": sum(o.held for o in pos),
        "positives_total": len(pos),
        "negatives_failed": sum(not o.held for o in neg),
        "negatives_total": len(neg),
        "positive_reasons": dict(Counter(o.reason for o in pos)),
        "negative_reasons": dict(Counter(o.reason for o in neg)),
        "seconds": time.perf_counter() - t0,
    }


def config_dict(config: PhysicsConfig) -> dict[str, Any]:
    """The config as a plain dict (for logs and label metadata)."""
    return asdict(config)
