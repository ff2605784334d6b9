"""Procedural object families: validity, canonical frame, determinism, variety, orientation."""

from __future__ import annotations

import json
from functools import cache

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from scenegrasp.objects.canonical import check_canonical, repair_mesh
from scenegrasp.objects.categories import ALL_CATEGORIES, CATEGORIES
from scenegrasp.objects.procedural import (
    GENERATORS,
    build_object,
    generate_object,
    sample_parameters,
)
from scenegrasp.objects.procedural._params import ParamSampler
from scenegrasp.objects.procedural._shapes import (
    check_profile,
    fillet_polyline,
    loft,
    rounded_slab,
    sweep_tube,
)

ALL = sorted(GENERATORS)
SEEDS = (0, 1, 2)
ORIENTATION_SEEDS = (0, 1, 2, 3)  # mug, laptop and camera orientation checks


@cache
def _mesh(category: str, seed: int) -> trimesh.Trimesh:
    return generate_object(category, seed)


def _ray_hits(mesh: trimesh.Trimesh, origin, direction) -> np.ndarray:
    """All hit points of one ray, (H, 3), sorted by distance from the origin."""
    locs, _, _ = mesh.ray.intersects_location([origin], [direction], multiple_hits=True)
    assert len(locs) > 0, f"ray from {origin} along {direction} misses the mesh"
    order = np.argsort(np.linalg.norm(locs - np.asarray(origin), axis=1))
    return locs[order]


# ---------------------------------------------------------------------------- registry / API


def test_registry_covers_every_category():
    assert set(GENERATORS) == set(ALL_CATEGORIES)


def test_unknown_category_lists_valid_names():
    with pytest.raises(ValueError) as err:
        generate_object("teapot", 0)
    for name in ALL_CATEGORIES:
        assert name in str(err.value)
    with pytest.raises(ValueError, match="valid categories"):
        sample_parameters("teapot", 0)


@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_bad_seed_is_rejected(seed):
    with pytest.raises(ValueError, match="seed"):
        generate_object("can", seed)


def test_synset_and_case_are_accepted():
    a = generate_object("can", 0)
    b = generate_object(CATEGORIES["can"].synset, 0)
    c = generate_object("CAN", 0)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.vertices, c.vertices)


@pytest.mark.parametrize("category", ALL)
def test_parameters_are_json_and_rebuild_the_mesh(category):
    params = sample_parameters(category, 1)
    assert params["category"] == category and params["seed"] == 1
    assert all(type(v) in (float, int, str) for v in params.values()), params
    restored = json.loads(json.dumps(params))
    assert restored == params
    rebuilt = build_object(restored)
    assert np.array_equal(rebuilt.vertices, _mesh(category, 1).vertices)


def test_category_is_mixed_into_the_seed():
    a = ParamSampler("bottle", 3).rng.uniform(size=4)
    b = ParamSampler("mug", 3).rng.uniform(size=4)
    c = ParamSampler("bottle", 3).rng.uniform(size=4)
    assert not np.allclose(a, b)
    assert np.array_equal(a, c)


# ---------------------------------------------------------------------------- every mesh


@pytest.mark.parametrize("category", ALL)
@pytest.mark.parametrize("seed", SEEDS)
def test_mesh_is_a_canonical_watertight_volume(category, seed):
    m = _mesh(category, seed)
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume > 0
    check_canonical(m, tol=1e-6)
    assert np.linalg.norm(m.extents) == pytest.approx(1.0, abs=1e-6)
    assert len(m.faces) <= 20_000
    repaired = repair_mesh(m, f"{category}/{seed}")
    assert repaired.faces.shape == m.faces.shape
    assert repaired.vertices.shape == m.vertices.shape
    assert repaired.volume == pytest.approx(m.volume, rel=1e-9)


@pytest.mark.parametrize("category", ALL)
def test_generation_is_deterministic(category):
    a = generate_object(category, 2)
    b = generate_object(category, 2)
    assert np.array_equal(a.vertices, b.vertices)
    assert np.array_equal(a.faces, b.faces)


@pytest.mark.parametrize("category", ALL)
def test_seeds_give_different_shapes(category):
    meshes = [_mesh(category, s) for s in SEEDS]
    for i in range(len(meshes)):
        for j in range(i + 1, len(meshes)):
            same_extents = np.allclose(meshes[i].extents, meshes[j].extents, atol=1e-4)
            same_volume = abs(meshes[i].volume - meshes[j].volume) < 1e-5
            assert not (same_extents and same_volume)


@pytest.mark.parametrize(
    ("category", "key", "at_least"),
    [
        ("bottle", "body_style", 4),
        ("bottle", "shoulder_style", 3),
        ("can", "style", 4),
        ("mug", "handle_style", 3),
        ("mug", "body_style", 3),
        ("camera", "style", 3),
        ("laptop", "hinge_style", 3),
        ("bowl", "rim_style", 3),
        ("distractor", "shape", 7),
    ],
)
def test_families_cover_their_variants(category, key, at_least):
    seen = {sample_parameters(category, s)[key] for s in range(40)}
    assert len(seen) >= at_least, seen


