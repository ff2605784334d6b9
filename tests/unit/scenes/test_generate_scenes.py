"""``generate scenes`` end to end on the tiny object set: files, round trip, resume, cross-checks."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh
from omegaconf import OmegaConf

from scenegrasp.config import ConfigError, compose_config
from scenegrasp.nocs.io import read_frame
from scenegrasp.nocs.pose_recovery import recover_instance_pose
from scenegrasp.nocs.root import NocsRoot
from scenegrasp.objects.categories import ID_TO_CATEGORY
from scenegrasp.objects.object_set import ObjectSet
from scenegrasp.scenes.grasps import SceneGrasps
from scenegrasp.scenes.layout import ObjectPool
from scenegrasp.scenes.synthesize import SceneConfig, SceneSynthesizer
from scenegrasp.tasks.generate_scenes import (
    MANIFEST_NAME,
    SCENE_MARKER,
    SceneTask,
    run_generate_scenes,
)
from scenegrasp.utils.io import read_json

FRAME_FILES = ("color.png", "depth.png", "depth_clean.png", "mask.png", "coord.png", "meta.txt",
               "label.json", "grasps.npz")  # fmt: skip


def _cfg(tmp_path, objects_root, *extra):
    return compose_config(
        "generate_scenes",
        ["scenes=tiny", f"objects_root={objects_root}", f"out_dir={tmp_path / 'scenes'}",
         "workers=0", *extra],
        output_dir=tmp_path / "run",
    )  # fmt: skip


@pytest.fixture(scope="module")
def scene_root(tmp_path_factory, tiny_object_set):
    tmp = tmp_path_factory.mktemp("scenes")
    cfg = _cfg(tmp, tiny_object_set)
    return run_generate_scenes(cfg), cfg


def test_writes_every_file_of_every_frame(scene_root):
    root, cfg = scene_root
    for split, n in cfg.scenes.splits.items():
        for scene in range(n):
            folder = root / split / f"{scene:05d}"
            assert (folder / SCENE_MARKER).is_file()
            for view in range(cfg.scenes.config.frames_per_scene):
                for suffix in FRAME_FILES:
                    assert (folder / f"{view:04d}_{suffix}").is_file(), (folder, view, suffix)
    assert (root / "contact_sheet.png").stat().st_size > 1000
    assert (root / "obj_models" / "test").is_dir()
    assert read_json(root / MANIFEST_NAME)["summary"]["failed"] == 0


def test_round_trip_matches_the_frames_made_in_memory(scene_root, tiny_object_set):
    root, cfg = scene_root
    config = SceneConfig.from_mapping(OmegaConf.to_container(cfg.scenes.config, resolve=True))
    synth = SceneSynthesizer(ObjectPool(ObjectSet(tiny_object_set), "train"), config, cfg.seed)
    task = SceneTask("train", 1, "train")
    for view, made in enumerate(synth.frames(task.key, task.name, "train")):
        frame = read_frame(root / "train" / task.name / f"{view:04d}")
        np.testing.assert_array_equal(frame.color, made.frame.color)
        np.testing.assert_array_equal(frame.mask, made.frame.mask)
        np.testing.assert_allclose(frame.depth, made.frame.depth, atol=5e-4 + 1e-6)
        np.testing.assert_allclose(frame.depth_clean, made.frame.depth_clean, atol=5e-4 + 1e-6)
        assert len(frame.instances) == len(made.frame.instances)
        for a, b in zip(frame.instances, made.frame.instances, strict=True):
            assert (a.inst_id, a.class_id, a.model_id) == (b.inst_id, b.class_id, b.model_id)
            np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-9)
            np.testing.assert_allclose(a.translation, b.translation, atol=1e-9)
            assert a.scale == pytest.approx(b.scale) and a.handle_visible == b.handle_visible
        grasps = SceneGrasps.load(root / "train" / task.name / f"{view:04d}_grasps.npz")
        np.testing.assert_allclose(grasps.poses, made.grasps.poses, atol=1e-5)


def test_nocs_root_reads_the_generated_split(scene_root):
    root, cfg = scene_root
    split = NocsRoot(root, "test")
    assert split.flavour == "ours"
    assert len(split) == cfg.scenes.splits.test * cfg.scenes.config.frames_per_scene
    frame = split[0]
    assert frame.instances and all(inst.has_pose for inst in frame.instances)


def test_back_projected_depth_lies_on_the_posed_meshes(scene_root, tiny_object_set):
    """Renderer cross-check on a real frame: clean depth -> points on the instance's surface,
    and the NOCS value of each pixel is the canonical coordinate of that surface point."""
    root, _ = scene_root
    frame = read_frame(root / "train" / "00000" / "0000")
    models = ObjectSet(tiny_object_set)
    K = frame.intrinsics
    checked = 0
    for inst in frame.instances:
        rows, cols = np.nonzero(frame.mask == inst.inst_id)
        if len(rows) < 20:
            continue
        z = frame.depth_clean[rows, cols].astype(np.float64)
        pts = np.stack([(cols - K[0, 2]) * z / K[0, 0], (rows - K[1, 2]) * z / K[1, 1], z], axis=1)
        item = next(it for it in models.items("train", inst.category)
                    if it.instance_id == inst.model_id)  # fmt: skip
        mesh = models.load_mesh(item).mesh.copy()
        mesh.apply_transform(inst.pose_matrix())
        _, dist, _ = trimesh.proximity.closest_point(mesh, pts[:300])
        assert np.max(dist) < 1e-3  # uint16 mm depth: 0.5 mm rounding + ray/mesh round-off
        canonical = (pts - inst.translation) @ inst.rotation / inst.scale
        coord = frame.coord[rows, cols]
        assert np.nanmax(np.abs(canonical - coord)) < 2.0 / 255 + 1e-3 / inst.scale
        checked += 1
    assert checked


def test_pose_recovery_from_rendered_nocs_maps(scene_root):
    """Umeyama + RANSAC on the NOCS map and clean depth: within 1 degree and 2 mm of the truth."""
    root, _ = scene_root
    checked = 0
    for prefix in sorted((root / "train").glob("*/*_color.png")):
        frame = read_frame(str(prefix)[: -len("_color.png")])
        frame.depth = frame.depth_clean
        for inst in frame.instances:
            if np.count_nonzero(frame.mask == inst.inst_id) < 200:
                continue
            fit = recover_instance_pose(frame, inst.inst_id, rng=np.random.default_rng(0))
            if ID_TO_CATEGORY[inst.class_id].symmetric:  # only the axis is defined
                cos = np.dot(fit.rotation[:, 1], inst.rotation[:, 1])
            else:
                cos = (np.trace(fit.rotation.T @ inst.rotation) - 1) / 2
            assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < 1.0
            assert np.linalg.norm(fit.translation - inst.translation) < 0.002
            assert fit.scale == pytest.approx(inst.scale, rel=0.01)
            checked += 1
    assert checked >= 2


def test_resume_redoes_only_incomplete_scenes(tmp_path, tiny_object_set):
    cfg = _cfg(tmp_path, tiny_object_set, "scenes.splits={train: 2, val: 0, test: 0}",
               "contact_sheet.enabled=false")  # fmt: skip
    root = run_generate_scenes(cfg)
    done = root / "train" / "00000" / "0000_color.png"
    killed = root / "train" / "00001"
    before_done, before_killed = done.stat().st_mtime_ns, (killed / "0001_color.png").read_bytes()
    (killed / SCENE_MARKER).unlink()  # as if killed before the scene finished
    (killed / "0001_mask.png").unlink()
    run_generate_scenes(cfg)
    assert done.stat().st_mtime_ns == before_done  # complete scene untouched
    assert (killed / SCENE_MARKER).is_file()
    assert (killed / "0001_color.png").read_bytes() == before_killed  # same frame again


def test_a_different_config_is_refused_unless_overwrite(tmp_path, tiny_object_set):
    base = ("scenes.splits={train: 1, val: 0, test: 0}", "contact_sheet.enabled=false")
    run_generate_scenes(_cfg(tmp_path, tiny_object_set, *base))
    with pytest.raises(ConfigError, match="seed"):
        run_generate_scenes(_cfg(tmp_path, tiny_object_set, *base, "seed=1"))
    root = run_generate_scenes(_cfg(tmp_path, tiny_object_set, *base, "seed=1", "overwrite=true"))
    assert (root / "train" / "00000" / SCENE_MARKER).is_file()


def test_scenes_of_a_rebuilt_object_set_are_refused_unless_overwrite(tmp_path, tiny_object_set):
    objects = tmp_path / "objects"
    shutil.copytree(tiny_object_set, objects)
    manifest = objects / "manifest.json"
    manifest.write_text(json.dumps({"config_hash": "0123456789abcdef"}))
    base = ("scenes.splits={train: 1, val: 0, test: 0}", "contact_sheet.enabled=false")
    run_generate_scenes(_cfg(tmp_path, objects, *base))
    run_generate_scenes(_cfg(tmp_path, objects, *base))  # unchanged: resumes
    manifest.write_text(json.dumps({"config_hash": "fedcba9876543210"}))  # rebuilt in place
    with pytest.raises(ConfigError, match="objects_config_hash"):
        run_generate_scenes(_cfg(tmp_path, objects, *base))
    run_generate_scenes(_cfg(tmp_path, objects, *base, "overwrite=true"))


def test_bad_config_and_missing_objects_are_named(tmp_path, tiny_object_set):
    with pytest.raises(ConfigError, match="n_object"):
        run_generate_scenes(_cfg(tmp_path, tiny_object_set, "+scenes.config.layout.n_object=[1,2]"))
    with pytest.raises(ConfigError, match="not an object set"):
        run_generate_scenes(_cfg(tmp_path, tmp_path / "nowhere"))
    broken = tmp_path / "objects"
    shutil.copytree(tiny_object_set, broken)
    shutil.rmtree(broken / "grasp_labels")
    with pytest.raises(ConfigError, match="no labelled instances"):
        run_generate_scenes(_cfg(tmp_path, broken, "overwrite=true"))


def test_scene_datamodule_from_the_packaged_config_on_a_generated_root(scene_root, tmp_path):
    """conf/data/scenes.yaml + the generated root -> a training batch with the stage-2 targets."""
    from hydra.utils import instantiate

    root, _ = scene_root
    cfg = compose_config("generate_scenes", ["+data=scenes", f"data.root={root}",
                                             "data.num_workers=0", "data.batch_size=2",
                                             ], output_dir=tmp_path)  # fmt: skip
    dm = instantiate(cfg.data, _convert_="all")
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    h, w = 120, 160
    assert batch["rgb"].shape == (2, 3, h, w) and batch["depth"].shape == (2, 1, h, w)
    assert batch["pose"].shape == (2, 13, h // 8, w // 8)
    assert batch["heatmap"].max() == pytest.approx(1.0)
    assert batch["gt_valid"].any()


def test_frames_carry_the_table_plane_and_camera_pose(scene_root):
    """The table plane in the label file is where the clean depth of table pixels lies."""
    root, _ = scene_root
    frame = read_frame(root / "train" / "00000" / "0001")
    n, d = np.asarray(frame.extra["table_plane"][:3]), frame.extra["table_plane"][3]
    assert np.linalg.norm(n) == pytest.approx(1.0)
    cam_to_world = np.asarray(frame.extra["cam_to_world"])
    np.testing.assert_allclose(cam_to_world[:3, :3].T @ [0, 0, 1], n, atol=1e-9)
    K = frame.intrinsics
    rows, cols = np.nonzero((frame.mask == 255) & (frame.depth_clean > 0))
    z = frame.depth_clean[rows, cols]
    pts = np.stack([(cols - K[0, 2]) * z / K[0, 0], (rows - K[1, 2]) * z / K[1, 1], z], axis=1)
    world = pts @ cam_to_world[:3, :3].T + cam_to_world[:3, 3]
    on_table = np.abs(world[:, 2]) < 2e-3  # the rest is floor (0.75 m below)
    assert on_table.mean() > 0.3
    np.testing.assert_allclose(pts[on_table] @ n, d, atol=2e-3)
