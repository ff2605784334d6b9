"""Score a prediction set on a NOCS-layout split: pose mAP, Chamfer, grasp success (and physics).

The `scenegrasp eval` task around it is :mod:`scenegrasp.tasks.eval`; the protocol is
docs/evaluation.md.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import trimesh
from omegaconf import DictConfig, OmegaConf, open_dict

from scenegrasp.config import ConfigError, dataclass_from_config
from scenegrasp.evaluation.oracle import OracleConfig, evaluated_instances, oracle_frame
from scenegrasp.evaluation.shape import ChamferAccumulator, match_for_shape
from scenegrasp.evaluation.stage1_in_scene import Stage1InScene, stage1_frame
from scenegrasp.inference.grasp_filter import GraspFilterConfig
from scenegrasp.metrics.pose_map import GTFrame, GTObject, PoseEvalConfig, gt_symmetric, iou_3d
from scenegrasp.nocs.frame import NocsFrame, NocsInstance
from scenegrasp.nocs.root import NocsRoot
from scenegrasp.objects.categories import CATEGORY_NAMES
from scenegrasp.predictions import FramePrediction, PredictionSet, load_predictions
from scenegrasp.scenes.grasps import SceneGrasps

log = logging.getLogger(__name__)

__all__ = ["evaluate_split"]


def _mesh_lookup(root: NocsRoot) -> Callable[[NocsInstance], trimesh.Trimesh | None]:
    def mesh_for(inst: NocsInstance) -> trimesh.Trimesh | None:
        if root.models is None:
            return None
        record = root.models.record(inst)
        return root.models.mesh(record) if record is not None else None

    return mesh_for


def _gt_frame(frame: NocsFrame, instances: list[NocsInstance]) -> GTFrame:
    return GTFrame(frame.frame_id, [
        GTObject(i.class_id, i.rotation, i.translation, i.scale,  # type: ignore[arg-type]
                 i.size if i.size is not None else np.ones(3) / np.sqrt(3), i.handle_visible)
        for i in instances
    ])  # fmt: skip


def _pred_canonical(obj: Any) -> np.ndarray:
    """A prediction's canonical points: given, or its camera points brought back by its pose."""
    if len(obj.points_canonical):
        return np.asarray(obj.points_canonical, dtype=np.float64)
    return (np.asarray(obj.points, dtype=np.float64) - obj.translation) @ obj.rotation / obj.scale


def _add_shapes(acc: ChamferAccumulator, pred: FramePrediction | None,
                gts: list[NocsInstance], mesh_for: Any, n_gt_points: int,
                legacy: bool) -> None:  # fmt: skip
    from scenegrasp.evaluation.oracle import model_samples

    objs = [o for o in (pred.objects if pred else []) if len(o.points) or len(o.points_canonical)]

    def iou(p: int, g: int) -> float:
        o, gt = objs[p], gts[g]
        gt_box = (float(gt.scale or 0.0) * np.asarray(gt.size), np.asarray(gt.rotation),
                  np.asarray(gt.translation))  # fmt: skip
        return iou_3d((o.scale * o.size, o.rotation, o.translation), gt_box,
                      symmetric=gt_symmetric(gt.class_id, gt.handle_visible), legacy=legacy)  # fmt: skip

    matches = match_for_shape(np.array([o.class_id for o in objs], dtype=np.int64),
                              np.array([o.score for o in objs]),
                              np.array([g.class_id for g in gts], dtype=np.int64), iou)  # fmt: skip
    for g, gt in enumerate(gts):
        mesh = mesh_for(gt)
        if g not in matches or mesh is None or gt.size is None:
            acc.add_unmatched(gt.category)
            continue
        gt_points = model_samples(mesh, n_gt_points, gt.model_id)
        acc.add(gt.category, _pred_canonical(objs[matches[g]]), gt_points, float(gt.scale))  # type: ignore[arg-type]


def _stage1(cfg: DictConfig) -> Stage1InScene:
    """``predictions=stage1``: the decoder and embeddings (``stage1.embeddings`` is set to the
    file used, for metrics.json)."""
    if not cfg.get("stage1"):
        raise ConfigError("predictions=stage1 needs stage1.checkpoint=<stage-1 .ckpt>")
    if not cfg.stage1.get("embeddings"):
        with open_dict(cfg):
            cfg.stage1.embeddings = str(Path(str(cfg.root)) / "embeddings.npz")
    return Stage1InScene.load(cfg.stage1.get("checkpoint"), str(cfg.stage1.embeddings))


