"""Bad data inputs get one line naming the file or argument, the problem and the fix.

Entry points, one table of :class:`Case` rows each: :class:`~scenegrasp.nocs.root.NocsRoot`
(index and every frame read, on a copy of a tiny generated root with one frame corrupted),
:meth:`~scenegrasp.inference.predictor.Predictor.predict` (the tiny trained checkpoints of
``tests/conftest.py``), :func:`~scenegrasp.objects.mesh_io.import_mesh`, and the CLI
(``scenegrasp eval`` / ``scenegrasp predict`` in-process). Rows with ``names=()`` are inputs
accepted by design; their ``check`` asserts the result is right.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import trimesh

from scenegrasp.inference.predictor import InputError, Predictor
from scenegrasp.nocs.io import NocsFormatError, frame_files, read_frame, write_frame
from scenegrasp.nocs.root import NocsRoot
from scenegrasp.objects.mesh_io import MeshFileNotFoundError, MeshInputError, import_mesh

from .conftest import assert_cli_refused, assert_one_line_error

FIRST, SECOND = "test/00000/0000", "test/00000/0001"  # the two frames of the tiny test split


@dataclass(frozen=True)
class Case:
    """One input: how to make it, what the error must name (``()``: accepted, see ``check``)."""

    id: str
    make: Callable[..., Any]
    names: tuple[str, ...] = ()
    error: type[BaseException] | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)
    check: Callable[..., None] | None = None


def _params(cases: list[Case]) -> list[Any]:
    return [pytest.param(c, id=c.id) for c in cases]


# --------------------------------------------------------------------------------------------
# NocsRoot: a copy of a tiny generated root (1 test scene, 2 frames at 160x128)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scene_root(make_scene_root) -> Path:
    return make_scene_root(
        "bad_data_inputs", "scenes.splits={train: 0, val: 0, test: 1}",
        "scenes.config.intrinsics.height=128", "scenes.config.intrinsics.cy=63.5",
    )  # fmt: skip


def _files(root: Path, frame: str = SECOND) -> dict[str, Path]:
    files = frame_files(root / frame)
    files["grasps"] = root / f"{frame}_grasps.npz"
    return files


def _png(path: Path, image: np.ndarray) -> None:
    assert cv2.imwrite(str(path), image)


def _read_png(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert image is not None, path
    return image


def _keep_only_color(root: Path) -> None:
    for kind, path in _files(root).items():
        if kind != "color":
            path.unlink()


def _remove(kind: str, frame: str = SECOND) -> Callable[[Path], None]:
    return lambda root: _files(root, frame)[kind].unlink()


def _remove_everywhere(kind: str) -> Callable[[Path], None]:
    def make(root: Path) -> None:
        for frame in (FIRST, SECOND):
            _files(root, frame)[kind].unlink()

    return make


def _label_intrinsics(i: int, j: int, value: float) -> Callable[[Path], None]:
    def make(root: Path) -> None:
        path = _files(root, FIRST)["label"]
        data = json.loads(path.read_text())
        data["intrinsics"][i][j] = value
        path.write_text(json.dumps(data))  # json writes NaN as NaN, which it also reads

    return make


def _crop(kinds: tuple[str, ...], rows: int = 8) -> Callable[[Path], None]:
    """Cut the last ``rows`` rows off the first frame's ``kinds`` images."""

    def make(root: Path) -> None:
        for kind in kinds:
            path = _files(root, FIRST)[kind]
            _png(path, np.ascontiguousarray(_read_png(path)[:-rows]))

    return make


def _depth_png(make_depth: Callable[[np.ndarray], np.ndarray]) -> Callable[[Path], None]:
    def make(root: Path) -> None:
        path = _files(root, FIRST)["depth"]
        _png(path, make_depth(_read_png(path)))

    return make


def _as_camera_layout(root: Path) -> None:
    """Rewrite the split as NOCS CAMERA would ship it: CAMERA/train, bgr8 depth, no labels,
    no clean depth or grasps."""
    for frame_id in (FIRST, SECOND):
        frame = read_frame(root / frame_id)
        frame.depth_clean = None
        write_frame(frame, root / "CAMERA" / "train" / frame_id.split("/", 1)[1],
                    depth_encoding="bgr8", write_label=False)  # fmt: skip


def _camera_without_coord(root: Path) -> None:
    _as_camera_layout(root)
    frame_files(root / "CAMERA" / "train" / "00000" / "0001")["coord"].unlink()


