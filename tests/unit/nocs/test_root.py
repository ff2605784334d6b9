"""scenegrasp.nocs.root: indexing fake CAMERA, REAL and our roots, and recovering their poses."""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import trimesh

from scenegrasp.config import ScenegraspError
from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame, NocsInstance
from scenegrasp.nocs.io import BGR8_NO_READING, NocsFormatError, frame_files, write_frame
from scenegrasp.nocs.root import CAMERA_INTRINSICS, REAL_INTRINSICS, NocsRoot
from scenegrasp.objects.mesh_io import write_obj_models_model

H, W = 480, 640
BOTTLE_SIZE = np.array([0.35, 1.0, 0.35]) / np.linalg.norm([0.35, 1.0, 0.35])
CAN_SIZE = np.array([0.6, 1.0, 0.6]) / np.linalg.norm([0.6, 1.0, 0.6])
CUBE = np.full(3, 1 / np.sqrt(3))
MUG_DIMS = np.array([0.10, 0.12, 0.08])  # REAL bbox dimensions, metres
# Frames of the fake CAMERA root: (scene, idx) -> seed.
CAMERA_FRAMES = {("00000", "0000"): 1, ("00000", "0001"): 2, ("00001", "0000"): 3}


def _frame(h: Any, boxes: list[Any], meta: list[NocsInstance], K: np.ndarray) -> NocsFrame:
    depth, mask, coord = h.render_boxes(K, (H, W), boxes)
    depth, coord = h.quantise(depth, coord)
    return NocsFrame(
        color=np.full((H, W, 3), 90, np.uint8),
        depth=depth,
        mask=mask,
        coord=coord,
        intrinsics=K,
        instances=meta,
    )


def _camera_boxes(h: Any, seed: int) -> list[Any]:
    rng = np.random.default_rng(seed)
    return [
        h.Box(1, h.random_rotation(rng), np.array([-0.12, 0.02, 0.8]), 0.22, BOTTLE_SIZE),
        h.Box(2, h.random_rotation(rng), np.array([0.13, -0.01, 0.85]), 0.18, CAN_SIZE),
        h.Box(3, h.random_rotation(rng), np.array([0.0, -0.16, 0.9]), 0.08, CUBE),
    ]


def _mug_box(h: Any, seed: int) -> Any:
    scale = float(np.linalg.norm(MUG_DIMS))
    rng = np.random.default_rng(seed)
    return h.Box(1, h.random_rotation(rng), np.array([0.02, 0.03, 0.7]), scale, MUG_DIMS / scale)


def _camera_meta() -> list[NocsInstance]:
    return [
        NocsInstance(1, 1, "bottle_a", "02876657"),
        NocsInstance(2, 4, "can_b", "02946921"),
        NocsInstance(3, 0, "cap_c", "02954340"),
    ]


