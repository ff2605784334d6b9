"""Checks of the multi-object scene renderer against closed-form or independently computed geometry.

Depth is checked by back-projecting pixels onto the posed meshes (trimesh proximity) and against
analytic planes and spheres; NOCS coordinates by transforming hit points back with the pose;
shadows against an analytic ray-sphere test; textures by re-deriving the stripe pattern from the
pose. Images are small (160 x 120) so the whole module runs in a few seconds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from scenegrasp.geometry.camera import Camera, Intrinsics
from scenegrasp.objects.procedural import generate_object
from scenegrasp.scenes.render import (
    Appearance,
    BackgroundSurface,
    Lighting,
    RenderObject,
    inputs,
    raycast,
    render_scene,
    shadows,
    texture_weight,
)

INTR = Intrinsics(fx=130.0, fy=125.0, cx=80.0, cy=60.0, width=161, height=121)
GREY = Appearance(color=(0.5, 0.5, 0.5))
AMBIENT_ONLY = Lighting(ambient=1.0, lights=[], shadows=False)


def _rot(*euler_deg: float) -> np.ndarray:
    return Rotation.from_euler("xyz", euler_deg, degrees=True).as_matrix()


def _obj(mesh, R=None, t=(0.0, 0.0, 0.8), s=0.2, inst=1, cls=1, app=GREY) -> RenderObject:
    R = np.eye(3) if R is None else R
    return RenderObject(mesh, R, np.asarray(t, dtype=float), s, inst, cls, app)


def _plane(z: float, half: float = 5.0, normal_tilt_deg: float = 0.0) -> trimesh.Trimesh:
    """A square of side ``2 half`` in the plane ``z`` (tilted about x by ``normal_tilt_deg``)."""
    v = np.array([[-half, -half, 0.0], [half, -half, 0.0], [half, half, 0.0], [-half, half, 0.0]])
    v = v @ _rot(normal_tilt_deg, 0.0, 0.0).T + [0.0, 0.0, z]
    return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)


def _backproject(depth: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(H, W) z-depth -> (H, W, 3) camera-frame points, with K only."""
    v, u = np.mgrid[0 : intr.height, 0 : intr.width].astype(np.float64)
    x = (u - intr.cx) / intr.fx * depth
    y = (v - intr.cy) / intr.fy * depth
    return np.stack([x, y, depth.astype(np.float64)], axis=-1)


def _posed(obj: RenderObject) -> trimesh.Trimesh:
    return trimesh.Trimesh(obj.camera_vertices(), obj.mesh.faces, process=False)


@pytest.fixture(scope="module")
def mug() -> trimesh.Trimesh:
    return generate_object("mug", 3)


@pytest.fixture(scope="module")
def mug_scene(mug):
    """A tilted mug and a camera (box) partly in front of a table plane, and their render."""
    box = trimesh.creation.box([0.6, 0.5, 0.7])
    objects = [
        _obj(mug, _rot(25, -40, 10), (0.03, -0.02, 0.62), 0.22, inst=4, cls=6),
        _obj(box, _rot(-10, 30, 5), (-0.12, 0.06, 0.75), 0.18, inst=9, cls=0),
    ]
    table = BackgroundSurface(_plane(1.1, normal_tilt_deg=-30.0), GREY)
    return objects, table, render_scene(objects, INTR, [table])


# ------------------------------------------------------------------------------ geometry
def test_backprojected_depth_lies_on_the_posed_meshes(mug_scene):
    objects, table, buf = mug_scene
    pts = _backproject(buf.depth, INTR)
    for obj in objects:
        sel = buf.mask == obj.inst_id
        assert sel.sum() > 200
        _, dist, _ = trimesh.proximity.closest_point(_posed(obj), pts[sel])
        assert dist.max() < 1e-5
    sel = buf.mask == 255
    _, dist, _ = trimesh.proximity.closest_point(table.mesh, pts[sel])
    assert sel.sum() > 1000 and dist.max() < 1e-5
    # hit points are the back-projected pixels (z-depth, not distance along the ray)
    assert np.abs(buf.hit_points[buf.depth > 0] - pts[buf.depth > 0]).max() < 1e-5