@pytest.mark.parametrize("category", sorted(CATEGORIES))
def test_objects_stand_stably_on_their_lowest_points(category):
    """The lowest vertices form a support polygon (not a point or a line) under the centre of
    mass, so the object rests on its bottom; which side is the bottom is checked per category
    below."""
    for seed in SEEDS:
        m = _mesh(category, seed)
        low = m.vertices[m.vertices[:, 1] < m.bounds[0, 1] + 2e-3][:, [0, 2]]
        assert len(low) >= 3
        support = ConvexHull(low)
        assert support.volume > 0.005  # "volume" of a 2D hull is its area
        com = m.center_mass[[0, 2]]
        assert np.all(support.equations[:, :2] @ com + support.equations[:, 2] <= 1e-9)


# ---------------------------------------------------------------------------- orientation


@pytest.mark.parametrize("category", ["bottle", "bowl", "can"])
def test_symmetric_classes_have_equal_x_and_z_extent(category):
    for seed in SEEDS:
        ext = _mesh(category, seed).extents
        assert ext[0] == pytest.approx(ext[2], rel=1e-6)


def test_bottle_top_is_narrower_than_body():
    for seed in SEEDS:
        v = _mesh("bottle", seed).vertices
        radial = np.max(np.abs(v[:, [0, 2]]), axis=1)
        top = v[:, 1] > v[:, 1].max() - 0.02  # cap, mouth or neck
        assert radial[top].max() < 0.75 * radial.max()


def test_bowl_is_open_with_a_real_wall():
    for seed in SEEDS:
        m = _mesh("bowl", seed)
        top = m.bounds[1, 1]
        height = m.extents[1]
        down = _ray_hits(m, [0.0, top + 0.1, 0.0], [0.0, -1.0, 0.0])
        assert down[0, 1] < top - 0.5 * height  # the first hit is the cavity floor
        floor = down[0, 1]
        y = floor + 0.5 * (top - floor)
        side = _ray_hits(m, [0.0, y, 0.0], [1.0, 0.0, 0.0])
        assert len(side) == 2  # inner wall, outer wall
        assert side[1, 0] - side[0, 0] >= 0.015


def test_mug_is_hollow_and_handle_points_to_plus_x():
    for seed in ORIENTATION_SEEDS:
        m = _mesh("mug", seed)
        v = m.vertices
        rim = v[v[:, 1] > v[:, 1].max() - 2e-3]
        axis_x = 0.5 * (rim[:, 0].min() + rim[:, 0].max())
        rim_r = 0.5 * (rim[:, 0].max() - rim[:, 0].min())
        assert abs(0.5 * (rim[:, 2].min() + rim[:, 2].max())) < 1e-6
        assert axis_x < -0.02  # the body sits on the -x side of the bbox centre
        handle = v[(np.abs(v[:, 2]) < 0.05) & (v[:, 0] > axis_x + rim_r + 0.05)]
        assert len(handle) > 0
        # on -x only the round body: it reaches as far from its axis as it does along z
        assert axis_x - v[:, 0].min() == pytest.approx(v[:, 2].max(), rel=1e-6)
        # open top and a real cavity
        top = m.bounds[1, 1]
        down = _ray_hits(m, [axis_x, top + 0.1, 0.0], [0.0, -1.0, 0.0])
        assert down[0, 1] < top - 0.5 * m.extents[1]
        # wall thickness, measured away from the handle
        y = 0.5 * (down[0, 1] + top)
        side = _ray_hits(m, [axis_x, y, 0.0], [0.0, 0.0, 1.0])
        wall = side[1, 2] - side[0, 2]
        assert 0.015 <= wall <= 0.12


def test_laptop_lid_rises_at_the_back_and_faces_plus_z():
    for seed in ORIENTATION_SEEDS:
        m = _mesh("laptop", seed)
        lo, hi = m.bounds
        bottom = m.vertices[m.vertices[:, 1] < lo[1] + 1e-4]
        z_front = bottom[:, 2].max()
        # base top, probed near the front edge
        base_top = _ray_hits(m, [0.0, hi[1] + 0.1, z_front - 0.03], [0.0, -1.0, 0.0])[0, 1]
        assert base_top - lo[1] < 0.15
        assert hi[1] > base_top + 0.2  # the lid stands well above the base
        top = m.vertices[m.vertices[:, 1] > hi[1] - 0.02]
        assert top[:, 2].mean() < 0.5 * (bottom[:, 2].min() + z_front)  # lid is at the back
        # looking from the user's side (+z), the first surface above the base is the screen
        y = base_top + 0.6 * (hi[1] - base_top)
        _, _, tri = m.ray.intersects_location(
            [[0.0, y, hi[2] + 0.1]], [[0.0, 0.0, -1.0]], multiple_hits=False
        )
        assert len(tri) == 1
        assert m.face_normals[tri[0], 2] > 0.2