@pytest.fixture(scope="module")
def camera_root(tmp_path_factory: pytest.TempPathFactory, helpers: Any) -> Path:
    """CAMERA-like: bgr8 depth (32001 = no reading), 4-field meta, no labels; obj_models holds
    the bottle only (the can's size must come from its NOCS map)."""
    root = tmp_path_factory.mktemp("nocs_camera")
    for (scene, idx), seed in CAMERA_FRAMES.items():
        prefix = root / "CAMERA" / "train" / scene / idx
        frame = _frame(helpers, _camera_boxes(helpers, seed), _camera_meta(), CAMERA_INTRINSICS)
        write_frame(frame, prefix, depth_encoding="bgr8", write_label=False)
        depth_path = frame_files(prefix)["depth"]
        img = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
        img[frame.depth == 0] = [0, BGR8_NO_READING // 256, BGR8_NO_READING % 256]
        cv2.imwrite(str(depth_path), img)
    box = trimesh.creation.box(extents=BOTTLE_SIZE)
    write_obj_models_model(root / "obj_models", "train", "02876657", "bottle_a", box)
    return root


@pytest.fixture(scope="module")
def real_root(tmp_path_factory: pytest.TempPathFactory, helpers: Any) -> Path:
    """REAL-like: Real/test/scene_1, uint16 depth, 3-field meta, obj_models/real_test."""
    root = tmp_path_factory.mktemp("nocs_real")
    models = root / "obj_models" / "real_test"
    models.mkdir(parents=True)
    trimesh.creation.box(extents=MUG_DIMS).export(models / "mug_test_norm.obj")
    (models / "mug_test_norm.txt").write_text(" ".join(f"{d:.6f}" for d in MUG_DIMS) + "\n")
    for idx, seed in (("0000", 11), ("0001", 12)):
        box = _mug_box(helpers, seed)
        frame = _frame(helpers, [box], [NocsInstance(1, 6, "mug_test_norm")], REAL_INTRINSICS)
        prefix = root / "Real" / "test" / "scene_1" / idx
        write_frame(frame, prefix, meta_format="real", write_label=False)
    return root


def _copy(root: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(root, tmp_path / "copy"))


def _check_pose(h: Any, inst: NocsInstance, box: Any, *, scale_rel: float = 0.01) -> None:
    assert inst.has_pose, inst.extra
    assert h.rotation_error_deg(inst.rotation, box.rotation) < 1.0
    assert np.linalg.norm(inst.translation - box.translation) < 0.002  # type: ignore[operator]
    assert inst.scale == pytest.approx(box.scale, rel=scale_rel)


# ---------------------------------------------------------------------------- CAMERA


def test_camera_index(camera_root: Path) -> None:
    ds = NocsRoot(camera_root, "CAMERA/train")
    assert len(ds) == 3
    assert ds.frame_ids == [
        "CAMERA/train/00000/0000",
        "CAMERA/train/00000/0001",
        "CAMERA/train/00001/0000",
    ]
    assert ds.flavour == "camera"
    np.testing.assert_array_equal(ds.intrinsics, CAMERA_INTRINSICS)
    assert ds.prefix(2) == camera_root / "CAMERA" / "train" / "00001" / "0000"
    assert "3 frames" in repr(ds)
    with pytest.raises(IndexError):
        ds[3]


def test_camera_pose_recovery(camera_root: Path, helpers: Any) -> None:
    ds = NocsRoot(camera_root, "CAMERA/train")
    for i, seed in enumerate(CAMERA_FRAMES.values()):
        frame = ds[i]
        assert frame.frame_id == ds.frame_ids[i]
        np.testing.assert_array_equal(frame.intrinsics, CAMERA_INTRINSICS)
        assert frame.depth[0, 0] == 0.0  # 32001 read as no reading
        boxes = _camera_boxes(helpers, seed)
        bottle, can, distractor = frame.instances
        _check_pose(helpers, bottle, boxes[0])
        _check_pose(helpers, can, boxes[1])
        assert not distractor.has_pose and distractor.class_id == 0
        # Bottle: mesh extents from obj_models; can: 2 max |coord| from the NOCS map.
        np.testing.assert_allclose(bottle.size, BOTTLE_SIZE, atol=1e-9)
        np.testing.assert_allclose(can.size, CAN_SIZE, atol=2.5 / 255)
        assert bottle.extra["pose_fit"]["inliers"] > 0.99 * bottle.extra["pose_fit"]["points"]
        assert bottle.extra["pose_fit"]["rmse"] < 0.002


def test_camera_reads_are_deterministic(camera_root: Path) -> None:
    ds = NocsRoot(camera_root, "CAMERA/train")
    a, b = ds[1], ds[-2]
    assert a.frame_id == b.frame_id
    for x, y in zip(a.instances, b.instances):
        if x.has_pose:
            np.testing.assert_array_equal(x.rotation, y.rotation)
            np.testing.assert_array_equal(x.translation, y.translation)


def test_camera_options(camera_root: Path) -> None:
    assert len(NocsRoot(camera_root, "CAMERA/train", max_frames=2)) == 2
    frame = NocsRoot(camera_root, "CAMERA/train", recover_poses=False)[0]
    assert not any(inst.has_pose for inst in frame.instances)
    frame = NocsRoot(camera_root, "CAMERA/train", categories=["bottle"])[0]
    bottle, can, distractor = frame.instances
    assert bottle.has_pose and not can.has_pose and can.extra["ignored"] is True
    assert distractor.extra["ignored"] is True
    K = CAMERA_INTRINSICS * [[1.01], [1.01], [1]]
    assert np.array_equal(NocsRoot(camera_root, "CAMERA/train", intrinsics=K)[0].intrinsics, K)
    no_models = NocsRoot(camera_root, "CAMERA/train", obj_models=None)
    assert no_models.models is not None  # <root>/obj_models is the default
    with pytest.raises(ValueError, match="flavour"):
        NocsRoot(camera_root, "CAMERA/train", flavour="kinect")
    with pytest.raises(ValueError, match="unknown category"):
        NocsRoot(camera_root, "CAMERA/train", categories=["chair"])


@pytest.mark.parametrize("kind", ["depth", "mask", "meta"])
def test_missing_frame_file(camera_root: Path, tmp_path: Path, kind: str) -> None:
    root = _copy(camera_root, tmp_path)
    missing = frame_files(root / "CAMERA" / "train" / "00000" / "0001")[kind]
    missing.unlink()
    with pytest.raises(NocsFormatError, match=f"{missing.name}: missing \\({kind} file"):
        NocsRoot(root, "CAMERA/train")
    assert len(NocsRoot(root, "CAMERA/train", max_frames=1)) == 1  # only kept frames checked


def test_missing_coord_is_named_unless_poses_are_not_recovered(
    camera_root: Path, tmp_path: Path
) -> None:
    root = _copy(camera_root, tmp_path)
    coord = frame_files(root / "CAMERA" / "train" / "00000" / "0000")["coord"]
    coord.unlink()
    with pytest.raises(NocsFormatError, match=rf"{coord.name}: missing \(coord file.*recovers"):
        NocsRoot(root, "CAMERA/train")
    # Without pose recovery the NOCS map is optional: in every frame or in none.
    with pytest.raises(NocsFormatError, match=rf"{coord.name}: missing.*2 of the 3 frames"):
        NocsRoot(root, "CAMERA/train", recover_poses=False)
    for path in root.glob("CAMERA/train/*/*_coord.png"):
        path.unlink()
    frame = NocsRoot(root, "CAMERA/train", recover_poses=False)[0]
    assert frame.coord is None
    assert not frame.instances[0].has_pose


def test_occluded_instance_stays_unposed(camera_root: Path, tmp_path: Path) -> None:
    root = _copy(camera_root, tmp_path)
    files = frame_files(root / "CAMERA" / "train" / "00000" / "0000")
    mask = cv2.imread(str(files["mask"]), cv2.IMREAD_UNCHANGED)
    mask[mask == 2] = BACKGROUND_ID  # the can is fully occluded: meta line, no pixels
    cv2.imwrite(str(files["mask"]), mask)
    bottle, can, _ = NocsRoot(root, "CAMERA/train")[0].instances
    assert bottle.has_pose and not can.has_pose
    assert "instance 2: only 0 pixels" in can.extra["pose_error"]


def test_empty_or_missing_split(camera_root: Path, tmp_path: Path) -> None:
    with pytest.raises(NocsFormatError, match=r"CAMERA/val not found.*_color.png.*holds: CAMERA"):
        NocsRoot(camera_root, "CAMERA/val")
    (tmp_path / "CAMERA" / "val" / "00000").mkdir(parents=True)
    with pytest.raises(NocsFormatError, match=r"CAMERA/val: no frames found.*\*/\*_color.png"):
        NocsRoot(tmp_path, "CAMERA/val")


# ---------------------------------------------------------------------------- REAL


def test_real_root(real_root: Path, helpers: Any) -> None:
    ds = NocsRoot(real_root, "Real/test")
    assert ds.flavour == "real"
    assert ds.frame_ids == ["Real/test/scene_1/0000", "Real/test/scene_1/0001"]
    np.testing.assert_array_equal(ds.intrinsics, REAL_INTRINSICS)
    norm = float(np.linalg.norm(MUG_DIMS))
    for i, seed in enumerate((11, 12)):
        (mug,) = ds[i].instances
        assert mug.synset is None and mug.model_id == "mug_test_norm"
        assert mug.scale == pytest.approx(norm, rel=1e-6)  # held fixed, from the .txt
        np.testing.assert_allclose(mug.size, MUG_DIMS / norm, rtol=1e-6)
        _check_pose(helpers, mug, _mug_box(helpers, seed))


def test_real_with_camera_intrinsics_is_worse(real_root: Path) -> None:
    """The flavour's intrinsics matter: the check above could not pass with the wrong K."""
    mug = NocsRoot(real_root, "Real/test", intrinsics=CAMERA_INTRINSICS)[0].instances[0]
    assert np.linalg.norm(mug.translation - np.array([0.02, 0.03, 0.7])) > 0.002


def test_load_canonical_points(real_root: Path, camera_root: Path) -> None:
    ds = NocsRoot(real_root, "Real/test")
    mug = ds[0].instances[0]
    pts = ds.load_canonical_points(mug, 500, np.random.default_rng(0))
    assert pts.shape == (500, 3)
    half = MUG_DIMS / np.linalg.norm(MUG_DIMS) / 2
    assert np.all(np.abs(pts) <= half + 1e-9)
    # On the surface: every point touches one face of the box.
    assert np.all(np.max(np.abs(pts) / half, axis=1) > 1 - 1e-9)
    again = ds.load_canonical_points(mug, 500, np.random.default_rng(0))
    np.testing.assert_array_equal(pts, again)
    assert ds.models is not None and ds.models.mesh.cache_info().hits >= 1
    cam = NocsRoot(camera_root, "CAMERA/train")
    bottle, can, _ = cam[0].instances
    assert cam.load_canonical_points(bottle, 10).shape == (10, 3)
    with pytest.raises(ScenegraspError, match="no model for instance 2"):
        cam.load_canonical_points(can, 10)


def test_root_pickles(real_root: Path) -> None:
    """DataLoader workers started with "spawn" pickle the dataset (mesh cache included)."""
    ds = NocsRoot(real_root, "Real/test")
    mug = ds[0].instances[0]
    ds.load_canonical_points(mug, 5)
    clone = pickle.loads(pickle.dumps(ds))
    assert clone.frame_ids == ds.frame_ids
    np.testing.assert_array_equal(clone[1].instances[0].rotation, ds[1].instances[0].rotation)
    np.testing.assert_array_equal(
        clone.load_canonical_points(mug, 5), ds.load_canonical_points(mug, 5)
    )


# ---------------------------------------------------------------------------- ours


def test_ours_root_reads_labels(tmp_path: Path, helpers: Any) -> None:
    K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng(21)
    box = helpers.Box(1, helpers.random_rotation(rng), np.array([0.0, 0.0, 0.8]), 0.25, BOTTLE_SIZE)
    inst = NocsInstance(
        1, 1, "bottle_a", "02876657", box.rotation, box.translation, box.scale, box.size
    )
    frame = _frame(helpers, [box], [inst], K)
    write_frame(frame, tmp_path / "train" / "00000" / "0000")
    ds = NocsRoot(tmp_path, "train")
    assert ds.flavour == "ours" and ds.intrinsics is None
    got = ds[0]
    np.testing.assert_array_equal(got.intrinsics, K)
    (read,) = got.instances
    np.testing.assert_array_equal(read.rotation, box.rotation)
    assert read.scale == box.scale and "pose_fit" not in read.extra
    with pytest.raises(ScenegraspError, match="no obj_models"):
        ds.load_canonical_points(read, 5)
    assert NocsRoot(tmp_path, "train", flavour="camera").flavour == "camera"


def test_pose_recovery_for_ours_without_pose(tmp_path: Path, helpers: Any) -> None:
    rot = helpers.random_rotation(np.random.default_rng(4))
    box = helpers.Box(1, rot, np.array([0.0, 0.0, 0.7]), 0.2, CAN_SIZE)
    frame = _frame(helpers, [box], [NocsInstance(1, 4, "can_b", "02946921")], CAMERA_INTRINSICS)
    write_frame(frame, tmp_path / "val" / "s0" / "0007")
    got = NocsRoot(tmp_path, "val")[0]
    assert got.frame_id == "val/s0/0007"
    _check_pose(helpers, got.instances[0], box)
