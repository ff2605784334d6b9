"""Stage 2: SceneGrasp-Net, the scene network (REFERENCE section 5), and its decoding.

- :mod:`~scenegrasp.models.scene_net.network`: :class:`SceneGraspNet`, its config and presets;
- :mod:`~scenegrasp.models.scene_net.backbone`: stems, ResNet trunk, FPN;
- :mod:`~scenegrasp.models.scene_net.heads`: semantic-FPN heads and the pose channel layout;
- :mod:`~scenegrasp.encoding.rotation`: rotation channels <-> rotation matrices;
- :mod:`~scenegrasp.models.scene_net.flops`: FLOP counting by forward hooks.
"""

from scenegrasp.encoding.rotation import rotation_channels, rotation_from_output
from scenegrasp.models.scene_net.flops import FlopCount, count_flops
from scenegrasp.models.scene_net.heads import PoseParts, pose_channels, split_pose
from scenegrasp.models.scene_net.network import (
    OUTPUT_KEYS,
    PRESETS,
    SIZE_DIVISOR,
    SceneGraspNet,
    SceneGraspNetConfig,
    check_scene_inputs,
    preset_config,
)

__all__ = [
    "OUTPUT_KEYS",
    "PRESETS",
    "SIZE_DIVISOR",
    "FlopCount",
    "PoseParts",
    "SceneGraspNet",
    "SceneGraspNetConfig",
    "check_scene_inputs",
    "count_flops",
    "pose_channels",
    "preset_config",
    "rotation_channels",
    "rotation_from_output",
    "split_pose",
]
