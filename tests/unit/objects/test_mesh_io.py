"""Tests for scenegrasp.objects.mesh_io: file loading, import into the canonical frame, and the
NOCS obj_models reader/writer, on tiny fake files built from trimesh primitives."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from scenegrasp.objects.canonical import MeshError, check_canonical
from scenegrasp.objects.mesh_io import (
    SUPPORTED_SUFFIXES,
    CanonicalMesh,
    ModelRecord,
    NocsObjModels,
    axis_rotation,
    import_mesh,
    load_mesh,
    read_bbox_dims,
    write_obj_models_model,
)

# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def make_box(extents, centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    return trimesh.creation.box(
        extents=extents, transform=trimesh.transformations.translation_matrix(centre)
    )


def make_cylinder(radius, height, centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """Cylinder along z, translated to ``centre``."""
    return trimesh.creation.cylinder(
        radius=radius,
        height=height,
        sections=24,
        transform=trimesh.transformations.translation_matrix(centre),
    )


def open_cylinder() -> trimesh.Trimesh:
    """A cylinder without its caps: open, and too large holes for repair_mesh to close."""
    c = make_cylinder(1.0, 2.0)
    keep = np.abs(c.face_normals[:, 2]) < 0.5
    return trimesh.Trimesh(c.vertices, c.faces[keep], process=False)


def export(mesh: trimesh.Trimesh, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(path)
    return path


def assert_same_points(a: np.ndarray, b: np.ndarray, tol: float = 1e-6) -> None:
    """Two vertex sets are equal up to order (each point has a partner within tol)."""
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    assert da.max() < tol and db.max() < tol, (da.max(), db.max())


def assert_canonical(mesh: trimesh.Trimesh) -> None:
    lo, hi = mesh.bounds
    assert abs(np.linalg.norm(hi - lo) - 1.0) < 1e-6
    np.testing.assert_allclose((lo + hi) / 2.0, 0.0, atol=1e-6)
    check_canonical(mesh)


# --------------------------------------------------------------------------------------------
# load_mesh
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".off", ".glb"])
def test_load_mesh_formats(tmp_path: Path, suffix: str) -> None:
    box = make_box((0.1, 0.2, 0.3), centre=(1.0, 2.0, 3.0))
    mesh = load_mesh(export(box, tmp_path / f"box{suffix}"))
    assert isinstance(mesh, trimesh.Trimesh)
    assert len(mesh.faces) == 12
    assert len(mesh.vertices) == 8  # stl/off/glb store split vertices: they must be merged
    np.testing.assert_allclose(mesh.bounds, box.bounds, atol=1e-6)
    assert mesh.is_watertight


def test_load_mesh_accepts_upper_case_suffix(tmp_path: Path) -> None:
    path = export(make_box((1, 1, 1)), tmp_path / "box.obj").rename(tmp_path / "BOX.OBJ")
    assert len(load_mesh(path).faces) == 12


def test_load_mesh_glb_scene_with_two_parts_is_one_mesh(tmp_path: Path) -> None:
    scene = trimesh.Scene()
    scene.add_geometry(
        make_box((1.0, 1.0, 1.0)),
        geom_name="a",
        transform=trimesh.transformations.translation_matrix([3.0, 0.0, 0.0]),
    )
    scene.add_geometry(make_cylinder(0.5, 2.0), geom_name="b")
    path = tmp_path / "two_parts.glb"
    scene.export(path)
    mesh = load_mesh(path)
    assert isinstance(mesh, trimesh.Trimesh)
    assert len(mesh.faces) == 12 + len(make_cylinder(0.5, 2.0).faces)
    assert mesh.body_count == 2
    # the box's node transform (x + 3) must have been applied
    np.testing.assert_allclose(mesh.bounds, [[-0.5, -0.5, -1.0], [3.5, 0.5, 1.0]], atol=1e-6)


def test_load_mesh_ignores_texture_seams(tmp_path: Path) -> None:
    """An OBJ whose faces use distinct UVs per corner must still load as a closed mesh."""
    box = make_box((1, 1, 1))
    lines = [f"v {x} {y} {z}" for x, y, z in box.vertices]
    for i, face in enumerate(box.faces):
        lines += [f"vt {0.1 * i} 0", f"vt {0.1 * i} 0.5", f"vt {0.1 * i} 1"]
        a, b, c = face + 1
        t = 3 * i + 1
        lines.append(f"f {a}/{t} {b}/{t + 1} {c}/{t + 2}")
    path = tmp_path / "textured.obj"
    path.write_text("\n".join(lines) + "\n")
    mesh = load_mesh(path)
    assert len(mesh.vertices) == 8
    assert mesh.is_watertight


def test_load_mesh_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"mesh file not found: .*nope\.obj"):
        load_mesh(tmp_path / "nope.obj")


def test_load_mesh_unsupported_suffix_lists_supported(tmp_path: Path) -> None:
    path = tmp_path / "model.fbx"
    path.write_text("whatever")
    with pytest.raises(ValueError, match=r"model\.fbx.*unsupported.*'\.fbx'") as info:
        load_mesh(path)
    for suffix in SUPPORTED_SUFFIXES:
        assert suffix in str(info.value)


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("empty.obj", b"", r"empty\.obj: file is empty"),
        ("words.obj", b"hello world\n", r"words\.obj: file holds no triangle faces"),
        ("corrupt.ply", b"garbage\x00\x01\x02", r"corrupt\.ply: could not read mesh"),
        ("corrupt.glb", b"glTF1234notreally", r"corrupt\.glb: could not read mesh"),
        ("truncated.off", b"OFF\n3 1\n", r"truncated\.off: could not read mesh"),
    ],
)
def test_load_mesh_bad_files_raise_mesh_error(
    tmp_path: Path, name: str, content: bytes, match: str
) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(MeshError, match=match):
        load_mesh(path)


def test_load_mesh_point_cloud_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "cloud.ply"
    trimesh.PointCloud(np.random.default_rng(0).normal(size=(20, 3))).export(path)
    with pytest.raises(MeshError, match=r"cloud\.ply: file holds no triangle faces"):
        load_mesh(path)


# --------------------------------------------------------------------------------------------
# axis_rotation
# --------------------------------------------------------------------------------------------


AXES = ["x", "y", "z", "-x", "-y", "-z"]
UNIT = {
    "x": [1, 0, 0],
    "y": [0, 1, 0],
    "z": [0, 0, 1],
    "-x": [-1, 0, 0],
    "-y": [0, -1, 0],
    "-z": [0, 0, -1],
}


@pytest.mark.parametrize("up", AXES)
def test_axis_rotation_maps_up_to_y(up: str) -> None:
    r = axis_rotation(up)
    assert abs(np.linalg.det(r) - 1.0) < 1e-12
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(r @ UNIT[up], [0, 1, 0], atol=1e-12)


@pytest.mark.parametrize("up", AXES)
@pytest.mark.parametrize("front", AXES)
def test_axis_rotation_maps_front_to_z(up: str, front: str) -> None:
    if up.lstrip("-") == front.lstrip("-"):
        with pytest.raises(ValueError, match="parallel"):
            axis_rotation(up, front)
        return
    r = axis_rotation(up, front)
    assert abs(np.linalg.det(r) - 1.0) < 1e-12
    np.testing.assert_allclose(r @ UNIT[up], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(r @ UNIT[front], [0, 0, 1], atol=1e-12)


def test_axis_rotation_accepts_plus_sign_and_case() -> None:
    np.testing.assert_array_equal(axis_rotation("+Z"), axis_rotation("z"))


@pytest.mark.parametrize("bad", ["w", "xy", "", "--x"])
def test_axis_rotation_rejects_bad_axis(bad: str) -> None:
    with pytest.raises(ValueError, match="invalid up_axis"):
        axis_rotation(bad)


# --------------------------------------------------------------------------------------------
# import_mesh
# --------------------------------------------------------------------------------------------


def test_import_mesh_canonicalises_and_records_scale(tmp_path: Path) -> None:
    extents = np.array([0.1, 0.6, 0.2])
    path = export(make_box(extents, centre=(5.0, -3.0, 2.0)), tmp_path / "my_bottle.ply")
    cm = import_mesh(path, "bottle")
    assert isinstance(cm, CanonicalMesh)
    assert_canonical(cm.mesh)
    assert cm.mesh.is_watertight
    assert cm.category == "bottle"
    assert cm.instance_id == "my_bottle"
    assert cm.source == str(path)
    # ply stores float32, so the file's diagonal is exact to ~1e-7 only
    assert cm.original_scale == pytest.approx(np.linalg.norm(extents), rel=1e-6)
    assert cm.nocs_bbox is None and cm.metric_scale is None
    np.testing.assert_allclose(cm.mesh.extents, extents / np.linalg.norm(extents), atol=1e-6)


def test_import_mesh_category_by_synset_and_instance_id(tmp_path: Path) -> None:
    path = export(make_box((1, 1, 1)), tmp_path / "x.obj")
    cm = import_mesh(path, "03797390", instance_id="cup-7")
    assert cm.category == "mug"
    assert cm.instance_id == "cup-7"


def test_import_mesh_unknown_category(tmp_path: Path) -> None:
    path = export(make_box((1, 1, 1)), tmp_path / "x.obj")
    with pytest.raises(ValueError, match="unknown category 'teapot'"):
        import_mesh(path, "teapot")


def test_import_mesh_up_axis_z_makes_long_z_box_long_in_y(tmp_path: Path) -> None:
    path = export(make_box((0.1, 0.2, 0.9), centre=(1.0, 1.0, 1.0)), tmp_path / "tall.obj")
    plain = import_mesh(path, "bottle")
    assert int(np.argmax(plain.mesh.extents)) == 2
    cm = import_mesh(path, "bottle", up_axis="z")
    ext = cm.mesh.extents * np.linalg.norm([0.1, 0.2, 0.9])
    # 90 degrees about -x: z -> y, y -> -z; x unchanged
    np.testing.assert_allclose(ext, [0.1, 0.9, 0.2], atol=1e-9)
    assert_canonical(cm.mesh)
    assert cm.mesh.volume > 0  # winding still outward after the rotation


def test_import_mesh_front_axis(tmp_path: Path) -> None:
    extents = np.array([1.0, 2.0, 3.0])
    path = export(make_box(extents), tmp_path / "b.obj")
    cm = import_mesh(path, "camera", up_axis="x", front_axis="y")
    # file x -> y, file y -> z, so file z -> x
    np.testing.assert_allclose(cm.mesh.extents, [3.0, 1.0, 2.0] / np.linalg.norm(extents))


def test_import_mesh_up_axis_rotates_geometry_not_just_bounds(tmp_path: Path) -> None:
    """A vertex marker at +z in the file must end up at +y after up_axis='z'."""
    cone = trimesh.creation.cone(radius=0.5, height=2.0, sections=16)  # apex at +z
    path = export(cone, tmp_path / "cone.obj")
    cm = import_mesh(path, "bottle", up_axis="z")
    apex = cm.mesh.vertices[np.argmax(cm.mesh.vertices[:, 1])]
    np.testing.assert_allclose(apex[[0, 2]], 0.0, atol=1e-9)
    assert apex[1] == pytest.approx(cm.mesh.bounds[1, 1])
    # and the base disc (file z = 0) is at the bottom, spanning x and z
    assert cm.mesh.vertices[:, 1].min() == pytest.approx(cm.mesh.bounds[0, 1])


def test_import_mesh_bad_axis_fails_before_loading(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="invalid front_axis 'q'"):
        import_mesh(tmp_path / "missing.obj", "bottle", front_axis="q")


def test_import_mesh_remeshes_an_open_mesh_keeping_its_shape(tmp_path: Path, caplog) -> None:
    """A tube open at both ends stays a tube (a wall behind the sheet), not a closed can."""
    path = export(open_cylinder(), tmp_path / "open_can.obj")
    with caplog.at_level(logging.INFO, logger="scenegrasp.objects.mesh_io"):
        cm = import_mesh(path, "can")
    assert cm.mesh.is_watertight and cm.mesh.volume > 0
    assert_canonical(cm.mesh)
    assert cm.repair is not None and cm.repair.method == "winding"
    assert cm.repair.surface_distance < 0.01  # of the diagonal
    solid = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=24)
    assert cm.repair.volume < 0.2 * solid.volume  # hollow: a wall, not a filled can
    assert cm.repair.concavity > 0.7
    assert "open_can.obj: repair winding: surface distance" in caplog.text


def test_import_mesh_reports_a_closed_mesh_as_cleaned_only(tmp_path: Path) -> None:
    cm = import_mesh(export(make_box((1, 2, 1)), tmp_path / "b.obj"), "can")
    assert cm.repair is not None and cm.repair.method == "clean"
    assert cm.repair.surface_distance < 1e-6 and cm.repair.faces_in == cm.repair.faces_out


def test_import_mesh_hull_fallback_only_when_asked(tmp_path: Path, caplog) -> None:
    path = export(open_cylinder(), tmp_path / "open_can.obj")
    with caplog.at_level(logging.WARNING, logger="scenegrasp.objects.mesh_io"):
        cm = import_mesh(path, "can", repair="hull")
    assert cm.mesh.is_watertight and cm.mesh.volume > 0
    assert_canonical(cm.mesh)
    assert "convex hull" in caplog.text and "open_can.obj" in caplog.text


def test_import_mesh_repair_false_keeps_open_mesh(tmp_path: Path) -> None:
    path = export(open_cylinder(), tmp_path / "open_can.obj")
    cm = import_mesh(path, "can", repair=False)
    assert not cm.mesh.is_watertight
    assert_canonical(cm.mesh)


def test_import_mesh_rejects_bad_repair_value(tmp_path: Path) -> None:
    path = export(make_box((1, 1, 1)), tmp_path / "b.obj")
    with pytest.raises(ValueError, match="repair must be True, False, 'winding'"):
        import_mesh(path, "can", repair="pymeshlab")  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# NOCS obj_models
# --------------------------------------------------------------------------------------------

BOTTLE, BOWL, MUG = "02876657", "02880940", "03797390"
REAL_BOTTLE_EXTENTS = np.array([0.07, 0.2, 0.07])
REAL_MUG_EXTENTS = np.array([0.12, 0.09, 0.1])
REAL_CAN_EXTENTS = np.array([0.066, 0.12, 0.066])


@pytest.fixture
def nocs_root(tmp_path: Path) -> Path:
    root = tmp_path / "obj_models"
    # ShapeNet part: non-canonical on purpose, to check the defensive canonicalisation.
    export(
        make_cylinder(0.2, 1.5, centre=(0.3, 0.1, -0.2)),
        root / "train" / BOTTLE / "b1" / "model.obj",
    )
    export(make_box((0.5, 0.3, 0.4), centre=(2, 2, 2)), root / "train" / MUG / "m1" / "model.obj")
    export(make_box((1, 1, 1)), root / "train" / "99999999" / "zz" / "model.obj")  # unknown
    export(make_box((1, 2, 1)), root / "train" / "distractor" / "d1" / "model.obj")
    (root / "train" / BOTTLE / "no_model").mkdir()  # folder without model.obj
    export(make_cylinder(0.5, 0.3), root / "val" / BOWL / "w1" / "model.obj")
    # REAL part: metric meshes centred at the origin plus bbox dims.
    real = root / "real_train"
    export(make_box(REAL_BOTTLE_EXTENTS), real / "bottle_red_stanford_norm.obj")
    (real / "bottle_red_stanford_norm.txt").write_text(" ".join(map(str, REAL_BOTTLE_EXTENTS)))
    export(make_box(REAL_MUG_EXTENTS), real / "mug2_scan_norm.obj")
    (real / "mug2_scan_norm.txt").write_text("\n".join(map(str, REAL_MUG_EXTENTS)) + "\n")
    export(make_box((0.1, 0.1, 0.1)), real / "teapot_blue_norm.obj")  # unknown category
    test = root / "real_test"
    export(make_box(REAL_CAN_EXTENTS), test / "can_arizona_tea_norm.obj")
    (test / "can_arizona_tea_norm.txt").write_text("0.066 0.12\n0.066\n")
    export(make_box((0.3, 0.02, 0.2)), test / "laptop_air_xin_norm.obj")  # no .txt
    export(make_box((0.1, 0.1, 0.1)), test / "bowl_white_small_norm.obj")
    (test / "bowl_white_small_norm.txt").write_text("0.1 0.1\n")  # malformed: 2 numbers
    return root


def test_splits_in_nocs_order(nocs_root: Path) -> None:
    assert NocsObjModels(nocs_root).splits() == ["train", "val", "real_train", "real_test"]


def test_parent_of_obj_models_is_accepted(nocs_root: Path) -> None:
    assert NocsObjModels(nocs_root.parent).root == nocs_root


def test_shapenet_instances_and_unknown_synset_warning(nocs_root: Path, caplog) -> None:
    with caplog.at_level(logging.WARNING, logger="scenegrasp.objects.mesh_io"):
        records = NocsObjModels(nocs_root).instances("train")
    got = [(r.category, r.synset, r.model_id) for r in records]
    assert got == [("bottle", BOTTLE, "b1"), ("mug", MUG, "m1"), ("distractor", "distractor", "d1")]
    assert "unknown synset '99999999'" in caplog.text
    assert "no model.obj" in caplog.text
    r = records[0]
    assert r.mesh_path == nocs_root / "train" / BOTTLE / "b1" / "model.obj"
    assert r.bbox_path is None and r.bbox_dims is None and not r.is_real


def test_instances_category_filter(nocs_root: Path) -> None:
    models = NocsObjModels(nocs_root)
    assert [r.model_id for r in models.instances("train", "mug")] == ["m1"]
    assert [r.model_id for r in models.instances("train", MUG)] == ["m1"]
    assert [r.model_id for r in models.instances("train", "distractor")] == ["d1"]
    assert models.instances("train", "laptop") == []
    with pytest.raises(ValueError, match="unknown category 'spoon'"):
        models.instances("train", "spoon")


def test_instances_unknown_split(nocs_root: Path) -> None:
    with pytest.raises(ValueError, match=r"split 'test' not found.*present splits: train, val"):
        NocsObjModels(nocs_root).instances("test")


def test_real_instances_parse_category_and_bbox(nocs_root: Path, caplog) -> None:
    models = NocsObjModels(nocs_root)
    with caplog.at_level(logging.WARNING, logger="scenegrasp.objects.mesh_io"):
        train = models.instances("real_train")
    assert [(r.category, r.model_id) for r in train] == [
        ("bottle", "bottle_red_stanford_norm"),
        ("mug", "mug2_scan_norm"),
    ]
    assert "teapot_blue_norm" in caplog.text
    assert all(r.is_real and r.synset is None for r in train)
    np.testing.assert_allclose(train[0].bbox_dims, REAL_BOTTLE_EXTENTS)
    np.testing.assert_allclose(train[1].bbox_dims, REAL_MUG_EXTENTS)  # one number per line
    test = {r.model_id: r for r in models.instances("real_test")}
    assert {r.category for r in test.values()} == {"can", "laptop", "bowl"}
    np.testing.assert_allclose(test["can_arizona_tea_norm"].bbox_dims, REAL_CAN_EXTENTS)
    assert test["laptop_air_xin_norm"].bbox_path is None
    assert test["bowl_white_small_norm"].bbox_dims is None  # malformed: fails on load


def test_load_shapenet_model_is_canonical(nocs_root: Path) -> None:
    models = NocsObjModels(nocs_root)
    (bottle,) = models.instances("train", "bottle")
    cm = models.load(bottle)
    assert_canonical(cm.mesh)
    assert cm.mesh.is_watertight
    assert cm.category == "bottle" and cm.instance_id == "b1"
    assert cm.source == str(bottle.mesh_path)
    assert cm.original_scale == pytest.approx(np.linalg.norm([0.4, 0.4, 1.5]), rel=1e-6)
    assert cm.nocs_bbox is None


def test_load_real_model_scale_and_vertices(nocs_root: Path) -> None:
    models = NocsObjModels(nocs_root)
    for record, extents in zip(
        models.instances("real_train"), [REAL_BOTTLE_EXTENTS, REAL_MUG_EXTENTS]
    ):
        cm = models.load(record)
        norm = float(np.linalg.norm(extents))
        assert_canonical(cm.mesh)
        assert cm.metric_scale == pytest.approx(norm, rel=1e-9)
        np.testing.assert_allclose(cm.nocs_bbox, extents)
        assert cm.original_scale == pytest.approx(norm, rel=1e-6)
        # NOCS definition of the canonical REAL model: file vertices / norm(bbox dims)
        raw = trimesh.load(record.mesh_path, force="mesh")
        assert_same_points(cm.mesh.vertices, np.asarray(raw.vertices) / norm)


def test_load_real_missing_txt(nocs_root: Path) -> None:
    models = NocsObjModels(nocs_root)
    (laptop,) = models.instances("real_test", "laptop")
    with pytest.raises(
        FileNotFoundError, match=r"laptop_air_xin_norm\.obj: REAL model has no bbox"
    ):
        models.load(laptop)


def test_load_real_malformed_txt(nocs_root: Path) -> None:
    models = NocsObjModels(nocs_root)
    (bowl,) = models.instances("real_test", "bowl")
    with pytest.raises(ValueError, match=r"bowl_white_small_norm\.txt: bbox file must hold 3"):
        models.load(bowl)


def test_load_real_bbox_mismatch_warns(nocs_root: Path, caplog) -> None:
    real = nocs_root / "real_train"
    (real / "mug2_scan_norm.txt").write_text("0.3 0.3 0.3")
    models = NocsObjModels(nocs_root)
    (mug,) = models.instances("real_train", "mug")
    with caplog.at_level(logging.WARNING, logger="scenegrasp.objects.mesh_io"):
        cm = models.load(mug)
    assert "differs from the bbox file's norm" in caplog.text
    assert_canonical(cm.mesh)
    assert cm.metric_scale == pytest.approx(np.linalg.norm([0.3, 0.3, 0.3]))


def test_load_non_watertight_model_is_remeshed_or_hulled_when_asked(nocs_root: Path) -> None:
    export(open_cylinder(), nocs_root / "val" / BOWL / "open1" / "model.obj")
    models = NocsObjModels(nocs_root)
    (rec,) = [r for r in models.instances("val") if r.model_id == "open1"]
    remeshed, hull = models.load(rec), models.load(rec, repair="hull")
    assert remeshed.mesh.is_watertight and remeshed.repair.method == "winding"
    assert hull.mesh.is_watertight and hull.repair.method == "hull"
    assert hull.repair.concavity < 0.01 < 0.5 < remeshed.repair.concavity


def test_load_record_with_missing_mesh_file(tmp_path: Path) -> None:
    rec = ModelRecord("train", "mug", MUG, "gone", tmp_path / "gone" / "model.obj")
    root = tmp_path / "r"
    (root / "train").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="gone"):
        NocsObjModels(root).load(rec)


def test_missing_root(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"not found.*train/<synset>/<model_id>/model\.obj"):
        NocsObjModels(tmp_path / "nowhere")


def test_empty_root(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"holds no split folders.*real_train/<name>\.obj"):
        NocsObjModels(tmp_path / "empty")


def test_read_bbox_dims_layouts(tmp_path: Path) -> None:
    p = tmp_path / "a.txt"
    p.write_text("0.1\n0.2\n 0.3 \n")
    np.testing.assert_allclose(read_bbox_dims(p), [0.1, 0.2, 0.3])
    p.write_text("0.1 abc 0.3")
    with pytest.raises(ValueError, match=r"a\.txt: bbox file must hold 3 numbers"):
        read_bbox_dims(p)
    p.write_text("0.1 -0.2 0.3")
    with pytest.raises(ValueError, match="3 positive"):
        read_bbox_dims(p)


# --------------------------------------------------------------------------------------------
# write_obj_models_model
# --------------------------------------------------------------------------------------------


def test_write_then_read_round_trip(tmp_path: Path) -> None:
    root = tmp_path / "generated"
    src = trimesh.creation.icosphere(subdivisions=2)
    src.apply_scale([0.3, 1.0, 0.5])
    canonical = trimesh.Trimesh(src.vertices, src.faces)
    canonical.apply_translation(-canonical.bounds.mean(axis=0))
    canonical.apply_scale(1.0 / np.linalg.norm(canonical.extents))
    out = write_obj_models_model(root, "train", "bottle", "gen_000", canonical)
    assert out == root / "train" / BOTTLE / "gen_000" / "model.obj"
    d_out = write_obj_models_model(root, "train", "distractor", "d_000", make_box((1, 2, 3)))
    assert d_out == root / "train" / "distractor" / "d_000" / "model.obj"

    models = NocsObjModels(root)
    assert models.splits() == ["train"]
    records = models.instances("train")
    assert [(r.category, r.model_id) for r in records] == [
        ("bottle", "gen_000"),
        ("distractor", "d_000"),
    ]
    cm = models.load(records[0])
    assert len(cm.mesh.faces) == len(canonical.faces)
    assert_same_points(cm.mesh.vertices, canonical.vertices, tol=1e-8)
    assert cm.mesh.volume == pytest.approx(canonical.volume, rel=1e-6)
    assert cm.original_scale == pytest.approx(1.0, abs=1e-8)
    assert models.load(records[1]).category == "distractor"


def test_write_is_atomic_and_overwrites(tmp_path: Path) -> None:
    root = tmp_path / "gen"
    write_obj_models_model(root, "val", MUG, "m", make_box((1, 1, 1)))
    out = write_obj_models_model(root, "val", MUG, "m", make_box((1, 2, 3)))
    assert sorted(p.name for p in out.parent.iterdir()) == ["model.obj"]  # no temp files left
    np.testing.assert_allclose(load_mesh(out).extents, [1, 2, 3])


def test_write_failure_leaves_no_partial_file(tmp_path: Path, monkeypatch) -> None:
    root = tmp_path / "gen"

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr("scenegrasp.objects.mesh_io.obj_models.os.replace", boom)
    with pytest.raises(OSError, match="disk full"):
        write_obj_models_model(root, "train", MUG, "m", make_box((1, 1, 1)))
    folder = root / "train" / MUG / "m"
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize(
    ("split", "synset", "model_id", "match"),
    [
        ("real_train", MUG, "m", "real_\\* splits use the REAL layout"),
        ("train", "spoon", "m", "unknown category 'spoon'"),
        ("train", MUG, "../evil", "invalid model_id"),
        ("tr/ain", MUG, "m", "invalid split"),
        ("train", MUG, "", "invalid model_id"),
    ],
)
def test_write_rejects_bad_arguments(
    tmp_path: Path, split: str, synset: str, model_id: str, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        write_obj_models_model(tmp_path, split, synset, model_id, make_box((1, 1, 1)))


def test_write_rejects_empty_mesh(tmp_path: Path) -> None:
    empty = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    with pytest.raises(MeshError, match="train/03797390/m: mesh to write has no faces"):
        write_obj_models_model(tmp_path, "train", MUG, "m", empty)
