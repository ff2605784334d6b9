"""One synthetic scene, end to end: layout, looks, camera views, rendering, sensor noise, grasps.

A *scene* is one table-top layout seen from ``frames_per_scene`` camera poses (as NOCS scenes
are short sequences of one arrangement). The layout, the objects' colours, the table, the floor
and the lights (in the world frame) are drawn once per scene from the scene's seed; each view
draws its camera and its sensor noise. The scene grasps do not depend on the view: they are
filtered once per scene in the world frame and moved into each view's camera frame. Every random draw comes from generators seeded by
``(seed, scene, view)``, so a scene is reproducible on any worker, in any order.

Per view the result is a :class:`~scenegrasp.nocs.frame.NocsFrame` (noisy depth as the sensor's,
clean depth for targets, poses in the camera frame, mug handle visibility) and the view's
:class:`~scenegrasp.scenes.grasps.SceneGrasps`, with per-stage timings.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scenegrasp.config import dataclass_from_config
from scenegrasp.geometry.camera import Intrinsics
from scenegrasp.nocs.frame import NocsFrame, NocsInstance
from scenegrasp.scenes.appearance import (
    AppearanceConfig,
    sample_background,
    sample_lighting,
    sample_object_appearance,
)
from scenegrasp.scenes.grasps import SceneGraspConfig, SceneGraspLabeller, SceneGrasps
from scenegrasp.scenes.layout import (
    CameraSamplingConfig,
    LayoutConfig,
    ObjectPool,
    PlacedObject,
    SceneLayout,
    sample_camera,
    sample_layout,
)
from scenegrasp.scenes.noise import DepthNoiseConfig, apply_depth_noise
from scenegrasp.scenes.render import RenderBuffers, RenderObject, render_scene

__all__ = ["SceneConfig", "SceneSynthesizer", "SynthFrame"]

#: Handle pixels: canonical x beyond the mug body's radius times this (handles point to +x).
HANDLE_MARGIN = 1.02
#: A mug's handle counts as visible with at least this many handle pixels.
HANDLE_MIN_PIXELS = 10
_LOOK_STREAM, _LAYOUT_STREAM, _VIEW_STREAM = 0, 1, 2


@dataclass
class SceneConfig:
    """Everything that decides a scene (the ``scenes`` config node)."""

    layout: LayoutConfig = field(default_factory=LayoutConfig)
    camera: CameraSamplingConfig = field(default_factory=CameraSamplingConfig)
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)
    noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    grasps: SceneGraspConfig = field(default_factory=SceneGraspConfig)
    intrinsics: Intrinsics = field(
        default_factory=lambda: Intrinsics(577.5, 577.5, 319.5, 239.5, 640, 480)
    )
    frames_per_scene: int = 5

    def __post_init__(self) -> None:
        if self.frames_per_scene < 1:
            raise ValueError(f"frames_per_scene must be >= 1, got {self.frames_per_scene}")

    @classmethod
    def from_mapping(cls, node: Mapping[str, Any]) -> SceneConfig:
        """From the plain ``scenes`` config mapping; typos are named (ConfigError)."""
        node = dict(node)
        parts: dict[str, Any] = {}
        for key, sub in (("layout", LayoutConfig), ("camera", CameraSamplingConfig),
                         ("appearance", AppearanceConfig), ("noise", DepthNoiseConfig),
                         ("grasps", SceneGraspConfig)):  # fmt: skip
            parts[key] = dataclass_from_config(sub, _tuples(node.pop(key, None)), f"scenes.{key}")
        intr = node.pop("intrinsics", None)
        if intr is not None:
            parts["intrinsics"] = dataclass_from_config(Intrinsics, intr, "scenes.intrinsics")
        if "frames_per_scene" in node:
            parts["frames_per_scene"] = int(node.pop("frames_per_scene"))
        return dataclass_from_config(cls, {**node, **parts}, "scenes")


def _tuples(node: Any) -> Any:
    """Lists in a plain mapping -> tuples (the config dataclasses hold tuples)."""
    if isinstance(node, Mapping):
        return {k: tuple(v) if isinstance(v, list) else v for k, v in node.items()}
    return node


@dataclass
class SynthFrame:
    frame: NocsFrame
    grasps: SceneGrasps
    timings: dict[str, float]


def _rng(seed: int, scene: int, *stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, scene, *stream]))


def _camera_pose(obj: PlacedObject, world_to_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The object's canonical -> camera rotation and translation."""
    R = world_to_cam[:3, :3]
    return R @ obj.rotation, R @ obj.translation + world_to_cam[:3, 3]


def table_plane(world_to_cam: np.ndarray) -> np.ndarray:
    """(4,) ``[n, d]`` of the table top ``z_world = 0`` in the camera frame: ``n . x = d``."""
    n = world_to_cam[:3, 2]  # the world z axis in camera coordinates
    return np.append(n, float(n @ world_to_cam[:3, 3]))


