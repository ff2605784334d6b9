"""Bad files (issue 13, section 3): checkpoints, prediction sets, predict's colour and depth files.

Every case builds its file in ``tmp_path`` (the good checkpoints are the session's tiny trained
ones, :func:`tests.unit.conftest.checkpoints`) and asserts the project's own error with one
line naming the file and the problem (or, for the CLI, exit 1 and no traceback); the
accepted-by-design rows assert the result instead. One table per entry point:

* ``CHECKPOINT_CASES``: :func:`load_scene_net` and :func:`load_shapegrasp_checkpoint`;
* ``STAGE_CASES``: a checkpoint of the other stage, through the library loaders;
* ``CLI_CASES``: ``scenegrasp predict / export / embed objects / eval`` with a bad checkpoint,
  colour or depth file, or prediction set;
* ``PREDICTION_CASES``: :func:`load_predictions` (truncated, garbage, members, pickles, zip
  bombs, sizes that lie);
* ``DEPTH_CASES`` / ``RGB_CASES``: :func:`load_inputs` of ``scenegrasp predict``.
"""

from __future__ import annotations

import io
import pickle
import tracemalloc
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from scenegrasp.inference.predictor import InputError, Predictor
from scenegrasp.models.scene_module import load_scene_net
from scenegrasp.models.shape_grasp_module import load_shapegrasp_checkpoint
from scenegrasp.predictions import (
    FramePrediction,
    Grasps,
    PredictedObject,
    PredictionFormatError,
    PredictionSet,
    load_predictions,
)
from scenegrasp.tasks.predict import load_inputs
from scenegrasp.utils.checkpoint_io import CheckpointError

from .conftest import assert_cli_refused, assert_one_line_error

MARKER = "EXPLOITED"  # what a malicious pickle would create next to itself when loaded


