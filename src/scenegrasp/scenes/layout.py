"""Table-top scene layouts: which objects, at which scale, resting where, and from where they are seen.

World frame: z up, the table top is the plane ``z = 0``, the table is centred at the origin. An
object's canonical frame (y up, unit bounding-box diagonal, centred) maps to the world by
``p_world = t + R @ (scale * p_canonical)``.

Resting poses. With probability ``upright_probability`` (always for ``always_upright``
categories) an object stands on its canonical base (canonical y -> world z) with a uniform yaw;
otherwise it takes one of its stable resting poses (``trimesh.poses.compute_stable_poses`` on
the convex hull's centre of mass, drawn by their quasi-static probability) with a uniform yaw.
Either way its lowest point touches the table, so nothing floats and nothing sinks.

Clutter. Objects are placed in order of decreasing footprint, each at a uniform position in the
placement area, refused while it would overlap one already placed (footprint circles that don't
overlap are accepted at once; otherwise FCL decides on the
objects' convex hulls with a clearance of ``min_gap``, so objects never nest inside one
another, a can in a bowl say); an object that finds no place in ``max_tries``
draws is left out and named in ``SceneLayout.dropped``. Occlusion then comes from the camera.

Cameras look at a point near the objects' centroid from a distance, elevation above the table and
azimuth drawn from config ranges (NOCS REAL-like: 0.45-1.0 m, 25-75 degrees), with a small roll.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import fcl
import numpy as np
import trimesh

from scenegrasp.config import ConfigError
from scenegrasp.geometry.camera import Camera, Intrinsics, look_at_pose
from scenegrasp.geometry.transforms import similarity_matrix
from scenegrasp.objects.categories import CATEGORIES, DISTRACTOR, get_category
from scenegrasp.objects.object_set import ObjectItem, ObjectSet

__all__ = [
    "CameraSamplingConfig",
    "LayoutConfig",
    "ObjectPool",
    "PlacedObject",
    "SceneLayout",
    "sample_camera",
    "sample_layout",
]

#: canonical (y up) -> world (z up): a rotation of +90 degrees about x.
CANONICAL_TO_UPRIGHT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _range(value: Sequence[float], name: str, lo: float = -math.inf) -> tuple[float, float]:
    pair = tuple(float(v) for v in value)
    if len(pair) != 2 or not (lo <= pair[0] <= pair[1]) or not all(map(math.isfinite, pair)):
        raise ConfigError(f"{name} must be a [min, max] pair with {lo} <= min <= max, got {value}")
    return pair[0], pair[1]


@dataclass
class LayoutConfig:
    """How a scene is composed (see the module docstring)."""

    n_objects: tuple[int, int] = (2, 6)  # objects of the six categories per scene
    n_distractors: tuple[int, int] = (0, 2)  # NOCS class-0 clutter per scene
    categories: tuple[str, ...] | None = None  # None: all six
    upright_probability: float = 0.85
    always_upright: tuple[str, ...] = ("laptop", "camera")
    placement_extent: tuple[float, float] = (0.6, 0.45)  # x, y size of the placement area (m)
    table_size: tuple[float, float] = (1.6, 1.1)  # the table top (m)
    min_gap: float = 0.005  # clearance between objects (m)
    max_tries: int = 60  # position draws per object

    def __post_init__(self) -> None:
        lo_o, hi_o = _range(self.n_objects, "layout.n_objects", 0)
        lo_d, hi_d = _range(self.n_distractors, "layout.n_distractors", 0)
        if hi_o + hi_d > 254:
            raise ConfigError("layout: at most 254 objects fit the 8-bit instance mask")
        if hi_o + hi_d < 1:
            raise ConfigError("layout.n_objects and layout.n_distractors allow no object at all")
        self.n_objects, self.n_distractors = (int(lo_o), int(hi_o)), (int(lo_d), int(hi_d))
        if self.categories is not None:
            self.categories = tuple(get_category(c).name for c in self.categories)
            if any(c not in CATEGORIES for c in self.categories):
                raise ConfigError(
                    f"layout.categories must name NOCS categories, got {self.categories}"
                )
        for c in self.always_upright:
            get_category(c)
        if not 0.0 <= self.upright_probability <= 1.0:
            raise ConfigError(
                f"layout.upright_probability must be in [0, 1], got {self.upright_probability}"
            )
        for name in ("placement_extent", "table_size"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 2 or min(value) <= 0:
                raise ConfigError(f"layout.{name} must be two positive lengths, got {value}")
            setattr(self, name, value)
        if any(p > t for p, t in zip(self.placement_extent, self.table_size, strict=True)):
            raise ConfigError("layout.placement_extent must fit on layout.table_size")
        if self.min_gap < 0 or self.max_tries < 1:
            raise ConfigError("layout.min_gap must be >= 0 and layout.max_tries >= 1")


@dataclass
class CameraSamplingConfig:
    """Ranges of the camera's look-at pose, relative to the objects' centroid on the table."""

    distance: tuple[float, float] = (0.45, 1.0)  # eye to target (m)
    elevation_deg: tuple[float, float] = (25.0, 75.0)  # above the table plane
    azimuth_deg: tuple[float, float] = (0.0, 360.0)
    roll_deg: float = 5.0  # uniform in [-roll, roll] about the optical axis
    target_jitter: float = 0.05  # uniform offset of the look-at point in x, y (m)

    def __post_init__(self) -> None:
        self.distance = _range(self.distance, "camera.distance", 1e-3)
        self.elevation_deg = _range(self.elevation_deg, "camera.elevation_deg", 1.0)
        if self.elevation_deg[1] > 90.0:
            raise ConfigError("camera.elevation_deg must stay within 90 degrees")
        self.azimuth_deg = _range(self.azimuth_deg, "camera.azimuth_deg")
        if self.roll_deg < 0 or self.target_jitter < 0:
            raise ConfigError("camera.roll_deg and camera.target_jitter must be >= 0")


@dataclass
class PoolEntry:
    """One object a scene can use: a labelled instance (all its scales) or a distractor mesh."""

    item: ObjectItem
    category: str
    class_id: int
    split: str
    labelled: bool


@dataclass
class PlacedObject:
    """An object in a layout.

    Attributes:
        entry: where it comes from.
        inst_id: its id in the instance mask (1-based).
        scale: metric bounding-box diagonal (m).
        scale_index: the index of its grasp-label file (labelled objects), else None.
        rotation, translation: canonical -> world (``p = t + R (s p_c)``).
        upright: whether it stands on its canonical base.
    """

    entry: PoolEntry
    inst_id: int
    scale: float
    scale_index: int | None
    rotation: np.ndarray
    translation: np.ndarray
    upright: bool

    @property
    def category(self) -> str:
        return self.entry.category

    @property
    def model_id(self) -> str:
        return self.entry.item.instance_id

    def world_pose(self) -> np.ndarray:
        """(4, 4) similarity canonical -> world."""
        return similarity_matrix(self.rotation, self.translation, self.scale)


@dataclass
class SceneLayout:
    objects: list[PlacedObject]
    config: LayoutConfig
    dropped: list[str] = field(default_factory=list)

    def centroid(self) -> np.ndarray:
        """(3,) mean of the objects' centres (the table centre for an empty layout)."""
        if not self.objects:
            return np.zeros(3)
        return np.mean([o.translation for o in self.objects], axis=0)


