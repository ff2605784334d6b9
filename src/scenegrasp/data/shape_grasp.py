"""Stage-1 data: the (instance, scale) grasp-label files of an object set, as training batches.

One item is one label file ``grasp_labels/<split>/<synset>/<instance>/scale_<k>.npz`` (see
:mod:`scenegrasp.objects.grasp_labels`), its labelled points shuffled and subsampled to ``n_points``
without replacement. A file with fewer points than ``n_points`` is an error (``ValueError``
naming the file): sampling with replacement would duplicate points and bias the Chamfer loss,
and the labeller writes a fixed number of points per file, so the fix is to match ``n_points``
to it (``labeller.n_points``) or regenerate.

A batch (default collate) is a dict::

    points        (B, N, 3) float32  encoder input, canonical frame
    scale         (B,)      float32  metric scale s (bounding-box diagonal, m)
    category      (B,)      int64    NOCS class id (0 = distractor)
    gt_points     (B, N, 3) float32  the labelled points (the same points as ``points``, same
                                     order; ``points`` differs only with ``augment=True``)
    gt_success    (B, N)    float32  grasp success in {0, 1}
    gt_approach   (B, N, 3) float32  approach a (zeros where no grasp)
    gt_baseline   (B, N, 3) float32  baseline b
    gt_width      (B, N)    float32  width (m), 0 where no contact
    gt_width_bin  (B, N)    int64    width bin, -1 where no contact
    instance_id   list[str]

Determinism: the subsample of item ``i`` in epoch ``e`` is drawn from its own generator seeded by
``(seed, e, i)``, so it does not depend on the worker that loads it, the number of workers or the
order items are loaded in. The training loader's :class:`EpochSampler` passes ``(epoch, index)``
keys to the dataset and its shuffle order is seeded by ``(seed, epoch)``; Lightning calls its
``set_epoch`` before every epoch (a sampler in the main process, so it works with persistent
workers too). Validation and test sets use epoch 0 always: the same points every evaluation.
Under DDP, Lightning wraps the sampler (``use_distributed_sampler``) and its ``set_epoch`` then
reaches the wrapper only: every epoch draws the epoch-0 subsamples, still deterministic.

Splits are by instance: an object set puts every instance in one split folder, and
:func:`assert_disjoint_instances` (called by the datamodule's ``setup``) refuses sets where an
instance id appears in two splits.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from scenegrasp.objects.categories import get_category
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.objects.object_set import ObjectItem, ObjectSet

_GENERATE_HINT = (
    "make one with `scenegrasp generate objects` (e.g. `scenegrasp generate objects "
    "objects=tiny labeller=fast`) and pass its out_dir as root"
)
# Bits of the seed sequence that tell the shuffle order apart from the per-item draws.
_ITEM_STREAM, _ORDER_STREAM = 0, 1

BATCH_KEYS: tuple[str, ...] = (
    "points", "scale", "category", "gt_points", "gt_success", "gt_approach", "gt_baseline",
    "gt_width", "gt_width_bin", "instance_id",
)  # fmt: skip


def _open_object_set(root: str | os.PathLike[str]) -> ObjectSet:
    root = Path(root)
    if not (root / "obj_models").is_dir():
        what = "not found" if not root.exists() else "is not an object set (no obj_models/)"
        raise FileNotFoundError(f"object-set root {root} {what}; {_GENERATE_HINT}")
    return ObjectSet(root)


def _check_seed(seed: int, name: str = "seed") -> int:
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"{name} must be a non-negative int, got {seed!r}")
    return int(seed)


class ShapeGraspDataset(Dataset):
    """Every (instance, scale) label file of one split of an object set; see the module docstring.

    Args:
        root: object-set root (``obj_models/`` and ``grasp_labels/`` inside).
        split: split folder, e.g. ``"train"``.
        n_points: points per item, drawn without replacement from the file's labelled points.
        categories: category names to keep; ``None``: every labelled instance of the split
            (distractors too when the set labels them; their class id is 0).
        seed: base seed of the per-item subsampling (non-negative int).
        augment: add Gaussian noise of std ``jitter_std`` (canonical units) to the encoder
            input ``points`` only; the ground truth is never changed.
        jitter_std: see ``augment``.

    ``dataset[i]`` draws epoch :attr:`epoch` (0 unless :meth:`set_epoch` was called);
    ``dataset[(epoch, i)]`` draws the given epoch (what :class:`EpochSampler` passes).

    Raises:
        FileNotFoundError: the root or the split is missing, or the split has no label files.
        ValueError: an unknown category, bad ``n_points``/``seed``, or a label file with fewer
            than ``n_points`` points (the first file is read here, every file when loaded).
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: str,
        n_points: int,
        categories: Sequence[str] | None = None,
        seed: int = 0,
        augment: bool = False,
        jitter_std: float = 0.002,
    ) -> None:
        if isinstance(n_points, bool) or int(n_points) != n_points or n_points < 1:
            raise ValueError(f"n_points must be a positive int, got {n_points!r}")
        if not jitter_std >= 0:
            raise ValueError(f"jitter_std must be non-negative, got {jitter_std!r}")
        self.root = Path(root)
        self.split = split
        self.n_points = int(n_points)
        self.seed = _check_seed(seed)
        self.augment = bool(augment)
        self.jitter_std = float(jitter_std)
        self.epoch = 0
        objects = _open_object_set(self.root)
        if split not in objects.splits():
            raise FileNotFoundError(
                f"split {split!r} not found in {self.root / 'obj_models'} (present: "
                f"{', '.join(objects.splits()) or 'none'}); {_GENERATE_HINT}"
            )
        if categories is None:
            items = objects.items(split)
        else:
            names = sorted({get_category(c).name for c in categories})
            items = [it for name in names for it in objects.items(split, name)]
        self.items: list[ObjectItem] = [it for it in items if it.label_paths]
        self.entries: list[tuple[ObjectItem, int]] = [
            (it, k) for it in self.items for k in range(len(it.label_paths))
        ]
        if not self.entries:
            which = f" of categories {list(categories)}" if categories is not None else ""
            raise FileNotFoundError(
                f"no grasp label files{which} under {self.root / 'grasp_labels' / split}; "
                f"{_GENERATE_HINT}"
            )
        self._class_ids = {it.category: get_category(it.category).nocs_id for it in self.items}
        self._check_points_per_file(self.entries[0])

    def __repr__(self) -> str:
        return (
            f"ShapeGraspDataset({str(self.root)!r}, split={self.split!r}, "
            f"n_points={self.n_points}, items={len(self)}, instances={len(self.items)})"
        )

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def instance_ids(self) -> list[str]:
        """Instance ids of the split (those with labels), sorted by category then id."""
        return [it.instance_id for it in self.items]

    @property
    def categories(self) -> list[str]:
        """Category names present, sorted."""
        return sorted(self._class_ids)

    def set_epoch(self, epoch: int) -> None:
        """Epoch used by integer keys ``dataset[i]``."""
        self.epoch = _check_seed(epoch, "epoch")

    def path(self, index: int) -> Path:
        item, k = self.entries[index]
        return item.label_paths[k]

    def label_summaries(self) -> Iterator[tuple[int, float, np.ndarray]]:
        """``(NOCS class id, scale (m), success (M,))`` of every item, read from its label file
        (what :class:`~scenegrasp.metrics.grasp_prior.CategoryScalePrior` is fitted on)."""
        for item, k in self.entries:
            labels = GraspLabels.load(item.label_paths[k])
            yield self._class_ids[item.category], float(labels.scale), labels.success

    def _check_points_per_file(self, entry: tuple[ObjectItem, int]) -> None:
        item, k = entry
        path = item.label_paths[k]
        with np.load(path, allow_pickle=False) as z:
            count = z["points"].shape[0] if "points" in z.files else 0
        self._require_points(count, path)

    def _require_points(self, count: int, path: Path) -> None:
        if count < self.n_points:
            raise ValueError(
                f"{path} holds {count} labelled points, fewer than n_points={self.n_points}; "
                "items are drawn without replacement: lower n_points to at most the labeller's "
                "n_points, or regenerate the object set with more points"
            )

    def _key(self, key: int | tuple[int, int]) -> tuple[int, int]:
        if isinstance(key, tuple):
            epoch, index = key
        else:
            epoch, index = self.epoch, key
        index = int(index)
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} items")
        return _check_seed(epoch, "epoch"), index

    def generator(self, epoch: int, index: int) -> np.random.Generator:
        """The generator of item ``index`` in ``epoch`` (seeded by ``(seed, epoch, index)``)."""
        return np.random.default_rng([self.seed, _ITEM_STREAM, epoch, index])

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Any]:
        epoch, index = self._key(key)
        item, k = self.entries[index]
        path = item.label_paths[k]
        labels = GraspLabels.load(path)
        self._require_points(len(labels.points), path)
        rng = self.generator(epoch, index)
        pick = rng.permutation(len(labels.points))[: self.n_points]
        gt_points = torch.from_numpy(np.ascontiguousarray(labels.points[pick], dtype=np.float32))
        points = gt_points.clone()
        if self.augment and self.jitter_std > 0:
            noise = rng.normal(0.0, self.jitter_std, size=points.shape).astype(np.float32)
            points += torch.from_numpy(noise)
        return {
            "points": points,
            "scale": torch.tensor(labels.scale, dtype=torch.float32),
            "category": torch.tensor(self._class_ids[item.category], dtype=torch.int64),
            "gt_points": gt_points,
            "gt_success": torch.from_numpy(labels.success[pick].astype(np.float32)),
            "gt_approach": torch.from_numpy(labels.approach[pick].astype(np.float32)),
            "gt_baseline": torch.from_numpy(labels.baseline[pick].astype(np.float32)),
            "gt_width": torch.from_numpy(labels.width[pick].astype(np.float32)),
            "gt_width_bin": torch.from_numpy(labels.width_bin[pick].astype(np.int64)),
            "instance_id": item.instance_id,
        }


