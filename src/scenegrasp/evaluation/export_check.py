"""Judge an exported or quantised predictor by Table I on held-out frames, not by a tensor tolerance.

::

    results = table1(predictors, root, "val", max_frames=60)      # {name: {iou50: ..., ...}}
    check_table1(results, reference="torch", max_drop=1.0)        # raises on a loss > 1 point

Each predictor predicts the same frames; the predictions are scored by the evaluation engine
(:func:`~scenegrasp.evaluation.run.evaluate_split`, pose only: Table I), as ``scenegrasp eval``
would score them. The predictors are compared as given: the export's have no depth refinement
(``scenegrasp predict`` refines by default), so the table judges the networks alone.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from omegaconf import DictConfig, OmegaConf

from scenegrasp.config import ScenegraspError, config_dir

if TYPE_CHECKING:
    from scenegrasp.inference.predictor import Predictor

__all__ = ["CHECKED_METRICS", "TABLE1_METRICS", "Table1Error", "check_table1", "table1"]

#: Table I's columns, in percent
TABLE1_METRICS = ("iou25", "iou50", "5deg2cm", "5deg5cm", "10deg5cm", "10deg10cm")
#: the columns a converted model may not lose more than ``max_drop`` points on (issue 17)
CHECKED_METRICS = ("iou50", "10deg10cm")


class Table1Error(ScenegraspError, RuntimeError):
    """A converted predictor scores worse on Table I than the reference beyond the allowance."""


def _eval_config(predictions: Path, root: str, split: str, max_frames: int | None) -> Any:
    """``conf/eval.yaml``'s settings for ``predictions`` with the grasp metrics off."""
    cfg = OmegaConf.load(config_dir() / "eval.yaml")
    assert isinstance(cfg, DictConfig)
    cfg.pop("defaults", None)
    overrides = {"predictions": str(predictions), "root": root, "split": split,
                 "max_frames": max_frames, "obj_models": None, "flavour": "auto",
                 "grasps": {"enabled": False}, "physics": {"enabled": False}}  # fmt: skip
    return OmegaConf.merge(cfg, overrides)


def table1(
    predictors: Mapping[str, Predictor],
    root: str | os.PathLike[str],
    split: str,
    max_frames: int | None = None,
) -> dict[str, dict[str, float]]:
    """Table I (percent) of each predictor on the frames of ``root`` / ``split``."""
    from scenegrasp.evaluation.run import evaluate_split
    from scenegrasp.inference.results import to_frame_prediction
    from scenegrasp.nocs.root import NocsRoot
    from scenegrasp.predictions import PredictionSet

    frames = NocsRoot(str(root), split, recover_poses=False, max_frames=max_frames)
    if len(frames) == 0:
        raise Table1Error(f"{root} has no {split!r} frames to check the export on")
    inputs = [frames[i] for i in range(len(frames))]
    results: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="scenegrasp_table1_") as tmp:
        for name, predictor in predictors.items():
            predicted = [
                to_frame_prediction(f.frame_id, predictor.predict(f.color, f.depth, f.intrinsics))
                for f in inputs
            ]
            path = PredictionSet.from_frames(predicted, method=name).save(
                Path(tmp) / f"{len(results)}.npz"
            )
            scores = evaluate_split(_eval_config(path, str(root), split, max_frames))
            results[name] = {k: float(scores["pose_scalars"][k]) for k in TABLE1_METRICS}
            results[name]["frames"] = float(len(inputs))
    return results


def check_table1(
    results: Mapping[str, Mapping[str, float]],
    reference: str,
    max_drop: float = 1.0,
    metrics: Sequence[str] = CHECKED_METRICS,
) -> dict[str, dict[str, float]]:
    """Each result's loss against ``reference`` (points; positive: worse) on ``metrics``.

    Raises :class:`Table1Error` naming every predictor that loses more than ``max_drop``.
    """
    ref = results[reference]
    drops = {name: {m: ref[m] - r[m] for m in metrics} for name, r in results.items()
             if name != reference}  # fmt: skip
    bad = [f"{name} loses {d:.1f} points of {m}" for name, row in drops.items()
           for m, d in row.items() if d > max_drop]  # fmt: skip
    if bad:
        raise Table1Error(
            f"against {reference} on Table I: {'; '.join(bad)} (allowed: {max_drop:g})"
        )
    return drops
