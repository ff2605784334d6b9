"""Reading a frame's images: colour, depth (either encoding), mask, NOCS map."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from scenegrasp.nocs.io.layout import (
    BGR8_NO_READING,
    DEPTH_ENCODINGS,
    METRES_SUSPECT_MM,
    NocsFormatError,
)


def _read_image(path: Path, what: str) -> np.ndarray:
    """cv2-decode a file (any depth, channels as stored), with errors naming it."""
    if not path.is_file():
        raise NocsFormatError(f"{path}: {what} file is missing")
    data = np.fromfile(str(path), dtype=np.uint8)
    if data.size == 0:
        raise NocsFormatError(f"{path}: {what} file is empty")
    try:
        image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise NocsFormatError(f"{path}: {what} image could not be decoded ({exc})") from exc
    if image is None:
        raise NocsFormatError(f"{path}: {what} image is corrupt, truncated or not an image")
    return image


def _check_shape(image: np.ndarray, path: Path, shape: tuple[int, int], ref: Path) -> None:
    if image.shape[:2] != shape:
        raise NocsFormatError(
            f"{path}: image size {image.shape[1]}x{image.shape[0]} differs from "
            f"{ref.name}'s {shape[1]}x{shape[0]} (width x height)"
        )


def _read_color(path: Path) -> np.ndarray:
    img = _read_image(path, "color")
    if img.dtype != np.uint8:
        raise NocsFormatError(f"{path}: color image must be 8-bit, got {img.dtype}")
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise NocsFormatError(f"{path}: color image must have 3 channels, got shape {img.shape}")
    return np.ascontiguousarray(img[..., 2::-1])  # BGR(A) -> RGB


def _metres_hint(mm: np.ndarray) -> str:
    """Why ``mm`` looks like metres written as millimetres, or ``""``."""
    readings = mm[mm > 0]
    if readings.size and readings.max() < METRES_SUSPECT_MM:
        return (
            f"all non-zero readings are < {METRES_SUSPECT_MM} (max {readings.max()}): "
            "it looks like metres, expected millimetres"
        )
    return ""


def read_depth(path: str | os.PathLike[str], encoding: str = "auto") -> np.ndarray:
    """Read a NOCS depth PNG (see the module docstring) into (H, W) float32 metres, 0 = none.

    Args:
        path: the ``_depth.png`` (or ``_depth_clean.png``).
        encoding: ``"auto"`` (from the file: one 16-bit channel -> uint16, 3 or 4 8-bit
            channels -> bgr8), ``"uint16"`` or ``"bgr8"``.

    Raises:
        NocsFormatError: missing/corrupt file, a float or single-channel 8-bit image, an
            encoding other than the requested one, no reading at all (all zero), or readings
            that look like metres.
    """
    path = Path(path)
    if encoding not in ("auto", *DEPTH_ENCODINGS):
        raise ValueError(f"depth encoding must be auto, uint16 or bgr8, got {encoding!r}")
    img = _read_image(path, "depth")
    if img.dtype.kind == "f":
        raise NocsFormatError(
            f"{path}: depth is a float image ({img.dtype}); expected uint16 millimetres or "
            "3-channel 8-bit encoded millimetres"
        )
    if img.ndim == 2 and img.dtype == np.uint16:
        found = "uint16"
        mm = img
    elif img.ndim == 3 and img.shape[2] in (3, 4) and img.dtype == np.uint8:
        found = "bgr8"
        mm = img[..., 1].astype(np.uint16) * 256 + img[..., 2].astype(np.uint16)
        mm[mm == BGR8_NO_READING] = 0
    else:
        hint = _metres_hint(img) if img.ndim == 2 else ""
        raise NocsFormatError(
            f"{path}: depth image has an unsupported format ({img.dtype}, shape {img.shape}); "
            f"expected one uint16 channel or three 8-bit channels (millimetres)"
            + (f"; {hint}" if hint else "")
        )
    if encoding != "auto" and found != encoding:
        raise NocsFormatError(f"{path}: depth is {found}-encoded, expected {encoding}")
    if not mm.any():
        raise NocsFormatError(
            f"{path}: depth is all zero (no reading in any pixel): check the units (millimetres "
            "expected; metres would round to 0) and the file"
        )
    hint = _metres_hint(mm)
    if hint:
        raise NocsFormatError(f"{path}: depth: {hint} (write metres x 1000)")
    return (mm.astype(np.float32) / np.float32(1000.0)).astype(np.float32)


def _read_mask(path: Path) -> np.ndarray:
    img = _read_image(path, "mask")
    if img.dtype != np.uint8:
        raise NocsFormatError(f"{path}: mask must be 8-bit instance ids, got {img.dtype}")
    if img.ndim == 3:
        img = img[..., 2] if img.shape[2] >= 3 else img[..., 0]
    return np.ascontiguousarray(img)


def _read_coord(path: Path, background: np.ndarray, ref: Path) -> np.ndarray:
    img = _read_image(path, "coord")
    _check_shape(img, path, background.shape, ref)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (3, 4):
        raise NocsFormatError(
            f"{path}: NOCS map must be an 8-bit 3-channel image, got {img.dtype} {img.shape}"
        )
    bgr = img[..., :3]
    black = ~np.any(bgr, axis=2)
    coord = bgr[..., ::-1].astype(np.float32) / np.float32(255.0)
    coord[..., 2] = 1.0 - coord[..., 2]
    coord -= np.float32(0.5)
    coord[background | black] = np.nan
    return coord