def test_nocs_map_is_the_canonical_coordinate_of_the_hit(mug_scene):
    objects, _, buf = mug_scene
    pts = _backproject(buf.depth, INTR)
    for obj in objects:
        sel = buf.mask == obj.inst_id
        coord = buf.coord[sel].astype(np.float64)
        from_hits = (buf.hit_points[sel] - obj.translation) @ obj.rotation / obj.scale
        from_depth = (pts[sel] - obj.translation) @ obj.rotation / obj.scale
        assert np.abs(coord - from_hits).max() < 1e-5
        assert np.abs(coord - from_depth).max() < 2e-5
        lo, hi = obj.mesh.bounds
        assert np.all(coord >= lo - 1e-5) and np.all(coord <= hi + 1e-5)
        _, dist, _ = trimesh.proximity.closest_point(obj.mesh, coord)
        assert dist.max() < 1e-4  # on the canonical surface (canonical units)


def test_front_face_of_an_axis_aligned_box_has_constant_canonical_z():
    extents = np.array([0.5, 0.4, 0.3]) / np.linalg.norm([0.5, 0.4, 0.3])
    obj = _obj(trimesh.creation.box(extents), t=(0.0, 0.0, 1.0), s=0.3)
    buf = render_scene([obj], INTR, lighting=AMBIENT_ONLY)
    sel = buf.mask == 1
    assert sel.sum() > 500
    np.testing.assert_allclose(buf.coord[sel][:, 2], -extents[2] / 2, atol=1e-6)
    np.testing.assert_allclose(buf.depth[sel], 1.0 - 0.3 * extents[2] / 2, atol=1e-6)


def test_mask_class_and_background_buffers_agree(mug_scene):
    _, _, buf = mug_scene
    assert set(np.unique(buf.mask)) == {4, 9, 255}
    assert np.all(buf.class_map[buf.mask == 4] == 6)
    assert np.all(buf.class_map[buf.mask == 9] == 0)  # distractor
    assert np.all(buf.class_map[buf.mask == 255] == 0)
    inst = buf.mask != 255
    assert np.all(np.isfinite(buf.coord[inst])) and np.all(np.isnan(buf.coord[~inst]))
    # the table fills the view: background pixels have depth, hit points, normals, but no NOCS
    assert np.all(buf.depth > 0)
    assert np.all(np.isfinite(buf.hit_points))
    np.testing.assert_allclose(np.linalg.norm(buf.normals, axis=-1), 1.0, atol=1e-5)
    # normals face the camera (at the origin)
    assert np.all(np.sum(buf.normals * buf.hit_points, axis=-1) < 0)
    assert buf.color.dtype == np.uint8 and buf.color.shape == (121, 161, 3)
    assert buf.depth.dtype == np.float32 and buf.coord.dtype == np.float32


def test_misses_are_empty_and_take_the_background_colour():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    lighting = Lighting(background_color=(0.2, 0.4, 0.6))
    buf = render_scene([_obj(sphere)], INTR, lighting=lighting)
    miss = buf.mask == 255
    assert 0.3 < miss.mean() < 0.99
    assert np.all(buf.depth[miss] == 0) and np.all(buf.normals[miss] == 0)
    assert np.all(np.isnan(buf.hit_points[miss])) and np.all(np.isnan(buf.coord[miss]))
    assert np.all(buf.color[miss] == [51, 102, 153])
    assert np.all(buf.depth[~miss] > 0)


def test_empty_scenes_render_only_what_is_there():
    empty = render_scene([], INTR)
    assert np.all(empty.mask == 255) and np.all(empty.depth == 0)
    assert np.all(empty.color == 0) and np.all(np.isnan(empty.hit_points))
    only_bg = render_scene([], INTR, [BackgroundSurface(_plane(2.0), GREY)])
    assert np.all(only_bg.mask == 255) and np.all(np.isnan(only_bg.coord))
    np.testing.assert_allclose(only_bg.depth, 2.0, rtol=1e-6)


