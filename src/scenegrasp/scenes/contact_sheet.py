"""A contact sheet of a NOCS-layout root: a few frames as rows of colour, mask, NOCS map and depth.

The frames are read back from disk through :func:`scenegrasp.nocs.io.read_frame`, so the sheet
shows what a training job will load, not what the renderer held in memory.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame
from scenegrasp.nocs.io import read_frame
from scenegrasp.utils.io import write_bytes_atomic

__all__ = ["frame_panels", "write_contact_sheet"]

_LABEL_COLOR = (255, 255, 255)


def _instance_colors(n: int = 256) -> np.ndarray:
    """(n, 3) uint8 distinct colours (golden-ratio hues), black for the background id."""
    hues = (np.arange(n) * 0.618034 % 1.0 * 179).astype(np.uint8)
    hsv = np.stack([hues, np.full(n, 200, np.uint8), np.full(n, 230, np.uint8)], axis=1)
    rgb = cv2.cvtColor(hsv[None], cv2.COLOR_HSV2RGB)[0]
    rgb[BACKGROUND_ID] = 0
    return rgb


def frame_panels(frame: NocsFrame) -> list[np.ndarray]:
    """Four (H, W, 3) uint8 RGB panels: colour, instance mask, NOCS map, depth (turbo, near red)."""
    mask_rgb = _instance_colors()[frame.mask]
    coord = frame.coord if frame.coord is not None else np.full((*frame.shape, 3), np.nan)
    nocs = np.where(np.isfinite(coord), np.clip(coord + 0.5, 0.0, 1.0) * 255.0, 0.0)
    depth = frame.depth
    valid = depth > 0
    lo, hi = np.percentile(depth[valid], [1, 99]) if valid.any() else (0.0, 1.0)
    scaled = np.clip((depth - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    depth_rgb = cv2.applyColorMap(((1.0 - scaled) * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    depth_rgb = cv2.cvtColor(depth_rgb, cv2.COLOR_BGR2RGB)
    depth_rgb[~valid] = 0
    return [frame.color, mask_rgb, nocs.astype(np.uint8), depth_rgb]


def _caption(image: np.ndarray, text: str) -> np.ndarray:
    out = image.copy()
    scale = max(0.35, image.shape[0] / 600.0)
    cv2.putText(out, text, (4, int(16 * scale + 4)), cv2.FONT_HERSHEY_SIMPLEX, scale,
                _LABEL_COLOR, 1, cv2.LINE_AA)  # fmt: skip
    return out


def write_contact_sheet(
    prefixes: Sequence[str | os.PathLike[str]], path: str | os.PathLike[str], width: int = 320
) -> Path:
    """Write a PNG: one row per frame ``<prefix>``, panels resized to ``width`` pixels wide."""
    if not prefixes:
        raise ValueError("contact sheet: no frames given")
    rows = []
    for prefix in prefixes:
        frame = read_frame(prefix)
        panels = frame_panels(frame)
        h = round(frame.shape[0] * width / frame.shape[1])
        names = ("color", "mask", "NOCS", "depth")
        cells = [_caption(cv2.resize(p, (width, h), interpolation=cv2.INTER_NEAREST),
                          f"{frame.frame_id} {n}" if n == "color" else n)
                 for p, n in zip(panels, names, strict=True)]  # fmt: skip
        rows.append(np.concatenate(cells, axis=1))
    sheet = np.concatenate(rows, axis=0)
    ok, data = cv2.imencode(".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("contact sheet: PNG encoding failed")
    return write_bytes_atomic(path, data.tobytes())