class EpochSampler(Sampler[tuple[int, int]]):
    """Yields ``(epoch, index)`` keys for :class:`ShapeGraspDataset`, shuffled per epoch.

    The order of epoch ``e`` is a permutation seeded by ``(seed, e)``; ``set_epoch`` (Lightning
    calls it before each epoch) advances ``e``.
    """

    def __init__(self, n: int, seed: int = 0, shuffle: bool = True) -> None:
        self.n = int(n)
        self.seed = _check_seed(seed)
        self.shuffle = shuffle
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = _check_seed(epoch, "epoch")

    def __len__(self) -> int:
        return self.n

    def __iter__(self) -> Iterator[tuple[int, int]]:
        if self.shuffle:
            order = np.random.default_rng([self.seed, _ORDER_STREAM, self.epoch]).permutation(
                self.n
            )
        else:
            order = np.arange(self.n)
        epoch = self.epoch
        return iter([(epoch, int(i)) for i in order])


def assert_disjoint_instances(train: Any, val: Any = None, test: Any = None) -> None:
    """Raise ``ValueError`` if an instance id appears in two of the splits.

    Each argument is a :class:`ShapeGraspDataset` (anything with ``instance_ids``), an iterable
    of instance ids, or ``None`` (skipped).
    """
    named: dict[str, set[str]] = {}
    for name, split in (("train", train), ("val", val), ("test", test)):
        if split is None:
            continue
        if isinstance(split, str):
            raise TypeError(f"{name}: pass a dataset or a list of instance ids, not {split!r}")
        ids: Iterable[str] = getattr(split, "instance_ids", split)
        label = getattr(split, "split", name)
        label = label if isinstance(label, str) else name
        named[f"{name} ({label})" if label != name else name] = {str(i) for i in ids}
    names = list(named)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            shared = sorted(named[a] & named[b])
            if shared:
                more = f" and {len(shared) - 5} more" if len(shared) > 5 else ""
                raise ValueError(
                    f"splits {a} and {b} share {len(shared)} instance(s): "
                    f"{', '.join(shared[:5])}{more}; stage-1 splits must be by instance "
                    "(an instance in one split only)"
                )