def _camera_without_any_coord(root: Path) -> None:
    _as_camera_layout(root)
    for path in (root / "CAMERA" / "train").glob("*/*_coord.png"):
        path.unlink()


def _good_root(root: NocsRoot) -> None:
    assert root.flavour == "ours" and root.frame_ids == [FIRST, SECOND]
    assert root.image_size == (128, 160)
    for i in range(len(root)):
        frame = root[i]
        assert frame.shape == (128, 160) and frame.depth.max() > 0
        assert frame.instances and all(inst.has_pose for inst in frame.instances)
        assert frame.intrinsics[1, 2] == 63.5


def _no_grasps_root(root: NocsRoot) -> None:
    assert len(root) == 2 and root[1].frame_id == SECOND


def _camera_root_without_poses(root: NocsRoot) -> None:
    assert root.flavour == "camera" and len(root) == 2
    frame = root[0]
    assert frame.coord is None and not any(inst.has_pose for inst in frame.instances)


K_TINY = [[144.4, 0.0, 79.5], [0.0, 144.4, 63.5], [0.0, 0.0, 1.0]]
CAMERA = {"split": "CAMERA/train", "intrinsics": np.array(K_TINY)}

# fmt: off
NOCS_ROOT_CASES = [
    # A frame with some of its files but not all: named, never dropped from the split.
    Case("missing color", _remove("color"), ("0001_color.png", "missing", "color file", SECOND,
                                             "restore it")),
    Case("missing depth", _remove("depth"), ("0001_depth.png", "missing", "depth file")),
    Case("missing mask", _remove("mask"), ("0001_mask.png", "missing", "mask file")),
    Case("missing meta", _remove("meta"), ("0001_meta.txt", "missing", "meta file")),
    Case("missing label (ours)", _remove("label"), ("0001_label.json", "missing", "flavour ours")),
    Case("missing coord (ours: optional, but in every frame or none)", _remove("coord"),
         ("0001_coord.png", "missing", "1 of the 2 frames", "every frame or in none")),
    Case("missing grasps of one frame", _remove("grasps"),
         ("0001_grasps.npz", "missing", "every frame or in none")),
    Case("only the color file is left", _keep_only_color,
         ("0001_depth.png", "missing", "which has _color.png")),
    Case("camera flavour frame without its NOCS map", _camera_without_coord,
         ("0001_coord.png", "missing", "recovers the poses", "recover_poses=False"),
         kwargs=CAMERA),
    # label.json intrinsics
    Case("label fx NaN", _label_intrinsics(0, 0, float("nan")),
         ("0000_label.json", "intrinsics[0][0] (fx)", "NaN")),
    Case("label fx zero", _label_intrinsics(0, 0, 0.0),
         ("0000_label.json", "positive focal", "fx=0", "intrinsics[0][0]")),
    Case("label fy negative", _label_intrinsics(1, 1, -144.4),
         ("0000_label.json", "positive focal", "fy=-144.4", "intrinsics[1][1]")),
    Case("label principal point outside the image", _label_intrinsics(0, 2, 5000.0),
         ("0000_label.json", "principal point", "intrinsics[0][2]", "5000", "160x128")),
    # image sizes: colour vs depth vs mask vs the camera's
    Case("depth smaller than colour", _crop(("depth",)),
         ("0000_depth.png", "160x120", "0000_color.png", "160x128")),
    Case("mask smaller than colour", _crop(("mask",)),
         ("0000_mask.png", "160x120", "160x128")),
    Case("every image smaller than the camera's", _crop(("color", "depth", "mask", "coord",
                                                          "depth_clean")),
         ("0000_color.png", "160x120", "160x128", "manifest.json")),
    Case("camera flavour at another size without intrinsics=", _as_camera_layout,
         ("0000_color.png", "160x128", "640x480", "pass intrinsics="),
         kwargs={"split": "CAMERA/train"}),
    # depth values
    Case("all-zero depth", _depth_png(np.zeros_like),
         ("0000_depth.png", "all zero", "check the units")),
    Case("depth in metres in a millimetre file", _depth_png(lambda d: (d > 0).astype(np.uint16)),
         ("0000_depth.png", "looks like metres")),
    # arguments
    Case("intrinsics= with a zero focal length", lambda root: None,
         ("intrinsics", "positive focal"), error=ValueError,
         kwargs={"split": "test", "intrinsics": np.diag([0.0, 144.4, 1.0])}),
    # accepted by design
    Case("good root", lambda root: None, check=_good_root),
    Case("no frame has grasps (optional file)", _remove_everywhere("grasps"),
         check=_no_grasps_root),
    Case("camera flavour without NOCS maps, recover_poses=False", _camera_without_any_coord,
         kwargs={**CAMERA, "recover_poses": False}, check=_camera_root_without_poses),
]
# fmt: on


