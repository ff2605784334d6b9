"""The prediction file's format: version, keys, per-key shapes and dtypes, class ids, the error type."""

from __future__ import annotations

import numpy as np

from scenegrasp.config import ScenegraspError
from scenegrasp.objects.categories import CATEGORIES

FORMAT_VERSION = 1

KIND = "scenegrasp.predictions"

#: max |R^T R - I| of an accepted rotation (object and grasp rotations)
ROTATION_TOL = 1e-4

#: the predictable classes (1..6)
CLASS_IDS: tuple[int, ...] = tuple(c.nocs_id for c in CATEGORIES.values())

_OBJECT_KEYS = ("class_id", "score", "rotation", "translation", "scale", "size")

_SHAPES: dict[str, tuple[str, tuple[int, ...], str]] = {
    # key: (length key, trailing shape, dtype kind: i int, f float, U str)
    "frame_ids": ("F", (), "U"),
    "object_frame": ("O", (), "i"),
    "class_id": ("O", (), "i"),
    "score": ("O", (), "f"),
    "rotation": ("O", (3, 3), "f"),
    "translation": ("O", (3,), "f"),
    "scale": ("O", (), "f"),
    "size": ("O", (3,), "f"),
    "point_object": ("N", (), "i"),
    "points": ("N", (3,), "f"),
    "canonical_point_object": ("M", (), "i"),
    "points_canonical": ("M", (3,), "f"),
    "grasp_object": ("G", (), "i"),
    "grasp_poses": ("G", (4, 4), "f"),
    "grasp_widths": ("G", (), "f"),
    "grasp_scores": ("G", (), "f"),
}


_DTYPES = {
    "object_frame": np.int64, "class_id": np.int64, "score": np.float64,
    "rotation": np.float64, "translation": np.float64, "scale": np.float64, "size": np.float64,
    "point_object": np.int64, "points": np.float32, "canonical_point_object": np.int64,
    "points_canonical": np.float32, "grasp_object": np.int64, "grasp_poses": np.float32,
    "grasp_widths": np.float32, "grasp_scores": np.float32,
}  # fmt: skip


class PredictionFormatError(ScenegraspError, ValueError):
    """Predictions that cannot be evaluated (bad file, shapes, values, frames)."""


_EXPECTED = (
    "expected a scenegrasp predictions .npz (written by PredictionSet.save or scenegrasp "
    "predict): write it again"
)
