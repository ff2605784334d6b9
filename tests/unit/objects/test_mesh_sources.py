"""Object sets from user meshes: folder, CSV and NOCS layouts, repair, errors, mixing with the
procedural instances (the object-set job with the fake labeller of test_dataset_gen)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from test_dataset_gen import FAKE  # the fake labeller (pytest puts this folder on the path)

from scenegrasp.config import ConfigError, compose_config
from scenegrasp.objects.categories import get_category
from scenegrasp.objects.mesh_sources import find_mesh_entries
from scenegrasp.tasks.generate_objects import (
    DatasetGenerationError,
    generate_object_set,
    hashed_config,
    plan_instances,
)


def _box(path: Path, extents=(0.1, 0.2, 0.1)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(extents).export(path)
    return path


def _open_tube(path: Path) -> Path:
    c = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=24)
    keep = np.abs(c.face_normals[:, 2]) < 0.5
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(c.vertices, c.faces[keep], process=False).export(path)
    return path


def _cfg(tmp_path: Path, meshes: str, *overrides: str):
    return compose_config(
        "generate_objects",
        ["objects=tiny", "objects.instances.train=0", "objects.instances.val=0",
         "objects.instances.test=0", "objects.distractors.train=0", f"objects.meshes={meshes}",
         f"out_dir={tmp_path / 'set'}", "workers=0", "preview.enabled=false", *overrides],
        output_dir=tmp_path / "run",
    )  # fmt: skip


def _items(out: Path) -> dict:
    return {
        it["instance_id"]: it for it in json.loads((out / "manifest.json").read_text())["items"]
    }


def test_a_folder_of_meshes_becomes_an_object_set_and_a_broken_file_is_listed(tmp_path):
    root = tmp_path / "meshes"
    _box(root / "train" / "mug" / "cup.obj")
    _open_tube(root / "train" / "can" / "open_tin.stl")  # open: remeshed, not refused
    _box(root / "test" / "03797390" / "cup.obj")  # a synset folder names the category too
    (root / "train" / "can" / "broken.obj").write_text("v 0 0 0\nf 1 2 3\n")  # unusable
    with pytest.raises(DatasetGenerationError, match=r"1 of 4 instances failed") as err:
        generate_object_set(_cfg(tmp_path, f"{{root:{root},layout:folders,up_axis:y}}"), FAKE)
    assert "can_train_broken" in str(err.value)
    items = _items(tmp_path / "set")
    assert set(items) == {"mug_train_cup", "can_train_open_tin", "can_train_broken", "mug_test_cup"}
    tin = items["can_train_open_tin"]
    assert tin["status"] == "ok" and tin["source"].endswith("open_tin.stl")
    assert tin["parameters"]["repair"]["method"] == "winding"
    assert items["mug_train_cup"]["parameters"]["repair"]["method"] == "clean"
    assert len(items["mug_train_cup"]["scales"]) == 2  # the tiny preset's scales per instance
    lo, hi = get_category("mug").scale_range
    assert all(lo <= s <= hi for s in items["mug_train_cup"]["scales"])
    mesh = trimesh.load(tmp_path / "set" / tin["files"]["mesh"], force="mesh")
    assert mesh.is_watertight
    # the rerun keeps what was made and retries only the broken file
    with pytest.raises(DatasetGenerationError, match=r"1 of 4"):
        generate_object_set(_cfg(tmp_path, f"{{root:{root},layout:folders,up_axis:y}}"), FAKE)


def test_a_csv_gives_categories_splits_axes_and_scales(tmp_path):
    root = tmp_path / "csv"
    _box(root / "a.obj", (0.1, 0.1, 0.3))
    _box(root / "b.obj")
    (root / "meshes.csv").write_text(
        "path,category,split,up_axis,scale,scale_min,scale_max\n"
        "a.obj,bottle,train,z,0.25,,\n"
        "b.obj,bowl,val,,,0.2,0.3\n"
    )
    tasks = plan_instances(_cfg(tmp_path, f"{{root:{root},layout:csv}}").objects, False)
    by_id = {t.instance_id: t for t in tasks}
    assert set(by_id) == {"bottle_train_a", "bowl_val_b"}
    assert by_id["bottle_train_a"].scales == (0.25,) and by_id["bottle_train_a"].up_axis == "z"
    assert by_id["bowl_val_b"].up_axis == "y" and len(by_id["bowl_val_b"].scales) == 2
    assert all(0.2 <= s <= 0.3 for s in by_id["bowl_val_b"].scales)
    generate_object_set(_cfg(tmp_path, f"{{root:{root},layout:csv}}"), FAKE)
    bottle = trimesh.load(tmp_path / "set" / "obj_models" / "train" /
                          get_category("bottle").synset / "bottle_train_a" / "model.obj",
                          force="mesh")  # fmt: skip
    extents = bottle.extents
    assert extents[1] == pytest.approx(extents.max())  # the file's z (long side) is up (+y)


def test_a_nocs_obj_models_root_and_its_real_scale(tmp_path):
    root = tmp_path / "obj_models"
    _box(root / "train" / get_category("mug").synset / "abc123" / "model.obj")
    _box(root / "real_test" / "mug_scan_norm.obj", (0.3, 0.4, 0.3))
    (root / "real_test" / "mug_scan_norm.txt").write_text("0.09 0.12 0.09")
    entries = find_mesh_entries({"root": str(root), "layout": "nocs"})
    splits = {e.name: (e.split, e.scale) for e in entries}
    assert splits["abc123"] == ("train", None)
    assert splits["mug_scan_norm"][0] == "test"
    assert splits["mug_scan_norm"][1] == pytest.approx(np.linalg.norm([0.09, 0.12, 0.09]))


def test_user_meshes_mix_with_procedural_instances(tmp_path):
    root = tmp_path / "meshes"
    _box(root / "mug" / "mine.obj")
    cfg = _cfg(tmp_path, f"{{root:{root}}}", "objects.instances.train=1")
    tasks = plan_instances(cfg.objects, False)
    sources = [t.source for t in tasks]
    assert sources.count(None) == len(cfg.objects.categories) and len(tasks) == 1 + sources.count(
        None
    )
    mine = tasks[-1]
    assert mine.instance_id.startswith("mug_") and mine.instance_id.endswith("_mine")
    assert mine.split in {"train", "val", "test"}  # drawn from the path, the same everywhere


def test_sets_without_user_meshes_keep_their_config_hash(tmp_path):
    plain = compose_config("generate_objects", ["objects=tiny", f"out_dir={tmp_path}"],
                           output_dir=tmp_path / "run")  # fmt: skip
    assert "meshes" not in hashed_config(plain)["objects"]
    # nor sets made with the labeller's collision field off its wall-following raise
    assert not {"sdf_cells_per_wall", "sdf_resolution_max"} & set(hashed_config(plain)["labeller"])
    walls = compose_config("generate_objects", ["objects=tiny", "labeller.sdf_cells_per_wall=3"],
                           output_dir=tmp_path / "run2")  # fmt: skip
    assert hashed_config(walls)["labeller"]["sdf_cells_per_wall"] == 3


@pytest.mark.parametrize(
    ("node", "message"),
    [("{layout:folders}", "objects.meshes.root is not set"),
     ("{root:/nonexistent/x}", "is not a folder"),
     ("{root:ROOT,layout:zip}", "layout must be one of"),
     ("{root:ROOT,upaxis:z}", "unknown keys"),
     ("{root:ROOT,repair:fix}", "repair must be"),
     ("{root:ROOT,split_fractions:{train:0.5}}", "sum to 1")],
)  # fmt: skip
def test_bad_mesh_settings_are_named(tmp_path, node, message):
    root = tmp_path / "m"
    _box(root / "mug" / "a.obj")
    with pytest.raises(ConfigError, match=message):
        plan_instances(_cfg(tmp_path, node.replace("ROOT", str(root))).objects, False)


def test_an_unknown_category_folder_or_a_bad_csv_row_is_named(tmp_path):
    _box(tmp_path / "f" / "teapot" / "t.obj")
    with pytest.raises(ConfigError, match=r"folder .*teapot: unknown category 'teapot'"):
        find_mesh_entries({"root": str(tmp_path / "f")})
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "meshes.csv").write_text("path,category,scale\nmissing.obj,mug,\n")
    with pytest.raises(ConfigError, match=r"meshes.csv:2: mesh file .*missing.obj not found"):
        find_mesh_entries({"root": str(tmp_path / "c"), "layout": "csv"})
    _box(tmp_path / "c" / "x.obj")
    (tmp_path / "c" / "meshes.csv").write_text("path,category,scale\nx.obj,mug,-1\n")
    with pytest.raises(ConfigError, match=r"meshes.csv:2: scale must be positive"):
        find_mesh_entries({"root": str(tmp_path / "c"), "layout": "csv"})
