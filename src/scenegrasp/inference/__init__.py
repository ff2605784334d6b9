"""Inference: the trained two-stage model on one RGB-D image (REFERENCE sections 1, 5).

* :mod:`scenegrasp.inference.predictor`: :class:`Predictor` (checkpoints -> objects with pose,
  shape and grasps in the camera frame) and :func:`to_frame_prediction` (the evaluation format);
* :mod:`scenegrasp.inference.overlay`: the 2D overlay (PNG) and the 3D scene (GLB);
* :mod:`scenegrasp.tasks.predict`: the ``scenegrasp predict`` command.
"""

from scenegrasp.inference.predictor import (
    InferenceObject,
    InputError,
    Predictor,
    TrainingCamera,
    prepare_depth,
    to_frame_prediction,
)

__all__ = [
    "InferenceObject",
    "InputError",
    "Predictor",
    "TrainingCamera",
    "prepare_depth",
    "to_frame_prediction",
]
