"""Stage-2 data: NOCS-layout frames with their scene targets, as training batches.

One item is one frame (:class:`~scenegrasp.nocs.frame.NocsFrame`) and its targets from
:func:`~scenegrasp.data.scene_targets.make_scene_targets`. A batch (default collate) is a dict::

    rgb               (B, 3, H, W)    float32  network input, [0, 1] (colour-jittered in training)
    depth             (B, 1, H, W)    float32  network input, metres, 0 = no reading (noised in
                                               training when a depth-noise model is configured)
    heatmap           (B, 1, H, W)    float32  targets, see scene_targets
    segmentation      (B, H, W)       int64
    depth_target      (B, 1, H, W)    float32
    embedding         (B, E, h, w)    float32  h, w = H / stride, W / stride
    pose              (B, 13, h, w)   float32
    field_mask        (B, h, w)       bool
    embedding_mask    (B, h, w)       bool
    field_heatmap     (B, 1, h, w)    float32
    instance_map      (B, h, w)       int64    row of the gt_* table, -1 elsewhere
    nocs              (B, 3, H, W)    float32  NOCS-map target (see scene_targets)
    nocs_mask         (B, H, W)       bool
    gt_inst_id        (B, M)          int64    the padded instance table (M = max_instances):
    gt_class_id       (B, M)          int64    see scene_targets.InstanceTable
    gt_rotation       (B, M, 3, 3)    float32
    gt_rotation_raw   (B, M, 3, 3)    float32
    gt_translation    (B, M, 3)       float32
    gt_scale          (B, M)          float32
    gt_size           (B, M, 3)       float32
    gt_centre_px      (B, M, 2)       float32
    gt_handle_visible (B, M)          int8
    gt_valid          (B, M)          bool
    gt_embedding_valid (B, M)         bool
    intrinsics        (B, 3, 3)       float32
    frame_id          list[str]

Augmentation (:class:`AugmentConfig`, the training split only) changes the two inputs, never a
target: a colour jitter of ``rgb`` and a fresh draw of sensor noise for ``depth`` from an
injected depth-noise model (any callable ``(depth, rng) -> depth``; from a config,
:func:`scenegrasp.scenes.noise.apply_depth_noise` with its ``DepthNoiseConfig``). By default the
noise is drawn on the frame's clean depth, so that every epoch sees new noise instead of noise on
noise; frames without a clean depth (real sensors) keep their observed depth. Frames carry no
normals, so the noise model's grazing-angle dropout is skipped here.

Determinism: as in :mod:`scenegrasp.data.shape_grasp`, the augmentation of item ``i`` in epoch
``e`` comes from generators seeded by ``(seed, stream, e, i)`` (one stream for colour, one for
depth noise), so it does not depend on the worker or the loading order; the training loader's
:class:`~scenegrasp.data.shape_grasp.EpochSampler` passes ``(epoch, index)`` keys and shuffles
by ``(seed, epoch)``. Validation and test items are never augmented.

Embeddings (model id -> stage-1 embedding) travel as an ``.npz`` written by
:func:`save_embeddings` and read by :func:`load_embeddings`.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import inspect
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol, TypeVar

import lightning.pytorch as pl
import numpy as np
import torch
from omegaconf import DictConfig, ListConfig, OmegaConf
from torch.utils.data import Dataset

from scenegrasp.data.scene_augment import AugmentConfig, jitter_color
from scenegrasp.data.scene_embeddings import load_embeddings, load_embeddings_meta, save_embeddings
from scenegrasp.data.scene_targets import SceneTargetConfig, SceneTargets, make_scene_targets
from scenegrasp.data.shape_grasp import SplitLoaders
from scenegrasp.nocs.frame import NocsFrame
from scenegrasp.nocs.virtual_camera import ResampledFrames, camera_matrix

__all__ = [
    "AugmentConfig",
    "FrameSource",
    "SceneDataModule",
    "SceneTargetDataset",
    "jitter_color",
    "load_embeddings",
    "load_embeddings_meta",
    "save_embeddings",
]

# Bits of the seed sequence that tell the colour and depth-noise draws apart (stage 1 uses 0, 1).
_COLOR_STREAM, _DEPTH_STREAM = 2, 3

DepthNoise = Callable[..., np.ndarray]
_Config = TypeVar("_Config")


class FrameSource(Protocol):
    """What the dataset reads frames from: a list of frames, a ``NocsRoot``, ..."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> NocsFrame: ...