def test_camera_lens_points_plus_z_and_details_on_top():
    for seed in ORIENTATION_SEEDS:
        m = _mesh("camera", seed)
        v = m.vertices
        ext = m.extents
        front = v[v[:, 2] > v[:, 2].max() - 2e-3]
        fx, fy = np.ptp(front[:, 0]), np.ptp(front[:, 1])
        assert fx == pytest.approx(fy, rel=0.05)  # a round lens face
        assert fx < 0.75 * ext[0]
        back = v[v[:, 2] < v[:, 2].min() + 2e-3]
        assert np.ptp(back[:, 0]) > 0.6 * ext[0]  # the flat back of the body
        top = v[v[:, 1] > v[:, 1].max() - 2e-3]
        assert np.ptp(top[:, 0]) < 0.6 * ext[0]  # a button / hump, not the whole top


# ---------------------------------------------------------------------------- building blocks


def test_loft_matches_analytic_volume():
    prof = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0], [0.0, 2.0]])
    m = loft(prof, sections=256)
    assert m.is_volume
    assert m.volume == pytest.approx(2 * np.pi, rel=1e-3)
    square = loft(prof, sections=256, exponents=40.0)  # superellipse -> nearly a square prism
    assert square.volume == pytest.approx(8.0, rel=0.03)


def test_ring_loft_is_a_torus():
    t = np.linspace(0, 2 * np.pi, 129)[:-1]
    circle = np.column_stack([2.0 + 0.5 * np.cos(t), 0.5 * np.sin(t)])
    m = loft(circle, sections=128, closed=True)
    assert m.is_volume and m.euler_number == 0
    assert m.volume == pytest.approx(2 * np.pi**2 * 2.0 * 0.25, rel=2e-3)


def test_check_profile_rejects_bad_profiles():
    with pytest.raises(ValueError, match="axis"):
        check_profile(np.array([[0.5, 0.0], [1.0, 0.0], [0.0, 1.0]]))
    bowtie = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.5, 1.5], [0.0, 2.0]])
    with pytest.raises(ValueError, match="self-intersects"):
        check_profile(bowtie)
    with pytest.raises(ValueError, match="negative"):
        check_profile(np.array([[0.0, 0.0], [-1.0, 0.5], [0.0, 1.0]]))
    # collinear but disjoint segments are fine (a straight wall sampled finely)
    check_profile(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 2.0], [1.0, 3.0], [0, 3.0]]))


def test_sweep_tube_volume_and_winding():
    t = np.linspace(np.pi / 2, -np.pi / 2, 200)
    path = np.column_stack([np.cos(t), np.sin(t), np.zeros_like(t)])  # half circle, length pi
    m = sweep_tube(path, 0.1, 0.2, sections=64)
    assert m.is_volume
    assert m.volume == pytest.approx(np.pi * 0.1 * 0.2 * np.pi, rel=5e-3)
    assert m.extents[2] == pytest.approx(0.4, rel=1e-6)


def test_fillet_keeps_ends_and_rounds_corners():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    out = fillet_polyline(pts, [0.3], n_arc=9)
    assert np.allclose(out[0], pts[0]) and np.allclose(out[-1], pts[-1])
    assert np.min(np.linalg.norm(out - [1.0, 0.0], axis=1)) == pytest.approx(
        0.3 * (np.sqrt(2) - 1), rel=1e-6
    )
    with pytest.raises(ValueError, match="fillet radii"):
        fillet_polyline(pts, [0.1, 0.1])


def test_rounded_slab_extents():
    m = rounded_slab([1.0, 0.1, 0.6], 0.08, 0.03, center=[0.0, 0.05, 0.0])
    assert m.is_volume
    assert np.allclose(m.extents, [1.0, 0.1, 0.6], atol=1e-9)
    assert m.bounds[0, 1] == pytest.approx(0.0, abs=1e-12)


def test_every_distractor_shape_builds():
    """Each distractor shape, found by its first seed, is a valid canonical mesh (a shape that the
    variety test's 40 seeds happen to miss would otherwise go untested)."""
    from scenegrasp.objects.procedural.distractor import SHAPES

    first_seed: dict[str, int] = {}
    for seed in range(2000):
        first_seed.setdefault(str(sample_parameters("distractor", seed)["shape"]), seed)
        if len(first_seed) == len(SHAPES):
            break
    assert set(first_seed) == set(SHAPES)
    for shape, seed in first_seed.items():
        mesh = generate_object("distractor", seed)
        assert mesh.is_watertight and mesh.volume > 0, shape
        check_canonical(mesh)


@pytest.mark.slow
@pytest.mark.parametrize("category", ALL)
def test_every_family_builds_over_200_seeds(category):
    """Each of 200 seeds builds a valid canonical solid with the installed manifold3d (the lock's
    in CI, the newest in the weekly unlocked run): booleans must not depend on retries."""
    failures = []
    for seed in range(200):
        try:
            mesh = generate_object(category, seed)
        except Exception as exc:
            failures.append(f"seed {seed}: {type(exc).__name__}: {exc}")
            continue
        assert mesh.is_volume, f"{category} seed {seed}"
    assert not failures, f"{len(failures)} of 200 {category} seeds failed:\n" + "\n".join(
        failures[:5]
    )
