"""The physics check's settings, outcomes and jobs (docs/data_engine.md#the-physics-grasp-check)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from enum import Enum
from typing import Any, Literal

import numpy as np
import trimesh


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


def config_dict(config: PhysicsConfig) -> dict[str, Any]:
    """The config as a plain dict (for logs and label metadata)."""
    return asdict(config)
