"""The dense grasp labels of one object at one metric scale, and their on-disk format.

File format (``.npz``, version 1), one file per (object instance, scale):

============  ==========  ========================================================================
key           shape/dtype meaning
============  ==========  ========================================================================
points        (N,3) f4    surface points in the canonical frame (unit bbox diagonal)
normals       (N,3) f4    outward unit surface normals at ``points``
success       (N,) bool   gs: a collision-free antipodal grasp exists at this point
approach      (N,3) f4    a: approach direction (canonical frame axes); zeros where not success
baseline      (N,3) f4    b: closing direction, = -normal
width         (N,) f4     gw: metric distance to the opposite contact (m); 0 where no contact
width_bin     (N,) i1     index of ``width`` in the gripper's width bins (-1 where no contact)
free_angles   (N,) i2     number of collision-free approach angles out of ``n_approaches``
scale         () f8       metric scale s (bbox diagonal, metres)
meta          () str      JSON: format version, category, instance id, labeller settings
============  ==========  ========================================================================

A contact point ``p`` in metres is ``scale * points``; grasp poses follow
:func:`scenegrasp.gripper.grasp_pose` with that contact.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scenegrasp.utils.versioned_npz import read_versioned_npz, write_versioned_npz

__all__ = ["LABEL_FORMAT_VERSION", "GraspLabels"]

LABEL_FORMAT_VERSION = 1
_KEYS = ("points", "normals", "success", "approach", "baseline", "width", "width_bin",
         "free_angles", "scale")  # fmt: skip


@dataclass
class GraspLabels:
    points: np.ndarray  # (N, 3) canonical
    normals: np.ndarray  # (N, 3)
    success: np.ndarray  # (N,) bool
    approach: np.ndarray  # (N, 3)
    baseline: np.ndarray  # (N, 3)
    width: np.ndarray  # (N,) metres
    width_bin: np.ndarray  # (N,) int, -1 = no contact
    free_angles: np.ndarray  # (N,) int
    scale: float
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.points)
        for name in ("normals", "approach", "baseline"):
            if getattr(self, name).shape != (n, 3):
                raise ValueError(
                    f"{name} must have shape ({n}, 3), got {getattr(self, name).shape}"
                )
        for name in ("success", "width", "width_bin", "free_angles"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {getattr(self, name).shape}")
        if not self.scale > 0:
            raise ValueError(f"scale must be positive, got {self.scale}")

    @property
    def graspable_fraction(self) -> float:
        return float(np.mean(self.success)) if len(self.success) else 0.0

    def metric_contacts(self) -> np.ndarray:
        """(N, 3) contact points in metres, object-centred canonical axes."""
        return self.points.astype(np.float64) * self.scale

    def save(self, path: str | os.PathLike) -> None:
        """Write atomically (temp file in the same folder, then rename)."""
        arrays = {
            "points": self.points.astype(np.float32),
            "normals": self.normals.astype(np.float32),
            "success": self.success.astype(bool),
            "approach": self.approach.astype(np.float32),
            "baseline": self.baseline.astype(np.float32),
            "width": self.width.astype(np.float32),
            "width_bin": self.width_bin.astype(np.int8),
            "free_angles": self.free_angles.astype(np.int16),
            "scale": np.float64(self.scale),
        }
        write_versioned_npz(path, arrays, {**self.meta, "format_version": LABEL_FORMAT_VERSION})

    @classmethod
    def load(cls, path: str | os.PathLike) -> GraspLabels:
        data, meta = read_versioned_npz(path, "grasp label file", _KEYS, LABEL_FORMAT_VERSION)
        return cls(
            points=data["points"],
            normals=data["normals"],
            success=data["success"].astype(bool),
            approach=data["approach"],
            baseline=data["baseline"],
            width=data["width"],
            width_bin=data["width_bin"].astype(np.int64),
            free_angles=data["free_angles"].astype(np.int64),
            scale=float(data["scale"]),
            meta=meta,
        )
