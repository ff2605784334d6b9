"""A split of a NOCS-layout root (NOCS CAMERA, NOCS REAL, or our scenes) as an indexed dataset.

What is read, from which files, and the checks: docs/data_engine.md#reading-a-nocs-root.
"""

from __future__ import annotations

import logging
import os
import zlib
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from scenegrasp.config import ConfigError, ScenegraspError
from scenegrasp.nocs.frame import NocsFrame, NocsInstance
from scenegrasp.nocs.io import (
    FRAME_SUFFIXES,
    NocsFormatError,
    intrinsics_problem,
    read_frame,
)
from scenegrasp.nocs.model_library import ModelLibrary
from scenegrasp.nocs.pose_recovery import (
    PoseRecoveryError,
    coord_extent_size,
    instance_points,
    recover_instance_pose,
)
from scenegrasp.objects.categories import get_category
from scenegrasp.objects.mesh_io import ModelRecord, NocsObjModels
from scenegrasp.utils.io import read_json

__all__ = [
    "CAMERA_INTRINSICS",
    "FLAVOURS",
    "FRAME_FILE_SUFFIXES",
    "NOCS_IMAGE_SIZE",
    "REAL_INTRINSICS",
    "ModelLibrary",
    "NocsRoot",
    "default_intrinsics",
]

logger = logging.getLogger(__name__)


#: NOCS CAMERA (synthetic) pinhole K.
CAMERA_INTRINSICS = np.array([[577.5, 0.0, 319.5], [0.0, 577.5, 239.5], [0.0, 0.0, 1.0]])


#: NOCS REAL (Structure sensor) pinhole K.
REAL_INTRINSICS = np.array([[591.0125, 0.0, 322.525], [0.0, 590.16775, 244.11084], [0.0, 0.0, 1.0]])


FLAVOURS = ("camera", "real", "ours")


#: (H, W) of the NOCS CAMERA and REAL images (their default intrinsics' image size).
NOCS_IMAGE_SIZE = (480, 640)


#: Every file a frame may have, by kind: :data:`~scenegrasp.nocs.io.FRAME_SUFFIXES` and ours'
#: ground-truth grasps.
FRAME_FILE_SUFFIXES = {**FRAME_SUFFIXES, "grasps": "_grasps.npz"}


_ALWAYS_REQUIRED = ("color", "depth", "mask", "meta")


_COLOR_SUFFIX = FRAME_SUFFIXES["color"]


# Longest suffix first: a file is matched to one kind only.
_SUFFIX_ORDER = sorted(FRAME_FILE_SUFFIXES.items(), key=lambda item: -len(item[1]))


def _frame_groups(names: Sequence[str]) -> dict[str, set[str]]:
    """The frames among a scene folder's file names: ``{idx: {kinds of its files}}``."""
    groups: dict[str, set[str]] = {}
    for name in names:
        for kind, suffix in _SUFFIX_ORDER:
            if name.endswith(suffix) and len(name) > len(suffix):
                groups.setdefault(name[: -len(suffix)], set()).add(kind)
                break
    return groups


def _manifest_image_size(root: Path) -> tuple[int, int] | None:
    """(H, W) of a generated root's camera (its ``manifest.json``), ``None`` without one."""
    path = root / "manifest.json"
    if not path.is_file():
        return None
    try:
        data = read_json(path)
    except (OSError, ValueError) as exc:
        raise NocsFormatError(f"{path}: could not be read ({exc})") from exc
    if not isinstance(data, dict) or data.get("kind") != "scenegrasp.scenes":
        return None
    node: Any = data.get("config")
    for key in ("scenes", "config", "intrinsics"):
        node = node.get(key) if isinstance(node, dict) else None
    if node is None:
        return None
    try:
        h, w = int(node["height"]), int(node["width"])
    except (KeyError, TypeError, ValueError):
        raise NocsFormatError(
            f"{path}: scenes.config.intrinsics has no integer width and height ({node!r})"
        ) from None
    return h, w


def default_intrinsics(flavour: str) -> np.ndarray | None:
    """(3, 3) K of a flavour; ``None`` for ``"ours"`` (the label files hold it)."""
    if flavour not in FLAVOURS:
        raise ConfigError(f"unknown flavour {flavour!r}; use one of {', '.join(FLAVOURS)}")
    if flavour == "camera":
        return CAMERA_INTRINSICS.copy()
    if flavour == "real":
        return REAL_INTRINSICS.copy()
    return None


