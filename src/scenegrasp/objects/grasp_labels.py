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

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scenegrasp.utils.io import atomic_path

__all__ = ["LABEL_FORMAT_VERSION", "GraspLabels"]

LABEL_FORMAT_VERSION = 1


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
        meta = {"format_version": LABEL_FORMAT_VERSION, **self.meta}
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(
                fh,
                points=self.points.astype(np.float32),
                normals=self.normals.astype(np.float32),
                success=self.success.astype(bool),
                approach=self.approach.astype(np.float32),
                baseline=self.baseline.astype(np.float32),
                width=self.width.astype(np.float32),
                width_bin=self.width_bin.astype(np.int8),
                free_angles=self.free_angles.astype(np.int16),
                scale=np.float64(self.scale),
                meta=np.array(json.dumps(meta)),
            )

    @classmethod
    def load(cls, path: str | os.PathLike) -> GraspLabels:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"grasp label file not found: {path}")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except Exception as exc:  # zipfile/ValueError: corrupt or truncated
            raise ValueError(f"grasp label file {path} is corrupt or unreadable: {exc}") from exc
        missing = {
            "points", "normals", "success", "approach", "baseline", "width",
            "width_bin", "free_angles", "scale", "meta",
        } - set(data)  # fmt: skip
        if missing:
            raise ValueError(f"grasp label file {path} lacks keys {sorted(missing)}")
        meta = json.loads(str(data["meta"]))
        version = meta.get("format_version")
        if version != LABEL_FORMAT_VERSION:
            raise ValueError(
                f"grasp label file {path} has format version {version}, "
                f"this scenegrasp reads {LABEL_FORMAT_VERSION}"
            )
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