class _Exploit:
    """Unpickled, it creates ``MARKER`` (``open(path, "w")``): no shell, no network."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self) -> tuple[Any, ...]:
        return (open, (self.marker, "w"))


def _ckpt(ckpts: dict, stage: str) -> dict:
    return torch.load(ckpts[stage], map_location="cpu", weights_only=True)


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _torch_save(path: Path, obj: Any, **kwargs: Any) -> Path:
    torch.save(obj, path, **kwargs)
    return path


# --------------------------------------------------------------------------------------------
# Checkpoints through the library loaders
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    id: str
    make: Callable[[Path, dict], Path]  # (tmp_path, checkpoints) -> the bad file
    says: tuple[str, ...]  # what the one line holds besides the file's name


def _half(tmp: Path, c: dict) -> Path:
    data = Path(c["scene"]).read_bytes()
    return _write(tmp / "truncated.ckpt", data[: len(data) // 2])


def _pickle_exploit(protocol: int) -> Callable[[Path, dict], Path]:
    def make(tmp: Path, c: dict) -> Path:
        return _write(
            tmp / f"exploit{protocol}.ckpt", pickle.dumps(_Exploit(tmp / MARKER), protocol)
        )

    return make


def _npz_as_ckpt(tmp: Path, c: dict) -> Path:
    buf = io.BytesIO()
    np.savez(buf, weights=np.zeros(3))
    return _write(tmp / "arrays.ckpt", buf.getvalue())


def _no_entry(tmp: Path, c: dict) -> Path:
    """A Lightning-shaped dict with no scenegrasp entry, config or weights of ours."""
    return _torch_save(tmp / "foreign.ckpt", {"state_dict": {"layer.weight": torch.zeros(2)},
                                              "epoch": 3})  # fmt: skip


CHECKPOINT_CASES = [
    Case("truncated", _half, ("truncated or corrupt", "expected a .ckpt")),
    Case(
        "garbage-bytes",
        lambda t, c: _write(t / "garbage.ckpt", np.random.default_rng(0).bytes(4096)),
        ("not a torch checkpoint", "expected a .ckpt"),
    ),
    Case("empty", lambda t, c: _write(t / "empty.ckpt", b""), ("empty (0 bytes)",)),
    Case(
        "text-file",
        lambda t, c: _write(t / "notes.ckpt", b"model: stage1\nlr: 0.001\n"),
        ("is a text file", "expected a .ckpt"),
    ),
    Case("a-folder", lambda t, c: (t / "run.ckpt").mkdir() or t / "run.ckpt", ("is a folder",)),
    Case("missing", lambda t, c: t / "absent.ckpt", ("not found",)),
    Case(
        "torch-file-no-state-dict",
        lambda t, c: _torch_save(t / "dict.ckpt", {"foo": 1}),
        ("not a Lightning checkpoint", "no 'state_dict'"),
    ),
    Case(
        "bare-state-dict",
        lambda t, c: _torch_save(t / "bare.ckpt", _ckpt(c, "scene")["state_dict"]),
        ("not a Lightning checkpoint", "bare model.state_dict()"),
    ),
    Case("a-list", lambda t, c: _torch_save(t / "list.ckpt", [1, 2, 3]), ("holds a list",)),
    Case(
        "state-dict-not-tensors",
        lambda t, c: _torch_save(t / "ints.ckpt", {"state_dict": {"a": 1}}),
        ("not a mapping of names to tensors",),
    ),
    Case("no-scenegrasp-entry", _no_entry, ("no 'scenegrasp' entry", "not a checkpoint written")),
    Case("npz-not-torch", _npz_as_ckpt, ("zip archive but not a torch checkpoint",)),
    Case("malicious-pickle-proto2", _pickle_exploit(2), ("refused", "would call", "open")),
    Case("malicious-pickle-proto5", _pickle_exploit(5), ("refused", "would call", "open")),
    Case(
        "malicious-torch-zip",
        lambda t, c: _torch_save(
            t / "zip_exploit.ckpt", {"state_dict": {}, "x": _Exploit(t / MARKER)}
        ),
        ("refused", "torch file", "never runs code"),
    ),
]


@pytest.fixture
def bad_file(tmp_path, checkpoints) -> Callable[[Case], Path]:
    def build(case: Case) -> Path:
        return case.make(tmp_path, checkpoints)

    return build


def _refused_checkpoint(load: Callable[[Path], Any], case: Case, path: Path) -> None:
    with pytest.raises(CheckpointError) as err:
        load(path)
    assert_one_line_error(err.value, [path.name, *case.says])
    assert isinstance(err.value, ValueError)  # callers catching ValueError still do
    assert not (path.parent / MARKER).exists(), "a pickle ran code on load"


@pytest.mark.parametrize("case", CHECKPOINT_CASES, ids=lambda c: c.id)
def test_stage2_loader_refuses_bad_checkpoint_files(case, bad_file):
    _refused_checkpoint(load_scene_net, case, bad_file(case))


@pytest.mark.parametrize("case", CHECKPOINT_CASES, ids=lambda c: c.id)
def test_stage1_loader_refuses_bad_checkpoint_files(case, bad_file):
    _refused_checkpoint(load_shapegrasp_checkpoint, case, bad_file(case))


def test_the_exploit_is_real_so_its_refusal_means_something(tmp_path):
    """The payload does run when unpickled by plain ``pickle`` (so the loaders' refusal, and
    the absent marker, are meaningful)."""
    data = pickle.dumps(_Exploit(tmp_path / MARKER), 2)
    pickle.loads(data)  # trusted here: the test's own payload
    assert (tmp_path / MARKER).exists()


# --------------------------------------------------------------------------------------------
# A checkpoint of the other stage; and the accepted ones
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StageCase:
    id: str
    load: Callable[[dict], Any]
    file: str  # the checkpoint named: "shape" or "scene"
    says: tuple[str, ...]


STAGE_CASES = [
    StageCase("stage1-into-load_scene_net", lambda c: load_scene_net(c["shape"]), "shape",
              ("is a stage-1 shape-grasp checkpoint", "pass it as shape_checkpoint")),
    StageCase("stage2-into-load_shapegrasp_checkpoint",
              lambda c: load_shapegrasp_checkpoint(c["scene"]), "scene",
              ("is a stage-2 scene", "pass it as scene_checkpoint")),
    StageCase("stage1-as-Predictor-scene_ckpt",
              lambda c: Predictor.from_checkpoint(c["shape"], c["shape"]), "shape",
              ("is a stage-1 shape-grasp checkpoint", "pass it as shape_checkpoint")),
    StageCase("stage2-as-Predictor-shape_ckpt",
              lambda c: Predictor.from_checkpoint(c["scene"], c["scene"]), "scene",
              ("is a stage-2 scene", "give a stage-1 checkpoint here", "trained on")),
]  # fmt: skip


@pytest.mark.parametrize("case", STAGE_CASES, ids=lambda c: c.id)
def test_a_checkpoint_of_the_other_stage_says_which_it_is(case, checkpoints):
    with pytest.raises(CheckpointError) as err:
        case.load(checkpoints)
    message = assert_one_line_error(err.value, [Path(checkpoints[case.file]).name, *case.says])
    assert "unknown fields" not in message


def _legacy_format(tmp: Path, c: dict) -> Path:
    return _torch_save(tmp / "legacy.ckpt", _ckpt(c, "scene"), _use_new_zipfile_serialization=False)


def _stage1_without_kind(tmp: Path, c: dict) -> Path:
    ckpt = _ckpt(c, "shape")
    ckpt["scenegrasp"].pop("kind", None)  # written before the entry had a kind
    return _torch_save(tmp / "old_stage1.ckpt", ckpt)


ACCEPTED_CHECKPOINTS = [
    ("stage2-as-trained", lambda t, c: Path(c["scene"]), "scene"),
    ("stage1-as-trained", lambda t, c: Path(c["shape"]), "shape"),
    ("stage2-legacy-torch-format", _legacy_format, "scene"),
    ("stage1-entry-without-kind", _stage1_without_kind, "shape"),
]


@pytest.mark.parametrize(("make", "stage"), [a[1:] for a in ACCEPTED_CHECKPOINTS],
                         ids=[a[0] for a in ACCEPTED_CHECKPOINTS])  # fmt: skip
def test_good_checkpoints_still_load_with_their_weights(make, stage, tmp_path, checkpoints):
    path = make(tmp_path, checkpoints)
    saved = _ckpt(checkpoints, stage)["state_dict"]
    if stage == "scene":
        model: torch.nn.Module = load_scene_net(path)[0]
        prefix = "net."
    else:
        model = load_shapegrasp_checkpoint(path).model
        prefix = "model."
    state = model.state_dict()
    assert state and set(state) == {k[len(prefix) :] for k in saved}
    for name, value in state.items():
        assert torch.equal(value, saved[prefix + name]), name


# --------------------------------------------------------------------------------------------
# Through the CLI
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CliCase:
    id: str
    args: Callable[[Path, dict], list[str]]  # (tmp_path, checkpoints) -> argv; files in tmp_path
    names: Callable[[Path, dict], list[str]]  # what the one line holds
    code: int = 1


K = "intrinsics=[144.4,144.4,79.5,63.5]"
TEXT = b"model:\n  lr: 0.001\n"


def _frame(c: dict) -> str:
    return f"frame={c['frame']}"


def _depth_ok(tmp: Path) -> Path:
    path = tmp / "depth_ok.npy"
    np.save(path, np.full((128, 160), 0.7, np.float32))
    return path


def _bomb_predictions(tmp: Path) -> Path:
    return _bomb(tmp / "bomb.npz", _good_predictions(tmp / "small.npz"))


CLI_CASES = [
    CliCase("predict-truncated-scene_checkpoint",
            lambda t, c: ["predict", f"scene_checkpoint={_half(t, c)}", _frame(c)],
            lambda t, c: ["truncated.ckpt", "truncated or corrupt", "predict failed"]),
    CliCase("predict-malicious-scene_checkpoint",
            lambda t, c: ["predict", f"scene_checkpoint={_pickle_exploit(2)(t, c)}", _frame(c)],
            lambda t, c: ["exploit2.ckpt", "refused"]),
    CliCase("predict-stage1-as-scene_checkpoint",
            lambda t, c: ["predict", f"scene_checkpoint={c['shape']}", _frame(c)],
            lambda t, c: [Path(c["shape"]).name, "stage-1", "pass it as shape_checkpoint"]),
    CliCase("predict-stage2-as-shape_checkpoint",
            lambda t, c: ["predict", f"scene_checkpoint={c['scene']}",
                          f"shape_checkpoint={c['scene']}", _frame(c)],
            lambda t, c: [Path(c["scene"]).name, "stage-2", "pass it as scene_checkpoint"]),
    CliCase("export-stage1-as-scene_checkpoint",
            lambda t, c: ["export", f"scene_checkpoint={c['shape']}", f"out_dir={t / 'export'}"],
            lambda t, c: [Path(c["shape"]).name, "stage-1", "pass it as shape_checkpoint"]),
    CliCase("embed-objects-stage2-checkpoint",
            lambda t, c: ["embed", "objects", f"checkpoint={c['scene']}",
                          f"root={Path(c['frame']).parents[2]}", f"out={t / 'emb.npz'}"],
            lambda t, c: [Path(c["scene"]).name, "stage-2", "stage-1 shape-grasp checkpoint"]),
    CliCase("embed-objects-text-checkpoint",
            lambda t, c: ["embed", "objects", f"checkpoint={_write(t / 'cfg.ckpt', TEXT)}",
                          f"root={Path(c['frame']).parents[2]}"],
            lambda t, c: ["cfg.ckpt", "is a text file"]),
    CliCase("eval-run_dir-garbage-checkpoint",
            lambda t, c: ["eval", f"run_dir={c['run_dir']}",
                          f"checkpoint={_write(t / 'junk.ckpt', np.random.default_rng(3).bytes(65))}"],
            lambda t, c: ["junk.ckpt", "not a torch checkpoint", "expected a .ckpt"]),
    CliCase("eval-zip-bomb-predictions",
            lambda t, c: ["eval", f"predictions={_bomb_predictions(t)}",
                          f"root={Path(c['frame']).parents[2]}", "split=test"],
            lambda t, c: ["bomb.npz", "zip bomb", "refused before decompressing"]),
    CliCase("predict-rgb-not-an-image",
            lambda t, c: ["predict", f"scene_checkpoint={c['scene']}",
                          f"rgb={_write(t / 'photo.png', b'<html>not a png</html>')}",
                          f"depth={_depth_ok(t)}", K],
            lambda t, c: ["photo.png", "not a readable image", "expected a colour image"]),
    CliCase("predict-pickled-depth-npy",
            lambda t, c: ["predict", f"scene_checkpoint={c['scene']}",
                          f"rgb={_rgb_ok(t)}", f"depth={_pickled_depth(t)}", K],
            lambda t, c: ["pickled_depth.npy", "pickled Python objects", "refused"]),
]  # fmt: skip


@pytest.mark.parametrize("case", CLI_CASES, ids=lambda c: c.id)
def test_cli_refuses_bad_files_in_one_line(case, run_cli, tmp_path, checkpoints):
    work = tmp_path / "files"
    work.mkdir()
    outcome = run_cli(*case.args(work, checkpoints))
    assert_cli_refused(outcome, case.code, case.names(work, checkpoints))
    assert not (work / MARKER).exists()


# --------------------------------------------------------------------------------------------
# Prediction sets (load_predictions)
# --------------------------------------------------------------------------------------------


def _good_predictions(path: Path, compress: bool = False) -> Path:
    rng = np.random.default_rng(0)
    obj = PredictedObject(
        class_id=6, score=0.9, rotation=np.eye(3), translation=np.array([0.0, 0.0, 0.7]),
        scale=0.2, size=np.full(3, 0.5), points=rng.normal(size=(50, 3)),
        points_canonical=rng.uniform(-0.5, 0.5, (20, 3)),
        grasps=Grasps(np.tile(np.eye(4), (4, 1, 1)), np.full(4, 0.05), np.full(4, 0.8)),
    )  # fmt: skip
    frames = [FramePrediction("test/00000/0000", [obj]), FramePrediction("test/00000/0001")]
    return PredictionSet.from_frames(frames, method="m").save(path, compress=compress)


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def _zip(path: Path, members: dict[str, bytes], method: int = zipfile.ZIP_STORED) -> Path:
    with zipfile.ZipFile(path, "w", method) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=True)
    return buf.getvalue()


def _npy_header(shape: tuple[int, ...], descr: str = "<f4") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False,
                                               "shape": shape})  # fmt: skip
    return buf.getvalue()


def _bomb(path: Path, good: Path) -> Path:
    """``good``'s members, and a deflated ``points.npy`` of 200 MiB of zeros (~200 KB)."""
    rows = (200 << 20) // 12
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in _members(good).items():
            if name != "points.npy":
                zf.writestr(name, data)
        with zf.open("points.npy", "w") as fh:
            fh.write(_npy_header((rows, 3)))
            left, chunk = rows * 12, bytes(1 << 20)
            while left:
                fh.write(chunk[: min(left, len(chunk))])
                left -= min(left, len(chunk))
    return path