class ObjectPool:
    """The instances of one object-set split a scene draws from, with per-process mesh caches."""

    def __init__(self, object_set: ObjectSet, split: str, categories: Sequence[str] | None = None):
        self.object_set = object_set
        self.split = split
        wanted = tuple(categories) if categories else tuple(CATEGORIES)
        self.objects: dict[str, list[PoolEntry]] = {}
        for name in wanted:
            items = [it for it in object_set.items(split, name) if it.label_paths]
            if items:
                cid = get_category(name).nocs_id
                self.objects[name] = [PoolEntry(it, name, cid, split, True) for it in items]
        self.distractors = [
            PoolEntry(it, DISTRACTOR.name, 0, split, False)
            for it in object_set.items(split, DISTRACTOR.name)
        ]
        if not self.objects:
            raise ConfigError(
                f"object set {object_set.root} has no labelled instances of "
                f"{', '.join(wanted)} in split {split!r}: run `scenegrasp generate objects` first"
            )
        self._mesh = functools.lru_cache(maxsize=512)(self._load_mesh)
        self._stable = functools.lru_cache(maxsize=512)(self._stable_poses)
        self._hull = functools.lru_cache(maxsize=512)(lambda key: self._mesh(key).convex_hull)
        self._scales = functools.lru_cache(maxsize=2048)(self._label_scales)

    def _load_mesh(self, entry_key: tuple[str, str]) -> trimesh.Trimesh:
        entry = self._entry(entry_key)
        return self.object_set.load_mesh(entry.item).mesh

    def _entry(self, key: tuple[str, str]) -> PoolEntry:
        category, model_id = key
        group = self.distractors if category == DISTRACTOR.name else self.objects[category]
        for e in group:
            if e.item.instance_id == model_id:
                return e
        raise KeyError(key)

    def mesh(self, entry: PoolEntry) -> trimesh.Trimesh:
        """The canonical mesh (cached; do not modify it)."""
        return self._mesh((entry.category, entry.item.instance_id))

    def hull(self, entry: PoolEntry) -> trimesh.Trimesh:
        """The canonical mesh's convex hull (cached): the placement's collision proxy."""
        return self._hull((entry.category, entry.item.instance_id))

    def _stable_poses(self, key: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
        mesh = self._mesh(key)
        transforms, probs = trimesh.poses.compute_stable_poses(mesh.convex_hull, n_samples=1)
        return np.asarray(transforms), np.asarray(probs) / max(float(np.sum(probs)), 1e-12)

    def stable_poses(self, entry: PoolEntry) -> tuple[np.ndarray, np.ndarray]:
        """((P, 4, 4) resting transforms of the canonical mesh on z = 0, (P,) probabilities)."""
        return self._stable((entry.category, entry.item.instance_id))

    def _label_scales(self, path: str) -> float:
        with np.load(path, allow_pickle=False) as z:
            return float(z["scale"])

    def label_scale(self, entry: PoolEntry, index: int) -> float:
        """The metric scale of the ``index``-th label file of a labelled entry."""
        return self._scales(str(entry.item.label_paths[index]))


def _yaw(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _resting_rotation(
    pool: ObjectPool, entry: PoolEntry, config: LayoutConfig, rng: np.random.Generator
) -> tuple[np.ndarray, bool]:
    """Canonical -> world rotation of a resting object (yaw included) and whether it is upright."""
    yaw = _yaw(rng.uniform(0.0, 2.0 * math.pi))
    upright = entry.category in config.always_upright or rng.random() < config.upright_probability
    if upright:
        return yaw @ CANONICAL_TO_UPRIGHT, True
    transforms, probs = pool.stable_poses(entry)
    k = int(rng.choice(len(probs), p=probs))
    return yaw @ transforms[k][:3, :3], False


def _draw_objects(
    pool: ObjectPool, config: LayoutConfig, rng: np.random.Generator
) -> list[tuple[PoolEntry, float, int | None]]:
    """(entry, scale, scale index) of the objects and distractors of one scene."""
    names = [c for c in (config.categories or tuple(pool.objects)) if c in pool.objects]
    if not names:
        raise ConfigError(
            f"layout.categories {config.categories} has no instance in split {pool.split!r}"
        )
    drawn: list[tuple[PoolEntry, float, int | None]] = []
    for _ in range(int(rng.integers(config.n_objects[0], config.n_objects[1] + 1))):
        group = pool.objects[names[int(rng.integers(len(names)))]]
        entry = group[int(rng.integers(len(group)))]
        index = int(rng.integers(len(entry.item.label_paths)))
        drawn.append((entry, pool.label_scale(entry, index), index))
    if pool.distractors:
        for _ in range(int(rng.integers(config.n_distractors[0], config.n_distractors[1] + 1))):
            entry = pool.distractors[int(rng.integers(len(pool.distractors)))]
            drawn.append((entry, float(rng.uniform(*DISTRACTOR.scale_range)), None))
    return drawn


def _bvh(vertices: np.ndarray, faces: np.ndarray) -> fcl.BVHModel:
    model = fcl.BVHModel()
    model.beginModel(len(vertices), len(faces))
    model.addSubModel(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64))
    model.endModel()
    return model


def _distance(a: fcl.CollisionObject, b: fcl.CollisionObject) -> float:
    """Distance between two FCL objects (<= 0 when they touch or overlap)."""
    return float(fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult()))


