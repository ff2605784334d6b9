"""Writing one frame's files atomically (colour, depth, mask, NOCS map, meta, label)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame, NocsInstance
from scenegrasp.nocs.io.layout import (
    DEPTH_ENCODINGS,
    LABEL_FORMAT_VERSION,
    META_FORMATS,
    NocsFormatError,
    frame_files,
)
from scenegrasp.utils.io import to_jsonable, write_bytes_atomic, write_json_atomic

# zlib level 1 with the SUB row filter: a little faster than OpenCV's default and ~6% smaller
# files on rendered frames (measured against the default, the RLE/Huffman/fixed strategies,
# levels 0-3 and the other filters). The pixels are the same whatever the settings.
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]


def _encode_png(path: Path, image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image, _PNG_PARAMS)
    if not ok:
        raise NocsFormatError(f"{path}: could not encode a {image.shape} {image.dtype} PNG")
    return buf.tobytes()


def _depth_to_mm(depth: np.ndarray, path: Path) -> np.ndarray:
    """(H, W) float metres -> (H, W) uint16 millimetres, rounded; 0 stays 0."""
    depth = np.asarray(depth)
    if not np.all(np.isfinite(depth)):
        raise NocsFormatError(f"{path}: depth has NaN/inf values (use 0 for no reading)")
    if depth.min(initial=0.0) < 0:
        raise NocsFormatError(f"{path}: depth has negative values (min {depth.min():g} m)")
    mm = depth.astype(np.float64)
    mm *= 1000.0
    np.rint(mm, out=mm)
    if mm.max(initial=0) > 65535:
        raise NocsFormatError(
            f"{path}: depth {depth.max():g} m does not fit a uint16 millimetre PNG (max 65.535 m)"
        )
    return mm.astype(np.uint16)


def _encode_depth(mm: np.ndarray, encoding: str) -> np.ndarray:
    if encoding == "uint16":
        return mm
    out = np.zeros((*mm.shape, 3), np.uint8)  # BGR: B unused, G high byte, R low byte
    out[..., 1] = mm // 256
    out[..., 2] = mm % 256
    return out


def _coord_to_bgr(coord: np.ndarray, background: np.ndarray) -> np.ndarray:
    """(H, W, 3) canonical coords (NaN off instances) -> (H, W, 3) uint8 BGR NOCS image.

    Only the pixels off ``background`` (H, W) bool with finite coordinates are converted (the
    others are 0), one channel at a time: 1-D float64 arithmetic, the reader's exact inverse,
    ~10x faster than on the whole (H, W, 3) image.
    """
    background = np.asarray(background)
    h, w = background.shape
    out = np.zeros((h * w, 3), dtype=np.uint8)
    flat = np.asarray(coord).reshape(-1, 3)
    idx = np.flatnonzero(~background.reshape(-1))
    idx = idx[np.isfinite(flat.take(idx, axis=0)).all(axis=1)]
    for channel in range(3):
        x = flat[:, channel].take(idx).astype(np.float64)
        x += 0.5
        if channel == 2:  # the NOCS z axis is stored flipped
            np.subtract(1.0, x, out=x)
        x *= 255.0
        np.rint(x, out=x)
        np.clip(x, 0.0, 255.0, out=x)
        out[idx, 2 - channel] = x.astype(np.uint8)  # RGB -> BGR
    return out.reshape(h, w, 3)


def _check_token(value: str | None, what: str, path: Path) -> str:
    if value is None or not str(value) or any(c.isspace() for c in str(value)):
        raise NocsFormatError(f"{path}: {what} {value!r} must be a non-empty word without spaces")
    return str(value)


def _meta_text(instances: Sequence[NocsInstance], meta_format: str, path: Path) -> str:
    lines = []
    for inst in instances:
        model = _check_token(inst.model_id, f"instance {inst.inst_id}: model_id", path)
        if meta_format == "camera":
            synset = _check_token(inst.synset, f"instance {inst.inst_id}: synset", path)
            lines.append(f"{inst.inst_id} {inst.class_id} {synset} {model}")
        else:
            lines.append(f"{inst.inst_id} {inst.class_id} {model}")
    return "".join(line + "\n" for line in lines)


def _label_dict(frame: NocsFrame) -> dict[str, Any]:
    instances = []
    for inst in frame.instances:
        instances.append(
            {
                "inst_id": inst.inst_id,
                "class_id": inst.class_id,
                "model_id": inst.model_id,
                "synset": inst.synset,
                "rotation": to_jsonable(inst.rotation),
                "translation": to_jsonable(inst.translation),
                "scale": inst.scale,
                "size": to_jsonable(inst.size),
                "handle_visible": inst.handle_visible,
                "extra": to_jsonable(inst.extra),
            }
        )
    return {
        "format_version": LABEL_FORMAT_VERSION,
        "intrinsics": frame.intrinsics.tolist(),
        "depth_unit": "mm",
        "instances": instances,
        "frame": to_jsonable(frame.extra),
    }


def _check_mask_ids(
    mask: np.ndarray, instances: Sequence[NocsInstance], mask_path: Path, meta_path: Path
) -> None:
    mask = np.asarray(mask)
    # bincount is ~10x faster than unique on a uint8 mask
    present = np.flatnonzero(np.bincount(mask.reshape(-1))) if mask.dtype == np.uint8 else mask
    pixel_ids = {int(i) for i in np.unique(present)} - {BACKGROUND_ID}
    unknown = sorted(pixel_ids - {inst.inst_id for inst in instances})
    if unknown:
        raise NocsFormatError(
            f"{mask_path}: mask ids {unknown} have no line in {meta_path} "
            f"(meta ids: {sorted(inst.inst_id for inst in instances)})"
        )


def write_frame(
    frame: NocsFrame,
    prefix: str | os.PathLike[str],
    *,
    depth_encoding: str = "uint16",
    meta_format: str = "camera",
    write_label: bool = True,
    allow_empty: bool = False,
) -> list[Path]:
    """Write one frame's files (see the module docstring), each atomically.

    Args:
        frame: the frame; ``coord`` ``None`` writes no ``_coord.png``.
        prefix: ``<dir>/<idx>``, e.g. ``out/train/00012/0003`` (folders are created).
        depth_encoding: ``"uint16"`` or ``"bgr8"`` (NOCS CAMERA's 3-channel encoding).
        meta_format: ``"camera"`` (4 fields; every instance needs a synset) or ``"real"``.
        write_label: also write ``_label.json`` (poses, intrinsics; ours).
        allow_empty: allow a frame without instances and without mask ids.

    Returns:
        the written paths, in writing order.

    Raises:
        NocsFormatError: depth not finite, negative or above 65.535 m; mask ids without an
            instance; an empty frame (unless ``allow_empty``); a model id or synset that cannot
            be written on a meta line. Nothing is written in these cases.
        ValueError: unknown ``depth_encoding`` or ``meta_format``.
    """
    if depth_encoding not in DEPTH_ENCODINGS:
        raise ValueError(f"depth_encoding must be one of {DEPTH_ENCODINGS}, got {depth_encoding!r}")
    if meta_format not in META_FORMATS:
        raise ValueError(f"meta_format must be one of {META_FORMATS}, got {meta_format!r}")
    files = frame_files(prefix)
    # Everything is encoded first so that a bad frame writes no file at all.
    _check_mask_ids(frame.mask, frame.instances, files["mask"], files["meta"])
    if not allow_empty and not frame.instances:
        raise NocsFormatError(f"{files['meta']}: empty scene (no instances), not written")
    payload: list[tuple[Path, bytes]] = [
        (files["color"], _encode_png(files["color"], cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR))),
        (
            files["depth"],
            _encode_png(
                files["depth"],
                _encode_depth(_depth_to_mm(frame.depth, files["depth"]), depth_encoding),
            ),
        ),
        (files["mask"], _encode_png(files["mask"], np.asarray(frame.mask, dtype=np.uint8))),
    ]
    if frame.coord is not None:
        coord_img = _coord_to_bgr(frame.coord, frame.mask == BACKGROUND_ID)
        payload.append((files["coord"], _encode_png(files["coord"], coord_img)))
    if frame.depth_clean is not None:
        clean = _depth_to_mm(frame.depth_clean, files["depth_clean"])
        payload.append((files["depth_clean"], _encode_png(files["depth_clean"], clean)))
    meta = _meta_text(frame.instances, meta_format, files["meta"]).encode("utf-8")
    label = _label_dict(frame) if write_label else None
    written = []
    for path, data in payload:
        written.append(write_bytes_atomic(path, data))
    written.append(write_bytes_atomic(files["meta"], meta))
    if label is not None:
        written.append(write_json_atomic(files["label"], label))
    return written
