"""Augmentation of stage-2 training frames: colour jitter, and which depth the sensor noise is
redrawn on (the training split only)."""

from __future__ import annotations

import dataclasses
from typing import Any

import cv2
import numpy as np

__all__ = ["AugmentConfig", "jitter_color"]

_DEPTH_NOISE_INPUTS = ("clean", "observed")


def _range(name: str, value: Any, lo: float, hi: float) -> tuple[float, float]:
    pair = tuple(float(v) for v in value)
    if len(pair) != 2 or not lo <= pair[0] <= pair[1] <= hi:
        raise ValueError(
            f"augment.{name} must be a range [low, high] with {lo} <= low <= high <= {hi}, "
            f"got {value!r}"
        )
    return pair[0], pair[1]


def _probability(name: str, value: float) -> float:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"augment.{name} must be in [0, 1], got {value!r}")
    return float(value)


@dataclasses.dataclass
class AugmentConfig:
    """Input augmentation of the training split (targets are never changed).

    Attributes:
        enabled: switch the whole augmentation off with ``False``.
        color_probability: chance per item of a colour jitter.
        brightness: range of the factor the image is multiplied by.
        contrast: range of the factor that scales the image about its mean grey.
        saturation: range of the factor that scales the image about its per-pixel grey.
        hue: range of the hue shift, in turns (0.5 = half the colour wheel).
        depth_noise_probability: chance per item of a fresh depth-noise draw (when the
            dataset has a depth-noise model; without one there is no depth noise).
        depth_noise_input: ``"clean"``: noise the frame's clean depth (frames without one keep
            their observed depth); ``"observed"``: noise the observed depth.

    Each jitter factor is drawn uniformly from its range; a range ``[1, 1]`` (``[0, 0]`` for
    the hue) leaves that property alone.
    """

    enabled: bool = True
    color_probability: float = 1.0
    brightness: tuple[float, float] = (0.8, 1.2)
    contrast: tuple[float, float] = (0.8, 1.2)
    saturation: tuple[float, float] = (0.8, 1.2)
    hue: tuple[float, float] = (-0.05, 0.05)
    depth_noise_probability: float = 1.0
    depth_noise_input: str = "clean"

    def __post_init__(self) -> None:
        self.brightness = _range("brightness", self.brightness, 0.0, float("inf"))
        self.contrast = _range("contrast", self.contrast, 0.0, float("inf"))
        self.saturation = _range("saturation", self.saturation, 0.0, float("inf"))
        self.hue = _range("hue", self.hue, -0.5, 0.5)
        self.color_probability = _probability("color_probability", self.color_probability)
        self.depth_noise_probability = _probability(
            "depth_noise_probability", self.depth_noise_probability
        )
        if self.depth_noise_input not in _DEPTH_NOISE_INPUTS:
            raise ValueError(
                f"augment.depth_noise_input must be one of {_DEPTH_NOISE_INPUTS}, "
                f"got {self.depth_noise_input!r}"
            )


def _grey(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) -> (H, W, 1) luma (ITU-R 601 weights)."""
    return (rgb @ np.array([0.299, 0.587, 0.114], dtype=np.float32))[..., None]


def jitter_color(rgb: np.ndarray, rng: np.random.Generator, config: AugmentConfig) -> np.ndarray:
    """Brightness, contrast, saturation and hue jitter, in that order, each clipped to [0, 1].

    Args:
        rgb: (H, W, 3) float32 in [0, 1].
        rng: draws the four factors (always four draws, whatever the ranges).
        config: the ranges.

    Returns:
        (H, W, 3) float32 in [0, 1]; the input itself when every drawn factor is neutral.
    """
    b, c, s = (rng.uniform(*r) for r in (config.brightness, config.contrast, config.saturation))
    hue = rng.uniform(*config.hue)
    out = rgb
    if b != 1.0:
        out = np.clip(out * np.float32(b), 0.0, 1.0)
    if c != 1.0:
        mean = _grey(out).mean()
        out = np.clip((out - mean) * np.float32(c) + mean, 0.0, 1.0)
    if s != 1.0:
        grey = _grey(out)
        out = np.clip((out - grey) * np.float32(s) + grey, 0.0, 1.0)
    if hue != 0.0:
        hsv = cv2.cvtColor(np.ascontiguousarray(out, dtype=np.float32), cv2.COLOR_RGB2HSV)
        hsv[..., 0] = np.mod(hsv[..., 0] + np.float32(360.0 * hue), 360.0)
        out = np.clip(cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB), 0.0, 1.0)
    return out.astype(np.float32, copy=False)