# --------------------------------------------------------------------------------------------
# Dataset
# --------------------------------------------------------------------------------------------


def _check_seed(value: int, name: str) -> int:
    if isinstance(value, bool) or int(value) != value or value < 0:
        raise ValueError(f"{name} must be a non-negative int, got {value!r}")
    return int(value)


def _or_zeros(array: np.ndarray | None, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    return np.zeros(shape, dtype=dtype) if array is None else array


def _targets_to_tensors(targets: SceneTargets) -> dict[str, torch.Tensor]:
    out = {
        "heatmap": torch.from_numpy(targets.heatmap[None]),
        "segmentation": torch.from_numpy(targets.segmentation),
        "depth_target": torch.from_numpy(targets.depth[None]),
        "embedding": torch.from_numpy(targets.embedding),
        "pose": torch.from_numpy(targets.pose),
        "field_mask": torch.from_numpy(targets.field_mask),
        "embedding_mask": torch.from_numpy(targets.embedding_mask),
        "field_heatmap": torch.from_numpy(targets.field_heatmap[None]),
        "instance_map": torch.from_numpy(targets.instance_map.astype(np.int64)),
        "nocs": torch.from_numpy(_or_zeros(targets.nocs, (3, *targets.heatmap.shape), np.float32)),
        "nocs_mask": torch.from_numpy(_or_zeros(targets.nocs_mask, targets.heatmap.shape, bool)),
    }
    for name, array in targets.instances.arrays().items():
        out[f"gt_{name}"] = torch.from_numpy(array)
    return out


class SceneTargetDataset(Dataset):
    """Frames and their scene targets; see the module docstring for an item's keys.

    Args:
        frames: the frames (anything with ``len`` and integer indexing).
        embeddings: ``model_id`` -> (E,) stage-1 embedding, or ``None`` (no embedding targets).
        target_config: target settings (defaults: :class:`SceneTargetConfig`).
        augment: input augmentation, ``None`` for none (validation and test).
        seed: base seed of the augmentation (non-negative int).
        depth_noise: depth-noise model ``(depth (H, W) float32 m, rng) -> depth``, or ``None``.

    ``dataset[i]`` uses epoch :attr:`epoch` (0 unless :meth:`set_epoch` was called);
    ``dataset[(epoch, i)]`` the given epoch (what :class:`EpochSampler` passes).
    """

    def __init__(
        self,
        frames: FrameSource,
        embeddings: Mapping[str, np.ndarray] | None = None,
        target_config: SceneTargetConfig | None = None,
        *,
        augment: AugmentConfig | None = None,
        seed: int = 0,
        depth_noise: DepthNoise | None = None,
    ) -> None:
        self.frames = frames
        self.embeddings = embeddings
        self.target_config = target_config if target_config is not None else SceneTargetConfig()
        self.augment = augment if augment is not None and augment.enabled else None
        self.seed = _check_seed(seed, "seed")
        self.depth_noise = depth_noise
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.frames)

    def __repr__(self) -> str:
        return (
            f"SceneTargetDataset(frames={len(self)}, augment={self.augment is not None}, "
            f"depth_noise={self.depth_noise is not None}, seed={self.seed})"
        )

    def instance_scales(self, max_frames: int = 64) -> tuple[np.ndarray, np.ndarray]:
        """(N,) class ids and (N,) scales (m) of the posed objects (classes 1..6) of up to
        ``max_frames`` frames spread evenly over the dataset (for a per-class scale prior)."""
        classes, scales = [], []
        for i in self._spread_frames(max_frames):
            for inst in self.frames[int(i)].instances:
                if inst.class_id > 0 and inst.scale is not None and np.isfinite(inst.scale):
                    classes.append(int(inst.class_id))
                    scales.append(float(inst.scale))
        return np.asarray(classes, dtype=np.int64), np.asarray(scales, dtype=np.float64)

    def _spread_frames(self, max_frames: int) -> np.ndarray:
        """Indices of up to ``max_frames`` frames spread evenly over the dataset."""
        n = len(self.frames)
        return np.unique(np.linspace(0, max(n - 1, 0), min(n, max_frames)).round().astype(int))

    def instance_embeddings(self, max_frames: int = 64) -> tuple[np.ndarray, np.ndarray]:
        """(N,) class ids and (N, E) stage-1 embeddings of the objects (classes 1..6) of up to
        ``max_frames`` frames spread evenly over the dataset, one row per appearance; (0,) and
        (0, 0) without embeddings (for the network's mean-embedding start)."""
        none = np.zeros(0, dtype=np.int64), np.zeros((0, 0), dtype=np.float32)
        if self.embeddings is None:
            return none
        found = [(int(inst.class_id), self.embeddings[inst.model_id])
                 for i in self._spread_frames(max_frames)
                 for inst in self.frames[int(i)].instances
                 if inst.class_id > 0 and inst.model_id in self.embeddings]  # fmt: skip
        if not found:
            return none
        classes, codes = zip(*found, strict=True)
        return np.asarray(classes, dtype=np.int64), np.stack(codes).astype(np.float32)

    def set_epoch(self, epoch: int) -> None:
        """Epoch used by integer keys ``dataset[i]``."""
        self.epoch = _check_seed(epoch, "epoch")

    def _key(self, key: int | tuple[int, int]) -> tuple[int, int]:
        epoch, index = key if isinstance(key, tuple) else (self.epoch, key)
        index = int(index)
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} frames")
        return _check_seed(epoch, "epoch"), index

    def generator(self, stream: int, epoch: int, index: int) -> np.random.Generator:
        """The generator of one augmentation stream of item ``index`` in ``epoch``."""
        return np.random.default_rng([self.seed, stream, epoch, index])

    def _rgb(self, frame: NocsFrame, epoch: int, index: int) -> np.ndarray:
        rgb = frame.color.astype(np.float32) / np.float32(255.0)
        if self.augment is None:
            return rgb
        rng = self.generator(_COLOR_STREAM, epoch, index)
        if rng.random() < self.augment.color_probability:
            rgb = jitter_color(rgb, rng, self.augment)
        return rgb

    def _depth(self, frame: NocsFrame, epoch: int, index: int) -> np.ndarray:
        depth = np.array(frame.depth, dtype=np.float32)  # a copy: items never share frames' memory
        if self.augment is None or self.depth_noise is None:
            return depth
        source = depth if self.augment.depth_noise_input == "observed" else frame.depth_clean
        if source is None:
            return depth
        rng = self.generator(_DEPTH_STREAM, epoch, index)
        if rng.random() >= self.augment.depth_noise_probability:
            return depth
        source = np.array(source, dtype=np.float32)
        noisy = np.asarray(self.depth_noise(source, rng))
        if noisy.shape != depth.shape:
            raise ValueError(
                f"frame {frame.frame_id!r}: the depth-noise model returned shape {noisy.shape}, "
                f"expected {depth.shape}"
            )
        return noisy.astype(np.float32, copy=False)

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Any]:
        epoch, index = self._key(key)
        frame = self.frames[index]
        targets = make_scene_targets(frame, self.embeddings, self.target_config)
        rgb = self._rgb(frame, epoch, index)
        depth = self._depth(frame, epoch, index)
        item: dict[str, Any] = {
            "rgb": torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1))),
            "depth": torch.from_numpy(np.ascontiguousarray(depth[None])),
        }
        item.update(_targets_to_tensors(targets))
        item["intrinsics"] = torch.from_numpy(frame.intrinsics.astype(np.float32))
        item["frame_id"] = frame.frame_id
        return item