def test_sphere_occludes_the_box_behind_it_on_the_expected_disc():
    r, z = 0.1, 0.8
    # a unit icosphere with scale 2r has radius 2r; the renderer only needs the pose
    sphere = _obj(trimesh.creation.icosphere(subdivisions=5, radius=0.5), t=(0, 0, z), s=2 * r)
    box = _obj(trimesh.creation.box([1.0, 1.0, 0.1]), t=(0.0, 0.0, 1.25), s=1.0, inst=2, cls=2)
    buf = render_scene([box, sphere], INTR, lighting=AMBIENT_ONLY)
    v, u = np.mgrid[0 : INTR.height, 0 : INTR.width]
    # the silhouette is a disc of radius r / sqrt(z^2 - r^2) in normalised image coordinates
    # (an ellipse in pixels since fx != fy); measure radii in units of fx pixels
    rho = INTR.fx * r / np.sqrt(z**2 - r**2)
    ell = np.hypot((u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy) * INTR.fx
    assert np.all(buf.mask[ell < rho - 1.0] == 1)
    ring = (ell > rho + 1.0) & (ell < rho + 8.0)
    assert ring.sum() > 100 and np.all(buf.mask[ring] == 2)
    disc_area = np.pi * rho**2 * INTR.fy / INTR.fx  # ellipse in pixels
    assert abs((buf.mask == 1).sum() / disc_area - 1.0) < 0.03
    np.testing.assert_allclose(buf.depth[ring], 1.2, atol=1e-6)  # the box's front face
    assert abs(buf.depth[60, 80] - (z - r)) < 1e-3  # the pixel on the optical axis


@pytest.mark.parametrize("tilt_deg", [0.0, 35.0])
def test_depth_of_a_plane_is_analytic(tilt_deg):
    d = 1.3
    plane = _plane(d, normal_tilt_deg=tilt_deg)
    buf = render_scene([], INTR, [BackgroundSurface(plane, GREY)], AMBIENT_ONLY)
    n = _rot(tilt_deg, 0.0, 0.0) @ [0.0, 0.0, 1.0]
    v, u = np.mgrid[0 : INTR.height, 0 : INTR.width]
    rays = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones(u.shape)], -1)
    expected = (n @ [0.0, 0.0, d]) / (rays @ n)  # z of the ray-plane intersection (ray z = 1)
    assert np.all(buf.depth > 0)
    np.testing.assert_allclose(buf.depth, expected, rtol=1e-6)


# ------------------------------------------------------------------------------ shading
def _shadow_setup(shadows: bool):
    c, r = np.array([0.0, 0.0, 0.7]), 0.08
    light = np.array([-1.0, -1.0, -1.0]) / np.sqrt(3.0)
    sphere = _obj(trimesh.creation.icosphere(subdivisions=4, radius=0.5), t=c, s=2 * r)
    floor = BackgroundSurface(_plane(1.0), Appearance(color=(0.8, 0.6, 0.4)))
    lighting = Lighting(ambient=0.25, lights=[(light * 3.0, 0.6)], shadows=shadows)
    buf = render_scene([sphere], INTR, [floor], lighting)
    # analytic: the light ray from a floor point passes within r of the sphere centre
    p = buf.hit_points.astype(np.float64)
    w = c - p
    along = w @ light
    miss_dist = np.linalg.norm(w - along[..., None] * light, axis=-1)
    floor_px = buf.mask == 255
    shadowed = floor_px & (along > 0) & (miss_dist < 0.9 * r)
    lit = floor_px & ((miss_dist > 1.1 * r) | (along < 0))
    return buf, shadowed, lit, light


def test_shadows_darken_exactly_the_occluded_region():
    buf, shadowed, lit, light = _shadow_setup(shadows=True)
    assert shadowed.sum() > 100 and lit.sum() > 1000
    albedo = np.array([0.8, 0.6, 0.4])
    n_dot_l = light @ [0.0, 0.0, -1.0]  # the floor's normal faces the camera
    dark = np.round(255 * albedo * 0.25)
    bright = np.round(255 * albedo * (0.25 + 0.6 * n_dot_l))
    assert np.abs(buf.color[shadowed].astype(int) - dark).max() <= 1
    assert np.abs(buf.color[lit].astype(int) - bright).max() <= 1


def test_without_shadows_the_occluded_region_is_lit():
    buf, shadowed, lit, _ = _shadow_setup(shadows=False)
    assert np.all(buf.color[shadowed] == buf.color[lit][0])