def _with_member(good: Path, path: Path, name: str, data: bytes) -> Path:
    return _zip(path, {**_members(good), name: data})


def _header_lies(tmp: Path, good: Path) -> Path:
    """``points.npy`` whose header claims 10^9 rows (12 GB) over 600 bytes of data."""
    return _with_member(good, tmp / "lying_header.npz", "points.npy",
                        _npy_header((10**9, 3)) + bytes(600))  # fmt: skip


def _size_lies(tmp: Path, good: Path) -> Path:
    """``grasp_scores.npy`` deflated from 1 MiB past its array, its declared size patched down
    to the array's (a stream that inflates to more than the zip directory says)."""
    real = _npy(np.full(4, 0.8, np.float32))
    buf = io.BytesIO()
    members = {n: d for n, d in _members(good).items() if n != "grasp_scores.npy"}
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
        zf.writestr("grasp_scores.npy", real + bytes(1 << 20))
    data = bytearray(buf.getvalue())
    # the member's uncompressed size, in its local header and in the central directory
    _set_zip_field(data, b"PK\x03\x04", b"grasp_scores.npy", name_len_at=26, name_at=30,
                   size_at=22, value=len(real))  # fmt: skip
    _set_zip_field(data, b"PK\x01\x02", b"grasp_scores.npy", name_len_at=28, name_at=46,
                   size_at=24, value=len(real))  # fmt: skip
    return _write(tmp / "lying_size.npz", bytes(data))


