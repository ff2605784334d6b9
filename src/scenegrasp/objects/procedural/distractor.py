"""Procedural distractors (NOCS class 0): table-top clutter that is none of the six categories.

Family: rounded boxes, spheres and ellipsoids, tori lying flat, cones and frusta, pyramids,
wedges, L- and T-shaped blocks, capsules lying on their side and random convex hulls with a flat
base. Distractors have no canonical orientation; each is built resting on y = 0 with y up.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import trimesh

from ._params import ParamSampler, ParamValue, get_float, get_str
from ._shapes import arc, fillet_polyline, hull, loft, rounded_box, union

SHAPES = (
    "box",
    "sphere",
    "ellipsoid",
    "torus",
    "cone",
    "pyramid",
    "wedge",
    "lshape",
    "tshape",
    "capsule",
    "convex",
)


def sample(ps: ParamSampler) -> None:
    """Draw distractor parameters into ``ps.params`` (sizes relative to a unit largest side)."""
    shape = ps.choice("shape", SHAPES)
    ps.uniform("size_x", 0.4, 1.0)
    ps.uniform("size_y", 0.25, 1.0)
    ps.uniform("size_z", 0.4, 1.0)
    ps.uniform("rounding", 0.02, 0.15)  # edge radius / smallest size
    if shape == "torus":
        ps.uniform("tube_ratio", 0.18, 0.42)  # tube radius / ring radius
    elif shape in ("cone", "pyramid"):
        ps.uniform("top_ratio", 0.0, 0.6)  # top size / base size (0: apex)
    elif shape in ("lshape", "tshape"):
        ps.uniform("arm_ratio", 0.25, 0.5)  # arm thickness / size
    elif shape == "convex":
        ps.integer("n_points", 8, 24)
        ps.integer("point_seed", 0, 2**31 - 1)


def _extents(params: Mapping[str, ParamValue]) -> np.ndarray:
    return np.array([get_float(params, f"size_{a}") for a in "xyz"])


def build(params: Mapping[str, ParamValue]) -> trimesh.Trimesh:
    """Distractor solid (not canonicalised), resting on y = 0."""
    shape = get_str(params, "shape")
    e = _extents(params)
    rnd = get_float(params, "rounding") * e.min()
    if shape == "box":
        mesh = rounded_box(e, rnd)
    elif shape == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.5 * e.max())
    elif shape == "ellipsoid":
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
        mesh.apply_scale(e)
    elif shape == "torus":
        ring = 0.5 * max(e[0], e[2])
        tube = get_float(params, "tube_ratio") * ring
        circle = arc((ring - tube, tube), tube, -np.pi / 2, 1.5 * np.pi, 33)[:-1]
        flat = np.clip(e[1] / e.max(), 0.6, 1.0)  # a slightly squashed tube section
        circle[:, 1] = tube + (circle[:, 1] - tube) * flat
        mesh = loft(circle, 48, closed=True)
    elif shape == "cone":
        rb = 0.5 * max(e[0], e[2])
        rt = get_float(params, "top_ratio") * rb
        h = e[1] + 0.3 * rb
        if rt < 0.05 * rb:
            prof = fillet_polyline(np.array([[0.0, 0.0], [rb, 0.0], [0.0, h]]), [rnd])
        else:
            corners = np.array([[0.0, 0.0], [rb, 0.0], [rt, h], [0.0, h]])
            prof = fillet_polyline(corners, [rnd, min(rnd, 0.5 * rt)])
        mesh = loft(prof, 48)
    elif shape == "pyramid":
        k = get_float(params, "top_ratio")
        bx, bz, h = e[0] / 2, e[2] / 2, e[1]
        base = [[sx * bx, 0.0, sz * bz] for sx in (-1, 1) for sz in (-1, 1)]
        top = (
            [[sx * k * bx, h, sz * k * bz] for sx in (-1, 1) for sz in (-1, 1)]
            if k > 0.05
            else [[0, h, 0]]
        )
        mesh = hull(np.array(base + top))
    elif shape == "wedge":
        bx, bz, h = e[0] / 2, e[2] / 2, e[1]
        bottom = [[sx * bx, 0.0, sz * bz] for sx in (-1, 1) for sz in (-1, 1)]
        ridge = [[sx * bx, h, -bz] for sx in (-1, 1)]
        mesh = hull(np.array(bottom + ridge))
    elif shape in ("lshape", "tshape"):
        t = get_float(params, "arm_ratio")
        # the upright arm is kept off the foot's faces: coplanar faces make the boolean emit
        # near-duplicate vertices that vertex merging then fuses into a non-manifold mesh
        foot = rounded_box([e[0], t * e[1], e[2]], rnd, [0.0, t * e[1] / 2, 0.0])
        xa = -e[0] / 2 + 0.55 * t * e[0] if shape == "lshape" else 0.0
        y0 = 0.5 * t * e[1]
        arm = rounded_box([t * e[0], e[1] - y0, 0.94 * e[2]], rnd, [xa, (e[1] + y0) / 2, 0.0])
        mesh = union([foot, arm])
    elif shape == "capsule":
        radius = 0.25 * (e[1] + min(e[0], e[2]))
        length = max(e[0], e[2])
        mesh = trimesh.creation.capsule(
            height=max(length - 2 * radius, 0.1 * radius), radius=radius, count=[24, 16]
        )
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    elif shape == "convex":
        rng = np.random.default_rng(int(params["point_seed"]))
        pts = rng.normal(size=(int(params["n_points"]), 3))
        pts = (
            pts / np.linalg.norm(pts, axis=1, keepdims=True) * rng.uniform(0.6, 1.0, (len(pts), 1))
        )
        pts *= e / 2
        low = pts[:, 1] < np.quantile(pts[:, 1], 0.3)
        pts[low, 1] = pts[:, 1].min()  # a flat base to rest on
        mesh = hull(pts)
    else:
        raise ValueError(
            f"unknown distractor shape {shape!r}; valid shapes are: {', '.join(SHAPES)}"
        )
    mesh.apply_translation([0.0, -mesh.bounds[0, 1], 0.0])
    return mesh