def _table_scene(mug: trimesh.Trimesh, room: bool):
    """Objects on a table slab above a floor, seen from above and in front (y up world)."""
    cam = Camera.look_at(np.array([0.0, 0.55, 0.75]), np.array([0.0, -0.05, 0.0]), INTR)
    R_wc, to_cam = cam.world_to_cam[:3, :3], cam.world_to_camera

    def surface(mesh: trimesh.Trimesh, color) -> BackgroundSurface:
        moved = trimesh.Trimesh(to_cam(mesh.vertices), mesh.faces, process=False)
        return BackgroundSurface(moved, Appearance(color=color))

    table = trimesh.creation.box([0.5, 0.04, 0.4])
    table.apply_translation([0.0, -0.02, 0.0])
    floor = trimesh.creation.box([6.0, 0.02, 6.0])
    floor.apply_translation([0.0, -0.76, 0.0])
    background = [surface(table, (0.7, 0.6, 0.5)), surface(floor, (0.4, 0.5, 0.6))]
    if room:  # a non-convex wall (an L of two slabs as one mesh) and a ceiling above it all
        wall = trimesh.util.concatenate(
            [trimesh.creation.box([0.8, 0.6, 0.02]), trimesh.creation.box([0.02, 0.6, 0.5])]
        )
        wall.apply_translation([0.0, 0.1, -0.3])
        ceiling = trimesh.creation.box([6.0, 0.02, 6.0])
        ceiling.apply_translation([0.0, 2.0, 0.0])
        background += [surface(wall, (0.5, 0.5, 0.5)), surface(ceiling, (0.9, 0.9, 0.9))]
    placed = [
        (mug, (0.05, 0.02), 30.0),
        (trimesh.creation.icosphere(3), (-0.12, -0.05), 0.0),
        (trimesh.creation.box([0.3, 0.8, 0.5]), (0.14, -0.1), 60.0),
    ]
    objects = []
    for k, (mesh, xz, yaw) in enumerate(placed):
        s = 0.12
        R_w = _rot(0.0, yaw, 0.0)
        lift = -s * (mesh.vertices @ R_w.T)[:, 1].min()  # rest on the table top (y = 0)
        t_w = np.array([xz[0], lift, xz[1]])
        objects.append(_obj(mesh, R_wc @ R_w, to_cam(t_w), s, inst=k + 1))
    return cam, objects, background


@pytest.mark.parametrize("room", [False, True])
@pytest.mark.parametrize("light_world", [(0.5, 0.8, 0.3), (-0.7, 0.4, -0.2), (0.2, -1.0, 0.1)])
def test_shadow_culling_changes_nothing(mug, monkeypatch, room, light_world):
    cam, objects, background = _table_scene(mug, room)
    light = cam.world_to_cam[:3, :3] @ np.asarray(light_world)
    lighting = Lighting(ambient=0.2, lights=[(light, 0.7), (-light + [0.3, 0, 0], 0.3)])
    cast_fraction = []

    def spy(origins, *args):
        by_objects, by_background = culling(origins, *args)
        cast_fraction.append((by_objects | by_background)[np.any(origins != 0, axis=1)].mean())
        return by_objects, by_background

    def cast_all(origins, *args):
        return np.ones(len(origins), bool), np.ones(len(origins), bool)

    culling = shadows._may_be_blocked
    monkeypatch.setattr(shadows, "_may_be_blocked", spy)
    culled = render_scene(objects, INTR, background, lighting)
    if not room and light_world[1] > 0:  # lit from above: most table rays are culled
        assert cast_fraction[0] < 0.7
    monkeypatch.setattr(shadows, "_may_be_blocked", cast_all)
    brute = render_scene(objects, INTR, background, lighting)
    np.testing.assert_array_equal(culled.color, brute.color)
    plain = render_scene(objects, INTR, background, dataclasses.replace(lighting, shadows=False))
    assert np.mean(np.any(plain.color != brute.color, axis=-1)) > 0.01  # there are shadows
    if not room:
        assert np.any(culled.mask == 255) and len(np.unique(culled.mask)) == 4