class SplitLoaders:
    """The three dataloaders of a datamodule with ``splits`` {role: split or None}, a ``_dataset(
    role)`` method and ``batch_size``, ``seed``, ``num_workers``, ``pin_memory``, ``drop_last``:
    the training loader draws with an :class:`EpochSampler`, the others in order."""

    splits: dict[str, str | None]
    batch_size: int
    seed: int
    num_workers: int
    pin_memory: bool
    drop_last: bool

    def _dataset(self, role: str) -> Any:
        raise NotImplementedError

    def _loader(self, role: str, shuffle: bool) -> DataLoader:
        dataset = self._dataset(role)
        if dataset is None:
            raise ValueError(f"no {role} split configured (data.{role}_split is null)")
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            sampler=EpochSampler(len(dataset), self.seed, shuffle=True) if shuffle else None,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.num_workers > 0,
            drop_last=self.drop_last and shuffle,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader | list:
        return self._loader("val", shuffle=False) if self.splits["val"] is not None else []

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)


class ShapeGraspDataModule(SplitLoaders, pl.LightningDataModule):
    """Train / val / test :class:`ShapeGraspDataset` s of one object set.

    Args:
        root: object-set root (``scenegrasp generate objects`` writes one).
        batch_size: objects per batch (paper: 128).
        num_workers: loader worker processes (0: load in the main process).
        n_points: points per item (the labeller's ``n_points``, 2048, or fewer).
        categories: category names to keep (``None``: all).
        train_split, val_split, test_split: split folder names; ``None`` skips that split.
        seed: base seed of sampling and shuffling (see the module docstring).
        augment: input jitter on the training set (see :class:`ShapeGraspDataset`).
        pin_memory: the loaders' ``pin_memory``.
        drop_last: drop the last, smaller, training batch.

    Loaders keep their workers between epochs (``persistent_workers``) when ``num_workers > 0``.
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        batch_size: int = 32,
        num_workers: int = 0,
        n_points: int = 2048,
        categories: Sequence[str] | None = None,
        train_split: str | None = "train",
        val_split: str | None = "val",
        test_split: str | None = "test",
        seed: int = 0,
        augment: bool = False,
        pin_memory: bool = False,
        drop_last: bool = False,
    ) -> None:
        super().__init__()
        if isinstance(batch_size, bool) or int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
        if isinstance(num_workers, bool) or int(num_workers) != num_workers or num_workers < 0:
            raise ValueError(f"num_workers must be a non-negative int, got {num_workers!r}")
        self.root = Path(root)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.n_points = int(n_points)
        self.categories = list(categories) if categories is not None else None
        self.splits = {"train": train_split, "val": val_split, "test": test_split}
        self.seed = _check_seed(seed)
        self.augment = bool(augment)
        self.pin_memory = bool(pin_memory)
        self.drop_last = bool(drop_last)
        self.datasets: dict[str, ShapeGraspDataset] = {}

    def _dataset(self, role: str) -> ShapeGraspDataset | None:
        split = self.splits[role]
        if split is None:
            return None
        if role not in self.datasets:
            self.datasets[role] = ShapeGraspDataset(
                self.root,
                split,
                self.n_points,
                categories=self.categories,
                seed=self.seed,
                augment=self.augment and role == "train",
            )
        return self.datasets[role]

    def setup(self, stage: str | None = None) -> None:
        """Build the datasets ``stage`` needs and check that the splits share no instance.

        ``fit``: train and val; ``validate``: val; ``test``: test; ``None``: all.
        """
        roles = {
            "fit": ("train", "val"),
            "validate": ("val",),
            "test": ("test",),
            "predict": ("test",),
            None: ("train", "val", "test"),
        }.get(stage, ("train", "val", "test"))
        for role in roles:
            self._dataset(role)
        assert_disjoint_instances(*(self._instance_ids(r) for r in ("train", "val", "test")))

    def _instance_ids(self, role: str) -> list[str] | None:
        """Ids of a split for the disjointness check (a listing; no dataset is built)."""
        if role in self.datasets:
            return self.datasets[role].instance_ids
        split = self.splits[role]
        if split is None:
            return None
        objects = _open_object_set(self.root)
        if split not in objects.splits():
            return None
        return [it.instance_id for it in objects.items(split) if it.label_paths]
