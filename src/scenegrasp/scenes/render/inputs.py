"""What the renderer takes and returns: objects, background surfaces, appearance, lights, buffers."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from scenegrasp.nocs.frame import BACKGROUND_ID
from scenegrasp.objects.categories import ID_TO_CATEGORY

#: Procedural textures an :class:`Appearance` may use.
TEXTURES = ("plain", "stripes", "checker", "noise")

# Shadow rays start this far (metres) off the surface along its normal: far above float32
# round-off of camera-frame coordinates (~1e-7 m at 1 m), far below any visible contact gap.
SHADOW_OFFSET = 1e-4

# Key light: above the camera (-y), a little to the left (-x) and behind it (-z), so objects on a
# table cast visible shadows down-right of them.
DEFAULT_LIGHT_DIRECTION = (-0.3, -1.0, -0.45)
DEFAULT_LIGHT_INTENSITY = 0.75


def _check_rgb(value: Any, name: str) -> tuple[float, float, float]:
    c = np.asarray(value, dtype=np.float64).reshape(-1)
    if c.shape != (3,) or not np.all(np.isfinite(c)) or c.min() < 0.0 or c.max() > 1.0:
        raise ValueError(f"{name} must be 3 floats in [0, 1], got {value!r}")
    return float(c[0]), float(c[1]), float(c[2])


@dataclass
class Appearance:
    """How a surface looks: base albedo, an optional procedural pattern, optional highlights.

    Attributes:
        color: base albedo, RGB in [0, 1].
        texture: ``"plain"``, ``"stripes"`` (bands along one texture axis), ``"checker"`` (3D
            checkerboard) or ``"noise"`` (smooth value noise blending the two colours).
        texture_color: second colour of the pattern.
        texture_scale: pattern frequency in cycles per unit of the texture coordinates
            (canonical units for instances, metres for background surfaces); one cycle is one
            band of each colour.
        texture_axis: for stripes, the texture coordinate (0, 1, 2 = x, y, z) the bands run along.
        specular: Blinn-Phong weight (0 = matte); highlights are white.
        shininess: Blinn-Phong exponent.
        seed: lattice seed of the ``"noise"`` pattern.
    """

    color: tuple[float, float, float]
    texture: str = "plain"
    texture_color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    texture_scale: float = 8.0
    texture_axis: int = 1
    specular: float = 0.0
    shininess: float = 32.0
    seed: int = 0

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError on an invalid field (and normalise the colours to float tuples)."""
        self.color = _check_rgb(self.color, "Appearance.color")
        self.texture_color = _check_rgb(self.texture_color, "Appearance.texture_color")
        if self.texture not in TEXTURES:
            raise ValueError(f"Appearance.texture must be one of {TEXTURES}, got {self.texture!r}")
        if not (np.isfinite(self.texture_scale) and self.texture_scale > 0):
            raise ValueError(f"Appearance.texture_scale must be > 0, got {self.texture_scale}")
        if self.texture_axis not in (0, 1, 2):
            raise ValueError(f"Appearance.texture_axis must be 0, 1 or 2, got {self.texture_axis}")
        if not (np.isfinite(self.specular) and self.specular >= 0):
            raise ValueError(f"Appearance.specular must be >= 0, got {self.specular}")
        if not (np.isfinite(self.shininess) and self.shininess > 0):
            raise ValueError(f"Appearance.shininess must be > 0, got {self.shininess}")


def _check_mesh(mesh: Any, what: str) -> None:
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"{what}: mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ValueError(f"{what}: mesh is empty (no faces)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"{what}: mesh has non-finite vertices")


