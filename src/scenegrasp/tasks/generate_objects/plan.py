"""The instances an object-set config asks for: ids, seeds, scales, user meshes, and the hashed config."""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from scenegrasp.config import ConfigError
from scenegrasp.objects.categories import (
    CATEGORIES,
    DISTRACTOR,
    get_category,
    sample_scales,
)
from scenegrasp.tasks.generate_objects.manifest import MANIFEST_FORMAT_VERSION

SPLITS: tuple[str, ...] = ("train", "val", "test")

SCALE_DISTRIBUTIONS: tuple[str, ...] = ("uniform", "stratified", "loguniform")

# The scales are drawn from np.random.default_rng([seed, SCALE_STREAM]): derived from the
# instance seed, but not the same stream as the one the shape generator draws from.
SCALE_STREAM = 1

# An instance whose shape cannot be built is rebuilt from derived seeds (build_seed) this many
# times before it counts as failed; its scales and labeller seed stay those of its own seed.
BUILD_RETRIES = 3


@dataclass(frozen=True)
class InstanceTask:
    """One instance to make: its mesh and the labels at all its scales."""

    category: str
    synset: str
    split: str
    index: int
    instance_id: str
    seed: int
    scales: tuple[float, ...]
    distractor: bool
    label: bool
    meta: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)
    source: str | None = None  # a user mesh file (objects.meshes); None: procedural
    up_axis: str = "y"
    repair: bool | str = True

    @property
    def mesh_relpath(self) -> str:
        return f"obj_models/{self.split}/{self.synset}/{self.instance_id}/model.obj"

    @property
    def labels_reldir(self) -> str:
        return f"grasp_labels/{self.split}/{self.synset}/{self.instance_id}"

    @property
    def label_relpaths(self) -> list[str]:
        if not self.label:
            return []
        return [f"{self.labels_reldir}/scale_{k}.npz" for k in range(len(self.scales))]


def instance_id(category: str, split: str, index: int) -> str:
    """``f"{category}_{split}_{index:04d}"``."""
    return f"{category}_{split}_{index:04d}"


def instance_seed(base_seed: int, instance: str) -> int:
    """``zlib.crc32(f"{base_seed}/{instance}")``: stable across processes, machines, versions."""
    return zlib.crc32(f"{base_seed}/{instance}".encode())


def build_seed(seed: int, attempt: int) -> int:
    """The shape seed of build attempt ``attempt`` (0: the instance's own seed)."""
    return seed if attempt == 0 else zlib.crc32(f"{seed}/retry{attempt}".encode())


def instance_scales(category: str, seed: int, n: int, distribution: str) -> tuple[float, ...]:
    """The ``n`` metric scales of an instance (ascending), drawn from its seed."""
    rng = np.random.default_rng([seed, SCALE_STREAM])
    scales = np.sort(sample_scales(category, n, rng, distribution))
    return tuple(float(s) for s in scales)


def _int_counts(node: Any, what: str) -> dict[str, int]:
    if not isinstance(node, Mapping):
        raise ConfigError(f"{what} must map each split ({', '.join(SPLITS)}) to a count")
    unknown = set(node) - set(SPLITS)
    if unknown:
        raise ConfigError(f"{what} has unknown splits {sorted(unknown)}; use {', '.join(SPLITS)}")
    counts = {}
    for split in SPLITS:
        value = node.get(split, 0)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ConfigError(f"{what}.{split} must be a non-negative integer, got {value!r}")
        counts[split] = value
    return counts