def _open_and_read(root: Path, kwargs: dict[str, Any]) -> NocsRoot:
    kwargs = dict(kwargs)
    dataset = NocsRoot(root, kwargs.pop("split", "test"), **kwargs)
    for i in range(len(dataset)):
        dataset[i]
    return dataset


@pytest.mark.parametrize("case", _params(NOCS_ROOT_CASES))
def test_nocs_root(case: Case, scene_root: Path, tmp_path: Path) -> None:
    root = Path(shutil.copytree(scene_root, tmp_path / "root"))
    case.make(root)
    if not case.names:
        dataset = _open_and_read(root, case.kwargs)
        assert case.check is not None
        case.check(dataset)
        return
    with pytest.raises(case.error or NocsFormatError) as info:
        _open_and_read(root, case.kwargs)
    assert_one_line_error(info.value, case.names)


# --------------------------------------------------------------------------------------------
# Predictor.predict on the tiny trained checkpoints (160x128)
# --------------------------------------------------------------------------------------------


def _with_nan(rgb: np.ndarray) -> np.ndarray:
    out = rgb.astype(np.float32) / 255.0
    out[3, 4, 1] = np.nan
    return out


def _intrinsics(i: int, j: int, value: float) -> Callable[[np.ndarray], np.ndarray]:
    def make(K: np.ndarray) -> np.ndarray:
        K = K.copy()
        K[i, j] = value
        return K

    return make


def _same(a: list[Any], b: list[Any]) -> None:
    assert a and len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.class_id == y.class_id
        np.testing.assert_allclose(x.translation, y.translation, atol=1e-5)


def _mm(depth: np.ndarray) -> np.ndarray:
    return np.round(depth * 1000.0).astype(np.uint16)


def _far_background(depth: np.ndarray) -> np.ndarray:
    out = depth.copy()
    out[:4] = 30.0  # a few far readings (a window): legitimate metres, the median stays ~1 m
    return out


def _check_mm(predictor: Predictor, frame: Any, objects: list[Any]) -> None:
    _same(objects, predictor.predict(frame.color, frame.depth, frame.intrinsics))


def _check_far(predictor: Predictor, frame: Any, objects: list[Any]) -> None:
    assert objects and all(np.isfinite(o.translation).all() for o in objects)


# make(rgb, depth, K) -> (rgb, depth, K)
# fmt: off
PREDICT_CASES = [
    Case("empty 0x0 image", lambda c, d, K: (c[:0, :0], d[:0, :0], K), ("rgb", "empty image")),
    Case("rgb and depth of different sizes", lambda c, d, K: (c, d[:64], K),
         ("rgb", "depth", "(128, 160)", "(64, 160)", "same size")),
    Case("rgba image", lambda c, d, K: (np.dstack([c, c[..., :1]]), d, K),
         ("rgb", "(H, W, 3)", "(128, 160, 4)")),
    Case("grey image", lambda c, d, K: (c[..., 0], d, K), ("rgb", "(H, W, 3)")),
    Case("int64 rgb", lambda c, d, K: (c.astype(np.int64), d, K), ("rgb", "uint8", "int64")),
    Case("NaN in a float rgb", lambda c, d, K: (_with_nan(c), d, K), ("rgb", "NaN")),
    Case("float rgb in 0-255", lambda c, d, K: (c.astype(np.float32), d, K),
         ("rgb", "[0, 1]", "uint8")),
    Case("all-zero float depth", lambda c, d, K: (c, np.zeros_like(d), K),
         ("depth", "all zero", "check the units")),
    Case("all-zero uint16 depth", lambda c, d, K: (c, np.zeros(d.shape, np.uint16), K),
         ("depth", "all zero", "check the units")),
    Case("all-NaN depth", lambda c, d, K: (c, np.full_like(d, np.nan), K), ("depth", "NaN")),
    Case("negative depth", lambda c, d, K: (c, d - 5.0, K), ("depth", "negative", "use 0")),
    Case("millimetres given as float metres", lambda c, d, K: (c, _mm(d).astype(np.float32), K),
         ("depth", "looks like millimetres", "divide by 1000")),
    Case("metres given as uint16 millimetres", lambda c, d, K: (c, np.ceil(d).astype(np.uint16), K),
         ("depth", "looks like metres", "multiply by 1000")),
    Case("int32 depth", lambda c, d, K: (c, _mm(d).astype(np.int32), K), ("depth", "int32")),
    Case("depth with 2 channels", lambda c, d, K: (c, np.dstack([d, d]), K),
         ("depth", "(H, W)")),
    Case("principal point outside the image", lambda c, d, K: (c, d, _intrinsics(0, 2, 5000.0)(K)),
         ("intrinsics", "principal point", "5000", "160x128")),
    Case("principal point above the image", lambda c, d, K: (c, d, _intrinsics(1, 2, -40.0)(K)),
         ("intrinsics", "principal point", "-40")),
    Case("NaN focal length", lambda c, d, K: (c, d, _intrinsics(0, 0, np.nan)(K)),
         ("intrinsics", "NaN", "fx")),
    Case("zero focal length", lambda c, d, K: (c, d, _intrinsics(1, 1, 0.0)(K)),
         ("intrinsics", "positive focal", "fy=0")),
    Case("K not a pinhole matrix", lambda c, d, K: (c, d, _intrinsics(2, 2, 0.0)(K)),
         ("intrinsics", "last row")),
    Case("K of the wrong shape", lambda c, d, K: (c, d, K[:2]), ("intrinsics", "(3, 3)")),
    # accepted by design
    Case("uint16 millimetres (the dtype is the unit setting)",
         lambda c, d, K: (c, _mm(d), K), check=_check_mm),
    Case("float metres with far readings", lambda c, d, K: (c, _far_background(d), K),
         check=_check_far),
]
# fmt: on


