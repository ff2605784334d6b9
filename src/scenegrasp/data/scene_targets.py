"""Stage-2 training targets of one frame (REFERENCE section 5, CenterSnap's layout), in numpy.

The targets and the decisions behind them: docs/stage2.md#stage-2-training-targets.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from scenegrasp.data.target_geometry import (
    MIN_VARIANCE,
    canonical_symmetric_rotation,
    cell_centres,
    is_symmetric,
    mask_moments,
    render_gaussian,
)
from scenegrasp.nocs.frame import NocsFrame, NocsInstance

__all__ = [
    "MIN_VARIANCE",
    "NUM_CLASSES",
    "POSE_DIM",
    "InstanceTable",
    "SceneTargetConfig",
    "SceneTargets",
    "canonical_symmetric_rotation",
    "cell_centres",
    "is_symmetric",
    "make_scene_targets",
    "mask_moments",
    "render_gaussian",
]


#: Channels of the pose field: rotation (9, row-major) + translation (3) + scale (1).
POSE_DIM = 13


#: Segmentation classes: background/distractor (0) and the six NOCS categories.
NUM_CLASSES = 7


_OWNERSHIPS = ("heatmap", "mask")


_MISSING_EMBEDDING = ("error", "zero")


_UNPOSED = ("error", "ignore")


@dataclass
class SceneTargetConfig:
    """How :func:`make_scene_targets` builds targets (see the module docstring).

    Attributes:
        stride: stride of the embedding/pose fields (the network's: 8).
        heatmap_cov_factor: Gaussian covariance = factor x the mask pixels' covariance.
        min_pixels: instances with fewer visible pixels get no targets (too occluded).
        embedding_dim: E, the stage-1 embedding's length.
        include_distractors: give distractors (class 0) heatmap, fields and table rows;
            segmentation keeps them at 0 either way.
        canonicalize_symmetric: rotate symmetric poses about y to the canonical choice.
        max_instances: rows of the padded instance table.
        missing_embedding: ``"error"`` or ``"zero"`` for a model without an embedding.
        ownership: ``"heatmap"`` or ``"mask"``: which instance a stride cell belongs to.
        field_threshold: with heatmap ownership, cells where the heatmap is lower are nobody's.
        unposed: ``"error"`` or ``"ignore"`` for an instance with targets but no pose.
    """

    stride: int = 8
    heatmap_cov_factor: float = 0.8
    min_pixels: int = 20
    embedding_dim: int = 128
    include_distractors: bool = False
    canonicalize_symmetric: bool = True
    max_instances: int = 16
    missing_embedding: str = "error"
    ownership: str = "heatmap"
    field_threshold: float = 0.3
    unposed: str = "error"

    def __post_init__(self) -> None:
        for name in ("stride", "min_pixels", "embedding_dim", "max_instances"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"target.{name} must be a positive int, got {value!r}")
            setattr(self, name, int(value))
        if not (math.isfinite(self.heatmap_cov_factor) and self.heatmap_cov_factor > 0):
            raise ValueError(
                f"target.heatmap_cov_factor must be > 0, got {self.heatmap_cov_factor!r}"
            )
        if not 0.0 <= self.field_threshold <= 1.0:
            raise ValueError(
                f"target.field_threshold must be in [0, 1], got {self.field_threshold!r}"
            )
        if self.missing_embedding not in _MISSING_EMBEDDING:
            raise ValueError(
                f"target.missing_embedding must be one of {_MISSING_EMBEDDING}, "
                f"got {self.missing_embedding!r}"
            )
        if self.unposed not in _UNPOSED:
            raise ValueError(f"target.unposed must be one of {_UNPOSED}, got {self.unposed!r}")
        if self.ownership not in _OWNERSHIPS:
            raise ValueError(
                f"target.ownership must be one of {_OWNERSHIPS}, got {self.ownership!r}"
            )


@dataclass
class InstanceTable:
    """Ground truth of the instances with targets, padded to ``M = max_instances`` rows.

    Attributes:
        inst_id: (M,) int64 mask id, -1 in padding rows.
        class_id: (M,) int64 NOCS class id (0 = distractor), -1 in padding rows.
        rotation: (M, 3, 3) float32 the rotation target (canonicalised for symmetric objects).
        rotation_raw: (M, 3, 3) float32 the frame's rotation, as given.
        translation: (M, 3) float32 metres, camera frame.
        scale: (M,) float32 bounding-box diagonal, metres.
        size: (M, 3) float32 canonical tight-box extents, NaN where the source has none.
        centre_px: (M, 2) float32 (u, v) centre of the instance's Gaussian (mask-pixel mean).
        handle_visible: (M,) int8 1 / 0, -1 unknown (and not a mug).
        valid: (M,) bool row holds an instance.
        embedding_valid: (M,) bool the instance has an embedding target.
    """

    inst_id: np.ndarray
    class_id: np.ndarray
    rotation: np.ndarray
    rotation_raw: np.ndarray
    translation: np.ndarray
    scale: np.ndarray
    size: np.ndarray
    centre_px: np.ndarray
    handle_visible: np.ndarray
    valid: np.ndarray
    embedding_valid: np.ndarray

    @classmethod
    def empty(cls, rows: int) -> InstanceTable:
        return cls(
            inst_id=np.full(rows, -1, dtype=np.int64),
            class_id=np.full(rows, -1, dtype=np.int64),
            rotation=np.zeros((rows, 3, 3), dtype=np.float32),
            rotation_raw=np.zeros((rows, 3, 3), dtype=np.float32),
            translation=np.zeros((rows, 3), dtype=np.float32),
            scale=np.zeros(rows, dtype=np.float32),
            size=np.zeros((rows, 3), dtype=np.float32),
            centre_px=np.zeros((rows, 2), dtype=np.float32),
            handle_visible=np.full(rows, -1, dtype=np.int8),
            valid=np.zeros(rows, dtype=bool),
            embedding_valid=np.zeros(rows, dtype=bool),
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """Field name -> array, in declaration order."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def count(self) -> int:
        """Rows that hold an instance."""
        return int(self.valid.sum())


@dataclass
class SceneTargets:
    """Targets of one frame; shapes and meaning in the module docstring."""

    heatmap: np.ndarray
    segmentation: np.ndarray
    depth: np.ndarray
    embedding: np.ndarray
    pose: np.ndarray
    field_mask: np.ndarray
    embedding_mask: np.ndarray
    field_heatmap: np.ndarray
    instance_map: np.ndarray
    instances: InstanceTable
    frame_id: str = ""
    nocs: np.ndarray | None = None
    nocs_mask: np.ndarray | None = None


@dataclass
class _Selected:
    inst: NocsInstance
    mean: np.ndarray  # (2,) u, v
    heat: np.ndarray  # (H, W)
    peak: tuple[int, int]  # u, v
    pixels: tuple[np.ndarray, np.ndarray]  # rows, cols of the mask


def _where(frame: NocsFrame) -> str:
    return f"frame {frame.frame_id!r}" if frame.frame_id else "frame"


def _describe(inst: NocsInstance) -> str:
    return f"instance {inst.inst_id} ({inst.category}, model {inst.model_id!r})"


def _segmentation(frame: NocsFrame) -> np.ndarray:
    """(H, W) int64 class ids: the pixels of every class-1..6 instance not ignored, 0 elsewhere."""
    lut = np.zeros(256, dtype=np.int64)
    for inst in frame.instances:
        if not inst.extra.get("ignored"):
            lut[inst.inst_id] = inst.class_id
    return lut[frame.mask]


def _check_pose(frame: NocsFrame, inst: NocsInstance) -> None:
    if not inst.has_pose:
        why = inst.extra.get("pose_error")
        raise ValueError(
            f"{_where(frame)}: {_describe(inst)} has no pose"
            + (f" ({why})" if why else "")
            + "; scene targets need one for every instance with targets (read the frames with "
            "pose recovery, or set target.unposed=ignore to leave such instances out)"
        )
    used = [np.asarray(inst.rotation), np.asarray(inst.translation), np.asarray(inst.scale)]
    if not all(np.all(np.isfinite(a)) for a in used):
        raise ValueError(f"{_where(frame)}: {_describe(inst)} has a non-finite pose")


def _select(frame: NocsFrame, config: SceneTargetConfig) -> list[_Selected]:
    """The instances that get targets, in frame order, with their Gaussians."""
    out = []
    for inst in frame.instances:
        if inst.extra.get("ignored") or (inst.class_id == 0 and not config.include_distractors):
            continue
        rows, cols = np.nonzero(frame.mask == inst.inst_id)
        if len(rows) < config.min_pixels or (not inst.has_pose and config.unposed == "ignore"):
            continue
        _check_pose(frame, inst)
        mean, cov = mask_moments(cols, rows)
        heat, peak = render_gaussian(mean, config.heatmap_cov_factor * cov, frame.shape)
        out.append(_Selected(inst, mean, heat, peak, (rows, cols)))
    if len(out) > config.max_instances:
        raise ValueError(
            f"{_where(frame)} has {len(out)} instances with targets, more than "
            f"target.max_instances={config.max_instances}; raise it"
        )
    return out


def _embedding_of(
    frame: NocsFrame,
    inst: NocsInstance,
    embeddings: Mapping[str, np.ndarray] | None,
    config: SceneTargetConfig,
) -> np.ndarray | None:
    if embeddings is None:
        return None
    vector = embeddings.get(inst.model_id)
    if vector is None:
        if config.missing_embedding == "zero":
            return None
        raise ValueError(
            f"{_where(frame)}: no embedding for {_describe(inst)} among {len(embeddings)} "
            "models; compute embeddings for this object set, or set "
            "target.missing_embedding=zero to train without this embedding target"
        )
    vector = np.asarray(vector, dtype=np.float32)
    if vector.shape != (config.embedding_dim,):
        raise ValueError(
            f"{_where(frame)}: the embedding of {_describe(inst)} has shape {vector.shape}, "
            f"expected ({config.embedding_dim},) (target.embedding_dim)"
        )
    if not np.all(np.isfinite(vector)):
        raise ValueError(f"{_where(frame)}: the embedding of {_describe(inst)} is not finite")
    return vector


def _owners(selected: list[_Selected], frame: NocsFrame, config: SceneTargetConfig) -> np.ndarray:
    """(h, w) int16 owner of each stride cell: its row in ``selected``, -1 for none."""
    rows, cols = cell_centres(frame.shape, config.stride)
    owner = np.full((len(rows), len(cols)), -1, dtype=np.int16)
    if not selected:
        return owner
    cell_heat = np.stack([s.heat[np.ix_(rows, cols)] for s in selected])
    if config.ownership == "heatmap":
        best = cell_heat.max(axis=0)
        owned = (best >= config.field_threshold) & (best > 0)
        owner[owned] = np.argmax(cell_heat, axis=0)[owned]
    else:
        index = np.full(frame.shape, -1, dtype=np.int16)
        for k, s in enumerate(selected):
            index[s.pixels] = k
        owner = index[np.ix_(rows, cols)]
    claims: dict[tuple[int, int], int] = {}
    for k, s in enumerate(selected):
        cell = (s.peak[1] // config.stride, s.peak[0] // config.stride)
        rival = claims.get(cell)
        if rival is None or cell_heat[k][cell] > cell_heat[rival][cell]:
            claims[cell] = k
    for cell, k in claims.items():
        owner[cell] = k
    return owner


def make_scene_targets(
    frame: NocsFrame,
    embeddings: Mapping[str, np.ndarray] | None,
    config: SceneTargetConfig | None = None,
) -> SceneTargets:
    """Stage-2 targets of one frame (layout and decisions in the module docstring).

    Args:
        frame: the frame; its instances with targets need poses.
        embeddings: ``model_id`` -> (E,) stage-1 embedding, or ``None`` (no embedding targets).
        config: target settings (defaults: :class:`SceneTargetConfig`).

    Raises:
        ValueError: H or W not a multiple of the stride; an instance with targets has no pose
            (``unposed="error"``) or a non-finite one; more such instances than
            ``max_instances``; an embedding is missing (``missing_embedding="error"``), has the
            wrong length or is not finite.
    """
    config = config if config is not None else SceneTargetConfig()
    h_img, w_img = frame.shape
    s = config.stride
    if h_img % s or w_img % s:
        raise ValueError(
            f"{_where(frame)}: image size {w_img} x {h_img} is not a multiple of the stride "
            f"{s} (target.stride); crop or pad the frames"
        )
    selected = _select(frame, config)
    heatmap = np.zeros(frame.shape, dtype=np.float32)
    for sel in selected:
        np.maximum(heatmap, sel.heat, out=heatmap)

    table = InstanceTable.empty(config.max_instances)
    values = np.zeros((len(selected), POSE_DIM), dtype=np.float32)
    vectors = np.zeros((len(selected), config.embedding_dim), dtype=np.float32)
    for k, sel in enumerate(selected):
        inst = sel.inst
        raw = np.asarray(inst.rotation, dtype=np.float64)
        t = np.asarray(inst.translation, dtype=np.float64)
        R = raw
        if config.canonicalize_symmetric and is_symmetric(inst):
            R = canonical_symmetric_rotation(raw, t)
        values[k] = np.concatenate([R.reshape(-1), t, [inst.scale]])
        vector = _embedding_of(frame, inst, embeddings, config)
        if vector is not None:
            vectors[k] = vector
        table.inst_id[k], table.class_id[k] = inst.inst_id, inst.class_id
        table.rotation[k], table.rotation_raw[k], table.translation[k] = R, raw, t
        table.scale[k] = inst.scale
        table.size[k] = np.nan if inst.size is None else inst.size
        table.centre_px[k] = sel.mean
        table.handle_visible[k] = -1 if inst.handle_visible is None else int(inst.handle_visible)
        table.valid[k], table.embedding_valid[k] = True, vector is not None

    nocs, nocs_mask = _nocs_targets(frame, selected, table)
    owner = _owners(selected, frame, config)
    field_mask = owner >= 0
    pose = np.zeros((POSE_DIM, *owner.shape), dtype=np.float32)
    embedding = np.zeros((config.embedding_dim, *owner.shape), dtype=np.float32)
    pose[:, field_mask] = values[owner[field_mask]].T
    embedding[:, field_mask] = vectors[owner[field_mask]].T
    embedding_mask = field_mask.copy()
    embedding_mask[field_mask] = table.embedding_valid[owner[field_mask]]
    rows, cols = cell_centres(frame.shape, s)
    depth = frame.depth_clean if frame.depth_clean is not None else frame.depth
    return SceneTargets(
        heatmap=heatmap,
        segmentation=_segmentation(frame),
        depth=np.array(depth, dtype=np.float32),
        embedding=embedding,
        pose=pose,
        field_mask=field_mask,
        embedding_mask=embedding_mask,
        field_heatmap=heatmap[np.ix_(rows, cols)].copy(),
        instance_map=owner,
        instances=table,
        frame_id=frame.frame_id,
        nocs=nocs,
        nocs_mask=nocs_mask,
    )


def _nocs_targets(
    frame: NocsFrame, selected: list[_Selected], table: InstanceTable
) -> tuple[np.ndarray, np.ndarray]:
    """(3, H, W) float32 NOCS-map target and (H, W) bool mask of the selected instances' pixels
    with a finite coordinate (all False for a frame without a NOCS map).

    A symmetric instance's target rotation is ``R_c = R Ry(phi)``; its map is rotated to match,
    ``p' = R_c^T R p``, so that the map and the pose target describe the same canonical frame.
    """
    nocs = np.zeros((3, *frame.shape), dtype=np.float32)
    mask = np.zeros(frame.shape, dtype=bool)
    if frame.coord is None:
        return nocs, mask
    for k, sel in enumerate(selected):
        rows, cols = sel.pixels
        coords = frame.coord[rows, cols].astype(np.float64)  # (n, 3)
        finite = np.isfinite(coords).all(axis=1)
        to_target = table.rotation[k].astype(np.float64).T @ table.rotation_raw[k]
        coords = coords[finite] @ to_target.T
        nocs[:, rows[finite], cols[finite]] = coords.T
        mask[rows[finite], cols[finite]] = True
    return nocs, mask
