"""Scene-level ground-truth grasps: each object's dense labels, posed, free of the table and its neighbours.

An object's grasp labels (:class:`~scenegrasp.objects.grasp_labels.GraspLabels`, at the scale it was
placed at) are collision-free with the object itself and, with the labeller's support plane, with
a table under its base: the labeller chose each positive point's approach as the centre of its
longest run of free approach angles. In a scene that grasp may
hit the table or another object, so every positive grasp is tested again, with the labeller's
own gripper geometry, opening margin, approach path and clearance (read from the label file's
metadata), against

* the table top, the solid half-space below the world plane ``z = 0``, exactly; and
* every other object within reach (bounding spheres closer than ``reach``), as a signed
  distance grid of ``sdf_resolution`` cells along its longest side, with the grid's
  interpolation error added to the clearance: conservative, a kept grasp is free.

Kept grasps are written in the camera frame (for the coverage metric of the evaluation engine).
Only the labelled approach is re-tested, not the other free angles of the same point: a point
whose labelled approach is blocked in the scene is dropped, not re-aimed, so the scene set is
a subset of the object's labels (documented limitation; re-aiming would need each object's
self-collision field at the labeller's resolution).

File ``<idx>_grasps.npz`` (format version 1):

=============  ============  ===============================================================
key            shape/dtype   meaning
=============  ============  ===============================================================
poses          (G,4,4) f4    grasp poses in the camera frame (eq. 1 of the paper)
widths         (G,) f4       gripper width at the contact (m)
contacts       (G,3) f4      contact points in the camera frame (m)
inst_ids       (G,) u1       instance id (mask value) of the grasped object
point_index    (G,) i2       index of the point in the object's label file
meta           () str        JSON: format version, per instance {labelled, positives, kept}
=============  ============  ===============================================================
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scenegrasp.geometry.sdf import SDFGrid
from scenegrasp.geometry.transforms import similarity_matrix
from scenegrasp.grasps.collision import CollisionWorld
from scenegrasp.grasps.labeller import LabellerConfig, open_hand_collides
from scenegrasp.gripper import PandaGripper, grasp_pose
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.scenes.layout import ObjectPool, PlacedObject, SceneLayout
from scenegrasp.utils.versioned_npz import read_versioned_npz, write_versioned_npz

__all__ = ["SCENE_GRASPS_FORMAT_VERSION", "SceneGraspConfig", "SceneGrasps", "scene_grasps"]

SCENE_GRASPS_FORMAT_VERSION = 1


@dataclass
class SceneGraspConfig:
    enabled: bool = True
    sdf_resolution: int = 40  # neighbour distance grids (cells along the longest side)
    reach: float = 0.25  # m: neighbours farther than this from an object's sphere are ignored

    def __post_init__(self) -> None:
        if self.sdf_resolution < 8:
            raise ValueError(f"grasps.sdf_resolution must be >= 8, got {self.sdf_resolution}")
        if not self.reach > 0:
            raise ValueError(f"grasps.reach must be positive, got {self.reach}")


@dataclass
class SceneGrasps:
    """A frame's ground-truth grasps (see the module docstring for the fields)."""

    poses: np.ndarray  # (G, 4, 4)
    widths: np.ndarray  # (G,)
    contacts: np.ndarray  # (G, 3)
    inst_ids: np.ndarray  # (G,)
    point_index: np.ndarray  # (G,)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        g = len(self.poses)
        if self.poses.shape != (g, 4, 4) or self.contacts.shape != (g, 3):
            raise ValueError(f"poses must be (G, 4, 4) and contacts (G, 3), got "
                             f"{self.poses.shape}, {self.contacts.shape}")  # fmt: skip
        for name in ("widths", "inst_ids", "point_index"):
            if getattr(self, name).shape != (g,):
                raise ValueError(f"{name} must have shape ({g},), got {getattr(self, name).shape}")

    @classmethod
    def empty(cls) -> SceneGrasps:
        return cls(np.zeros((0, 4, 4)), np.zeros(0), np.zeros((0, 3)), np.zeros(0, np.uint8),
                   np.zeros(0, np.int16))  # fmt: skip

    def save(self, path: str | os.PathLike[str]) -> None:
        arrays = {
            "poses": self.poses.astype(np.float32),
            "widths": self.widths.astype(np.float32),
            "contacts": self.contacts.astype(np.float32),
            "inst_ids": self.inst_ids.astype(np.uint8),
            "point_index": self.point_index.astype(np.int16),
        }
        meta = {**self.meta, "format_version": SCENE_GRASPS_FORMAT_VERSION}
        write_versioned_npz(path, arrays, meta)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SceneGrasps:
        keys = ("poses", "widths", "contacts", "inst_ids", "point_index")
        data, meta = read_versioned_npz(path, "scene grasp file", keys, SCENE_GRASPS_FORMAT_VERSION)
        return cls(**{k: data[k] for k in keys}, meta=meta)

    def transformed(self, transform: np.ndarray) -> SceneGrasps:
        """The same grasps in another frame: ``transform`` (4, 4) rigid, old frame -> new."""
        T = np.asarray(transform, dtype=np.float64)
        return SceneGrasps(poses=T @ self.poses, widths=self.widths,
                           contacts=self.contacts @ T[:3, :3].T + T[:3, 3],
                           inst_ids=self.inst_ids, point_index=self.point_index,
                           meta=dict(self.meta))  # fmt: skip

    def subset(self, keep: np.ndarray) -> SceneGrasps:
        """The grasps selected by ``keep`` ((G,) bool or indices)."""
        return SceneGrasps(poses=self.poses[keep], widths=self.widths[keep],
                           contacts=self.contacts[keep], inst_ids=self.inst_ids[keep],
                           point_index=self.point_index[keep], meta=dict(self.meta))  # fmt: skip

    def of_instance(self, inst_id: int) -> np.ndarray:
        """(G_i,) indices of the grasps of one instance."""
        return np.nonzero(self.inst_ids == inst_id)[0]