def _handle_visible(buffers: RenderBuffers, inst_id: int, body_radius: float) -> bool:
    """Whether enough of a mug's handle (canonical x beyond its body) is seen in this view."""
    pixels = buffers.mask == inst_id
    x = buffers.coord[..., 0][pixels]
    return int(np.count_nonzero(x > HANDLE_MARGIN * body_radius)) >= HANDLE_MIN_PIXELS


class SceneSynthesizer:
    """Makes the frames of scenes drawn from an :class:`ObjectPool` (one per worker process)."""

    def __init__(self, pool: ObjectPool, config: SceneConfig, seed: int = 0) -> None:
        self.pool, self.config, self.seed = pool, config, int(seed)
        self.grasp_labeller = SceneGraspLabeller(pool, config.grasps)

    def layout(self, scene: int) -> SceneLayout:
        return sample_layout(self.pool, self.config.layout, _rng(self.seed, scene, _LAYOUT_STREAM))

    def frames(self, scene: int, scene_name: str, split: str) -> Iterator[SynthFrame]:
        """The views of scene number ``scene`` (named ``scene_name`` in frame ids)."""
        cfg = self.config
        t0 = time.perf_counter()
        layout = self.layout(scene)
        look_rng = _rng(self.seed, scene, _LOOK_STREAM)
        looks = [sample_object_appearance(look_rng, cfg.appearance) for _ in layout.objects]
        room_seed = int(look_rng.integers(2**63))
        t_layout = time.perf_counter() - t0
        t0 = time.perf_counter()
        world_grasps = self.grasp_labeller.world_grasps(layout)  # view-independent
        t_grasps = time.perf_counter() - t0
        for view in range(cfg.frames_per_scene):
            yield self._view(layout, looks, room_seed, world_grasps, scene, view, scene_name,
                             split, {"layout": t_layout, "grasps": t_grasps})  # fmt: skip
            t_layout = t_grasps = 0.0

    def _view(self, layout: SceneLayout, looks: list[Any], room_seed: int,
              world_grasps: SceneGrasps, scene: int, view: int, scene_name: str, split: str,
              timings: dict[str, float]) -> SynthFrame:  # fmt: skip
        cfg = self.config
        rng = _rng(self.seed, scene, _VIEW_STREAM, view)
        t0 = time.perf_counter()
        camera = sample_camera(layout, cfg.intrinsics, cfg.camera, rng)
        w2c = camera.world_to_cam
        room_rng = np.random.default_rng(room_seed)  # same room and lights in every view
        background = sample_background(room_rng, cfg.appearance, cfg.layout.table_size, w2c)
        lighting = sample_lighting(room_rng, cfg.appearance, w2c)
        objects = []
        for obj, look in zip(layout.objects, looks, strict=True):
            R, t = _camera_pose(obj, w2c)
            objects.append(RenderObject(self.pool.mesh(obj.entry), R, t, obj.scale, obj.inst_id,
                                        obj.entry.class_id, look))  # fmt: skip
        timings["setup"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        buffers = render_scene(objects, cfg.intrinsics, background, lighting)
        timings["render"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        depth = apply_depth_noise(buffers.depth, rng, cfg.noise, buffers.normals, cfg.intrinsics)
        timings["noise"] = time.perf_counter() - t0
        grasps = world_grasps.transformed(w2c)

        instances = []
        for obj, ro in zip(layout.objects, objects, strict=True):
            mesh = self.pool.mesh(obj.entry)
            handle = None
            if obj.category == "mug":
                body_radius = float(np.max(np.abs(mesh.vertices[:, 2])))
                handle = _handle_visible(buffers, obj.inst_id, body_radius)
            instances.append(
                NocsInstance(
                    inst_id=obj.inst_id,
                    class_id=obj.entry.class_id,
                    model_id=obj.model_id,
                    synset=obj.entry.item.record.synset,
                    rotation=ro.rotation,
                    translation=ro.translation,
                    scale=obj.scale,
                    size=np.asarray(mesh.extents, dtype=np.float64),
                    handle_visible=handle,
                    extra={
                        "object_split": obj.entry.split,
                        "scale_index": obj.scale_index,
                        "upright": obj.upright,
                        "visible_pixels": int(np.count_nonzero(buffers.mask == obj.inst_id)),
                    },
                )
            )
        frame = NocsFrame(
            color=buffers.color,
            depth=depth,
            mask=buffers.mask,
            coord=buffers.coord,
            intrinsics=cfg.intrinsics.K,
            instances=instances,
            depth_clean=buffers.depth,
            frame_id=f"{split}/{scene_name}/{view:04d}",
            extra={
                "table_plane": table_plane(w2c),
                "cam_to_world": camera.cam_to_world,
                "dropped": list(layout.dropped),
            },
        )
        return SynthFrame(frame=frame, grasps=grasps, timings=timings)
