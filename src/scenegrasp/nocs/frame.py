"""One RGB-D frame in memory, with its instances: what the NOCS-layout reader returns and writer takes.

Conventions (REFERENCE section 2):

* images are ``H x W``; ``color`` is RGB (the files are BGR on disk, the reader converts);
* ``depth`` is the z-depth in **metres**, float32, ``0`` where the sensor has no reading;
* ``mask`` holds per-pixel instance ids (uint8), :data:`BACKGROUND_ID` (255) where no instance;
* ``coord`` is the NOCS map: per pixel the canonical coordinates of the surface point, in
  ``[-0.5, 0.5]^3`` (unit bounding-box diagonal, centred), float32, ``NaN`` off the instances;
* an instance's pose maps canonical points to camera points:
  ``p_cam = t + R @ (scale * p_canonical)`` (OpenCV camera axes: x right, y down, z forward),
  ``scale`` is the metric bounding-box diagonal (m), ``size`` the canonical tight-box extents
  (so the metric box is ``scale * size``; ``|size| = 1`` for a tight, unit-diagonal model).

An instance without a pose (NOCS CAMERA ships none) has ``rotation``, ``translation``, ``scale``
and ``size`` set to ``None``; :mod:`scenegrasp.nocs.pose_recovery` recovers them from the NOCS map
and the depth.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scenegrasp.geometry.transforms import similarity_matrix
from scenegrasp.objects.categories import ID_TO_CATEGORY

__all__ = ["BACKGROUND_ID", "NocsFrame", "NocsInstance"]

#: Mask value of pixels that belong to no instance (NOCS convention).
BACKGROUND_ID = 255


@dataclass
class NocsInstance:
    """One object of a frame: its identity and (optionally) its pose.

    Attributes:
        inst_id: the id of its pixels in ``mask`` (1..254).
        class_id: NOCS class id, 1..6, or 0 for a distractor.
        model_id: the mesh's id (ShapeNet model id, REAL model name, or ours).
        synset: ShapeNet synset of the mesh (``obj_models/<split>/<synset>/<model_id>``) or
            ``None`` for a REAL model (``obj_models/real_*/<model_id>.obj``).
        rotation: (3, 3) float64, orthonormal, det +1; canonical -> camera.
        translation: (3,) float64, metres, camera frame (the canonical origin).
        scale: bounding-box diagonal in metres.
        size: (3,) canonical tight-box extents (unit-diagonal units).
        handle_visible: for mugs, whether the handle is visible (decides the mug's symmetry in
            evaluation); ``None`` when unknown or not a mug.
        extra: anything else a source carries (e.g. our ``object_set_item``, ``scale_index``).
    """

    inst_id: int
    class_id: int
    model_id: str
    synset: str | None = None
    rotation: np.ndarray | None = None
    translation: np.ndarray | None = None
    scale: float | None = None
    size: np.ndarray | None = None
    handle_visible: bool | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not 0 <= int(self.inst_id) < BACKGROUND_ID:
            raise ValueError(f"inst_id must be in 0..254, got {self.inst_id}")
        if int(self.class_id) not in ID_TO_CATEGORY:
            raise ValueError(
                f"instance {self.inst_id}: unknown NOCS class id {self.class_id} "
                f"(valid: {sorted(ID_TO_CATEGORY)})"
            )
        self.inst_id, self.class_id = int(self.inst_id), int(self.class_id)
        posed = [v is not None for v in (self.rotation, self.translation, self.scale)]
        if any(posed) and not all(posed):
            raise ValueError(
                f"instance {self.inst_id}: rotation, translation and scale go together "
                "(all set or all None)"
            )
        if self.rotation is not None:
            R = np.asarray(self.rotation, dtype=np.float64)
            if R.shape != (3, 3) or not np.all(np.isfinite(R)):
                raise ValueError(f"instance {self.inst_id}: rotation must be a finite 3x3 matrix")
            if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
                raise ValueError(
                    f"instance {self.inst_id}: rotation is not orthonormal with det +1"
                )
            self.rotation = R
            t = np.asarray(self.translation, dtype=np.float64).reshape(-1)
            if t.shape != (3,) or not np.all(np.isfinite(t)):
                raise ValueError(f"instance {self.inst_id}: translation must be 3 finite numbers")
            self.translation = t
            scale = float(self.scale)  # type: ignore[arg-type]
            if not (np.isfinite(scale) and scale > 0):
                raise ValueError(f"instance {self.inst_id}: scale must be > 0, got {self.scale}")
            self.scale = scale
        if self.size is not None:
            size = np.asarray(self.size, dtype=np.float64).reshape(-1)
            if size.shape != (3,) or not np.all(size > 0):
                raise ValueError(f"instance {self.inst_id}: size must be 3 positive extents")
            self.size = size

    @property
    def category(self) -> str:
        return ID_TO_CATEGORY[self.class_id].name

    @property
    def has_pose(self) -> bool:
        return self.rotation is not None

    def pose_matrix(self) -> np.ndarray:
        """(4, 4) similarity ``[[s R, t], [0, 1]]`` mapping canonical to camera points."""
        if not self.has_pose:
            raise ValueError(f"instance {self.inst_id} ({self.model_id}) has no pose")
        return similarity_matrix(self.rotation, self.translation, self.scale)  # type: ignore[arg-type]

    def to_camera(self, canonical_points: np.ndarray) -> np.ndarray:
        """(..., 3) canonical points -> (..., 3) camera-frame points (metres)."""
        if not self.has_pose:
            raise ValueError(f"instance {self.inst_id} ({self.model_id}) has no pose")
        assert self.rotation is not None and self.translation is not None and self.scale is not None
        return self.translation + self.scale * (canonical_points @ self.rotation.T)


@dataclass
class NocsFrame:
    """One RGB-D frame (see the module docstring for units and conventions).

    Attributes:
        color: (H, W, 3) uint8 RGB.
        depth: (H, W) float32 metres, 0 = no reading (the sensor's, possibly noisy).
        mask: (H, W) uint8 instance ids, 255 = background.
        coord: (H, W, 3) float32 NOCS map, NaN off the instances; ``None`` if the source has none.
        intrinsics: (3, 3) float64 pinhole K.
        instances: the frame's objects, in meta-file order.
        depth_clean: (H, W) float32 noiseless depth (ours only; training targets), or ``None``.
        frame_id: ``<split>/<scene>/<index>`` for messages.
        extra: frame-level facts a source carries; ours: ``table_plane`` ``[nx, ny, nz, d]``
            (camera frame, unit normal pointing up out of the table: the table top is
            ``n . x = d``, solid where ``n . x < d``), ``cam_to_world`` (4, 4, world z up, the
            table top at ``z = 0``), ``dropped`` (objects the layout could not place).
    """

    color: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    coord: np.ndarray | None
    intrinsics: np.ndarray
    instances: list[NocsInstance]
    depth_clean: np.ndarray | None = None
    frame_id: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"frame {self.frame_id}: " if self.frame_id else ""
        if self.color.ndim != 3 or self.color.shape[2] != 3 or self.color.dtype != np.uint8:
            raise ValueError(f"{where}color must be (H, W, 3) uint8, got "
                             f"{self.color.shape} {self.color.dtype}")  # fmt: skip
        h, w = self.color.shape[:2]
        for name in ("depth", "mask", "depth_clean"):
            arr = getattr(self, name)
            if arr is not None and arr.shape != (h, w):
                raise ValueError(f"{where}{name} must be ({h}, {w}) like color, got {arr.shape}")
        if self.coord is not None and self.coord.shape != (h, w, 3):
            raise ValueError(f"{where}coord must be ({h}, {w}, 3), got {self.coord.shape}")
        K = np.asarray(self.intrinsics, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"{where}intrinsics must be a 3x3 matrix, got {K.shape}")
        self.intrinsics = K
        ids = [inst.inst_id for inst in self.instances]
        if len(set(ids)) != len(ids):
            raise ValueError(f"{where}duplicate instance ids {sorted(ids)}")

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W)."""
        return self.color.shape[0], self.color.shape[1]

    def instance(self, inst_id: int) -> NocsInstance:
        for inst in self.instances:
            if inst.inst_id == inst_id:
                return inst
        raise KeyError(f"frame {self.frame_id}: no instance with id {inst_id}")
