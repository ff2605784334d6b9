"""scenegrasp: one RGB-D image in; every object's class, 6-DoF pose, scale, 3D shape and dense grasps out."""

__version__ = "0.1.0"