def sample_layout(pool: ObjectPool, config: LayoutConfig, rng: np.random.Generator) -> SceneLayout:
    """Draw a scene's objects and place them resting on the table without overlap."""
    drawn = _draw_objects(pool, config, rng)
    candidates = []
    for entry, scale, index in drawn:
        rotation, upright = _resting_rotation(pool, entry, config, rng)
        verts = scale * pool.mesh(entry).vertices @ rotation.T  # (V, 3), origin at the centre
        radius = float(np.max(np.linalg.norm(verts[:, :2], axis=1)))
        candidates.append((entry, scale, index, rotation, upright, verts, radius))
    candidates.sort(key=lambda c: -c[6])

    placed: list[PlacedObject] = []
    solids: list[tuple[fcl.CollisionObject, np.ndarray, float]] = []  # (FCL object, xy, radius)
    dropped: list[str] = []
    half_area = np.asarray(config.placement_extent) / 2.0
    half_table = np.asarray(config.table_size) / 2.0
    for entry, scale, index, rotation, upright, verts, radius in candidates:
        lift = -float(verts[:, 2].min())
        hull = pool.hull(entry)
        bvh = _bvh(scale * hull.vertices @ rotation.T, hull.faces)
        for _ in range(config.max_tries):
            xy = rng.uniform(-half_area, half_area)
            if np.any(np.abs(verts[:, :2] + xy) > half_table):
                continue
            solid = fcl.CollisionObject(bvh, fcl.Transform(np.array([xy[0], xy[1], lift])))
            if any(
                np.linalg.norm(c - xy) < r + radius + config.min_gap
                and _distance(solid, other) < config.min_gap
                for other, c, r in solids
            ):
                continue
            solids.append((solid, xy, radius))
            placed.append(
                PlacedObject(
                    entry=entry,
                    inst_id=len(placed) + 1,
                    scale=scale,
                    scale_index=index,
                    rotation=rotation,
                    translation=np.array([xy[0], xy[1], lift]),
                    upright=upright,
                )
            )
            break
        else:
            dropped.append(f"{entry.item.instance_id}@{scale:.3f}m")
    return SceneLayout(objects=placed, config=config, dropped=dropped)


def sample_camera(
    layout: SceneLayout,
    intrinsics: Intrinsics,
    config: CameraSamplingConfig,
    rng: np.random.Generator,
) -> Camera:
    """A camera looking at the layout from a random pose within ``config``'s ranges (world z up)."""
    target = layout.centroid().copy()
    target[2] = 0.0
    target[:2] += rng.uniform(-config.target_jitter, config.target_jitter, size=2)
    if layout.objects:  # look at mid-height of the objects, as a person holding a camera would
        target[2] = 0.5 * float(np.mean([o.translation[2] for o in layout.objects]))
    distance = rng.uniform(*config.distance)
    elevation = math.radians(rng.uniform(*config.elevation_deg))
    azimuth = math.radians(rng.uniform(*config.azimuth_deg))
    offset = distance * np.array(
        [
            math.cos(elevation) * math.cos(azimuth),
            math.cos(elevation) * math.sin(azimuth),
            math.sin(elevation),
        ]
    )
    pose = look_at_pose(target + offset, target, up=(0.0, 0.0, 1.0))
    roll = math.radians(rng.uniform(-config.roll_deg, config.roll_deg))
    c, s = math.cos(roll), math.sin(roll)
    pose[:3, :3] = pose[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Camera(intrinsics, pose)
