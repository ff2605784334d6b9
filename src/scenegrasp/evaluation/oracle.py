"""Oracle predictions: the ground truth of a split written as a prediction set, optionally perturbed.

The evaluation engine is tested (and its tables sanity-checked) on predictions whose quality is
known: the ground truth itself must score 100 on every pose metric, 0 Chamfer and full coverage,
and perturbing it must degrade every number monotonically. For each evaluated ground-truth object
(class 1..6, at least ``min_visible_pixels`` visible, posed):

* pose: the rotation turned by ``rotation_deg`` about a random axis, the translation moved by
  ``translation_cm`` in a random direction, the scale multiplied by ``1 + scale_rel * N(0, 1)``;
* shape: ``n_points`` samples of the ground-truth mesh (seeded by model id), moved by
  ``shape_noise`` (canonical units, Gaussian), posed with the *perturbed* pose;
* grasps: the frame's ground-truth scene grasps of the object, each base moved by ``grasp_cm``
  in a random direction, scores 1 (or uniform in [0, 1] with ``random_scores``).

Magnitudes are exact (a rotation of exactly ``rotation_deg``), directions random: a
perturbation level is a fixed distance from the truth, which makes degradation monotone.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from scenegrasp.nocs.frame import NocsFrame, NocsInstance
from scenegrasp.predictions import FramePrediction, Grasps, PredictedObject
from scenegrasp.scenes.grasps import SceneGrasps

__all__ = ["OracleConfig", "evaluated_instances", "oracle_frame"]


@dataclass
class OracleConfig:
    rotation_deg: float = 0.0
    translation_cm: float = 0.0
    scale_rel: float = 0.0
    shape_noise: float = 0.0
    grasp_cm: float = 0.0
    random_scores: bool = False
    n_points: int = 1024
    min_visible_pixels: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("rotation_deg", "translation_cm", "scale_rel", "shape_noise", "grasp_cm"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"oracle.{name} must be >= 0, got {getattr(self, name)}")
        if self.n_points < 1:
            raise ValueError(f"oracle.n_points must be >= 1, got {self.n_points}")


def evaluated_instances(frame: NocsFrame, min_visible_pixels: int = 1) -> list[NocsInstance]:
    """The frame's ground-truth objects the tables count: class 1..6, posed, visible."""
    ids, counts = np.unique(frame.mask, return_counts=True)
    visible = dict(zip(ids.tolist(), counts.tolist(), strict=True))
    return [inst for inst in frame.instances
            if inst.class_id != 0 and inst.has_pose
            and visible.get(inst.inst_id, 0) >= min_visible_pixels]  # fmt: skip


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _rotation(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1 - np.cos(angle_rad)) * K @ K


def model_samples(mesh: trimesh.Trimesh, n: int, model_id: str) -> np.ndarray:
    """(n, 3) surface samples of a canonical mesh, seeded by its model id."""
    points, _ = trimesh.sample.sample_surface(mesh, n, seed=zlib.crc32(model_id.encode()))
    return np.asarray(points, dtype=np.float64)


def oracle_frame(
    frame: NocsFrame,
    grasps: SceneGrasps | None,
    mesh_for: Callable[[NocsInstance], trimesh.Trimesh | None],
    config: OracleConfig,
) -> FramePrediction:
    """The (perturbed) ground truth of one frame as a :class:`FramePrediction`."""
    rng = np.random.default_rng([config.seed, zlib.crc32(frame.frame_id.encode())])
    objects = []
    for inst in evaluated_instances(frame, config.min_visible_pixels):
        R = _rotation(_unit(rng), np.radians(config.rotation_deg)) @ inst.rotation
        t = np.asarray(inst.translation) + _unit(rng) * config.translation_cm / 100.0
        s = float(inst.scale or 0.0) * max(1.0 + config.scale_rel * rng.normal(), 0.05)
        mesh = mesh_for(inst)
        canonical = np.zeros((0, 3))
        if mesh is not None:
            canonical = model_samples(mesh, config.n_points, inst.model_id)
            canonical = canonical + config.shape_noise * rng.normal(size=canonical.shape)
        points = t + s * canonical @ R.T
        objects.append(
            PredictedObject(
                class_id=inst.class_id,
                score=1.0 if not config.random_scores else float(rng.uniform(0.5, 1.0)),
                rotation=R,
                translation=t,
                scale=s,
                size=inst.size if inst.size is not None else np.ones(3) / np.sqrt(3),
                points=points,
                points_canonical=canonical,
                grasps=_oracle_grasps(grasps, inst.inst_id, rng, config),
            )
        )
    return FramePrediction(frame.frame_id, objects)


def _oracle_grasps(grasps: SceneGrasps | None, inst_id: int, rng: np.random.Generator,
                   config: OracleConfig) -> Grasps:  # fmt: skip
    if grasps is None:
        return Grasps.empty()
    sel = grasps.of_instance(inst_id)
    poses = grasps.poses[sel].astype(np.float64).copy()
    if config.grasp_cm > 0 and len(sel):
        shift = rng.normal(size=(len(sel), 3))
        shift /= np.linalg.norm(shift, axis=1, keepdims=True)
        poses[:, :3, 3] += shift * config.grasp_cm / 100.0
    scores = rng.uniform(size=len(sel)) if config.random_scores else np.ones(len(sel))
    return Grasps(poses, grasps.widths[sel], scores)


def oracle_predictions(frames: Sequence[NocsFrame], grasps: Sequence[SceneGrasps | None],
                       mesh_for: Callable[[NocsInstance], trimesh.Trimesh | None],
                       config: OracleConfig) -> list[FramePrediction]:  # fmt: skip
    """:func:`oracle_frame` of every frame."""
    return [oracle_frame(f, g, mesh_for, config) for f, g in zip(frames, grasps, strict=True)]
