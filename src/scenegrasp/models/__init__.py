"""Networks: components (PointNet encoder, shape-grasp decoder, ...) and the models built from them.

Stage 1 is :class:`~scenegrasp.models.shape_grasp_ae.ShapeGraspAE`, the scale-based shape-grasp
auto-encoder whose decoder the scene network of stage 2 reuses.
"""

from scenegrasp.models.shape_grasp_ae import ShapeGraspAE, ShapeGraspAEConfig, ShapeGraspOutput

__all__ = ["ShapeGraspAE", "ShapeGraspAEConfig", "ShapeGraspOutput"]
