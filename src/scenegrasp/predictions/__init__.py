"""The prediction format: what any method writes so that :mod:`scenegrasp.evaluation` can score it.

The format, field by field: docs/evaluation.md#the-prediction-format.
"""

from scenegrasp.predictions.format import FORMAT_VERSION, KIND, ROTATION_TOL, PredictionFormatError
from scenegrasp.predictions.records import (
    FramePrediction,
    Grasps,
    PredictedObject,
    PredictionSet,
    align_frames,
    extra_frames,
    load_predictions,
    missing_frames,
    save_predictions,
)
from scenegrasp.predictions.validation import validate_objects

__all__ = [
    "FORMAT_VERSION",
    "KIND",
    "ROTATION_TOL",
    "FramePrediction",
    "Grasps",
    "PredictedObject",
    "PredictionFormatError",
    "PredictionSet",
    "align_frames",
    "extra_frames",
    "load_predictions",
    "missing_frames",
    "save_predictions",
    "validate_objects",
]
