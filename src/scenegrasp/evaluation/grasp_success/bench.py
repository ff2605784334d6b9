"""The analytic grasp check's speed on a synthetic scene (`scenegrasp bench eval`)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import trimesh

from scenegrasp.evaluation.grasp_success.check import check_grasps
from scenegrasp.evaluation.grasp_success.scene_geometry import (
    ObjectGeometryCache,
    SceneGeometry,
    _soup,
    posed_object,
)
from scenegrasp.nocs.frame import NocsInstance


def bench_scene(seed: int = 0, sdf_resolution: int = 64) -> SceneGeometry:
    """A typical table-top scene: five procedural objects (about 28k faces) on a table."""
    from scenegrasp.objects.procedural import generate_object
    from scenegrasp.scenes.synthesize import table_plane

    rng = np.random.default_rng(seed)
    cache = ObjectGeometryCache(sdf_resolution)
    objects = []
    cats = ("bottle", "can", "mug", "camera", "laptop")
    scales = (0.25, 0.2, 0.15, 0.2, 0.3)
    spots = ((-0.2, -0.1), (0.0, -0.15), (0.2, -0.05), (-0.1, 0.15), (0.15, 0.2))
    for k, (cat, s, (x, y)) in enumerate(zip(cats, scales, spots), start=1):
        mesh = generate_object(cat, seed + k)
        rot = _yaw(rng.uniform(0, 2 * np.pi)) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])
        lowest = float(np.min((s * mesh.vertices @ rot.T)[:, 2]))
        inst = NocsInstance(k, _class_id(cat), f"{cat}_{seed}", "bench", rot,
                            np.array([x, y, -lowest]), s)  # fmt: skip
        objects.append(posed_object(inst, mesh, cache))
    return SceneGeometry(objects, table_plane(np.eye(4)))  # world = camera frame here


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _class_id(category: str) -> int:
    from scenegrasp.objects.categories import get_category

    return get_category(category).nocs_id


def random_surface_grasps(
    geometry: SceneGeometry, n: int, rng: np.random.Generator, noise: float = 0.2
) -> tuple[np.ndarray, np.ndarray]:
    """(n, 4, 4) poses and (n,) widths of plausible predictions: contacts on the objects' surface,
    baseline along the inward normal plus ``noise``, approach from above with a random tilt,
    width to the opposite side
    (clipped to w_max) jittered by up to 1 cm."""
    from scenegrasp.gripper import grasp_pose

    mesh = trimesh.Trimesh(*_soup(geometry.objects), process=False)
    points, faces = trimesh.sample.sample_surface(mesh, n, seed=rng)
    b = -mesh.face_normals[faces] + noise * rng.normal(size=(n, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    # approach from above (against the table normal), tilted at random: table grasps' typical
    up = geometry.table[:3] if geometry.table is not None else np.array([0.0, 0.0, 1.0])
    a = -up + rng.normal(size=(n, 3))
    a -= np.sum(a * b, axis=1, keepdims=True) * b
    _, dist, _ = geometry.first_hits(points + 1e-5 * b, b)
    w = np.clip(np.where(np.isfinite(dist), dist, 0.08) + rng.uniform(-0.01, 0.01, n), 0, 0.08)
    return grasp_pose(points, a, b, w), w


def bench_grasp_check(n_grasps: int = 20000, repeats: int = 3, seed: int = 0) -> dict[str, Any]:
    """Time :func:`check_grasps` on :func:`bench_scene` (5 objects, about 28k faces).

    Two workloads of ``n_grasps`` each: ``random``, plausible predictions
    (:func:`random_surface_grasps`; most collide, and colliding grasps leave the box test early),
    and ``free``, the collision-free ones among them repeated to ``n_grasps`` (the box test's worst
    case: every box is refined down to the surface). Median of ``repeats`` runs each.
    """
    geometry = bench_scene(seed)
    poses, widths = random_surface_grasps(geometry, n_grasps, np.random.default_rng(seed))
    out: dict[str, Any] = {"n_grasps": n_grasps, "n_objects": len(geometry.objects),
                           "n_faces": geometry.n_faces}  # fmt: skip
    first = check_grasps(geometry, poses, widths)
    workloads = [("random", np.arange(n_grasps))]
    if first.collision_free.any():
        workloads.append(("free", np.resize(np.nonzero(first.collision_free)[0], n_grasps)))
    for name, sel in workloads:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            check = check_grasps(geometry, poses[sel], widths[sel])
            times.append(time.perf_counter() - t0)
        median = float(np.median(times))
        out[f"{name}_seconds_median"] = median
        out[f"{name}_grasps_per_s"] = n_grasps / median
        out[f"{name}_collision_free_fraction"] = float(check.collision_free.mean())
        out[f"{name}_success_fraction"] = float(check.success.mean())
    return out
