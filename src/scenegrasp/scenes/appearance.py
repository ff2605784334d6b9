"""Random looks of a scene: object colours and textures, the table and floor, the lights.

Everything is drawn from one ``numpy`` generator, so a frame's look is reproducible from its seed.
The room: a table top (a slab of ``table_size`` whose top face is the world plane ``z = 0``) on a
floor ``table_height`` below it, each with its own colour and texture; rays that miss both see
the background colour (a far wall). Lights are a key light from above at a random azimuth and
elevation plus an optional fill light, given here in the world frame and turned into the camera
frame for the renderer.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import numpy as np
import trimesh

from scenegrasp.config import ConfigError
from scenegrasp.scenes.render import TEXTURES, Appearance, BackgroundSurface, Lighting

__all__ = ["AppearanceConfig", "sample_background", "sample_lighting", "sample_object_appearance"]


@dataclass
class AppearanceConfig:
    """Ranges of the random look (colours are drawn in HSV)."""

    object_textures: tuple[str, ...] = TEXTURES
    object_saturation: tuple[float, float] = (0.1, 0.9)
    object_value: tuple[float, float] = (0.25, 0.95)
    specular: tuple[float, float] = (0.0, 0.4)
    table_textures: tuple[str, ...] = ("plain", "stripes", "noise", "checker")
    table_height: float = 0.75  # table top above the floor (m)
    table_thickness: float = 0.04
    floor_size: float = 8.0
    ambient: tuple[float, float] = (0.15, 0.45)
    key_intensity: tuple[float, float] = (0.5, 0.9)
    key_elevation_deg: tuple[float, float] = (35.0, 85.0)
    fill_probability: float = 0.5
    fill_intensity: tuple[float, float] = (0.1, 0.3)
    shadows: bool = True

    def __post_init__(self) -> None:
        for name in ("object_textures", "table_textures"):
            values = tuple(getattr(self, name))
            bad = [t for t in values if t not in TEXTURES]
            if bad or not values:
                raise ConfigError(f"appearance.{name}: unknown texture(s) {bad}; valid: {TEXTURES}")
            setattr(self, name, values)
        if not 0.0 <= self.fill_probability <= 1.0:
            raise ConfigError("appearance.fill_probability must be in [0, 1]")
        if self.table_height <= 0 or self.table_thickness <= 0 or self.floor_size <= 0:
            raise ConfigError("appearance: table_height, table_thickness, floor_size must be > 0")


def _uniform(rng: np.random.Generator, pair: tuple[float, float]) -> float:
    return float(rng.uniform(pair[0], pair[1]))


def _random_color(rng: np.random.Generator, sat: tuple[float, float],
                  val: tuple[float, float]) -> tuple[float, float, float]:  # fmt: skip
    r, g, b = colorsys.hsv_to_rgb(float(rng.random()), _uniform(rng, sat), _uniform(rng, val))
    return (r, g, b)


def sample_object_appearance(rng: np.random.Generator, config: AppearanceConfig) -> Appearance:
    """A random colour, pattern and shininess for one object."""
    texture = config.object_textures[int(rng.integers(len(config.object_textures)))]
    return Appearance(
        color=_random_color(rng, config.object_saturation, config.object_value),
        texture=texture,
        texture_color=_random_color(rng, config.object_saturation, config.object_value),
        texture_scale=float(rng.uniform(2.0, 10.0)),
        texture_axis=int(rng.integers(3)),
        specular=_uniform(rng, config.specular),
        shininess=float(rng.uniform(8.0, 64.0)),
        seed=int(rng.integers(2**31)),
    )


def _surface_look(rng: np.random.Generator, textures: tuple[str, ...], value: tuple[float, float],
                  scale: tuple[float, float]) -> Appearance:  # fmt: skip
    return Appearance(
        color=_random_color(rng, (0.0, 0.6), value),
        texture=textures[int(rng.integers(len(textures)))],
        texture_color=_random_color(rng, (0.0, 0.6), value),
        texture_scale=float(rng.uniform(*scale)),
        texture_axis=int(rng.integers(2)),
        seed=int(rng.integers(2**31)),
    )


def sample_background(
    rng: np.random.Generator,
    config: AppearanceConfig,
    table_size: tuple[float, float],
    world_to_cam: np.ndarray,
) -> list[BackgroundSurface]:
    """The table slab and the floor, in the camera frame given by ``world_to_cam`` (4, 4).

    Their textures are pinned to the world (``texture_frame``), so every view of a scene sees
    the same table pattern."""
    slab = trimesh.creation.box(extents=(table_size[0], table_size[1], config.table_thickness))
    slab.apply_translation((0.0, 0.0, -config.table_thickness / 2.0))
    floor = trimesh.creation.box(extents=(config.floor_size, config.floor_size, 0.02))
    floor.apply_translation((0.0, 0.0, -config.table_height - 0.01))
    out = []
    for mesh, look in (
        (slab, _surface_look(rng, config.table_textures, (0.3, 0.9), (2.0, 12.0))),
        (floor, _surface_look(rng, config.table_textures, (0.1, 0.6), (0.5, 4.0))),
    ):
        mesh.apply_transform(world_to_cam)
        out.append(BackgroundSurface(mesh=mesh, appearance=look,
                                     texture_frame=np.linalg.inv(world_to_cam)))  # fmt: skip
    return out


def sample_lighting(
    rng: np.random.Generator, config: AppearanceConfig, world_to_cam: np.ndarray
) -> Lighting:
    """A key light from above (+ maybe a fill light), directions turned into the camera frame."""

    def direction(elevation_deg: float) -> np.ndarray:
        az, el = rng.uniform(0.0, 2.0 * math.pi), math.radians(elevation_deg)
        world = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        return world_to_cam[:3, :3] @ world

    lights = [(direction(_uniform(rng, config.key_elevation_deg)),
               _uniform(rng, config.key_intensity))]  # fmt: skip
    if rng.random() < config.fill_probability:
        lights.append((direction(float(rng.uniform(10.0, 60.0))),
                       _uniform(rng, config.fill_intensity)))  # fmt: skip
    gray = float(rng.uniform(0.2, 0.8))
    tint = rng.uniform(-0.08, 0.08, size=3)
    background = tuple(float(v) for v in np.clip(gray + tint, 0.0, 1.0))
    return Lighting(
        ambient=_uniform(rng, config.ambient),
        lights=lights,
        shadows=config.shadows,
        background_color=background,  # type: ignore[arg-type]
    )