@pytest.mark.parametrize("case", _params(PREDICT_CASES))
def test_predictor_predict(case: Case, tiny_predictor: Predictor, tiny_frame: Any) -> None:
    predictor, frame = tiny_predictor, tiny_frame
    rgb, depth, K = case.make(frame.color, frame.depth, frame.intrinsics)
    if not case.names:
        assert case.check is not None
        case.check(predictor, frame, predictor.predict(rgb, depth, K))
        return
    with pytest.raises(InputError) as info:
        predictor.predict(rgb, depth, K)
    assert_one_line_error(info.value, case.names)


# --------------------------------------------------------------------------------------------
# import_mesh
# --------------------------------------------------------------------------------------------


def _write(name: str, content: bytes | str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        path = folder / name
        if isinstance(content, str):
            path.write_text(content)
        else:
            path.write_bytes(content)
        return path

    return make


def _box(name: str = "box.obj", extents: tuple[float, ...] = (1.0, 1.0, 1.0)):
    def make(folder: Path) -> Path:
        path = folder / name
        trimesh.creation.box(extents=extents).export(path)
        return path

    return make


def _long_z_box(mesh: Any) -> None:
    lo, hi = mesh.mesh.bounds
    assert np.linalg.norm(hi - lo) == pytest.approx(1.0)
    extents = hi - lo
    assert extents[1] > 2 * extents[0] and mesh.category == "bottle"


_TETRA = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"

# fmt: off
MESH_CASES = [
    Case("missing file", lambda folder: folder / "nope.obj", ("nope.obj", "not found"),
         error=MeshFileNotFoundError),
    Case("empty file", _write("empty.obj", b""), ("empty.obj", "empty", "export the mesh")),
    Case("unknown extension", _write("model.fbx", "x"), ("model.fbx", "'.fbx'", ".obj, .ply")),
    Case("corrupt ply", _write("bad.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex "
                                          b"100\nproperty float x\nend_header\n\x00\x01"),
         ("bad.ply", "could not read mesh", "export the mesh again")),
    Case("corrupt glb", _write("bad.glb", b"glTF\x02\x00\x00\x00garbage"),
         ("bad.glb", "could not read mesh")),
    Case("binary garbage as obj", _write("bad.obj", b"\x00\xff\xfe garbage \x89PNG"),
         ("bad.obj", "no triangle faces")),
    Case("NaN vertex", _write("nan.obj", _TETRA.replace("v 1 0 0", "v nan 0 0")),
         ("nan.obj", "NaN", "vertex")),
    Case("zero faces", _write("cloud.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
         ("cloud.obj", "no triangle faces")),
    Case("face index out of range", _write("idx.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"),
         ("idx.obj", "could not read mesh")),
    Case("bad up_axis", _box(), ("box.obj", "up_axis", "'w'", "x, y, z"), kwargs={"up_axis": "w"}),
    Case("front_axis parallel to up_axis", _box(), ("box.obj", "front_axis", "perpendicular"),
         kwargs={"up_axis": "z", "front_axis": "-z"}),
    Case("unknown category", _box(), ("box.obj", "category", "teapot", "bottle, bowl"),
         kwargs={"category": "teapot"}),
    Case("category not a string", _box(), ("box.obj", "category", "None"),
         kwargs={"category": None}),
    Case("bad repair value", _box(), ("box.obj", "repair", "'maybe'"), kwargs={"repair": "maybe"}),
    Case("degenerate mesh (a point)", _write("point.obj", "v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n"),
         ("point.obj",), kwargs={"repair": False}),
    # accepted by design
    Case("z-up box", _box("tall.obj", (0.2, 0.2, 1.0)), kwargs={"up_axis": "z"},
         check=_long_z_box),
]
# fmt: on


@pytest.mark.parametrize("case", _params(MESH_CASES))
def test_import_mesh(case: Case, tmp_path: Path) -> None:
    path = case.make(tmp_path)
    kwargs = {"category": "bottle", **case.kwargs}
    if not case.names:
        assert case.check is not None
        case.check(import_mesh(path, **kwargs))
        return
    with pytest.raises(case.error or MeshInputError) as info:
        import_mesh(path, **kwargs)
    assert_one_line_error(info.value, case.names)


# --------------------------------------------------------------------------------------------
# Through the CLI: exit 1, one line, no traceback
# --------------------------------------------------------------------------------------------


@pytest.fixture
def frame_files_on_disk(checkpoints, tiny_frame, tmp_path: Path) -> dict[str, str]:
    """The checkpoints' frame as rgb.png + depth .npy files (float metres and uint16 mm)."""
    frame = tiny_frame
    cv2.imwrite(str(tmp_path / "rgb.png"), frame.color[..., ::-1])
    np.save(tmp_path / "depth_m.npy", frame.depth)
    np.save(tmp_path / "depth_mm.npy", _mm(frame.depth))
    np.save(tmp_path / "depth_zero.npy", np.zeros_like(frame.depth))
    return {
        "scene": f"scene_checkpoint={checkpoints['scene']}",
        "rgb": f"rgb={tmp_path / 'rgb.png'}",
        "m": f"depth={tmp_path / 'depth_m.npy'}",
        "mm": f"depth={tmp_path / 'depth_mm.npy'}",
        "zero": f"depth={tmp_path / 'depth_zero.npy'}",
        "frame": f"frame={checkpoints['frame']}",
    }


GOOD_K = "intrinsics=[144.4,144.4,79.5,63.5]"

# make(files, the root missing a colour file, tmp_path) -> the arguments after "scenegrasp"
# fmt: off
CLI_CASES = [
    Case("predict: principal point outside the image",
         lambda f, root, tmp: ["predict", f["scene"], f["rgb"], f["m"],
                         "intrinsics=[144.4,144.4,5000,63.5]"],
         ("intrinsics", "principal point", "5000", "160x128")),
    Case("predict frame=: intrinsics with a zero focal length",
         lambda f, root, tmp: ["predict", f["scene"], f["frame"], "intrinsics=[0,144.4,79.5,63.5]"],
         ("intrinsics", "positive focal", "fx=0")),
    Case("predict: an all-zero depth file",
         lambda f, root, tmp: ["predict", f["scene"], f["rgb"], f["zero"], GOOD_K],
         ("depth_zero.npy", "all zero", "check the units")),
    Case("eval: a frame missing its colour file", lambda f, root, tmp: ["eval", "predictions=oracle",
         f"root={root}", "split=test", "grasps.enabled=false"],
         ("0001_color.png", "missing", "color file")),
    # accepted by design: uint16 millimetres in a .npy
    Case("predict: depth as uint16 millimetres",
         lambda f, root, tmp: ["predict", f["scene"], f["rgb"], f["mm"], GOOD_K, "glb=false",
                         "heatmap_threshold=0.0", f"out_dir={tmp / 'out'}"]),
]
# fmt: on


@pytest.mark.parametrize("case", _params(CLI_CASES))
def test_cli(case: Case, run_cli, frame_files_on_disk, scene_root: Path, tmp_path: Path) -> None:
    root = Path(shutil.copytree(scene_root, tmp_path / "root"))
    _remove("color")(root)
    outcome = run_cli(*case.make(frame_files_on_disk, root, tmp_path))
    if not case.names:
        assert outcome.code == 0, outcome.text[-3000:]
        summary = json.loads((tmp_path / "out" / "predictions.json").read_text())
        assert summary["num_objects"] > 0
        return
    assert_cli_refused(outcome, 1, case.names)