# --------------------------------------------------------------------------------------------
# Datamodule
# --------------------------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=True)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    return value


def _unknown_keys_error(what: str, unknown: list[str], known: list[str]) -> ValueError:
    hints = []
    for key in unknown:
        close = difflib.get_close_matches(key, known, n=1)
        hints.append(f"{key!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    return ValueError(f"{what} has unknown keys {', '.join(hints)}; valid keys: {sorted(known)}")


def _config_from(cls: type[_Config], value: Any, what: str) -> _Config:
    """``cls`` from a mapping (unknown keys named in a ValueError), an instance, or ``None``."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    fields = _plain(value)
    if not isinstance(fields, Mapping):
        raise TypeError(f"{what} must be a mapping of {cls.__name__} fields, got {value!r}")
    fields = {str(k): v for k, v in fields.items() if k != "_target_"}
    known = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(fields) - set(known))
    if unknown:
        raise _unknown_keys_error(what, unknown, known)
    return cls(**fields)


def _depth_noise_model(value: Any) -> DepthNoise | None:
    """``apply_depth_noise`` bound to a ``DepthNoiseConfig`` from ``value``; ``None`` for none."""
    if value is None:
        return None
    from scenegrasp.scenes.noise import DepthNoiseConfig, apply_depth_noise

    config = _config_from(DepthNoiseConfig, value, "data.depth_noise")
    if not getattr(config, "enabled", True):
        return None
    return functools.partial(apply_depth_noise, config=config)


class SceneDataModule(SplitLoaders, pl.LightningDataModule):
    """Train / val / test :class:`SceneTargetDataset` s over a NOCS-layout root.

    Args:
        root: the dataset root (NOCS CAMERA, REAL, or our generated scenes).
        train_split, val_split, test_split: split folder names (e.g. ``train``, ``val``,
            ``real_test``); ``None`` skips that split.
        flavour, obj_models: passed to ``NocsRoot``.
        embeddings_path: ``.npz`` of stage-1 embeddings (:func:`save_embeddings`), or ``None``
            (no embedding targets).
        batch_size: frames per batch (public code: 64).
        num_workers: loader worker processes (0: load in the main process).
        max_frames: at most this many frames per split (``None``: all).
        camera: ``{fx, fy, cx, cy, width, height}`` of a virtual camera every split's frames
            are resampled into before their targets are made
            (:class:`~scenegrasp.nocs.virtual_camera.ResampledFrames`; e.g. half the rendered
            size for a CPU budget), or ``None``: the frames as stored. The checkpoint records it
            as the training camera, so the predictor resamples a user's image the same way.
        target: :class:`SceneTargetConfig` fields.
        augment: :class:`AugmentConfig` fields (training split only).
        depth_noise: ``DepthNoiseConfig`` fields for the training depth noise, or ``None`` (no
            depth noise; so is ``enabled: false``).
        seed: base seed of augmentation and shuffling.
        pin_memory: the loaders' ``pin_memory``.
        drop_last: drop the last, smaller, training batch.

    Nothing is read before :meth:`setup`. Loaders keep their workers between epochs
    (``persistent_workers``) when ``num_workers > 0``. Unknown keys in ``target``, ``augment``
    or ``depth_noise`` are a ``ValueError`` naming them; :meth:`from_config` checks the top
    level too.
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        train_split: str | None = "train",
        val_split: str | None = "val",
        test_split: str | None = None,
        flavour: str = "auto",
        obj_models: str | os.PathLike[str] | None = None,
        embeddings_path: str | os.PathLike[str] | None = None,
        batch_size: int = 8,
        num_workers: int = 0,
        max_frames: int | None = None,
        camera: Mapping[str, Any] | None = None,
        target: SceneTargetConfig | Mapping[str, Any] | None = None,
        augment: AugmentConfig | Mapping[str, Any] | None = None,
        depth_noise: Any = None,
        seed: int = 0,
        pin_memory: bool = False,
        drop_last: bool = False,
    ) -> None:
        super().__init__()
        if isinstance(batch_size, bool) or int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"data.batch_size must be a positive int, got {batch_size!r}")
        self.root = Path(root)
        self.splits = {"train": train_split, "val": val_split, "test": test_split}
        self.flavour = flavour
        self.obj_models = obj_models
        self.embeddings_path = Path(embeddings_path) if embeddings_path is not None else None
        self.batch_size = int(batch_size)
        self.num_workers = _check_seed(num_workers, "data.num_workers")
        self.max_frames = max_frames
        self.camera = None if camera is None else dict(camera)
        if self.camera is not None:
            camera_matrix(self.camera, "data.camera")  # refuse a bad camera before any reading
        self.target = _config_from(SceneTargetConfig, target, "data.target")
        self.augment = _config_from(AugmentConfig, augment, "data.augment")
        self.depth_noise = _depth_noise_model(depth_noise)
        self.seed = _check_seed(seed, "data.seed")
        self.pin_memory = bool(pin_memory)
        self.drop_last = bool(drop_last)
        self.datasets: dict[str, SceneTargetDataset] = {}
        self._embeddings: dict[str, np.ndarray] | None = None
        self._embeddings_loaded = False

    @classmethod
    def from_config(cls, config: Mapping[str, Any] | DictConfig) -> SceneDataModule:
        """The datamodule from a config mapping; a key it does not take is a ``ValueError``."""
        values = _plain(config)
        values = {str(k): v for k, v in values.items() if k != "_target_"}
        known = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise _unknown_keys_error("data config", unknown, known)
        return cls(**values)

    def _open_split(self, split: str) -> FrameSource:
        """The frames of one split folder (a ``NocsRoot``)."""
        from scenegrasp.nocs.root import NocsRoot

        return NocsRoot(
            self.root,
            split,
            flavour=self.flavour,
            obj_models=self.obj_models,
            max_frames=self.max_frames,
        )

    @property
    def embeddings(self) -> dict[str, np.ndarray] | None:
        """The embeddings of ``embeddings_path`` (read once), ``None`` without one."""
        if not self._embeddings_loaded and self.embeddings_path is not None:
            mapping = load_embeddings(self.embeddings_path)
            dim = len(next(iter(mapping.values())))
            if dim != self.target.embedding_dim:
                raise ValueError(
                    f"embeddings file {self.embeddings_path} holds {dim}-d embeddings, but "
                    f"data.target.embedding_dim is {self.target.embedding_dim}"
                )
            self._embeddings = mapping
        self._embeddings_loaded = True
        return self._embeddings

    def _dataset(self, role: str) -> SceneTargetDataset | None:
        split = self.splits[role]
        if split is None:
            return None
        if role not in self.datasets:
            train = role == "train"
            frames = self._open_split(split)
            if self.camera is not None:
                frames = ResampledFrames(frames, self.camera)
            self.datasets[role] = SceneTargetDataset(
                frames,
                self.embeddings,
                self.target,
                augment=self.augment if train else None,
                seed=self.seed,
                depth_noise=self.depth_noise if train else None,
            )
        return self.datasets[role]

    def setup(self, stage: str | None = None) -> None:
        """Build the datasets ``stage`` needs.

        ``fit``: train and val; ``validate``: val; ``test``/``predict``: test; ``None``: all.
        """
        roles = {
            "fit": ("train", "val"),
            "validate": ("val",),
            "test": ("test",),
            "predict": ("test",),
        }.get(stage or "", ("train", "val", "test"))
        for role in roles:
            self._dataset(role)
