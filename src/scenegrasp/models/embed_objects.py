"""Stage-1 embeddings of every model of an ``obj_models`` folder: the stage-2 embedding targets.

The scene network regresses, per object, the embedding the trained stage-1 encoder gives that
object's canonical point cloud (REFERENCE section 5). The embedding does not depend on the
object's metric scale (the scale is appended after the encoder), so it is computed once per
*model*: ``n_points`` points sampled uniformly on the canonical mesh's surface (as the grasp
labeller samples the stage-1 training clouds), seeded per model, encoded in batches.

``scenegrasp embed objects checkpoint=<stage-1 .ckpt> root=<NOCS-layout root>`` writes
``<root>/embeddings.npz`` (:func:`scenegrasp.data.scene_data.save_embeddings`), which the scene
datamodule reads through ``data.embeddings_path``. Works the same for the real NOCS
``obj_models`` (ShapeNet ``train``/``val`` and ``real_*`` models).
"""

from __future__ import annotations

import logging
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import trimesh

from scenegrasp.config import ConfigError
from scenegrasp.objects.mesh_io import NocsObjModels

log = logging.getLogger(__name__)


def model_points(mesh: trimesh.Trimesh, n_points: int, model_id: str, seed: int = 0) -> np.ndarray:
    """(n_points, 3) float32 surface samples of a canonical mesh, seeded by the model id."""
    model_seed = zlib.crc32(f"{seed}/{model_id}".encode())
    points, _ = trimesh.sample.sample_surface(mesh, n_points, seed=model_seed)
    return np.asarray(points, dtype=np.float32)


@torch.no_grad()
def embed_obj_models(
    encoder: Callable[[torch.Tensor], torch.Tensor],
    obj_models: str | Path,
    n_points: int,
    splits: list[str] | None = None,
    batch_size: int = 32,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """``{model_id: (E,) float32}`` for every model of ``obj_models`` (optionally some splits).

    Args:
        encoder: maps (B, N, 3) canonical points to (B, E) embeddings, e.g. the
            ``encode`` method of a :class:`~scenegrasp.models.shape_grasp_ae.ShapeGraspAE` in
            eval mode.
    """
    models = NocsObjModels(obj_models)
    records = [r for s in (splits or models.splits()) for r in models.instances(s)]
    if not records:
        raise ConfigError(f"{obj_models} holds no models (splits {splits or models.splits()})")
    ids = [r.model_id for r in records]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ConfigError(f"{obj_models}: model ids appear in several splits: {dup[:5]}")
    out: dict[str, np.ndarray] = {}
    for start in range(0, len(records), batch_size):
        chunk = records[start : start + batch_size]
        clouds = np.stack([model_points(models.load(r).mesh, n_points, r.model_id, seed)
                           for r in chunk])  # fmt: skip
        emb = encoder(torch.from_numpy(clouds)).cpu().numpy().astype(np.float32)
        out.update(zip((r.model_id for r in chunk), emb, strict=True))
        log.info("embedded %d / %d models", min(start + batch_size, len(records)), len(records))
    return out
