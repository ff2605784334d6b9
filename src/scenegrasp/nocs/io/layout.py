"""The NOCS file layout: frame files, formats, the error type and the intrinsics check."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from scenegrasp.config import ScenegraspError

#: Value of a "no reading" pixel in NOCS CAMERA's 3-channel depth.
BGR8_NO_READING = 32001

#: A millimetre depth whose non-zero readings are all below this looks like metres.
METRES_SUSPECT_MM = 20

LABEL_FORMAT_VERSION = 1

DEPTH_ENCODINGS = ("uint16", "bgr8")

META_FORMATS = ("camera", "real")

#: File name suffixes of a frame (after ``<prefix>``).
FRAME_SUFFIXES = {
    "color": "_color.png",
    "depth": "_depth.png",
    "mask": "_mask.png",
    "coord": "_coord.png",
    "meta": "_meta.txt",
    "label": "_label.json",
    "depth_clean": "_depth_clean.png",
}


_META_FIELDS = {"camera": 4, "real": 3}

_META_HELP = {
    "camera": "inst_id cls_id synset model_id",
    "real": "inst_id cls_id model_name",
}


class NocsFormatError(ScenegraspError, ValueError):
    """A NOCS-layout file that is missing, unreadable or inconsistent (the message names it)."""


def frame_files(prefix: str | os.PathLike[str]) -> dict[str, Path]:
    """The paths of a frame's files by kind (see :data:`FRAME_SUFFIXES`)."""
    prefix = Path(prefix)
    return {k: prefix.with_name(prefix.name + s) for k, s in FRAME_SUFFIXES.items()}


_K_ENTRIES = {(0, 0): "fx", (1, 1): "fy", (0, 2): "cx", (1, 2): "cy"}


def intrinsics_problem(
    K: Any, shape: tuple[int, int] | None = None, key: str = "intrinsics"
) -> str | None:
    """What is wrong with a pinhole K (for an ``(H, W)`` image when ``shape`` is given), or
    ``None``. The text names ``key`` and the entry (``key[0][0]`` ...): callers prefix the file
    or argument. O(1)."""
    try:
        arr = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError):
        return f"{key} is not numeric: {K!r}"
    if arr.shape != (3, 3):
        return f"{key} must have shape (3, 3), got {arr.shape}"
    bad = np.argwhere(~np.isfinite(arr))
    if len(bad):
        i, j = (int(x) for x in bad[0])
        name = _K_ENTRIES.get((i, j))
        what = f"{key}[{i}][{j}]" + (f" ({name})" if name else "")
        return f"{key} has NaN or inf values: {what} is {arr[i, j]}"
    fx, fy = float(arr[0, 0]), float(arr[1, 1])
    if not (fx > 0 and fy > 0):
        return (
            f"{key} must have positive focal lengths, got fx={fx:g} ({key}[0][0]), "
            f"fy={fy:g} ({key}[1][1]) (pixels)"
        )
    if not np.array_equal(arr[2], [0.0, 0.0, 1.0]):
        return f"{key} must have the last row [0, 0, 1] (a pinhole K), got {arr[2].tolist()}"
    if shape is not None:
        h, w = int(shape[0]), int(shape[1])
        cx, cy = float(arr[0, 2]), float(arr[1, 2])
        if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
            return (
                f"{key} principal point (cx, cy) = ({cx:g}, {cy:g}) ({key}[0][2], {key}[1][2]) "
                f"lies outside the {w}x{h} image (width x height; cx must be in "
                f"[-0.5, {w - 0.5:g}], cy in [-0.5, {h - 0.5:g}]): these intrinsics do not "
                "belong to this image"
            )
    return None