def evaluate_split(cfg: DictConfig) -> dict[str, Any]:
    """All metrics of ``cfg`` (see the module docstring); writes nothing."""
    from scenegrasp.evaluation.grasp_success import GraspSuccessCoverage, SceneGeometry
    from scenegrasp.metrics.pose_metric import evaluate_pose, scalar_metrics

    root = NocsRoot(str(cfg.root), str(cfg.split), flavour=str(cfg.flavour),
                    obj_models=cfg.get("obj_models"), max_frames=cfg.get("max_frames"))  # fmt: skip
    mesh_for = _mesh_lookup(root)
    oracle = dataclass_from_config(OracleConfig, cfg.get("oracle"), "oracle")
    pose_cfg = dataclass_from_config(PoseEvalConfig, cfg.get("pose"), "pose")
    use_oracle = str(cfg.predictions) == "oracle"
    stage1 = _stage1(cfg) if str(cfg.predictions) == "stage1" else None
    grasp_filter = dataclass_from_config(GraspFilterConfig, cfg.get("grasp_filter"), "grasp_filter")
    generated = use_oracle or stage1 is not None  # predictions made here from the ground truth
    predictions: PredictionSet | None = None
    if not generated:
        predictions = load_predictions(str(cfg.predictions))
        extra = sorted(set(predictions.frames) - set(root.frame_ids))
        if extra:
            raise ConfigError(f"{cfg.predictions}: {len(extra)} predicted frames are not in "
                              f"{cfg.root}/{cfg.split} (first: {extra[:3]})")  # fmt: skip
    table = _table_mode(cfg.grasps.table)
    grasp_eval = GraspSuccessCoverage(mesh_for, table=table,
                                      sdf_resolution=int(cfg.grasps.sdf_resolution))  # fmt: skip
    shapes = ChamferAccumulator(list(CATEGORY_NAMES))
    gt_frames: list[GTFrame] = []
    pred_frames: list[FramePrediction | None] = []
    physics_items: list[tuple[Any, Any]] = []
    n_grasp_frames = 0
    t0 = time.perf_counter()
    for i in range(len(root)):
        frame = root[i]
        gts = evaluated_instances(frame, int(cfg.min_visible_pixels))
        grasp_path = Path(f"{root.prefix(i)}_grasps.npz")
        gt_grasps = SceneGrasps.load(grasp_path) if grasp_path.is_file() else None
        if gt_grasps is not None:  # grasps of objects nobody can see are not ground truth
            gt_grasps = gt_grasps.subset(np.isin(gt_grasps.inst_ids, [g.inst_id for g in gts]))
        if use_oracle:
            pred: FramePrediction | None = oracle_frame(frame, gt_grasps, mesh_for, oracle)
        elif stage1 is not None:
            pred = stage1_frame(frame, stage1, int(cfg.min_visible_pixels), grasp_filter)
        else:
            assert predictions is not None
            pred = predictions.frames.get(frame.frame_id)
        gt_frames.append(_gt_frame(frame, gts))
        pred_frames.append(pred)
        _add_shapes(shapes, pred, gts, mesh_for, int(cfg.shape.n_gt_points), pose_cfg.legacy_iou)
        if cfg.grasps.enabled and gt_grasps is not None:
            geometry = SceneGeometry.from_frame(frame, mesh_for, table=table,
                                                cache=grasp_eval.cache)  # fmt: skip
            grasp_eval.update(frame, geometry, pred.grasps() if pred else _no_grasps(), gt_grasps)
            n_grasp_frames += 1
            if cfg.physics.enabled and len(physics_items) < int(cfg.physics.max_frames) and pred:
                physics_items.append((geometry, pred.grasps()))
        if (i + 1) % 50 == 0:
            log.info(
                "evaluated %d / %d frames (%.1f s)", i + 1, len(root), time.perf_counter() - t0
            )

    if cfg.grasps.enabled and not n_grasp_frames:
        log.warning("no frame of %s/%s has a _grasps.npz (grasp labels): the grasp table is "
                    "empty; set grasps.enabled=false for data without them (real NOCS)",
                    cfg.root, cfg.split)  # fmt: skip
    method = "oracle" if use_oracle else "stage1" if stage1 is not None else "predictions"
    present = PredictionSet.from_frames([p for p in pred_frames if p is not None],
                                        method=method)  # fmt: skip
    if predictions is not None:
        present.meta = dict(predictions.meta)
    pose = evaluate_pose(present, gt_frames, pose_cfg)
    out: dict[str, Any] = {
        "root": str(cfg.root), "split": str(cfg.split), "frames": len(root),
        "method": method if generated else present.method,
        "missing_frames": pose.get("missing_frames", []),
        "pose": {k: v for k, v in pose.items() if k != "missing_frames"},
        "pose_scalars": scalar_metrics(pose),
        "shape": shapes.compute(),
        "grasp_frames": n_grasp_frames,
    }  # fmt: skip
    if use_oracle:
        out["oracle"] = OmegaConf.to_container(cfg.oracle, resolve=True)
    if stage1 is not None:
        out["stage1"] = OmegaConf.to_container(cfg.stage1, resolve=True)
        out["grasp_filter"] = dataclasses.asdict(grasp_filter)
    grasp_result = grasp_eval.compute() if n_grasp_frames else None
    out["grasps"] = grasp_result.metrics("grasp") if grasp_result is not None else {}
    out["_grasp_curve"] = grasp_result.curve if grasp_result is not None else None
    if physics_items:
        from scenegrasp.evaluation.grasp_physics import PhysicsEvalConfig, physics_success

        phys_cfg = PhysicsEvalConfig(max_per_frame=int(cfg.physics.max_per_frame))
        counts = physics_success(physics_items, phys_cfg, workers=int(cfg.physics.workers))
        out["physics"] = {k: {"total": c.total, "held": c.held, "success_rate": c.success_rate,
                              "reasons": dict(c.reasons)} for k, c in counts.items()}  # fmt: skip
    out["seconds"] = time.perf_counter() - t0
    return out


def _table_mode(value: Any) -> Literal["auto", "frame", "fit", "none"]:
    if value not in ("auto", "frame", "fit", "none"):
        raise ConfigError(f"grasps.table must be auto, frame, fit or none, got {value!r}")
    return cast(Literal["auto", "frame", "fit", "none"], value)


def _no_grasps() -> Any:
    from scenegrasp.predictions import Grasps

    return Grasps.empty()
