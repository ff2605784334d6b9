"""One frame: validate the inputs, cast, shade, shadow and fill the buffers."""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from scenegrasp.geometry.camera import Intrinsics
from scenegrasp.geometry.embree_bvh import require_embree
from scenegrasp.nocs.frame import BACKGROUND_ID
from scenegrasp.scenes.render.inputs import (
    SHADOW_OFFSET,
    BackgroundSurface,
    Lighting,
    RenderBuffers,
    RenderObject,
)
from scenegrasp.scenes.render.raycast import (
    _assemble,
    _bounding_spheres,
    _build_scenes,
    _object_footprint,
    _primary_hits,
    _put_rows,
    _take_rows,
)
from scenegrasp.scenes.render.shading import _albedo, _shade
from scenegrasp.scenes.render.shadows import _occluders, _shadow


def _to_uint8(rgb: np.ndarray) -> np.ndarray:
    return np.clip(rgb * 255.0 + 0.5, 0.0, 255.0).astype(np.uint8)


def _validate(
    objects: Sequence[RenderObject],
    intrinsics: Intrinsics,
    background: Sequence[BackgroundSurface],
    lighting: Lighting,
) -> None:
    if not isinstance(intrinsics, Intrinsics):
        raise ValueError(f"intrinsics must be an Intrinsics, got {type(intrinsics).__name__}")
    seen: set[int] = set()
    for obj in objects:
        if not isinstance(obj, RenderObject):
            raise ValueError(f"objects must be RenderObject instances, got {type(obj).__name__}")
        obj.validate()
        if obj.inst_id in seen:
            raise ValueError(f"duplicate inst_id {obj.inst_id}: every object needs its own id")
        seen.add(obj.inst_id)
    for surf in background:
        if not isinstance(surf, BackgroundSurface):
            raise ValueError(
                f"background must hold BackgroundSurface instances, got {type(surf).__name__}"
            )
        surf.validate()
    if not isinstance(lighting, Lighting):
        raise ValueError(f"lighting must be a Lighting, got {type(lighting).__name__}")
    lighting.validate()


def _empty_buffers(h: int, w: int, background_color: Sequence[float]) -> RenderBuffers:
    color = np.empty((h, w, 3), dtype=np.uint8)
    color[:] = _to_uint8(np.asarray(background_color))
    return RenderBuffers(
        color=color,
        depth=np.zeros((h, w), dtype=np.float32),
        mask=np.full((h, w), BACKGROUND_ID, dtype=np.uint8),
        class_map=np.zeros((h, w), dtype=np.uint8),
        coord=np.full((h, w, 3), np.nan, dtype=np.float32),
        normals=np.zeros((h, w, 3), dtype=np.float32),
        hit_points=np.full((h, w, 3), np.nan, dtype=np.float32),
    )


def render_scene(
    objects: Sequence[RenderObject],
    intrinsics: Intrinsics,
    background: Sequence[BackgroundSurface] = (),
    lighting: Lighting | None = None,
) -> RenderBuffers:
    """Ray-cast one frame of posed instances and background surfaces (conventions: docs/data_engine.md#the-renderer).

    Args:
        objects: the instances (may be empty), posed in the camera frame, distinct ``inst_id``.
        intrinsics: pinhole intrinsics; the image is ``intrinsics.height x intrinsics.width``.
        background: non-instance surfaces, already in the camera frame.
        lighting: lights and shadows; default :class:`Lighting()` (one key light, shadows on).
    Returns:
        :class:`RenderBuffers` with every buffer of shape (H, W[, 3]).
    Raises:
        RuntimeError: embree (``embreex``) is not available.
        ValueError: an invalid object, surface, lighting or duplicate ``inst_id``.
    """
    require_embree()
    lighting = Lighting() if lighting is None else lighting
    objects, background = list(objects), list(background)
    _validate(objects, intrinsics, background, lighting)
    h, w = intrinsics.shape
    appearances = [o.appearance for o in objects] + [b.appearance for b in background]
    if not appearances:
        return _empty_buffers(h, w, lighting.background_color)

    geom = _assemble(objects, background)
    scenes = _build_scenes(geom, lighting.shadows)
    spheres = _bounding_spheres(geom)
    hits = _primary_hits(scenes, intrinsics, _object_footprint(geom, spheres, intrinsics))
    miss = np.flatnonzero(~hits.hit)

    coord = np.full((h * w, 3), np.nan, dtype=np.float32)
    for k, obj in enumerate(objects):
        idx = hits.pixels(k)
        local = (_take_rows(hits.points, idx) - obj.translation) @ obj.rotation / obj.scale
        _put_rows(coord, idx, local)
    albedo = _albedo(hits, len(objects), appearances, background, coord)
    shadow = None
    if lighting.shadows:
        origins = hits.points + np.float32(SHADOW_OFFSET) * hits.normals
        occluders = _occluders(geom, spheres)
        shadow = functools.partial(_shadow, origins=origins, scenes=scenes, occluders=occluders)
    color = _to_uint8(_shade(hits, albedo, appearances, lighting, shadow))
    color[miss] = _to_uint8(np.asarray(lighting.background_color))

    # Lookup tables over surfaces, the last entry standing for misses (surface -1).
    n_bg = len(background) + 1
    inst_of = np.array([o.inst_id for o in objects] + [BACKGROUND_ID] * n_bg, dtype=np.uint8)
    class_of = np.array([o.class_id for o in objects] + [0] * n_bg, dtype=np.uint8)
    points = hits.points
    points[miss] = np.nan
    return RenderBuffers(
        color=color.reshape(h, w, 3),
        depth=hits.depth.reshape(h, w),
        mask=inst_of[hits.surface].reshape(h, w),
        class_map=class_of[hits.surface].reshape(h, w),
        coord=coord.reshape(h, w, 3),
        normals=hits.normals.reshape(h, w, 3),
        hit_points=points.reshape(h, w, 3),
    )