# ------------------------------------------------------------------------------ two scenes
# The renderer casts primary rays into a background scene (without the faces of closed convex
# surfaces turned away from the camera) and, in the objects' image footprint, into an object
# scene; shadow rays go to the scenes they may meet. The references below are one embree scene
# over every face, as the renderer had it before: the results must be the same, bit for bit.
def _one_scene(objects, background):
    from embreex.mesh_construction import TriangleMesh
    from embreex.rtcore_scene import EmbreeScene

    geom = raycast._assemble(objects, background)
    offsets = np.cumsum([0] + [len(v) for v in geom.vertices])
    faces = np.concatenate([f + o for f, o in zip(geom.faces, offsets)]).astype(np.int32)
    scene = EmbreeScene(robust=True)
    TriangleMesh(scene, np.concatenate(geom.vertices).astype(np.float32), faces)
    surface_of_face = np.repeat(np.arange(len(geom.faces)), [len(f) for f in geom.faces])
    return scene, np.append(surface_of_face, -1)


def _reference_hits(objects, background, intr):
    """(surface, depth, unit normals facing the camera, barycentric distance to the hit
    triangle's nearest edge; inf for a miss) of every pixel, from one scene."""
    scene, surface_of_face = _one_scene(objects, background)
    origins, directions = raycast._pixel_rays(intr)
    res = scene.run(origins, directions, output=1)
    hit = res["primID"] >= 0
    n = res["Ng"]
    norm2 = np.einsum("ij,ij->i", n, n)
    k = np.where(norm2 > 0, 1.0 / np.sqrt(np.maximum(norm2, 1e-30)), 0.0).astype(np.float32)
    k[np.einsum("ij,ij->i", n, directions) > 0] *= -1.0
    depth = np.where(hit, res["tfar"], np.float32(0.0))
    u, v = res["u"], res["v"]
    edge_distance = np.where(hit, np.minimum(np.minimum(u, v), 1.0 - u - v), np.inf)
    return surface_of_face[res["primID"]], depth, n * k[:, None], edge_distance


def _split_scene_cases(mug):
    cam, objects, background = _table_scene(mug, room=False)
    _, _, room = _table_scene(mug, room=True)
    cases = [(objects, background), (objects, room), (objects, []), ([], background)]
    mug_objects = [_obj(mug, _rot(25, -40, 10), (0.03, -0.02, 0.62), 0.22, inst=4, cls=6)]
    cases.append((mug_objects, [BackgroundSurface(_plane(1.1, normal_tilt_deg=-30.0), GREY)]))
    # the camera inside a closed box (a room): none of its faces may be left out
    box = trimesh.creation.box([3.0, 3.0, 3.0])
    cases.append((mug_objects, [BackgroundSurface(box, GREY)]))
    # objects at the image border, behind the camera and across its plane (sphere footprints)
    edge = [_obj(mug, t=(0.45, 0.05, 0.7), s=0.3, inst=1), _obj(mug, t=(0.0, 0.0, -0.5), inst=2),
            _obj(mug, t=(-0.1, 0.0, 0.06), s=0.3, inst=3)]  # fmt: skip
    cases.append((edge, background))
    for eye in [(0.6, 0.3, 0.4), (-0.2, 1.2, 0.3)]:  # other views of the table
        view = Camera.look_at(np.array(eye), np.array([0.0, 0.0, 0.0]), INTR)
        to_cam, R_wc = view.world_to_camera, view.world_to_cam[:3, :3]
        moved = [dataclasses.replace(o, rotation=R_wc @ cam.world_to_cam[:3, :3].T @ o.rotation,
                                     translation=to_cam(cam.camera_to_world(o.translation)))
                 for o in objects]  # fmt: skip
        surfaces = [BackgroundSurface(trimesh.Trimesh(to_cam(cam.camera_to_world(b.mesh.vertices)),
                                                      b.mesh.faces, process=False), b.appearance)
                    for b in background]  # fmt: skip
        cases.append((moved, surfaces))
    return cases