def _set_zip_field(data: bytearray, signature: bytes, name: bytes, *, name_len_at: int,
                   name_at: int, size_at: int, value: int) -> None:  # fmt: skip
    """Overwrite a 4-byte field of the zip header (``signature``) whose file name is ``name``."""
    pos = data.find(signature)
    while pos >= 0:
        n = int.from_bytes(data[pos + name_len_at : pos + name_len_at + 2], "little")
        if data[pos + name_at : pos + name_at + n] == name:
            data[pos + size_at : pos + size_at + 4] = value.to_bytes(4, "little")
            return
        pos = data.find(signature, pos + 4)
    raise AssertionError(f"no {signature!r} header for {name!r}")


def _object_frame_ids(tmp: Path, good: Path) -> Path:
    return _with_member(good, tmp / "object_ids.npz", "frame_ids.npy",
                        _npy(np.array(["test/00000/0000", "test/00000/0001"], dtype=object)))  # fmt: skip


def _pickled_meta(tmp: Path, good: Path) -> Path:
    return _with_member(good, tmp / "pickled_meta.npz", "meta.npy",
                        _npy(np.array([_Exploit(tmp / MARKER)], dtype=object)))  # fmt: skip


@dataclass(frozen=True)
class PredCase:
    id: str
    make: Callable[[Path, Path], Path]  # (tmp_path, a good predictions file) -> the bad file
    says: tuple[str, ...]