@functools.lru_cache(maxsize=64)
def _labeller_config(settings_json: str) -> LabellerConfig:
    """The labeller settings a label file was made with (its ``meta["labeller"]``, as JSON)."""
    known = LabellerConfig.__dataclass_fields__
    settings = json.loads(settings_json)
    fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                              for k, v in settings.items() if k in known}  # fmt: skip
    return LabellerConfig(**fields)


class _GridCache:
    """Canonical distance grids of the pool's meshes, per process (LRU)."""

    def __init__(self, pool: ObjectPool, resolution: int) -> None:
        self.pool, self.resolution = pool, resolution
        self._grid = functools.lru_cache(maxsize=512)(self._build)

    def _build(self, key: tuple[str, str]) -> SDFGrid:
        mesh = self.pool._mesh(key)
        return SDFGrid.from_mesh(mesh, resolution=self.resolution)

    def __call__(self, obj: PlacedObject) -> SDFGrid:
        return self._grid((obj.category, obj.model_id))


@functools.lru_cache(maxsize=4096)
def _labels(path: str) -> GraspLabels:
    return GraspLabels.load(path)


class SceneGraspLabeller:
    """Turns a layout's object labels into the frame's collision-free grasps."""

    def __init__(self, pool: ObjectPool, config: SceneGraspConfig | None = None) -> None:
        self.pool = pool
        self.config = config or SceneGraspConfig()
        self._grids = _GridCache(pool, self.config.sdf_resolution)
        self.gripper = PandaGripper()

    def _world(self, layout: SceneLayout, index: int) -> CollisionWorld:
        obj = layout.objects[index]
        world = CollisionWorld().add_plane((0.0, 0.0, 1.0), 0.0)
        for j, other in enumerate(layout.objects):
            gap = np.linalg.norm(other.translation - obj.translation)
            if j != index and gap < (obj.scale + other.scale) / 2.0 + self.config.reach:
                world.add_grid(
                    self._grids(other).scaled(other.scale),
                    similarity_matrix(other.rotation, other.translation),
                )
        return world

    def object_grasps(self, layout: SceneLayout, index: int) -> dict[str, np.ndarray]:
        """World-frame collision-free grasps of ``layout.objects[index]`` (empty if unlabelled)."""
        obj = layout.objects[index]
        if not obj.entry.labelled or obj.scale_index is None:
            return {}
        labels = _labels(str(obj.entry.item.label_paths[obj.scale_index]))
        idx = np.nonzero(labels.success)[0]
        if not len(idx):
            return {"point_index": idx}
        cfg = _labeller_config(json.dumps(labels.meta.get("labeller") or {}, sort_keys=True))
        grip = self.gripper
        R, t, s = obj.rotation, obj.translation, labels.scale
        contact = t + (s * labels.points[idx].astype(np.float64)) @ R.T
        approach = labels.approach[idx].astype(np.float64) @ R.T
        baseline = labels.baseline[idx].astype(np.float64) @ R.T
        width = labels.width[idx].astype(np.float64)
        poses = grasp_pose(contact, approach, baseline, width)
        world = self._world(layout, index)
        hit = open_hand_collides(world, poses, width, cfg, grip)
        keep = ~hit
        return {"poses": poses[keep], "widths": width[keep], "contacts": contact[keep],
                "point_index": idx[keep], "positives": np.array(len(idx))}  # fmt: skip

    def world_grasps(self, layout: SceneLayout) -> SceneGrasps:
        """All objects' kept grasps in the world frame (the same for every view of a layout)."""
        if not self.config.enabled:
            return SceneGrasps.empty()
        parts, meta = [], {}
        for i, obj in enumerate(layout.objects):
            g = self.object_grasps(layout, i)
            kept = len(g.get("point_index", ()))
            meta[str(obj.inst_id)] = {"labelled": bool(g), "kept": kept,
                                      "positives": int(g.get("positives", kept))}  # fmt: skip
            if kept:
                parts.append((obj.inst_id, g))
        if not parts:
            out = SceneGrasps.empty()
            out.meta = {"instances": meta}
            return out
        return SceneGrasps(
            poses=np.concatenate([g["poses"] for _, g in parts]),
            widths=np.concatenate([g["widths"] for _, g in parts]),
            contacts=np.concatenate([g["contacts"] for _, g in parts]),
            inst_ids=np.concatenate([np.full(len(g["poses"]), i) for i, g in parts]).astype(
                np.uint8
            ),
            point_index=np.concatenate([g["point_index"] for _, g in parts]).astype(np.int16),
            meta={"instances": meta},
        )

    def __call__(self, layout: SceneLayout, world_to_cam: np.ndarray) -> SceneGrasps:
        """All objects' kept grasps, in the camera frame given by ``world_to_cam`` (4, 4)."""
        return self.world_grasps(layout).transformed(world_to_cam)


def scene_grasps(
    pool: ObjectPool, layout: SceneLayout, world_to_cam: np.ndarray,
    config: SceneGraspConfig | None = None,
) -> SceneGrasps:  # fmt: skip
    """One-off convenience: :class:`SceneGraspLabeller` ``(pool, config)(layout, world_to_cam)``."""
    return SceneGraspLabeller(pool, config)(layout, world_to_cam)
