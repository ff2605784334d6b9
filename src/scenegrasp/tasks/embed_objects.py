"""``scenegrasp embed objects``: the stage-1 embeddings of a root's models, ``<root>/embeddings.npz``
(what :mod:`scenegrasp.models.embed_objects` computes; the scene datamodule reads the file)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from scenegrasp.config import ConfigError
from scenegrasp.models.embed_objects import embed_obj_models

__all__ = ["run_embed_objects"]

log = logging.getLogger(__name__)


def run_embed_objects(cfg: DictConfig) -> Path:
    """The ``embed objects`` task (see the module docstring)."""
    from scenegrasp.data.scene_data import save_embeddings
    from scenegrasp.models.shape_grasp_module import load_shapegrasp_checkpoint

    if cfg.get("checkpoint") is None:
        raise ConfigError("checkpoint=<stage-1 .ckpt> is required (scenegrasp train shapegrasp)")
    module = load_shapegrasp_checkpoint(str(cfg.checkpoint))
    model = module.model.eval()
    root = Path(str(cfg.root))
    obj_models = Path(str(cfg.get("obj_models") or root / "obj_models"))
    n_points = int(cfg.get("n_points") or model.config.n_points)
    splits = list(cfg.splits) if cfg.get("splits") else None
    table = embed_obj_models(model.encode, obj_models, n_points, splits,
                             int(cfg.batch_size), int(cfg.seed))  # fmt: skip
    out = Path(str(cfg.get("out") or root / "embeddings.npz"))
    meta: dict[str, Any] = {"checkpoint": str(Path(str(cfg.checkpoint)).resolve()),
                            "n_points": n_points, "seed": int(cfg.seed),
                            "obj_models": str(obj_models.resolve())}  # fmt: skip
    save_embeddings(out, table, meta)
    log.info("%d embeddings -> %s", len(table), out)
    return out
