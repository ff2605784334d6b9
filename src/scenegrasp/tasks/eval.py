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
``config.yaml``; :func:`~scenegrasp.training.eval_tracking.log_eval_to_run`). The folder is checked
before anything is evaluated.

Both folders' ``config.yaml`` are read through :func:`~scenegrasp.utils.safe_config.
load_saved_config`: a ``_target_`` (or an interpolation resolver) that the project's own configs
do not use is refused, naming the file and key, before anything is built or evaluated.
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from scenegrasp.config import ConfigError, dataclass_from_config
from scenegrasp.evaluation.run import evaluate_split
from scenegrasp.inference.grasp_filter import GraspFilterConfig
from scenegrasp.utils.io import to_jsonable, write_json_atomic
from scenegrasp.utils.run_folder import find_checkpoint, load_run_config

__all__ = ["predict_run", "run_eval"]

log = logging.getLogger(__name__)


def predict_run(cfg: DictConfig, out_dir: Path) -> DictConfig:
    """Predict the split of ``cfg.run_dir``'s data root with its checkpoint; the eval config
    pointed at those predictions (a copy: ``predictions``, ``root``, ``flavour`` when ``auto``:
    the run's, ``method_name``).

    Raises:
        ConfigError: not a training run folder, a stage-1 run, or no such checkpoint.
    """
    from scenegrasp.inference.predictor import Predictor
    from scenegrasp.tasks.predict import predict_split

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
    from scenegrasp.training.eval_tracking import log_eval_to_run, run_logger_config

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
