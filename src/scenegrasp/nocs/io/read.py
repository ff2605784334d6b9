"""Reading one whole frame into a NocsFrame."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame
from scenegrasp.nocs.io.images import _check_shape, _read_color, _read_coord, _read_mask, read_depth
from scenegrasp.nocs.io.layout import NocsFormatError, frame_files, intrinsics_problem
from scenegrasp.nocs.io.meta import _frame_id, _merge_label, _optional_array, _read_label, read_meta
from scenegrasp.nocs.io.write import _check_mask_ids


def read_frame(
    prefix: str | os.PathLike[str],
    *,
    intrinsics: np.ndarray | None = None,
    depth_encoding: str = "auto",
    meta_format: str = "auto",
    allow_empty: bool = False,
    frame_id: str | None = None,
    image_size: tuple[int, int] | None = None,
    image_size_source: str = "the camera's image size",
) -> NocsFrame:
    """Read one frame's files (see the module docstring) into a :class:`NocsFrame`.

    Args:
        prefix: ``<dir>/<idx>``; the files are ``<prefix>_color.png`` etc.
        intrinsics: (3, 3) K used when there is no ``_label.json`` (the label's K wins).
        depth_encoding: ``"auto"``, ``"uint16"`` or ``"bgr8"``.
        meta_format: ``"auto"``, ``"camera"`` or ``"real"``.
        allow_empty: accept a frame with no meta instance and no mask id.
        frame_id: id to give the frame; default ``<split>/<scene>/<idx>`` from the path.
        image_size: (H, W) the images must have (the camera's), or ``None``;
            ``image_size_source`` says where it comes from, for the message.

    Returns:
        the frame; instances in meta order, posed when the label file has poses, with
        ``handle_visible`` from the label (else ``None``); ``coord`` is ``None`` without a
        ``_coord.png``.

    Raises:
        NocsFormatError: a missing or unreadable file, images of different sizes, a depth that
            is all zero, looks like metres or is float, a bad meta line, mask ids without a meta
            line, label and meta disagreeing, no intrinsics or unusable ones
            (:func:`intrinsics_problem`: the message names the label file and key), or an empty
            scene (unless ``allow_empty``).
    """
    files = frame_files(prefix)
    label = _read_label(files["label"]) if files["label"].is_file() else None
    instances = read_meta(files["meta"], meta_format)
    frame_extra: dict[str, Any] = {}
    if label is not None:
        frame_extra = label.get("frame") or {}
        if not isinstance(frame_extra, dict):
            raise NocsFormatError(f"{files['label']}: 'frame' must be an object")
        instances = _merge_label(instances, label, files["label"], files["meta"])
        K = _optional_array(label.get("intrinsics"), (3, 3), "intrinsics", str(files["label"]))
        if K is None:
            raise NocsFormatError(f"{files['label']}: has no intrinsics")
        k_where, k_key = f"{files['label']}", "intrinsics"
    elif intrinsics is not None:
        K = np.asarray(intrinsics, dtype=np.float64)
        k_where = f"{files['color']} (no {files['label'].name})"
        k_key = "the given intrinsics"
    else:
        raise NocsFormatError(
            f"{files['meta']}: no intrinsics: the frame has no {files['label'].name} and none "
            "were given (pass intrinsics=, e.g. the CAMERA or REAL defaults)"
        )

    color = _read_color(files["color"])
    shape = color.shape[:2]
    if image_size is not None and shape != tuple(image_size):
        raise NocsFormatError(
            f"{files['color']}: image size {shape[1]}x{shape[0]} differs from "
            f"{image_size[1]}x{image_size[0]} (width x height), {image_size_source}"
        )
    problem = intrinsics_problem(K, shape, k_key)
    if problem is not None:
        raise NocsFormatError(f"{k_where}: {problem}")
    depth = read_depth(files["depth"], depth_encoding)
    _check_shape(depth, files["depth"], shape, files["color"])
    mask = _read_mask(files["mask"])
    _check_shape(mask, files["mask"], shape, files["color"])
    _check_mask_ids(mask, instances, files["mask"], files["meta"])
    if not instances and not allow_empty:
        raise NocsFormatError(
            f"{files['meta']}: empty scene (no instances in the meta file and no ids in "
            f"{files['mask'].name}); pass allow_empty=True to accept it"
        )
    coord = None
    if files["coord"].is_file():
        coord = _read_coord(files["coord"], mask == BACKGROUND_ID, files["color"])
    depth_clean = None
    if files["depth_clean"].is_file():
        depth_clean = read_depth(files["depth_clean"], "auto")
        _check_shape(depth_clean, files["depth_clean"], shape, files["color"])
    try:
        return NocsFrame(
            color=color,
            depth=depth,
            mask=mask,
            coord=coord,
            intrinsics=K,
            instances=instances,
            depth_clean=depth_clean,
            frame_id=frame_id if frame_id is not None else _frame_id(Path(prefix)),
            extra=frame_extra,
        )
    except ValueError as exc:
        raise NocsFormatError(f"{Path(prefix)}: {exc}") from exc
