"""Building blocks of the models: plain ``nn.Module`` s with tensor shapes in their docstrings."""

from scenegrasp.models.components.pointnet import PointNetEncoder
from scenegrasp.models.components.shape_grasp_decoder import (
    ShapeGraspDecoder,
    ShapeGraspOutput,
    gram_schmidt,
)

__all__ = ["PointNetEncoder", "ShapeGraspDecoder", "ShapeGraspOutput", "gram_schmidt"]