def plan_instances(objects: Mapping[str, Any], label_distractors: bool) -> list[InstanceTask]:
    """Every instance of the object set, in a fixed order (split, category, index).

    Args:
        objects: the ``objects`` config node as a plain mapping.
        label_distractors: whether distractors get grasp labels too.

    Raises:
        ConfigError: unknown/duplicate categories, bad counts or an unknown scale distribution.
    """
    categories = list(objects.get("categories") or [])
    if not categories:
        raise ConfigError("objects.categories is empty: name at least one category")
    names = []
    for name in categories:
        if not isinstance(name, str) or name.strip().lower() not in CATEGORIES:
            raise ConfigError(
                f"objects.categories: unknown category {name!r}; valid: {', '.join(CATEGORIES)} "
                "(distractors are set with objects.distractors)"
            )
        names.append(name.strip().lower())
    if len(set(names)) != len(names):
        raise ConfigError(f"objects.categories lists a category twice: {names}")
    instances = _int_counts(objects.get("instances"), "objects.instances")
    distractors = _int_counts(objects.get("distractors") or {}, "objects.distractors")
    n_scales = objects.get("scales_per_instance")
    if isinstance(n_scales, bool) or not isinstance(n_scales, int) or n_scales < 1:
        raise ConfigError(
            f"objects.scales_per_instance must be a positive integer, got {n_scales!r}"
        )
    distribution = objects.get("scale_distribution", "stratified")
    if distribution not in SCALE_DISTRIBUTIONS:
        raise ConfigError(
            f"objects.scale_distribution must be one of {', '.join(SCALE_DISTRIBUTIONS)}, "
            f"got {distribution!r}"
        )
    base_seed = objects.get("base_seed", 0)
    if isinstance(base_seed, bool) or not isinstance(base_seed, int):
        raise ConfigError(f"objects.base_seed must be an integer, got {base_seed!r}")

    tasks = []
    for split in SPLITS:
        groups = [(get_category(n), instances[split], False) for n in names]
        groups.append((DISTRACTOR, distractors[split], True))
        for cat, count, is_distractor in groups:
            for index in range(count):
                iid = instance_id(cat.name, split, index)
                seed = instance_seed(base_seed, iid)
                tasks.append(
                    InstanceTask(
                        category=cat.name,
                        synset=cat.synset,
                        split=split,
                        index=index,
                        instance_id=iid,
                        seed=seed,
                        scales=instance_scales(cat.name, seed, n_scales, distribution),
                        distractor=is_distractor,
                        label=(not is_distractor) or label_distractors,
                    )
                )
    if objects.get("meshes") is not None:
        tasks += _plan_user_meshes(objects["meshes"], tasks, base_seed, n_scales, distribution)
    return tasks


def _plan_user_meshes(
    node: Mapping[str, Any],
    planned: Sequence[InstanceTask],
    base_seed: int,
    n_scales: int,
    distribution: str,
) -> list[InstanceTask]:
    """One task per mesh of ``objects.meshes`` (:mod:`scenegrasp.objects.mesh_sources`); ids
    ``<category>_<split>_<file stem>``, indices after the procedural instances'."""
    from scenegrasp.objects.mesh_io import is_repair_mode
    from scenegrasp.objects.mesh_sources import find_mesh_entries

    repair = node.get("repair", True)
    if not is_repair_mode(repair):
        raise ConfigError(f"objects.meshes.repair must be true, false, winding, manifold, "
                          f"meshfix or hull, got {repair!r}")  # fmt: skip
    taken = {t.instance_id for t in planned}
    counts: dict[tuple[str, str], int] = {}
    for t in planned:
        counts[(t.category, t.split)] = counts.get((t.category, t.split), 0) + 1
    tasks = []
    for entry in find_mesh_entries(node):
        iid, n = f"{entry.category}_{entry.split}_{entry.name}", 1
        while iid in taken:
            n += 1
            iid = f"{entry.category}_{entry.split}_{entry.name}-{n}"
        taken.add(iid)
        index = counts.get((entry.category, entry.split), 0)
        counts[(entry.category, entry.split)] = index + 1
        seed = instance_seed(base_seed, iid)
        if entry.scale is not None:
            scales: tuple[float, ...] = (entry.scale,)
        elif entry.scale_range is not None:
            lo, hi = entry.scale_range
            rng = np.random.default_rng([seed, SCALE_STREAM])
            edges = np.linspace(lo, hi, n_scales + 1)
            scales = tuple(
                float(x) for x in edges[:-1] + rng.uniform(size=n_scales) * np.diff(edges)
            )
        else:
            scales = instance_scales(entry.category, seed, n_scales, distribution)
        cat = get_category(entry.category)
        tasks.append(InstanceTask(
            category=cat.name, synset=cat.synset, split=entry.split, index=index,
            instance_id=iid, seed=seed, scales=scales, distractor=False, label=True,
            source=str(entry.path), up_axis=entry.up_axis, repair=repair,
        ))  # fmt: skip
    return tasks


def _node(cfg: DictConfig, key: str) -> Any:
    if key not in cfg:
        raise ConfigError(f"the config has no {key!r} section")
    value = cfg[key]
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value


def hashed_config(cfg: DictConfig) -> dict[str, Any]:
    """The part of the config that decides the files (what the config hash is taken over)."""
    objects = _node(cfg, "objects")
    if isinstance(objects, dict) and objects.get("meshes") is None:
        objects.pop("meshes", None)  # sets made before user meshes existed keep their hash
    labeller = _node(cfg, "labeller")
    if isinstance(labeller, dict) and not labeller.get("sdf_cells_per_wall"):
        # sets made before the wall-following field existed keep their hash
        labeller.pop("sdf_cells_per_wall", None)
        labeller.pop("sdf_resolution_max", None)
    return {
        "manifest_format_version": MANIFEST_FORMAT_VERSION,
        "objects": objects,
        "labeller": labeller,
        "label_distractors": bool(cfg.get("label_distractors", False)),
    }
