"""The embree core against analytic hits on boxes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from scenegrasp.geometry.embree_bvh import EmbreeBVH, require_embree

pytestmark = pytest.mark.skipif(not trimesh.ray.has_embree, reason="needs embreex")


def _box(center, extents=(1.0, 1.0, 1.0)) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents)
    box.apply_translation(center)
    return box


def test_first_hits_meet_the_nearest_face_at_the_analytic_distance():
    near, far = _box((0.0, 0.0, 3.0)), _box((0.0, 0.0, 6.0), (4.0, 4.0, 1.0))
    bvh = EmbreeBVH([(near.vertices, near.faces), (far.vertices, far.faces)])
    rng = np.random.default_rng(0)
    xy = rng.uniform(-1.8, 1.8, (500, 2))
    origins = np.zeros((500, 3), np.float32)
    directions = np.column_stack([xy / 10.0, np.ones(500)]).astype(np.float32)  # z = 1 rays
    hits = bvh.first_hits(origins, directions)
    # a ray with z = 1 reaches z = 2.5 at (x, y) = xy / 4: inside the near box's face when |.| < 0.5
    on_near = np.all(np.abs(xy / 10.0 * 2.5) < 0.5, axis=1)
    on_far = ~on_near & np.all(np.abs(xy / 10.0 * 5.5) < 2.0, axis=1)
    assert np.array_equal(hits["geomID"] == 0, on_near)
    np.testing.assert_allclose(hits["tfar"][on_near], 2.5, atol=1e-5)
    assert np.array_equal(hits["geomID"] == 1, on_far)
    np.testing.assert_allclose(hits["tfar"][on_far], 5.5, atol=1e-5)
    assert np.all(hits["primID"][~on_near & ~on_far] == -1)
    face_normals = near.face_normals[hits["primID"][on_near]]
    np.testing.assert_allclose(face_normals, np.tile([0.0, 0.0, -1.0], (on_near.sum(), 1)))


def test_occlusion_queries_see_any_blocker_along_the_ray():
    box = _box((0.0, 0.0, 3.0))
    bvh = EmbreeBVH([(box.vertices, box.faces)])
    origins = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 5.0]], np.float32)
    blocked = bvh.occluded(origins, np.array([0.0, 0.0, 1.0]))
    assert blocked.tolist() == [True, False, False]
    assert bvh.occluded(np.zeros((0, 3), np.float32), np.array([0.0, 0.0, 1.0])).shape == (0,)


def test_a_missing_embree_is_named(monkeypatch):
    monkeypatch.setattr(trimesh.ray, "has_embree", False)
    with pytest.raises(RuntimeError, match="picture rendering needs embree"):
        require_embree("picture rendering")