PREDICTION_CASES = [
    PredCase("truncated", lambda t, g: _write(t / "cut.npz", g.read_bytes()[: g.stat().st_size // 2]),
             ("not a readable .npz file", "truncated", "expected a scenegrasp predictions")),
    PredCase("garbage", lambda t, g: _write(t / "noise.npz", np.random.default_rng(1).bytes(3000)),
             ("not a readable .npz file", "not a zip archive")),
    PredCase("empty", lambda t, g: _write(t / "empty.npz", b""), ("empty, 0 bytes",)),
    PredCase("a-single-npy", lambda t, g: _write(t / "one.npz", _npy(np.zeros(3))),
             ("a single .npy array",)),
    PredCase("wrong-members", lambda t, g: _zip(t / "other.npz", {"foo.npy": _npy(np.zeros(3))}),
             ("no 'meta' entry", "'foo'", "not a scenegrasp predictions file")),
    PredCase("members-missing", lambda t, g: _zip(t / "meta_only.npz",
                                                  {"meta.npy": _members(g)["meta.npy"]}),
             ("missing arrays",)),
    PredCase("pickled-object-frame-ids", _object_frame_ids,
             ("'frame_ids.npy'", "pickled Python objects", "refused")),
    PredCase("pickled-meta-exploit", _pickled_meta, ("'meta.npy'", "pickled Python objects", "refused")),
    PredCase("zip-bomb-200MiB-in-200KB", lambda t, g: _bomb(t / "bomb.npz", g),
             ("refused before decompressing", "zip bomb", "'points.npy'")),
    PredCase("npy-header-lies", _header_lies, ("'points.npy'", "truncated or forged")),
    PredCase("zip-size-lies", _size_lies, ("'grasp_scores.npy'", "corrupt")),
    PredCase("not-a-predictions-file", lambda t, g: _with_member(
                 g, t / "kind.npz", "meta.npy", _npy(np.array('{"kind": "other"}'))),
             ("not a scenegrasp predictions file",)),
]  # fmt: skip


@pytest.mark.parametrize("case", PREDICTION_CASES, ids=lambda c: c.id)
def test_load_predictions_refuses_bad_files(case, tmp_path):
    good = _good_predictions(tmp_path / "good.npz")
    path = case.make(tmp_path, good)
    tracemalloc.start()
    try:
        with pytest.raises(PredictionFormatError) as err:
            load_predictions(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert_one_line_error(err.value, [path.name, *case.says])
    assert peak < 16 << 20, f"{peak / 2**20:.0f} MiB allocated before refusing"
    assert not (tmp_path / MARKER).exists()


@pytest.mark.parametrize("compress", [False, True], ids=["stored", "compressed"])
def test_good_predictions_still_load(compress, tmp_path):
    path = _good_predictions(tmp_path / "good.npz", compress=compress)
    ps = load_predictions(path)
    assert list(ps.frames) == ["test/00000/0000", "test/00000/0001"]
    obj = ps.frames["test/00000/0000"].objects[0]
    assert obj.class_id == 6 and obj.points.shape == (50, 3) and len(obj.grasps.widths) == 4
    assert np.allclose(obj.translation, [0.0, 0.0, 0.7])
    assert ps.frames["test/00000/0001"].objects == []


# --------------------------------------------------------------------------------------------
# predict's colour and depth files (load_inputs)
# --------------------------------------------------------------------------------------------


def _rgb_ok(tmp: Path) -> Path:
    path = tmp / "rgb_ok.png"
    cv2.imwrite(str(path), np.full((128, 160, 3), 90, np.uint8))
    return path


def _npy_file(name: str, arr: np.ndarray) -> Callable[[Path], Path]:
    def make(tmp: Path) -> Path:
        path = tmp / name
        np.save(path, arr, allow_pickle=True)
        return path

    return make


def _pickled_depth(tmp: Path) -> Path:
    return _npy_file("pickled_depth.npy", np.array([_Exploit(tmp / MARKER)], dtype=object))(tmp)


def _truncated_depth(tmp: Path) -> Path:
    path = _npy_file("cut_depth.npy", np.full((128, 160), 0.7, np.float32))(tmp)
    return _write(path, path.read_bytes()[:4000])


@dataclass(frozen=True)
class InputCase:
    id: str
    make: Callable[[Path], Path]  # tmp_path -> the bad colour or depth file
    says: tuple[str, ...]


DEPTH_CASES = [
    InputCase("pickled-object-npy", _pickled_depth, ("pickled Python objects", "refused")),
    InputCase("3d-npy", _npy_file("rgb_like.npy", np.zeros((128, 160, 3), np.float32)),
              ("must have shape (H, W)", "expected an (H, W) depth map")),
    InputCase("1d-npy", _npy_file("flat.npy", np.zeros(20480, np.float32)), ("(H, W)",)),
    InputCase("empty-npy", _npy_file("nothing.npy", np.zeros((0, 0), np.float32)), ("is empty",)),
    InputCase("string-dtype-npy", _npy_file("words.npy", np.full((4, 4), "far")),
              ("uint16 (millimetres) or float (metres)", "dtype <U3")),
    InputCase("bool-dtype-npy", _npy_file("mask.npy", np.ones((4, 4), bool)), ("dtype bool",)),
    InputCase("millimetres-as-float", _npy_file("mm.npy", np.full((4, 4), 700.0, np.float32)),
              ("looks like millimetres",)),
    InputCase("truncated-npy", _truncated_depth, ("truncated", "expected an (H, W) depth map")),
    InputCase("npz-named-npy", lambda t: _write(t / "two.npy", _members_zip()), ("an .npz archive",)),
    InputCase("text-named-npy", lambda t: _write(t / "depth.npy", b"0.7 0.7 0.7\n"),
              ("not a readable .npy file", "no .npy header")),
    InputCase("garbage-png", lambda t: _write(t / "depth.png", np.random.default_rng(2).bytes(900)),
              ("not an image", "expected an (H, W) depth map")),
]  # fmt: skip


def _members_zip() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, depth=np.zeros((4, 4), np.float32))
    return buf.getvalue()


def _inputs(rgb: Path, depth: Path) -> Any:
    return OmegaConf.create({"frame": None, "rgb": str(rgb), "depth": str(depth),
                             "intrinsics": [144.4, 144.4, 79.5, 63.5], "frame_id": None})  # fmt: skip


@pytest.mark.parametrize("case", DEPTH_CASES, ids=lambda c: c.id)
def test_predict_refuses_bad_depth_files(case, tmp_path):
    path = case.make(tmp_path)
    with pytest.raises(InputError) as err:
        load_inputs(_inputs(_rgb_ok(tmp_path), path))
    assert_one_line_error(err.value, [path.name, "depth", *case.says])
    assert not (tmp_path / MARKER).exists()


RGB_CASES = [
    InputCase("text-file", lambda t: _write(t / "photo.png", b"<html>not a png</html>"),
              ("not a readable image", "expected a colour image file")),
    InputCase("empty-file", lambda t: _write(t / "blank.jpg", b""), ("is empty (0 bytes)",)),
    InputCase("truncated-png", lambda t: _write(t / "cut.png", _png_bytes()[:60]),
              ("not a readable image",)),
    InputCase("npy-as-rgb", _npy_file("colour.npy", np.zeros((4, 4, 3), np.uint8)),
              ("not a readable image",)),
]  # fmt: skip


def _png_bytes() -> bytes:
    ok, data = cv2.imencode(".png", np.full((32, 32, 3), 90, np.uint8))
    assert ok
    return data.tobytes()


@pytest.mark.parametrize("case", RGB_CASES, ids=lambda c: c.id)
def test_predict_refuses_bad_colour_files(case, tmp_path):
    path = case.make(tmp_path)
    with pytest.raises(InputError) as err:
        load_inputs(_inputs(path, _depth_ok(tmp_path)))
    assert_one_line_error(err.value, [path.name, "rgb", *case.says])


ACCEPTED_DEPTHS = [
    ("float32-metres-npy", np.full((128, 160), 0.7, np.float32), 0.7),
    ("float64-metres-npy", np.full((128, 160), 0.7, np.float64), 0.7),
    ("uint16-millimetres-npy", np.full((128, 160), 700, np.uint16), 0.7),
    ("hw1-float32-npy", np.full((128, 160, 1), 0.7, np.float32), 0.7),
    ("fortran-order-npy", np.asfortranarray(np.tile(np.linspace(0.5, 0.9, 160), (128, 1))), None),
]


@pytest.mark.parametrize(("arr", "metres"), [a[1:] for a in ACCEPTED_DEPTHS],
                         ids=[a[0] for a in ACCEPTED_DEPTHS])  # fmt: skip
def test_good_depth_and_colour_files_still_load(arr, metres, tmp_path):
    depth_path = tmp_path / "depth.npy"
    np.save(depth_path, arr)
    frame_id, rgb, depth, K = load_inputs(_inputs(_rgb_ok(tmp_path), depth_path))
    assert frame_id == "rgb_ok" and rgb.shape == (128, 160, 3) and rgb.dtype == np.uint8
    assert (rgb == 90).all() and K[0, 0] == pytest.approx(144.4)
    assert depth.shape == (128, 160) and depth.dtype == np.float32
    expected = np.full((128, 160), metres) if metres is not None else arr
    assert np.allclose(depth, expected, atol=1e-6)


def _scaled_inputs(rgb: Path, depth: Path, depth_scale: Any) -> Any:
    cfg = _inputs(rgb, depth)
    cfg.depth_scale = depth_scale
    return cfg


@pytest.mark.parametrize(
    ("name", "arr", "scale"),
    [
        ("quarter-mm.png", np.full((128, 160), 2800, np.uint16), 0.00025),
        ("mm-float.npy", np.full((128, 160), 700.0, np.float32), 0.001),
        ("metres.npy", np.full((128, 160), 0.7, np.float64), 1),
        ("cm-int32.npy", np.full((128, 160), 70, np.int32), 0.01),
    ],
)
def test_depth_scale_states_the_unit(name, arr, scale, tmp_path):
    path = tmp_path / name
    if name.endswith(".png"):
        cv2.imwrite(str(path), arr)
    else:
        np.save(path, arr)
    _, _, depth, _ = load_inputs(_scaled_inputs(_rgb_ok(tmp_path), path, scale))
    assert depth.dtype == np.float32 and np.allclose(depth, 0.7, atol=1e-6)


def test_a_wrong_depth_scale_is_refused_in_one_line(tmp_path):
    path = tmp_path / "mm.png"
    cv2.imwrite(str(path), np.full((128, 160), 700, np.uint16))
    with pytest.raises(InputError) as err:  # millimetres said to be metres
        load_inputs(_scaled_inputs(_rgb_ok(tmp_path), path, 1.0))
    assert_one_line_error(err.value, ["mm.png", "depth_scale 1", "looks like millimetres"])
    for bad in (0, -0.001, "mm", True):
        with pytest.raises(InputError, match="depth_scale must be a number > 0"):
            load_inputs(_scaled_inputs(_rgb_ok(tmp_path), path, bad))
    colour = tmp_path / "colour.png"
    cv2.imwrite(str(colour), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(InputError, match="expected one channel of numbers"):
        load_inputs(_scaled_inputs(_rgb_ok(tmp_path), colour, 0.001))
    frame = OmegaConf.create({"frame": str(tmp_path / "x"), "depth_scale": 0.001})
    with pytest.raises(InputError, match="depth_scale applies to depth="):
        load_inputs(frame)
