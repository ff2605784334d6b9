"""Physics check of parallel-jaw grasps in PyBullet (DIRECT mode): close, lift, shake, still held?

The protocol: docs/data_engine.md#the-physics-grasp-check.
"""

from scenegrasp.grasps.physics.checker import PhysicsGraspChecker
from scenegrasp.grasps.physics.config import (
    GraspOutcome,
    GraspResult,
    PhysicsConfig,
    PhysicsJob,
    config_dict,
)
from scenegrasp.grasps.physics.decomposition import convex_decomposition
from scenegrasp.grasps.physics.hand import hand_urdf
from scenegrasp.grasps.physics.labels import check_labels, label_grasp_poses, y_up_to_z_up
from scenegrasp.grasps.physics.parallel import check_grasps_parallel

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