def _detect_flavour(split: str, has_labels: bool) -> str:
    if has_labels:
        return "ours"
    first = Path(split).parts[0].lower() if Path(split).parts else ""
    return "real" if first == "real" else "camera"


class NocsRoot:
    """One split of a NOCS-layout root; ``root[i]`` reads frame ``i`` (and recovers poses).

    Args:
        root: the dataset root.
        split: split folder relative to ``root``: ``"CAMERA/train"``, ``"Real/test"``,
            ``"train"`` ...
        flavour: ``"camera"``, ``"real"``, ``"ours"`` or ``"auto"`` (see the module docstring).
        obj_models: obj_models folder (or a :class:`NocsObjModels`); default
            ``<root>/obj_models`` if it exists. Needed for REAL scales, mesh sizes and
            :meth:`load_canonical_points`.
        intrinsics: (3, 3) K replacing the flavour's default (ours: used only for frames
            without a label file, which then need not have one); a finite pinhole K with
            positive focal lengths.
        recover_poses: recover the poses of instances that have none (``"camera"`` and
            ``"real"``: every frame then needs its ``_coord.png``).
        categories: category names whose instances carry labels; instances of other categories
            stay in the frame without pose and with ``extra["ignored"] = True``. ``None``: all.
        max_frames: keep only the first ``max_frames`` frames (in sorted order).
        seed: base seed of the per-frame RANSAC generators.
        ransac_iterations, inlier_threshold_m, min_pixels: pose-recovery settings.
        mesh_cache_size: meshes kept by the LRU cache.

    Raises:
        NocsFormatError: the split folder is missing or holds no frame, or a frame misses a
            file it needs (see the module docstring; the message names the missing file).
            Reading a frame (``root[i]``) raises it for any problem of the frame's files,
            naming the file.
        ConfigError: unknown flavour or category, ``max_frames < 1``, or unusable
            ``intrinsics`` (both are ``ValueError`` too).
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: str,
        *,
        flavour: str = "auto",
        obj_models: str | os.PathLike[str] | NocsObjModels | None = None,
        intrinsics: np.ndarray | None = None,
        recover_poses: bool = True,
        categories: Sequence[str] | None = None,
        max_frames: int | None = None,
        seed: int = 0,
        ransac_iterations: int = 200,
        inlier_threshold_m: float = 0.01,
        min_pixels: int = 10,
        mesh_cache_size: int = 64,
    ) -> None:
        if flavour not in ("auto", *FLAVOURS):
            raise ConfigError(f"unknown flavour {flavour!r}; use auto, {', '.join(FLAVOURS)}")
        if max_frames is not None and max_frames < 1:
            raise ConfigError(f"max_frames must be >= 1 or None, got {max_frames}")
        if intrinsics is not None:
            problem = intrinsics_problem(intrinsics, None, "intrinsics")
            if problem is not None:
                raise ConfigError(f"NocsRoot({root}, {split}): {problem}")
        self.root = Path(root)
        self.split = Path(split).as_posix().strip("/")
        self.split_dir = self.root / self.split
        self.recover_poses = recover_poses
        try:
            self.categories = (
                None if categories is None else frozenset(get_category(c).name for c in categories)
            )
        except ValueError as exc:
            raise ConfigError(f"categories: {exc}") from None
        self.seed = int(seed)
        self.ransac_iterations = ransac_iterations
        self.inlier_threshold_m = inlier_threshold_m
        self.min_pixels = min_pixels
        frames = self._scan(max_frames)
        has_labels = any("label" in kinds for _, kinds in frames)
        self.flavour: str = (
            _detect_flavour(self.split, has_labels) if flavour == "auto" else flavour
        )
        self._check_complete(frames, given_intrinsics=intrinsics is not None)
        self._prefixes = [prefix for prefix, _ in frames]
        self.frame_ids: list[str] = [self._frame_id(p) for p in self._prefixes]
        self.intrinsics: np.ndarray | None = (
            np.asarray(intrinsics, dtype=np.float64)
            if intrinsics is not None
            else default_intrinsics(self.flavour)
        )
        #: (H, W) every frame's images must have (``None``: not known); and where it is from.
        self.image_size: tuple[int, int] | None = None
        self.image_size_source = ""
        if intrinsics is None and self.flavour in ("camera", "real"):
            self.image_size = NOCS_IMAGE_SIZE
            self.image_size_source = (
                f"NOCS {self.flavour.upper()}'s image size, that of its default intrinsics "
                "(pass intrinsics= for another camera)"
            )
        elif self.flavour == "ours":
            self.image_size = _manifest_image_size(self.root)
            self.image_size_source = (
                f"the image size of {self.root / 'manifest.json'} (scenes.config.intrinsics)"
            )
        self.models = self._open_models(obj_models, mesh_cache_size)

    # ---------------------------------------------------------------------------- index

    def _frame_id(self, prefix: Path) -> str:
        return f"{self.split}/{prefix.parent.name}/{prefix.name}"

    def _scan(self, max_frames: int | None) -> list[tuple[Path, set[str]]]:
        """Every frame (prefix, kinds of its files), sorted; the first ``max_frames`` only."""
        pattern = f"{self.split_dir}/*/*{_COLOR_SUFFIX}"
        if not self.split_dir.is_dir():
            present = sorted(p.name for p in self.root.iterdir()) if self.root.is_dir() else []
            raise NocsFormatError(
                f"split folder {self.split_dir} not found (looked for {pattern}); "
                f"{self.root} holds: {', '.join(present) or 'nothing (or does not exist)'}"
            )
        with os.scandir(self.split_dir) as entries:
            scenes = sorted(e.name for e in entries if e.is_dir() and not e.name.startswith("."))
        frames: list[tuple[Path, set[str]]] = []
        for name in scenes:
            scene = self.split_dir / name
            groups = _frame_groups(os.listdir(scene))
            frames.extend((scene / idx, groups[idx]) for idx in sorted(groups))
            if max_frames is not None and len(frames) >= max_frames:
                break
        if not frames:
            raise NocsFormatError(
                f"{self.split_dir}: no frames found (looked for {pattern}, i.e. "
                f"<scene>/<idx>{_COLOR_SUFFIX} and the other files of a frame)"
            )
        return frames[:max_frames] if max_frames is not None else frames

    def _check_complete(self, frames: list[tuple[Path, set[str]]], given_intrinsics: bool) -> None:
        """Every frame has the files it needs (module docstring), else the first missing one
        is named."""
        required = {kind: "" for kind in _ALWAYS_REQUIRED}
        if self.flavour == "ours" and not given_intrinsics:
            required["label"] = "; flavour ours reads the frame's intrinsics and poses from it"
        if self.flavour in ("camera", "real") and self.recover_poses:
            required["coord"] = (
                f"; flavour {self.flavour} recovers the poses from this NOCS map "
                "(recover_poses=False reads frames without poses)"
            )
        counts = {kind: 0 for kind in FRAME_FILE_SUFFIXES}
        for _, kinds in frames:
            for kind in kinds:
                counts[kind] += 1
        everywhere = [k for k in FRAME_FILE_SUFFIXES if k not in required and counts[k]]
        if self.flavour == "ours" and given_intrinsics and "label" in everywhere:
            everywhere.remove("label")  # documented: frames without a label use intrinsics=
        kinds_needed = [*required, *everywhere]
        for prefix, kinds in frames:
            if len(kinds) == len(FRAME_FILE_SUFFIXES) or all(k in kinds for k in kinds_needed):
                continue
            kind = next(k for k in kinds_needed if k not in kinds)
            path = prefix.with_name(prefix.name + FRAME_FILE_SUFFIXES[kind])
            fid = self._frame_id(prefix)
            if kind in required:
                has = ", ".join(FRAME_FILE_SUFFIXES[k] for k in FRAME_FILE_SUFFIXES if k in kinds)
                raise NocsFormatError(
                    f"{path}: missing ({kind} file of frame {fid}, which has {has}"
                    f"{required[kind]}): restore it, or delete the frame's other files"
                )
            raise NocsFormatError(
                f"{path}: missing ({kind} file of frame {fid}; {counts[kind]} of the "
                f"{len(frames)} frames of {self.split} have one, and an optional file must be in "
                "every frame or in none): restore it (ours: regenerate the scene)"
            )

    def _open_models(
        self, obj_models: str | os.PathLike[str] | NocsObjModels | None, cache_size: int
    ) -> ModelLibrary | None:
        if isinstance(obj_models, NocsObjModels):
            return ModelLibrary(obj_models, cache_size)
        if obj_models is None:
            default = self.root / "obj_models"
            if not default.is_dir():
                return None
            obj_models = default
        return ModelLibrary(NocsObjModels(obj_models), cache_size)

    def __len__(self) -> int:
        return len(self._prefixes)

    def __repr__(self) -> str:
        return (
            f"NocsRoot({str(self.root)!r}, {self.split!r}, flavour={self.flavour!r}, "
            f"{len(self)} frames)"
        )

    def prefix(self, i: int) -> Path:
        """The file prefix ``<root>/<split>/<scene>/<idx>`` of frame ``i``."""
        return self._prefixes[i]

    # ---------------------------------------------------------------------------- frames

    def __getitem__(self, i: int) -> NocsFrame:
        if not -len(self) <= i < len(self):
            raise IndexError(f"frame index {i} out of range for {len(self)} frames")
        i = i % len(self)
        frame = read_frame(
            self._prefixes[i],
            intrinsics=self.intrinsics,
            frame_id=self.frame_ids[i],
            image_size=self.image_size,
            image_size_source=self.image_size_source,
        )
        rng = np.random.default_rng([self.seed, zlib.crc32(self.frame_ids[i].encode())])
        frame.instances = [self._labelled(frame, inst, rng) for inst in frame.instances]
        return frame

    def _record(self, inst: NocsInstance) -> ModelRecord | None:
        return self.models.record(inst) if self.models is not None else None

    def _labelled(
        self, frame: NocsFrame, inst: NocsInstance, rng: np.random.Generator
    ) -> NocsInstance:
        """The instance with its labels: as read, recovered, or stripped (other categories)."""
        if self.categories is not None and inst.category not in self.categories:
            return replace(
                inst,
                rotation=None,
                translation=None,
                scale=None,
                size=None,
                extra={**inst.extra, "ignored": True},
            )
        record = self._record(inst)
        known = ModelLibrary.real_scale_size(record) if record is not None else None
        if inst.has_pose:
            if inst.size is None:
                return replace(inst, size=self._size(frame, inst, record, known, None))
            return inst
        if not self.recover_poses or inst.class_id == 0:
            return inst
        try:
            fit = recover_instance_pose(
                frame,
                inst.inst_id,
                rng,
                iterations=self.ransac_iterations,
                inlier_threshold_m=self.inlier_threshold_m,
                known_scale=known[0] if known is not None else None,
                min_pixels=self.min_pixels,
            )
        except PoseRecoveryError as exc:
            logger.debug("%s", exc)
            return replace(inst, extra={**inst.extra, "pose_error": str(exc)})
        return replace(
            inst,
            rotation=fit.rotation,
            translation=fit.translation,
            scale=fit.scale,
            size=self._size(frame, inst, record, known, fit.inliers),
            extra={
                **inst.extra,
                "pose_fit": {
                    "rmse": fit.rmse,
                    "inliers": fit.num_inliers,
                    "points": len(fit.inliers),
                },
            },
        )

    def _size(
        self,
        frame: NocsFrame,
        inst: NocsInstance,
        record: ModelRecord | None,
        known: tuple[float, np.ndarray] | None,
        inliers: np.ndarray | None,
    ) -> np.ndarray | None:
        """Canonical extents: REAL bbox, else mesh extents, else from the visible coords."""
        if known is not None:
            return known[1]
        if record is not None and not record.is_real and self.models is not None:
            extents = self.models.extents(record)
            if extents is not None:
                return extents
        try:
            coord, _, _ = instance_points(frame, inst.inst_id, 1)
        except PoseRecoveryError:
            return None
        if inliers is not None and len(inliers) == len(coord):
            coord = coord[inliers]
        return coord_extent_size(coord)

    # ---------------------------------------------------------------------------- models

    def load_canonical_points(
        self, inst: NocsInstance, n: int, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Sample ``n`` points uniformly on the surface of an instance's canonical mesh.

        Args:
            inst: an instance of one of this root's frames.
            n: number of points (>= 1).
            rng: generator for the sampling; ``None``: seed 0 (reproducible).

        Returns:
            (n, 3) float64 canonical (unit-diagonal, centred) coordinates.

        Raises:
            ScenegraspError: no obj_models folder, or it has no model for the instance.
        """
        if n < 1:
            raise ValueError(f"number of points must be >= 1, got {n}")
        if self.models is None:
            raise ScenegraspError(
                f"{self.root}: no obj_models folder (pass obj_models=) to load the mesh of "
                f"instance {inst.inst_id} ({inst.model_id})"
            )
        record = self.models.record(inst)
        if record is None:
            raise ScenegraspError(
                f"{self.models.obj_models.root}: no model for instance {inst.inst_id} "
                f"(synset {inst.synset}, model {inst.model_id})"
            )
        mesh = self.models.mesh(record)
        seed: Any = rng if rng is not None else np.random.default_rng(0)
        points, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
        return np.asarray(points, dtype=np.float64)
