"""The camera a scene network was trained with, read from its checkpoint or its training root."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scenegrasp.inference.inputs import InputError, check_intrinsics
from scenegrasp.models.shape_grasp_module import (
    CHECKPOINT_KEY,
)


@dataclass(frozen=True)
class TrainingCamera:
    """The camera the network was trained with: (3, 3) ``K`` and the image ``height, width``."""

    K: np.ndarray
    height: int
    width: int

    @classmethod
    def from_mapping(cls, value: Mapping[str, Any]) -> TrainingCamera:
        """From ``{fx, fy, cx, cy, width, height}`` (the scene generator's ``intrinsics``)."""
        fx, fy, cx, cy = (float(value[k]) for k in ("fx", "fy", "cx", "cy"))
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(check_intrinsics(K), int(value["height"]), int(value["width"]))

    def to_mapping(self) -> dict[str, float | int]:
        """The inverse of :meth:`from_mapping`."""
        K = self.K
        return {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]),
                "cy": float(K[1, 2]), "width": self.width, "height": self.height}  # fmt: skip


def _find_intrinsics(value: Any) -> Mapping[str, Any] | None:
    """The first ``intrinsics`` mapping with fx, fy, cx, cy, width, height in a nested config."""
    keys = {"fx", "fy", "cx", "cy", "width", "height"}
    if isinstance(value, Mapping):
        found = value.get("intrinsics")
        if isinstance(found, Mapping) and keys <= set(found):
            return found
        for child in value.values():
            hit = _find_intrinsics(child)
            if hit is not None:
                return hit
    return None


def training_camera_from_checkpoint(ckpt: Mapping[str, Any]) -> TrainingCamera | None:
    """The training camera saved in the checkpoint (``train_camera``: the first training
    batch's), else the one in the scene root's ``manifest.json`` named by the checkpoint's run
    config (``data.root``; checkpoints of older versions), else ``None``."""
    entry = ckpt.get(CHECKPOINT_KEY)
    saved = entry.get("train_camera") if isinstance(entry, Mapping) else None
    if isinstance(saved, Mapping):
        try:
            return TrainingCamera.from_mapping(saved)
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"the checkpoint's train_camera is unusable: {exc}") from exc
    run = entry.get("run_config") if isinstance(entry, Mapping) else None
    data = run.get("data") if isinstance(run, Mapping) else None
    root = data.get("root") if isinstance(data, Mapping) else None
    if not root:
        return None
    manifest = Path(str(root)) / "manifest.json"
    try:
        found = _find_intrinsics(json.loads(manifest.read_text()).get("config"))
        return None if found is None else TrainingCamera.from_mapping(found)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
