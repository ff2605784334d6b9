"""CPU ray-cast renderer of posed multi-object scenes: colour, depth, mask, classes, NOCS map.

Conventions and the ray-casting scheme: docs/data_engine.md#the-renderer.
"""

from scenegrasp.scenes.render.frame import render_scene
from scenegrasp.scenes.render.inputs import (
    DEFAULT_LIGHT_DIRECTION,
    DEFAULT_LIGHT_INTENSITY,
    SHADOW_OFFSET,
    TEXTURES,
    Appearance,
    BackgroundSurface,
    Lighting,
    RenderBuffers,
    RenderObject,
)
from scenegrasp.scenes.render.shading import texture_weight

__all__ = [
    "DEFAULT_LIGHT_DIRECTION",
    "DEFAULT_LIGHT_INTENSITY",
    "SHADOW_OFFSET",
    "TEXTURES",
    "Appearance",
    "BackgroundSurface",
    "Lighting",
    "RenderBuffers",
    "RenderObject",
    "render_scene",
    "texture_weight",
]
