"""``scenegrasp eval``: score a prediction set on a NOCS-layout split; the paper's tables and plots.

Inputs: a dataset split (``root``, ``split``: ours, NOCS CAMERA or REAL through
:class:`~scenegrasp.nocs.root.NocsRoot`) and ``predictions``: a prediction file
(:mod:`scenegrasp.predictions`), ``oracle`` (the ground truth, perturbed by
``oracle.*``: :mod:`scenegrasp.evaluation.oracle`) or ``stage1`` (the ground truth with shape
and grasps decoded by the stage-1 model ``stage1.checkpoint`` from each object's embedding:
:mod:`scenegrasp.evaluation.stage1_in_scene`). Frames are read one at a time.

Scored (REFERENCE section 6): NOCS pose/detection mAP (:mod:`.pose`, exact IoU or
``pose.legacy_iou=true`` for the published numbers), Chamfer per category (:mod:`.shape`), grasp
success against coverage with the analytic check against the ground-truth scene (:mod:`
.grasp_success`; frames need their ``_grasps.npz``; the ground-truth grasps are those of the
counted objects, at least ``min_visible_pixels`` visible), and optionally (``physics.enabled``) the
pybullet check of the top predicted grasps of the first ``physics.max_frames`` frames.

Written to ``out_dir`` (default: the run folder): ``metrics.json`` (everything, including the
missing frames), ``table_pose``, ``table_shape``, ``table_grasps`` (``.md`` and ``.csv``, ours beside
the paper's), ``tables.md``, ``pose_map.png`` and ``success_coverage.png``.

``run_dir=<stage-2 run folder>`` re-evaluates a finished run from its saved ``config.yaml``
and a checkpoint (``checkpoint=best``, ``last`` or a path): that checkpoint predicts
``<the run's data.root>/<split>`` (with the depth refinement of ``refine.*`` and the grasp
filter of ``grasp_filter.*``, as ``scenegrasp predict`` does) into
``<out_dir>/predictions/predictions.npz`` (every grasp kept with its score, as the coverage
sweep needs), which is then scored as above; ``root`` and
``predictions`` are taken from the run, ``split`` from this config. A stage-1 run has no scenes
to predict: ``scenegrasp retest run_dir=<it>`` re-tests it (and a stage-2 run's losses).

``track_run=<training run folder>`` also logs the three tables, the two plots and the numeric
metrics under ``eval/<split>`` to that run's W&B / TensorBoard trackers (those of its saved
``config.yaml``; :func:`~scenegrasp.training.tracking.log_eval_to_run`). The folder is checked
before anything is evaluated.

Both folders' ``config.yaml`` are read through :func:`~scenegrasp.utils.safe_config.
load_saved_config`: a ``_target_`` (or an interpolation resolver) that the project's own configs
do not use is refused, naming the file and key, before anything is built or evaluated.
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
from scenegrasp.utils.io import to_jsonable, write_json_atomic

log = logging.getLogger(__name__)

__all__ = ["evaluate_split", "run_eval"]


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


def predict_run(cfg: DictConfig, out_dir: Path) -> DictConfig:
    """Predict the split of ``cfg.run_dir``'s data root with its checkpoint; the eval config
    pointed at those predictions (a copy: ``predictions``, ``root``, ``flavour`` when ``auto``:
    the run's, ``method_name``).

    Raises:
        ConfigError: not a training run folder, a stage-1 run, or no such checkpoint.
    """
    from scenegrasp.inference.predict_task import predict_split
    from scenegrasp.inference.predictor import Predictor
    from scenegrasp.training.retest import find_checkpoint, load_run_config

    run_dir = Path(str(cfg.run_dir))
    run_cfg = load_run_config(run_dir)
    if run_cfg.task_name != "train_scenegrasp":
        raise ConfigError(
            f"run_dir={run_dir} is a {run_cfg.task_name} run: eval scores scene predictions "
            f"(Tables I-III); re-test it with `scenegrasp retest run_dir={run_dir}`"
        )
    checkpoint = find_checkpoint(run_dir, str(cfg.get("checkpoint") or "best"))
    root = str(run_cfg.data.root)
    flavour = str(cfg.get("flavour") or "auto")
    if flavour == "auto":  # the run's own (a NOCS REAL fine-tune says real)
        flavour = str(run_cfg.data.get("flavour") or "auto")
    log.info("predicting %s / %s with %s", root, cfg.split, checkpoint)
    from scenegrasp.inference.depth_refine import DepthRefineConfig

    refine = dataclass_from_config(DepthRefineConfig, cfg.get("refine"), "refine")
    grasp_filter = dataclass_from_config(GraspFilterConfig, cfg.get("grasp_filter"), "grasp_filter")
    predictor = Predictor.from_checkpoint(
        checkpoint, gs_threshold=0.0, refine=refine, grasp_filter=grasp_filter
    )
    predict_cfg = OmegaConf.create({
        "root": root, "split": str(cfg.split), "flavour": flavour,
        "max_frames": cfg.get("max_frames"), "out_dir": str(out_dir),
        "scene_checkpoint": str(checkpoint),
    })  # fmt: skip
    predict_split(predict_cfg, predictor)
    updated = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    assert isinstance(updated, DictConfig)
    updated.predictions = str(out_dir / "predictions.npz")
    updated.root, updated.flavour = root, flavour
    updated.method_name = cfg.get("method_name") or f"{run_dir.name} ({checkpoint.name})"
    return updated


def run_eval(cfg: DictConfig) -> Path:
    """The ``eval`` task: :func:`evaluate_split`, then tables, plots and ``metrics.json``.

    With ``track_run`` set, they are also logged to that training run's trackers (see the
    module docstring); a folder without ``config.yaml`` is a :class:`ConfigError` raised before
    evaluating.

    Returns:
        The folder written to (``out_dir``, default the run folder).
    """
    from scenegrasp.evaluation.report import (
        grasp_table,
        pose_table,
        shape_table,
        write_plots,
        write_tables,
    )
    from scenegrasp.training.tracking import log_eval_to_run, run_logger_config

    track_run = Path(str(cfg.track_run)) if cfg.get("track_run") else None
    if track_run is not None:
        run_logger_config(track_run)  # fail fast: a typo must not wait for the evaluation

    out_dir = Path(str(cfg.get("out_dir") or cfg.paths.output_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    if cfg.get("run_dir"):
        cfg = predict_run(cfg, out_dir / "predictions")
    result = evaluate_split(cfg)
    curve = result.pop("_grasp_curve")
    method = str(cfg.get("method_name") or result["method"])
    tables = {
        "table_pose": pose_table(result["pose"], method),
        "table_shape": shape_table(result["shape"], method),
        "table_grasps": grasp_table(result["grasps"], result.get("physics"), method),
    }
    note = (f"# Evaluation of {method} on {result['root']} / {result['split']} "
            f"({result['frames']} frames, {len(result['missing_frames'])} missing)\n\n"
            "Paper rows: NOCS REAL-test (REFERENCE section 8), for orientation only.\n\n")  # fmt: skip
    write_tables(out_dir, tables, note)
    plots = write_plots(out_dir, result["pose"], curve)
    write_json_atomic(out_dir / "metrics.json", to_jsonable(result, nonfinite_to_text=True))
    log.info("tables and plots in %s (%.1f s)", out_dir, result["seconds"])
    if track_run is not None:
        kinds = log_eval_to_run(track_run, tables, plots, result, prefix=f"eval/{result['split']}")
        if kinds:
            log.info("tables, plots and metrics logged to %s of %s", ", ".join(kinds), track_run)
    return out_dir