def test_split_scenes_give_the_one_scene_primary_hits(mug):
    footprint_fraction, hidden_faces = [], 0
    for objects, background in _split_scene_cases(mug):
        surface, depth, normals, edge_distance = _reference_hits(objects, background, INTR)
        geom = raycast._assemble(objects, background)
        scenes = raycast._build_scenes(geom, shadows=False)
        spheres = raycast._bounding_spheres(geom)
        footprint = raycast._object_footprint(geom, spheres, INTR)
        hits = raycast._primary_hits(scenes, INTR, footprint)
        # embree builds may differ in the last float bits (different BVHs), which can send a
        # ray that grazes a triangle edge to its neighbour: exact ids away from edges, a few
        # changes at edges, and the floats to tolerances far below any real error (1e-5 on
        # unit normals; 1e-6 relative on depth, a micrometre at 1 m)
        interior = edge_distance > 1e-4
        np.testing.assert_array_equal(hits.surface[interior], surface[interior])
        same = hits.surface == surface
        assert (~same).sum() <= max(3, 1e-3 * len(same)), f"{(~same).sum()} pixels changed surface"
        np.testing.assert_allclose(hits.depth[same], depth[same], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(hits.normals[same], normals[same], rtol=0, atol=1e-5)
        assert np.all(footprint[(surface >= 0) & (surface < len(objects))])
        footprint_fraction.append(footprint.mean())
        hidden_faces += sum(raycast._hidden_back_faces(v, f).sum()
                            for v, f in zip(geom.vertices[len(objects):], geom.faces[len(objects):]))  # fmt: skip
    assert min(f for f in footprint_fraction if f > 0) < 0.5  # object rays are culled
    assert hidden_faces > 0  # and background faces left out


def test_split_scenes_give_the_one_scene_shadows(mug):
    for objects, background in _split_scene_cases(mug)[:4]:
        scene, _ = _one_scene(objects, background)
        geom = raycast._assemble(objects, background)
        scenes = raycast._build_scenes(geom, shadows=True)
        spheres = raycast._bounding_spheres(geom)
        hits = raycast._primary_hits(scenes, INTR, np.ones(INTR.width * INTR.height, bool))
        origins = hits.points + np.float32(inputs.SHADOW_OFFSET) * hits.normals
        for light in ([0.3, -1.0, -0.4], [-0.7, -0.2, 0.5], [0.1, 0.9, -0.2]):
            l32 = (np.asarray(light) / np.linalg.norm(light)).astype(np.float32)
            ndl = hits.normals @ l32
            expected = ndl.copy()
            lit = np.flatnonzero(ndl > 0)
            blocked = scene.run(origins[lit], l32[None], query="OCCLUDED") != -1
            expected[lit[blocked]] = 0.0
            occluders = shadows._occluders(geom, spheres)
            shadows._shadow(ndl, l32, origins, scenes, occluders)
            # one BVH against several: a shadow ray grazing an edge may decide differently
            differ = ndl != expected
            assert differ.sum() <= max(3, 1e-3 * len(ndl)), f"{differ.sum()} shadow pixels differ"
            assert np.all((ndl[differ] == 0) | (expected[differ] == 0))  # only lit vs shadowed


def test_back_faces_are_left_out_only_of_closed_convex_surfaces():
    box = trimesh.creation.box([0.4, 0.3, 0.2])
    box.apply_translation([0.5, 0.4, 1.0])  # the camera sees its -x, -y and -z sides
    hidden = raycast._hidden_back_faces(box.vertices, box.faces)
    assert hidden.sum() == 6 and np.all(box.face_normals[hidden] @ [0.5, 0.4, 1.0] > 0)
    plane = _plane(1.0)  # open: both sides are visible
    assert not raycast._hidden_back_faces(plane.vertices, plane.faces).any()
    inside = trimesh.creation.box([3.0, 3.0, 3.0])  # the camera is inside
    assert not raycast._hidden_back_faces(inside.vertices, inside.faces).any()
    flipped = box.copy()
    flipped.invert()  # inward normals
    assert not raycast._hidden_back_faces(flipped.vertices, flipped.faces).any()
    mug = generate_object("mug", 3)  # closed, not convex
    lifted = mug.vertices + np.array([0.0, 0.0, 1.0])
    assert not raycast._hidden_back_faces(lifted, mug.faces).any()


def test_specular_highlight_brightens_the_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=4)
    lights = [(np.array([0.0, 0.0, -1.0]), 0.5)]
    matte = render_scene([_obj(sphere)], INTR, lighting=Lighting(0.1, lights, shadows=False))
    shiny_app = Appearance(color=(0.5, 0.5, 0.5), specular=1.0, shininess=20.0)
    shiny = render_scene(
        [_obj(sphere, app=shiny_app)], INTR, lighting=Lighting(0.1, lights, shadows=False)
    )
    assert shiny.color.max() >= matte.color.max() + 80
    rim = (matte.mask == 1) & (matte.color[..., 0] < 40)  # normals far from the half vector
    assert rim.sum() > 20
    assert np.abs(shiny.color[rim].astype(int) - matte.color[rim]).max() <= 3


