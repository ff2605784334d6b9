"""The floating Panda hand as a URDF: palm box and two prismatic fingers."""

from __future__ import annotations

import numpy as np

from scenegrasp.grasps.physics.config import PhysicsConfig
from scenegrasp.gripper import PandaGripper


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
