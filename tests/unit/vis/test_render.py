"""Checks of the camera model, the ray-cast renderer and the object-grid writer.

The renderer is checked against closed-form geometry of a sphere (projected disc area, depth,
Lambert shading), not against itself.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from scenegrasp.geometry.camera import Camera, Intrinsics, look_at_pose, orbit_camera
from scenegrasp.gripper import grasp_pose
from scenegrasp.objects.canonical import canonicalize
from scenegrasp.objects.grasp_labels import GraspLabels
from scenegrasp.vis.object_grid import (
    GridItem,
    grid_image_size,
    load_grid_items,
    write_object_grid,
    write_object_grid_from_root,
)
from scenegrasp.vis.render import (
    DEFAULT_LIGHT_DIR,
    auto_camera,
    draw_grippers,
    render_mesh,
    render_mesh_buffers,
)

RADIUS = 0.3
EYE = np.array([1.2, 0.9, 1.6])  # a generic, off-axis eye looking at the origin
DIST = float(np.linalg.norm(EYE))
SIZE = 201  # odd: the centre pixel lies exactly on the optical axis


@pytest.fixture(scope="module")
def sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=5, radius=RADIUS)


@pytest.fixture(scope="module")
def cam() -> Camera:
    return Camera.look_at(EYE, np.zeros(3), Intrinsics.from_fov(SIZE, 30.0))


@pytest.fixture(scope="module")
def sphere_render(sphere, cam):
    return render_mesh_buffers(sphere, cam, color=(0.8, 0.8, 0.8), background=(0, 0, 0))


def _analytic_sphere(cam: Camera):
    """Per-pixel analytic ray/sphere hit, computed from K and R directly: (hit mask, z-depth, normals)."""
    k = cam.intrinsics
    v, u = np.mgrid[0 : k.height, 0 : k.width].astype(float)
    d_cam = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], -1)
    d = d_cam @ cam.cam_to_world[:3, :3].T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = cam.cam_to_world[:3, 3]
    b = d @ o  # |o + t d|^2 = r^2 -> t^2 + 2 b t + |o|^2 - r^2 = 0
    disc = b**2 - (o @ o - RADIUS**2)
    hit = disc > 0
    t = -b - np.sqrt(np.where(hit, disc, 0.0))
    p = o + t[..., None] * d
    zdepth = (p - o) @ cam.cam_to_world[:3, 2]
    return hit, zdepth, p / RADIUS


# --------------------------------------------------------------------------------- camera
def test_look_at_pose_is_opencv_and_right_handed():
    pose = look_at_pose([0, 0, 2.0], [0, 0, 0])
    R = pose[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, 2], [0, 0, -1])  # z forward, towards the target
    assert np.allclose(R[:, 0], [1, 0, 0])  # x right: looking down -z with y up, +x is right
    assert np.allclose(R[:, 1], [0, -1, 0])  # y down
    # Looking straight down the up axis still gives a valid frame.
    R2 = look_at_pose([0, 3.0, 0], [0, 0, 0])[:3, :3]
    assert np.allclose(R2.T @ R2, np.eye(3)) and np.allclose(R2[:, 2], [0, -1, 0])


def test_principal_point_maps_to_optical_axis(cam):
    k = cam.intrinsics
    assert (k.cx, k.cy) == ((SIZE - 1) / 2, (SIZE - 1) / 2)
    p = cam.backproject(np.array([k.cx, k.cy]), 2.5)
    ray = (p - cam.position) / np.linalg.norm(p - cam.position)
    assert np.allclose(ray, cam.forward, atol=1e-12)
    assert np.allclose(cam.forward, -EYE / DIST)
    uv, z = cam.project(np.zeros(3))  # the look-at target
    assert np.allclose(uv, [k.cx, k.cy]) and np.isclose(z, DIST)


def test_image_axes_and_fov():
    intr = Intrinsics.from_fov((64, 48), 40.0)  # fov across the smaller side (height)
    cam = Camera.look_at([0, 0, 2.0], [0, 0, 0], intr)
    (u_r, v_r), _ = cam.project(np.array([0.1, 0.0, 0.0]))
    (u_u, v_u), _ = cam.project(np.array([0.0, 0.1, 0.0]))
    assert u_r > intr.cx and np.isclose(v_r, intr.cy)  # world +x is to the right
    assert v_u < intr.cy and np.isclose(u_u, intr.cx)  # world +y (up) is higher in the image
    # A point at half the fov above the axis lands on the top edge of the image (v = -0.5).
    top = np.array([0.0, 2.0 * np.tan(np.radians(20.0)), 0.0])
    assert np.isclose(cam.project(top)[0][1], -0.5)
    uv, z = cam.project(np.array([0.0, 0.0, 3.0]))  # behind the camera
    assert z < 0 and np.all(np.isnan(uv))


def test_project_backproject_round_trip():
    rng = np.random.default_rng(0)
    intr = Intrinsics(fx=510.0, fy=490.0, cx=311.5, cy=243.0, width=640, height=480)
    cam = orbit_camera(rng.normal(size=3), 1.7, 63.0, -21.0, intr)
    uv = rng.uniform([0, 0], [640, 480], size=(50, 2))
    depth = rng.uniform(0.2, 5.0, size=50)
    pts = cam.backproject(uv, depth)
    uv2, depth2 = cam.project(pts)
    assert np.allclose(uv2, uv, atol=1e-9) and np.allclose(depth2, depth, rtol=1e-12)
    assert np.allclose(Intrinsics.from_matrix(intr.K, 640, 480).K, intr.K)


def test_rays_pass_through_pixel_centres(cam):
    o, d = cam.rays()
    assert o.shape == d.shape == (SIZE * SIZE, 3)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    uv, _ = cam.project(o + 0.7 * d)
    assert np.allclose(uv, cam.pixel_grid().reshape(-1, 2), atol=1e-9)


def test_invalid_camera_inputs():
    with pytest.raises(ValueError, match="fov"):
        Intrinsics.from_fov(32, 180.0)
    with pytest.raises(ValueError, match="coincide"):
        look_at_pose([1, 1, 1], [1, 1, 1])
    with pytest.raises(ValueError, match="orthonormal"):
        Camera(Intrinsics.from_fov(8, 30), np.diag([2.0, 1, 1, 1]))


# ------------------------------------------------------------------------------- renderer
def test_sphere_silhouette_area_matches_projected_disc(sphere_render, cam):
    # The silhouette of a sphere centred on the optical axis is a disc of angular radius
    # asin(r / d); on the image plane its radius is f tan(asin(r / d)).
    f = cam.intrinsics.fx
    area = np.pi * (f * np.tan(np.arcsin(RADIUS / DIST))) ** 2
    assert area > 1000  # a meaningful number of pixels
    assert sphere_render.mask.sum() == pytest.approx(area, rel=0.02)
    hit, _, _ = _analytic_sphere(cam)
    assert np.mean(hit != sphere_render.mask) < 0.003  # same pixels, not only the same count


def test_sphere_depth(sphere_render, cam, sphere):
    c = SIZE // 2
    # Tessellation: the mesh lies inside the sphere by at most r (1 - cos(edge angle)).
    edge = np.max(sphere.edges_unique_length) / RADIUS
    tess = RADIUS * (1 - np.cos(edge))
    assert sphere_render.mask[c, c]
    assert sphere_render.depth[c, c] == pytest.approx(DIST - RADIUS, abs=tess + 1e-6)
    hit, zdepth, normals = _analytic_sphere(cam)
    # Along a ray meeting the surface at incidence angle i the gap grows to tess / cos(i).
    view = cam.position - normals * RADIUS
    cos_i = np.sum(normals * view, -1) / np.linalg.norm(view, axis=-1)
    use = hit & sphere_render.mask & (cos_i > 0.3)  # away from grazing rays
    err = np.abs(sphere_render.depth - zdepth)[use]
    assert use.sum() > 5000
    assert np.all(err <= 1.05 * tess / cos_i[use] + 1e-6)
    assert np.median(err) < tess
    assert np.all(sphere_render.depth[~sphere_render.mask] == 0)
    assert np.all(sphere_render.image[~sphere_render.mask] == 0)  # the background colour
    assert np.all(sphere_render.face_index[~sphere_render.mask] == -1)


def test_shading_follows_lambert(sphere_render, cam):
    hit, _, normals = _analytic_sphere(cam)
    use = hit & sphere_render.mask
    light = cam.rotation @ np.asarray(DEFAULT_LIGHT_DIR)
    light /= np.linalg.norm(light)
    ndotl = np.clip(normals @ light, 0, None)[use]
    grey = sphere_render.image[..., 0].astype(float)[use]
    assert np.corrcoef(ndotl, grey)[0, 1] > 0.98
    # The brightest pixels are those whose normal faces the light.
    bright = grey >= np.percentile(grey, 99.5)
    assert np.min(ndotl[bright]) > np.cos(np.radians(8))
    # Facing the light is much brighter than grazing it.
    assert grey[ndotl > 0.95].mean() > grey[ndotl < 0.1].mean() + 100
    # Expected value: 255 * albedo * (ambient + diffuse * n.l) with the default weights.
    assert np.median(np.abs(grey - 255 * 0.8 * (0.35 + 0.65 * ndotl))) < 3.0


@pytest.mark.parametrize(("eye_z", "red_side"), [(2.0, "left"), (-2.0, "right")])
def test_point_colors_nearest_point(sphere, eye_z, red_side):
    pts = sphere.vertices
    colors = np.where(pts[:, :1] < 0, [[1.0, 0, 0]], [[0, 1.0, 0]])  # world -x red, +x green
    cam = Camera.look_at([0, 0, eye_z], [0, 0, 0], Intrinsics.from_fov(65, 35.0))
    res = render_mesh_buffers(sphere, cam, point_colors=(pts, colors))
    img = res.image.astype(int)
    cols = np.arange(65)[None, :].repeat(65, 0)
    left = res.mask & (cols < 30)
    right = res.mask & (cols > 34)
    red_px, green_px = (left, right) if red_side == "left" else (right, left)
    assert red_px.sum() > 200 and green_px.sum() > 200
    assert np.all(img[red_px, 0] > img[red_px, 1]) and np.all(img[red_px, 2] == 0)
    assert np.all(img[green_px, 1] > img[green_px, 0])
    # Far from every coloured point the base colour stays.
    res2 = render_mesh_buffers(
        sphere, cam, point_colors=(pts[:1] * 10, colors[:1]), max_point_distance=0.01,
        color=(0.5, 0.5, 0.5),
    )  # fmt: skip
    px = res2.image[res2.mask].astype(int)
    assert np.all(px[:, 0] == px[:, 1])


def test_vertex_colors_and_errors(sphere, cam):
    vc = np.where(sphere.vertices[:, 1:2] > 0, [[0, 0, 255]], [[255, 255, 0]]).astype(np.uint8)
    img = render_mesh(sphere, cam, vertex_colors=vc)
    c = SIZE // 2
    assert img[c - 25, c, 2] > img[c - 25, c, 0]  # upper half blue
    assert img[c + 25, c, 0] > img[c + 25, c, 2]  # lower half yellow
    with pytest.raises(ValueError, match="vertex_colors"):
        render_mesh(sphere, cam, vertex_colors=vc[:10])
    with pytest.raises(ValueError, match="point_colors"):
        render_mesh(sphere, cam, point_colors=(sphere.vertices, np.zeros((3, 3))))
    with pytest.raises(TypeError):
        render_mesh(trimesh.PointCloud(sphere.vertices), cam)


def test_auto_camera_frames_the_mesh():
    box = trimesh.creation.box([2.0, 0.5, 0.3])
    box.apply_translation([5.0, -1.0, 2.0])
    for az, el in ((0, 0), (35, 25), (200, -60), (10, 90)):
        res = render_mesh_buffers(box, auto_camera(box, az, el, 48))
        rows, cols = np.nonzero(res.mask)
        assert res.mask.sum() > 50
        assert rows.min() > 0 and cols.min() > 0 and rows.max() < 47 and cols.max() < 47
    img = render_mesh(box, view_dir=[0, 0, -1], image_size=(40, 30))
    assert img.shape == (30, 40, 3)


def test_draw_grippers(cam):
    img = np.full((SIZE, SIZE, 3), 255, np.uint8)
    pose = grasp_pose(np.zeros(3), -cam.rotation[:, 1], cam.rotation[:, 0], 0.08)
    out = draw_grippers(img, cam, pose[None], [0.08], color=(0, 0, 255), thickness=2)
    assert np.all(img == 255)  # the input is not modified
    changed = np.any(out != 255, axis=-1)
    assert changed.sum() > 50
    # Approach along the image's up direction: the skeleton spans rows above the contact row.
    (_u0, v0), _ = cam.project(np.zeros(3))
    palm = pose[:3, 3] + pose[:3, 2] * 0.0584
    (up, vp), _ = cam.project(palm)
    assert changed[round(vp), round(up)] and vp > v0  # palm below the contact (fingers point up)
    behind = pose.copy()
    behind[:3, 3] = cam.position - 5 * cam.forward
    out2 = draw_grippers(img, cam, behind[None], [0.08])
    assert np.all(out2 == 255)


# ----------------------------------------------------------------------------- object grid
def _labelled_item(category: str, mesh: trimesh.Trimesh, iid: str, seed: int) -> GridItem:
    mesh = canonicalize(mesh)
    pts, fid = trimesh.sample.sample_surface(mesh, 800, seed=seed)
    n = len(pts)
    nrm = mesh.face_normals[fid]
    success = pts[:, 0] > 0  # half graspable
    labels = GraspLabels(
        points=pts, normals=nrm, success=success, approach=np.zeros((n, 3)),
        baseline=-nrm, width=np.zeros(n), width_bin=np.full(n, -1),
        free_angles=np.zeros(n, int), scale=0.2,
    )  # fmt: skip
    return GridItem(category, iid, mesh, labels, caption="test")


def _read_png(path) -> np.ndarray:
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    return (img[..., :3] * 255).round().astype(np.uint8)


def test_write_object_grid(tmp_path):
    items = [
        _labelled_item("can", trimesh.creation.cylinder(0.3, 1.0), "can_0000", 0),
        _labelled_item("mug", trimesh.creation.box([1, 1.2, 0.8]), "mug_0000", 1),
        GridItem("mug", "mug_0001", canonicalize(trimesh.creation.icosphere(2))),
        {"category": "02946921", "instance_id": "can_0001",
         "mesh": canonicalize(trimesh.creation.capsule(1.0, 0.3))},
    ]  # fmt: skip
    out = write_object_grid(items, tmp_path / "sub" / "grid.png", 3, 48, title="Test grid")
    assert out.is_file() and not list(out.parent.glob(".*"))  # no temp file left behind
    img = _read_png(out)
    w, h = grid_image_size(2, 2, 48, True)
    assert img.shape == (h, w, 3)
    non_white = np.any(img < 240, axis=-1).mean()
    assert non_white > 0.1
    r, g, b = (img[..., i].astype(int) for i in range(3))
    assert np.sum((g > r + 60) & (g > b + 60)) > 50  # graspable green present
    assert np.sum((r > g + 80) & (r > b + 80)) > 50  # non-graspable red present


def test_write_object_grid_errors(tmp_path):
    with pytest.raises(ValueError, match="empty"):
        write_object_grid([], tmp_path / "g.png")
    bad = trimesh.creation.box([1, 1, 1])
    with pytest.raises(ValueError, match="unknown category"):
        write_object_grid([GridItem("teapot", "t0", bad)], tmp_path / "g.png")
    item = _labelled_item("can", trimesh.creation.cylinder(0.3, 1.0), "can_0000", 0)
    item.mesh = item.mesh.copy().apply_scale(0.2)  # metric mesh, canonical labels
    with pytest.raises(ValueError, match="canonical frame"):
        write_object_grid([item], tmp_path / "g.png")
    assert not (tmp_path / "g.png").exists()


def _make_root(root, n_per_cat: int = 2):
    for synset, mesh in (
        ("02946921", trimesh.creation.cylinder(0.3, 1.0)),
        ("distractor", trimesh.creation.box([1, 0.4, 0.7])),
    ):
        for i in range(n_per_cat):
            iid = f"{synset}_{i:04d}"
            d = root / "obj_models" / "train" / synset / iid
            d.mkdir(parents=True)
            canonicalize(mesh).export(d / "model.obj")
            if synset != "distractor":
                for k, s in enumerate((0.15, 0.2, 0.3)):
                    lab = _labelled_item("can", mesh, iid, i).labels
                    lab.scale = s
                    lab.save(root / "grasp_labels" / "train" / synset / iid / f"scale_{k}.npz")


def test_write_object_grid_from_root(tmp_path):
    root = tmp_path / "objects"
    _make_root(root)
    items = load_grid_items(root, per_category=1)
    assert [(it.category, it.labels is not None) for it in items] == [
        ("can", True), ("distractor", False),
    ]  # fmt: skip
    assert items[0].labels.scale == pytest.approx(0.2)  # the middle of three scales
    out = write_object_grid_from_root(root, tmp_path / "grid.png", per_category=2, image_size=40)
    assert _read_png(out).shape[:2] == grid_image_size(2, 2, 40, True)[::-1]


def test_write_object_grid_from_root_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        write_object_grid_from_root(tmp_path / "missing", tmp_path / "g.png")
    (tmp_path / "empty" / "obj_models" / "train").mkdir(parents=True)
    with pytest.raises(ValueError, match="no objects"):
        write_object_grid_from_root(tmp_path / "empty", tmp_path / "g.png")
    with pytest.raises(ValueError, match="no objects"):
        load_grid_items(tmp_path / "empty", split="val")


def test_grasp_score_colors_run_from_fail_to_success_colour():
    from scenegrasp.vis.render import GRASP_FAIL_COLOR, GRASP_SUCCESS_COLOR, grasp_score_colors

    c = grasp_score_colors(np.array([0.0, 0.5, 1.0, -3.0, 7.0, np.nan]))
    np.testing.assert_allclose(c[0], GRASP_FAIL_COLOR)
    np.testing.assert_allclose(c[2], GRASP_SUCCESS_COLOR)
    np.testing.assert_allclose(c[1], 0.5 * (np.array(GRASP_FAIL_COLOR) + GRASP_SUCCESS_COLOR))
    np.testing.assert_allclose(c[3], GRASP_FAIL_COLOR)  # clipped
    np.testing.assert_allclose(c[4], GRASP_SUCCESS_COLOR)
    np.testing.assert_allclose(c[5], GRASP_FAIL_COLOR)  # NaN reads as no confidence