# ------------------------------------------------------------------------------ textures
def test_stripes_are_attached_to_the_object_not_the_camera():
    # colours whose 8-bit values are integers, so the expected pixels are exact
    app = Appearance(color=(0.2, 0.4, 0.8), texture="stripes", texture_color=(1.0, 0.6, 0.2),
                     texture_scale=3.0, texture_axis=1)  # fmt: skip
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    camera_frame_disagreement = []
    for R, t in [(np.eye(3), (0.0, 0.0, 0.8)), (_rot(40, 20, -70), (0.08, -0.05, 0.9))]:
        obj = _obj(mesh, R, t, s=0.35, app=app)
        buf = render_scene([obj], INTR, lighting=AMBIENT_ONLY)
        sel = buf.mask == 1
        canon = (buf.hit_points[sel].astype(np.float64) - obj.translation) @ R / obj.scale
        phase = 2 * 3.0 * canon[:, 1]
        clear = np.abs(phase - np.round(phase)) > 1e-3  # away from band boundaries
        band = np.floor(phase).astype(int) & 1
        expected = np.where(band[:, None] == 1, [255, 153, 51], [51, 102, 204])
        assert clear.sum() > 1000 and 0.2 < band.mean() < 0.8
        np.testing.assert_array_equal(buf.color[sel][clear], expected[clear])
        cam_phase = 2 * 3.0 * buf.hit_points[sel][:, 1] / obj.scale
        cam_band = np.floor(cam_phase).astype(int) & 1
        camera_frame_disagreement.append(np.mean(cam_band != band))
    # the rotated pose breaks any agreement with a camera-frame pattern
    assert camera_frame_disagreement[1] > 0.25


def test_background_texture_uses_camera_frame_coordinates():
    app = Appearance(color=(0.0, 0.0, 0.0), texture="checker", texture_color=(1.0, 1.0, 1.0),
                     texture_scale=5.0)  # fmt: skip
    # z = 1.03 keeps the plane off a cell boundary along z (2 * 5 * 1.03 = 10.3)
    buf = render_scene([], INTR, [BackgroundSurface(_plane(1.03), app)], AMBIENT_ONLY)
    cells = np.floor(2 * 5.0 * buf.hit_points.astype(np.float64)).astype(int).sum(-1) & 1
    phase = 2 * 5.0 * buf.hit_points[..., :2].astype(np.float64)
    clear = np.all(np.abs(phase - np.round(phase)) > 1e-3, axis=-1)
    np.testing.assert_array_equal(buf.color[..., 0][clear], 255 * cells[clear])
    assert 0.3 < cells.mean() < 0.7


def test_background_texture_frame_pins_the_pattern_to_the_world():
    app = Appearance(color=(0.0, 0.0, 0.0), texture="stripes", texture_color=(1.0, 1.0, 1.0),
                     texture_scale=4.0, texture_axis=0)  # fmt: skip
    floor = trimesh.creation.box([4.0, 0.02, 4.0])  # world y up, top face at y = 0.01
    for eye in ([0.0, 1.0, 1.0], [0.7, 0.8, -0.4]):
        cam = Camera.look_at(np.array(eye), np.array([0.1, 0.0, 0.0]), INTR)
        moved = trimesh.Trimesh(cam.world_to_camera(floor.vertices), floor.faces, process=False)
        surf = BackgroundSurface(moved, app, texture_frame=cam.cam_to_world)
        buf = render_scene([], INTR, [surf], AMBIENT_ONLY)
        world_x = cam.camera_to_world(buf.hit_points.astype(np.float64))[..., 0]
        phase = 2 * 4.0 * world_x
        clear = np.abs(phase - np.round(phase)) > 1e-3
        expected = 255 * (np.floor(phase).astype(int) & 1)
        assert clear.sum() > 5000
        np.testing.assert_array_equal(buf.color[..., 0][clear], expected[clear])
    with pytest.raises(ValueError, match="texture_frame"):
        BackgroundSurface(floor, app, texture_frame=np.eye(3))


