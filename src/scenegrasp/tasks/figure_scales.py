"""``scenegrasp figure scales``: the scale figure of a trained stage-1 checkpoint for one object."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from scenegrasp.vis.scale_figure import write_scale_figure

__all__ = ["run_figure_scales"]


def run_figure_scales(cfg: Any) -> Path:
    """``scenegrasp figure scales``: the scale figure of a trained checkpoint for one object.

    The object is the ``index``-th instance of ``category`` in ``split`` of the object set at
    ``objects_root`` (its first label file's points, subsampled to the model's N with ``seed``);
    the scales span the category's range (or ``scales``).
    """
    from scenegrasp.config import ConfigError
    from scenegrasp.models.shape_grasp_module import load_shapegrasp_checkpoint
    from scenegrasp.objects.categories import get_category
    from scenegrasp.objects.object_set import ObjectSet

    if cfg.get("checkpoint") is None:
        raise ConfigError("checkpoint=<stage-1 .ckpt> is required")
    model = load_shapegrasp_checkpoint(str(cfg.checkpoint)).model.eval()
    category = get_category(str(cfg.category))
    items = ObjectSet(str(cfg.objects_root)).items(str(cfg.split), category.name)
    if not items:
        raise ConfigError(f"no {category.name} instance in split {cfg.split} of {cfg.objects_root}")
    item = items[int(cfg.index) % len(items)]
    labels = ObjectSet.load_labels(item, 0)
    n = min(model.config.n_points, len(labels.points))
    pick = np.random.default_rng(int(cfg.seed)).choice(len(labels.points), n, replace=False)
    lo, hi = category.scale_range
    scales = list(cfg.get("scales") or np.linspace(lo, hi, int(cfg.n_scales)))
    out = Path(str(cfg.get("out") or Path(str(cfg.paths.output_dir)) / "scale_figure.png"))
    return write_scale_figure(model, labels.points[pick], scales, out,
                              n_grasps=int(cfg.n_grasps), threshold=float(cfg.threshold),
                              title=f"{item.instance_id}: decoded at {len(scales)} scales",
                              category=category.nocs_id)  # fmt: skip