@dataclass
class RenderObject:
    """One instance, posed in the camera frame: ``p_cam = t + R @ (scale * p_canonical)``.

    Attributes:
        mesh: the mesh in its canonical frame (unit bounding-box diagonal, centred).
        rotation: (3, 3) orthonormal, det +1, canonical -> camera.
        translation: (3,) metres, camera frame.
        scale: metres (bounding-box diagonal), > 0.
        inst_id: its id in the mask, 0..254.
        class_id: NOCS class id 0..6 (0 = distractor).
        appearance: how it looks; textures use its canonical coordinates.
    """

    mesh: trimesh.Trimesh
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    inst_id: int
    class_id: int
    appearance: Appearance

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError on an invalid field (and normalise the pose to float64 arrays)."""
        what = f"object inst_id={self.inst_id}"
        if not (isinstance(self.inst_id, (int, np.integer)) and 0 <= self.inst_id < BACKGROUND_ID):
            raise ValueError(
                f"{what}: inst_id must be an integer in 0..{BACKGROUND_ID - 1} "
                f"({BACKGROUND_ID} marks the background), got {self.inst_id!r}"
            )
        if not (isinstance(self.class_id, (int, np.integer)) and self.class_id in ID_TO_CATEGORY):
            raise ValueError(
                f"{what}: class_id must be a NOCS class id in {sorted(ID_TO_CATEGORY)}, "
                f"got {self.class_id!r}"
            )
        self.inst_id, self.class_id = int(self.inst_id), int(self.class_id)
        _check_mesh(self.mesh, what)
        R = np.asarray(self.rotation, dtype=np.float64)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ValueError(f"{what}: rotation must be a finite 3x3 matrix, got shape {R.shape}")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
            raise ValueError(f"{what}: rotation is not orthonormal with det +1")
        t = np.asarray(self.translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(
                f"{what}: translation must be 3 finite numbers, got {self.translation}"
            )
        s = float(self.scale)
        if not (np.isfinite(s) and s > 0):
            raise ValueError(f"{what}: scale must be finite and > 0, got {self.scale}")
        if not isinstance(self.appearance, Appearance):
            raise ValueError(f"{what}: appearance must be an Appearance")
        self.appearance.validate()
        self.rotation, self.translation, self.scale = R, t, s

    def camera_vertices(self) -> np.ndarray:
        """(V, 3) float64 mesh vertices in the camera frame (metres)."""
        v = np.asarray(self.mesh.vertices, dtype=np.float64)
        return v @ (self.scale * self.rotation).T + self.translation


@dataclass
class BackgroundSurface:
    """A table top, floor or wall: rendered, but not an instance (mask 255, class 0, no NOCS).

    Attributes:
        mesh: already in the camera frame (metres).
        appearance: textures use the camera-frame hit point (metres), or ``texture_frame`` of it.
        texture_frame: optional (4, 4) rigid or affine map from camera-frame points to texture
            coordinates, e.g. ``cam_to_world`` so that the pattern stays put on the table
            across the views of a scene; None = the camera frame itself.
    """

    mesh: trimesh.Trimesh
    appearance: Appearance
    texture_frame: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        _check_mesh(self.mesh, "background surface")
        if not isinstance(self.appearance, Appearance):
            raise ValueError("background surface: appearance must be an Appearance")
        self.appearance.validate()
        if self.texture_frame is not None:
            T = np.asarray(self.texture_frame, dtype=np.float64)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ValueError("background surface: texture_frame must be a finite 4x4 matrix")
            self.texture_frame = T

    def texture_coords(self, points: np.ndarray) -> np.ndarray:
        """(K, 3) camera-frame points -> (K, 3) texture coordinates."""
        if self.texture_frame is None:
            return points
        T = self.texture_frame
        return points @ T[:3, :3].T.astype(points.dtype) + T[:3, 3].astype(points.dtype)


def _default_lights() -> list[tuple[np.ndarray, float]]:
    return [(np.asarray(DEFAULT_LIGHT_DIRECTION, dtype=np.float64), DEFAULT_LIGHT_INTENSITY)]


@dataclass
class Lighting:
    """Ambient light plus directional lights, all in the camera frame.

    Attributes:
        ambient: ambient intensity, >= 0.
        lights: ``(direction, intensity)`` pairs; ``direction`` (3,) points *towards* the light
            (need not be unit length), ``intensity >= 0``. Default: one key light above the camera.
        shadows: cast one shadow ray per light per lit pixel.
        background_color: RGB in [0, 1] of pixels whose ray hits nothing.
    """

    ambient: float = 0.3
    lights: list[tuple[np.ndarray, float]] = field(default_factory=_default_lights)
    shadows: bool = True
    background_color: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        if not (np.isfinite(self.ambient) and self.ambient >= 0):
            raise ValueError(f"Lighting.ambient must be >= 0, got {self.ambient}")
        self.background_color = _check_rgb(self.background_color, "Lighting.background_color")
        for k, light in enumerate(self.lights):
            try:
                direction, intensity = light
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"Lighting.lights[{k}] must be a (direction, intensity) pair"
                ) from exc
            d = np.asarray(direction, dtype=np.float64).reshape(-1)
            if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-12:
                raise ValueError(f"Lighting.lights[{k}]: direction must be a non-zero 3-vector")
            if not (np.isfinite(intensity) and intensity >= 0):
                raise ValueError(f"Lighting.lights[{k}]: intensity must be >= 0, got {intensity}")

    def unit_lights(self) -> list[tuple[np.ndarray, float]]:
        """``(unit direction (3,) float64, intensity)`` per light."""
        out = []
        for direction, intensity in self.lights:
            d = np.asarray(direction, dtype=np.float64).reshape(3)
            out.append((d / np.linalg.norm(d), float(intensity)))
        return out


@dataclass
class RenderBuffers:
    """What :func:`render_scene` produces; ``H, W`` are the intrinsics' image size."""

    color: np.ndarray  # (H, W, 3) uint8 RGB
    depth: np.ndarray  # (H, W) float32 metres, z-depth, 0 where the ray hits nothing
    mask: np.ndarray  # (H, W) uint8 instance id, 255 on background surfaces and misses
    class_map: np.ndarray  # (H, W) uint8 NOCS class id of the instance, 0 elsewhere
    coord: np.ndarray  # (H, W, 3) float32 canonical coords of the hit, NaN off instances
    normals: np.ndarray  # (H, W, 3) float32 unit normals facing the camera, 0 where no hit
    hit_points: np.ndarray  # (H, W, 3) float32 camera-frame hit points, NaN where no hit