def test_noise_texture_is_smooth_seeded_and_in_range():
    q = np.random.default_rng(0).uniform(-3, 3, size=(5000, 3))
    app = Appearance(color=(0.0, 0.0, 0.0), texture="noise", texture_scale=2.0, seed=5)
    w = texture_weight(app, q)
    assert w.min() >= 0.0 and w.max() <= 1.0 and w.std() > 0.1
    np.testing.assert_array_equal(w, texture_weight(app, q))
    other = texture_weight(
        Appearance(color=(0.0, 0.0, 0.0), texture="noise", texture_scale=2.0, seed=6), q
    )
    assert np.mean(np.abs(other - w)) > 0.05
    near = texture_weight(app, q + 1e-3)
    assert np.abs(near - w).max() < 0.02  # continuous


# ------------------------------------------------------------------------------ errors
def test_invalid_objects_are_rejected():
    mesh = trimesh.creation.box()
    with pytest.raises(ValueError, match="orthonormal"):
        _obj(mesh, R=2 * np.eye(3))
    with pytest.raises(ValueError, match="orthonormal"):
        _obj(mesh, R=np.diag([1.0, 1.0, -1.0]))  # a reflection
    with pytest.raises(ValueError, match="3x3"):
        _obj(mesh, R=np.eye(4))
    with pytest.raises(ValueError, match="rotation"):
        _obj(mesh, R=np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="translation"):
        _obj(mesh, t=(0.0, np.nan, 1.0))
    for bad in (0.0, -0.1, np.nan):
        with pytest.raises(ValueError, match="scale"):
            _obj(mesh, s=bad)
    for bad in (255, -1, 300):
        with pytest.raises(ValueError, match="inst_id"):
            _obj(mesh, inst=bad)
    with pytest.raises(ValueError, match="class_id"):
        _obj(mesh, cls=7)
    with pytest.raises(ValueError, match="empty"):
        _obj(trimesh.Trimesh())
    with pytest.raises(ValueError, match="empty"):
        BackgroundSurface(trimesh.Trimesh(), GREY)


def test_render_scene_rechecks_objects_and_ids():
    mesh = trimesh.creation.box()
    with pytest.raises(ValueError, match="duplicate inst_id 3"):
        render_scene([_obj(mesh, inst=3), _obj(mesh, inst=3)], INTR)
    obj = _obj(mesh)
    obj.scale = -1.0  # mutated after construction
    with pytest.raises(ValueError, match="scale"):
        render_scene([obj], INTR)
    with pytest.raises(ValueError, match="intrinsics"):
        render_scene([], INTR.K)  # type: ignore[arg-type]


def test_invalid_appearance_and_lighting_are_rejected():
    with pytest.raises(ValueError, match="texture must be one of"):
        Appearance((0.5, 0.5, 0.5), texture="wood")
    with pytest.raises(ValueError, match="color"):
        Appearance((0.5, 1.5, 0.5))
    with pytest.raises(ValueError, match="texture_scale"):
        Appearance((0.5, 0.5, 0.5), texture_scale=0.0)
    with pytest.raises(ValueError, match="texture_axis"):
        Appearance((0.5, 0.5, 0.5), texture_axis=3)
    with pytest.raises(ValueError, match="specular"):
        Appearance((0.5, 0.5, 0.5), specular=-1.0)
    with pytest.raises(ValueError, match="ambient"):
        Lighting(ambient=-0.1)
    with pytest.raises(ValueError, match="direction"):
        Lighting(lights=[(np.zeros(3), 1.0)])
    with pytest.raises(ValueError, match="intensity"):
        Lighting(lights=[(np.ones(3), -1.0)])
    with pytest.raises(ValueError, match="pair"):
        Lighting(lights=[np.ones(3)])  # type: ignore[list-item]


def test_missing_embree_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(trimesh.ray, "has_embree", False)
    with pytest.raises(RuntimeError, match="embree"):
        render_scene([], INTR)
