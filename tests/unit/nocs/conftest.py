"""Fixtures for the NOCS tests: an analytic box "renderer" and small frames.

No renderer exists yet, so NOCS maps and depth are made by exact ray casting of oriented boxes
(slab method): for each pixel ray ``p(l) = l * K^-1 [u, v, 1]`` (so ``l`` is the z-depth) the
nearest box hit gives the depth, the instance id and the canonical coordinate
``R^T (p - t) / scale``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame, NocsInstance


@dataclass
class Box:
    """A box instance: canonical extents ``size`` (unit diagonal), pose (R, t, scale)."""

    inst_id: int
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    size: np.ndarray


Rendered = tuple[np.ndarray, np.ndarray, np.ndarray]
RenderFn = Callable[[np.ndarray, tuple[int, int], Sequence[Box]], Rendered]


def render_boxes(K: np.ndarray, shape: tuple[int, int], boxes: Sequence[Box]) -> Rendered:
    """Ray-cast boxes into (depth (H, W) float32 m, mask (H, W) uint8, coord (H, W, 3) NaN off)."""
    h, w = shape
    v, u = np.mgrid[0:h, 0:w]
    uv1 = np.stack([u, v, np.ones_like(u)], axis=-1).reshape(-1, 3).astype(np.float64)
    rays = uv1 @ np.linalg.inv(K).T  # z component 1
    best = np.full(len(rays), np.inf)
    mask = np.full(len(rays), BACKGROUND_ID, np.uint8)
    coord = np.full((len(rays), 3), np.nan)
    for box in boxes:
        a = rays @ box.rotation / box.scale  # R^T d / s, row-wise
        b = -(box.rotation.T @ box.translation) / box.scale
        half = np.asarray(box.size) / 2.0
        with np.errstate(divide="ignore", invalid="ignore"):
            l1, l2 = (-half - b) / a, (half - b) / a
        near = np.max(np.minimum(l1, l2), axis=1)
        far = np.min(np.maximum(l1, l2), axis=1)
        hit = (near <= far) & (near > 0) & (near < best)
        best[hit] = near[hit]
        mask[hit] = box.inst_id
        coord[hit] = near[hit, None] * a[hit] + b
    depth = np.where(np.isfinite(best), best, 0.0).astype(np.float32)
    return depth.reshape(h, w), mask.reshape(h, w), coord.reshape(h, w, 3).astype(np.float32)


def quantise(depth: np.ndarray, coord: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the PNG files keep: depth to 1 mm, coords to 1/255."""
    d = (np.rint(depth * 1000.0) / 1000.0).astype(np.float32)
    c = (np.rint((coord + 0.5) * 255.0) / 255.0 - 0.5).astype(np.float32)
    return d, c


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    return Rotation.random(random_state=np.random.RandomState(int(rng.integers(2**31)))).as_matrix()


def unit_size(extents: Sequence[float]) -> np.ndarray:
    e = np.asarray(extents, dtype=np.float64)
    return e / np.linalg.norm(e)


def rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


@pytest.fixture(scope="session")
def render() -> RenderFn:
    return render_boxes


@pytest.fixture(scope="session")
def helpers() -> SimpleNamespace:
    """The module-level helpers (conftest modules cannot be imported by the tests)."""
    return SimpleNamespace(
        Box=Box,
        render_boxes=render_boxes,
        quantise=quantise,
        random_rotation=random_rotation,
        unit_size=unit_size,
        rotation_error_deg=rotation_error_deg,
    )


@pytest.fixture
def small_frame() -> NocsFrame:
    """64x48 frame: a bottle and a mug with poses, a distractor without, depth with holes."""
    rng = np.random.default_rng(7)
    h, w = 48, 64
    mask = np.full((h, w), BACKGROUND_ID, np.uint8)
    mask[5:20, 5:25] = 1
    mask[25:40, 30:60] = 2
    mask[2:8, 50:60] = 3
    coord = np.full((h, w, 3), np.nan, np.float32)
    on = mask != BACKGROUND_ID
    coord[on] = rng.uniform(-0.45, 0.45, size=(int(on.sum()), 3)).astype(np.float32)
    depth = rng.uniform(0.3, 2.0, size=(h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.1] = 0.0
    clean = rng.uniform(0.3, 2.0, size=(h, w)).astype(np.float32)
    instances = [
        NocsInstance(
            inst_id=1,
            class_id=1,
            model_id="bottle_model_a",
            synset="02876657",
            rotation=random_rotation(rng),
            translation=np.array([0.05, -0.02, 0.7]),
            scale=0.2345678901234,
            size=unit_size([0.3, 1.0, 0.3]),
            extra={"object_set_item": 12, "scale_index": np.int64(3)},
        ),
        NocsInstance(
            inst_id=2,
            class_id=6,
            model_id="mug_model_b",
            synset="03797390",
            rotation=random_rotation(rng),
            translation=np.array([-0.1, 0.03, 0.9]),
            scale=0.15,
            size=unit_size([1.0, 0.8, 0.7]),
            handle_visible=True,
        ),
        NocsInstance(inst_id=3, class_id=0, model_id="cap_xyz", synset="02954340"),
    ]
    return NocsFrame(
        color=rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8),
        depth=depth,
        mask=mask,
        coord=coord,
        intrinsics=np.array([[60.0, 0.0, 31.5], [0.0, 61.0, 23.5], [0.0, 0.0, 1.0]]),
        instances=instances,
        depth_clean=clean,
        frame_id="train/00012/0003",
    )
