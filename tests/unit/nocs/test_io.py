"""scenegrasp.nocs.io: one frame's files, round trips and every bad-input error."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from scenegrasp.config import ScenegraspError
from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame
from scenegrasp.nocs.io import (
    BGR8_NO_READING,
    NocsFormatError,
    frame_files,
    read_depth,
    read_frame,
    read_meta,
    write_frame,
)


def _png(path: Path, image: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", image)
    assert ok
    path.write_bytes(buf.tobytes())


def _assert_same(a: NocsFrame, b: NocsFrame) -> None:
    np.testing.assert_array_equal(a.color, b.color)
    np.testing.assert_allclose(a.depth, b.depth, atol=0.0005 + 1e-7)
    np.testing.assert_array_equal(a.depth == 0, b.depth == 0)
    np.testing.assert_array_equal(a.mask, b.mask)
    assert a.coord is not None and b.coord is not None
    np.testing.assert_array_equal(np.isnan(a.coord), np.isnan(b.coord))
    np.testing.assert_allclose(a.coord, b.coord, atol=1.0 / 255.0)
    assert len(a.instances) == len(b.instances)
    for x, y in zip(a.instances, b.instances):
        assert (x.inst_id, x.class_id, x.model_id, x.synset) == (
            y.inst_id,
            y.class_id,
            y.model_id,
            y.synset,
        )
        assert x.handle_visible == y.handle_visible
        assert x.scale == y.scale
        for name in ("rotation", "translation", "size"):
            u, v = getattr(x, name), getattr(y, name)
            assert (u is None) == (v is None), name
            if u is not None:
                np.testing.assert_array_equal(u, v)


@pytest.fixture
def prefix(tmp_path: Path) -> Path:
    return tmp_path / "train" / "00012" / "0003"


def test_round_trip_uint16(small_frame: NocsFrame, prefix: Path) -> None:
    written = write_frame(small_frame, prefix)
    names = sorted(p.name for p in written)
    assert names == sorted(
        f"0003_{k}"
        for k in (
            *("color.png", "depth.png", "mask.png", "coord.png", "depth_clean.png"),
            *("meta.txt", "label.json"),
        )
    )
    # Atomic writes leave no temp files behind.
    assert sorted(p.name for p in prefix.parent.iterdir()) == names
    depth_png = cv2.imread(str(frame_files(prefix)["depth"]), cv2.IMREAD_UNCHANGED)
    assert depth_png.dtype == np.uint16 and depth_png.ndim == 2
    back = read_frame(prefix)
    _assert_same(small_frame, back)
    assert back.frame_id == "train/00012/0003"
    np.testing.assert_array_equal(back.intrinsics, small_frame.intrinsics)
    assert back.depth_clean is not None
    np.testing.assert_allclose(back.depth_clean, small_frame.depth_clean, atol=0.0005 + 1e-7)
    assert back.instances[0].extra == {"object_set_item": 12, "scale_index": 3}
    assert back.instances[1].handle_visible is True
    assert back.instances[0].handle_visible is None
    assert not back.instances[2].has_pose
    meta = frame_files(prefix)["meta"].read_text().splitlines()
    assert meta[0] == "1 1 02876657 bottle_model_a"
    assert meta[2] == "3 0 02954340 cap_xyz"


def test_color_is_bgr_on_disk(small_frame: NocsFrame, prefix: Path) -> None:
    write_frame(small_frame, prefix)
    on_disk = cv2.imread(str(frame_files(prefix)["color"]), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(on_disk[..., ::-1], small_frame.color)


def test_coord_file_transform(small_frame: NocsFrame, prefix: Path) -> None:
    """Pin the on-disk NOCS map transform: RGB = (x, y, 1 - z) + 0.5 ... written as BGR."""
    write_frame(small_frame, prefix)
    bgr = cv2.imread(str(frame_files(prefix)["coord"]), cv2.IMREAD_COLOR)
    assert small_frame.coord is not None
    c = small_frame.coord[10, 10]
    expected = np.rint(np.array([c[0] + 0.5, c[1] + 0.5, 1.0 - (c[2] + 0.5)]) * 255)
    np.testing.assert_array_equal(bgr[10, 10, ::-1], expected)
    assert np.all(bgr[small_frame.mask == BACKGROUND_ID] == 0)


def test_coord_image_is_the_whole_image_formula_bit_for_bit() -> None:
    """The per-channel, instance-pixels-only conversion equals the straightforward one, also on
    values that round to the 8-bit steps' edges, out of [-0.5, 0.5], NaN and inf."""
    from scenegrasp.nocs.io.write import _coord_to_bgr

    rng = np.random.default_rng(0)
    coord = rng.uniform(-0.7, 0.7, size=(40, 50, 3)).astype(np.float32)
    steps = rng.random(coord.shape) < 0.3
    coord[steps] = ((rng.integers(0, 256, coord.shape)[steps] + 0.5) / 255.0 - 0.5).astype(
        np.float32
    )
    for value in (np.nan, np.inf, -np.inf, 0.5, -0.5, 1e-30):
        coord.reshape(-1)[rng.integers(0, coord.size, 20)] = value
    background = rng.random((40, 50)) < 0.3

    rgb = coord.astype(np.float64) + 0.5
    rgb[..., 2] = 1.0 - rgb[..., 2]
    off = background | ~np.all(np.isfinite(rgb), axis=2)
    with np.errstate(over="ignore", invalid="ignore"):
        expected = np.clip(np.rint(np.nan_to_num(rgb) * 255.0), 0, 255).astype(np.uint8)
    expected[off] = 0
    np.testing.assert_array_equal(_coord_to_bgr(coord, background), expected[..., ::-1])


def test_round_trip_bgr8_encoding(small_frame: NocsFrame, prefix: Path) -> None:
    write_frame(small_frame, prefix, depth_encoding="bgr8")
    img = cv2.imread(str(frame_files(prefix)["depth"]), cv2.IMREAD_UNCHANGED)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    _assert_same(small_frame, read_frame(prefix))
    with pytest.raises(NocsFormatError, match=r"0003_depth\.png.*expected uint16"):
        read_frame(prefix, depth_encoding="uint16")


def test_hand_encoded_bgr8_depth_with_no_reading(tmp_path: Path) -> None:
    mm = np.array([[0, 1234, 65535], [BGR8_NO_READING, 300, 256]], dtype=np.int64)
    img = np.zeros((2, 3, 3), np.uint8)
    img[..., 0] = 77  # B is not part of the encoding
    img[..., 1] = mm // 256
    img[..., 2] = mm % 256
    path = tmp_path / "0000_depth.png"
    _png(path, img)
    depth = read_depth(path)
    assert depth.dtype == np.float32
    expected = np.where(mm == BGR8_NO_READING, 0, mm) / 1000.0
    np.testing.assert_allclose(depth, expected, atol=1e-6)
    assert read_depth(path, "bgr8")[1, 0] == 0.0
    with pytest.raises(NocsFormatError, match="uint16"):
        read_depth(path, "uint16")


def test_real_meta_format(small_frame: NocsFrame, prefix: Path) -> None:
    write_frame(small_frame, prefix, meta_format="real", write_label=False)
    lines = frame_files(prefix)["meta"].read_text().splitlines()
    assert lines == ["1 1 bottle_model_a", "2 6 mug_model_b", "3 0 cap_xyz"]
    assert not frame_files(prefix)["label"].exists()
    K = np.diag([500.0, 500.0, 1.0])
    back = read_frame(prefix, intrinsics=K)
    assert [i.synset for i in back.instances] == [None, None, None]
    assert [i.model_id for i in back.instances] == ["bottle_model_a", "mug_model_b", "cap_xyz"]
    assert not any(i.has_pose for i in back.instances)
    assert all(i.handle_visible is None for i in back.instances)
    np.testing.assert_array_equal(back.intrinsics, K)
    assert read_frame(prefix, intrinsics=K, meta_format="real").instances[1].class_id == 6
    with pytest.raises(NocsFormatError, match=r"0003_meta\.txt line 1.*3 fields"):
        read_frame(prefix, intrinsics=K, meta_format="camera")


def test_label_intrinsics_win(small_frame: NocsFrame, prefix: Path) -> None:
    write_frame(small_frame, prefix)
    back = read_frame(prefix, intrinsics=np.eye(3))
    np.testing.assert_array_equal(back.intrinsics, small_frame.intrinsics)


def test_meta_line_without_pixels_is_allowed(small_frame: NocsFrame, prefix: Path) -> None:
    small_frame.mask[small_frame.mask == 2] = BACKGROUND_ID
    write_frame(small_frame, prefix)
    assert [i.inst_id for i in read_frame(prefix).instances] == [1, 2, 3]


def test_three_channel_mask_is_accepted(small_frame: NocsFrame, prefix: Path) -> None:
    write_frame(small_frame, prefix)
    _png(frame_files(prefix)["mask"], np.repeat(small_frame.mask[..., None], 3, axis=2))
    np.testing.assert_array_equal(read_frame(prefix).mask, small_frame.mask)


def test_no_coord_file_reads_as_none(small_frame: NocsFrame, prefix: Path) -> None:
    small_frame.coord = None
    small_frame.depth_clean = None
    written = write_frame(small_frame, prefix)
    assert not any(p.name.endswith(("_coord.png", "_depth_clean.png")) for p in written)
    back = read_frame(prefix)
    assert back.coord is None and back.depth_clean is None


def test_empty_scene(small_frame: NocsFrame, prefix: Path) -> None:
    small_frame.mask[:] = BACKGROUND_ID
    small_frame.instances = []
    with pytest.raises(NocsFormatError, match="empty scene"):
        write_frame(small_frame, prefix)
    write_frame(small_frame, prefix, allow_empty=True)
    with pytest.raises(NocsFormatError, match=r"0003_meta.txt: empty scene"):
        read_frame(prefix)
    assert read_frame(prefix, allow_empty=True).instances == []


def test_no_intrinsics_is_an_error(small_frame: NocsFrame, prefix: Path) -> None:
    write_frame(small_frame, prefix, write_label=False)
    with pytest.raises(NocsFormatError, match="no intrinsics"):
        read_frame(prefix)


def test_error_is_a_user_facing_value_error() -> None:
    assert issubclass(NocsFormatError, ScenegraspError)
    assert issubclass(NocsFormatError, ValueError)


# ---------------------------------------------------------------------------- write errors


@pytest.mark.parametrize(
    ("value", "pattern"), [(70.0, "does not fit"), (np.nan, "NaN"), (-0.1, "negative")]
)
def test_write_refuses_bad_depth(
    small_frame: NocsFrame, prefix: Path, value: float, pattern: str
) -> None:
    small_frame.depth[0, 0] = value
    with pytest.raises(NocsFormatError, match=f"0003_depth.png.*{pattern}"):
        write_frame(small_frame, prefix)
    assert not prefix.parent.exists() or not any(prefix.parent.iterdir())


def test_write_refuses_mask_ids_without_instance(small_frame: NocsFrame, prefix: Path) -> None:
    small_frame.mask[0, 0] = 9
    with pytest.raises(NocsFormatError, match=r"0003_mask.png: mask ids \[9\]"):
        write_frame(small_frame, prefix)


def test_write_camera_meta_needs_synset(small_frame: NocsFrame, prefix: Path) -> None:
    small_frame.instances[2].synset = None
    with pytest.raises(NocsFormatError, match=r"0003_meta\.txt.*synset"):
        write_frame(small_frame, prefix)
    write_frame(small_frame, prefix, meta_format="real")


# ---------------------------------------------------------------------------- read errors

Mutator = Callable[[dict[str, Path]], None]


def _rm(kind: str) -> Mutator:
    return lambda f: f[kind].unlink()


def _garbage(kind: str) -> Mutator:
    return lambda f: f[kind].write_bytes(b"this is not a png" * 20)


def _truncate(kind: str) -> Mutator:
    def mutate(f: dict[str, Path]) -> None:
        data = f[kind].read_bytes()
        f[kind].write_bytes(data[: len(data) // 2])

    return mutate


def _empty(kind: str) -> Mutator:
    return lambda f: f[kind].write_bytes(b"")


def _resize(kind: str) -> Mutator:
    def mutate(f: dict[str, Path]) -> None:
        img = cv2.imread(str(f[kind]), cv2.IMREAD_UNCHANGED)
        _png(f[kind], np.ascontiguousarray(img[:-2]))

    return mutate


def _depth(image: np.ndarray) -> Mutator:
    return lambda f: _png(f["depth"], image)


def _float_depth(f: dict[str, Path]) -> None:
    ok, buf = cv2.imencode(".tiff", np.full((48, 64), 0.7, np.float32))
    assert ok
    f["depth"].write_bytes(buf.tobytes())  # decoders go by content, not by the suffix


def _meta(text: str) -> Mutator:
    return lambda f: f["meta"].write_text(text)


def _edit_label(edit: Callable[[dict], None]) -> Mutator:
    def mutate(f: dict[str, Path]) -> None:
        data = json.loads(f["label"].read_text())
        edit(data)
        f["label"].write_text(json.dumps(data))

    return mutate


_META_OK = "1 1 02876657 bottle_model_a\n2 6 03797390 mug_model_b\n3 0 02954340 cap_xyz\n"
_METRES = np.zeros((48, 64), np.uint16)
_METRES[10:20, 10:20] = 1  # "1" = one metre written into a millimetre file
_METRES[20:30, 10:20] = 3

BAD_CASES: dict[str, tuple[Mutator, str, str]] = {
    "missing color": (_rm("color"), "0003_color.png", "missing"),
    "missing depth": (_rm("depth"), "0003_depth.png", "missing"),
    "missing mask": (_rm("mask"), "0003_mask.png", "missing"),
    "missing meta": (_rm("meta"), "0003_meta.txt", "missing"),
    "corrupt color": (_garbage("color"), "0003_color.png", "corrupt"),
    "truncated depth": (_truncate("depth"), "0003_depth.png", "corrupt, truncated"),
    "truncated coord": (_truncate("coord"), "0003_coord.png", "corrupt, truncated"),
    "empty mask": (_empty("mask"), "0003_mask.png", "empty"),
    "small depth": (_resize("depth"), "0003_depth.png", "differs from"),
    "small mask": (_resize("mask"), "0003_mask.png", "differs from"),
    "small coord": (_resize("coord"), "0003_coord.png", "differs from"),
    "small clean depth": (_resize("depth_clean"), "0003_depth_clean.png", "differs from"),
    "depth in metres": (_depth(_METRES), "0003_depth.png", "looks like metres"),
    "bgr8 depth in metres": (
        _depth(np.stack([np.zeros_like(_METRES)] * 2 + [_METRES], axis=2).astype(np.uint8)),
        "0003_depth.png",
        "looks like metres",
    ),
    "8-bit single depth": (
        _depth(np.full((48, 64), 2, np.uint8)),
        "0003_depth.png",
        "unsupported format.*looks like metres",
    ),
    "float depth": (_float_depth, "0003_depth.png", "float image"),
    "unknown class": (
        _meta(_META_OK.replace("2 6 03797390", "2 7 03797390")),
        "0003_meta.txt line 2",
        "unknown class id 7",
    ),
    "five fields": (_meta(_META_OK + "4 1 02876657 a b\n"), "0003_meta.txt line 4", "5 fields"),
    "mixed fields": (_meta(_META_OK + "4 1 bottle_real\n"), "0003_meta.txt line 4", "3 fields"),
    "two fields": (_meta("1 1\n"), "0003_meta.txt line 1", "2 fields"),
    "non-integer id": (_meta(_META_OK.replace("1 1 0287", "x 1 0287")), "line 1", "not an integer"),
    "duplicate id": (_meta(_META_OK + "3 0 02954340 cap_xyz\n"), "line 4", "duplicate"),
    "class/synset mismatch": (
        _meta(_META_OK.replace("2 6 03797390", "2 6 02946921")),
        "0003_meta.txt line 2",
        "mug.*does not match synset 02946921.*can",
    ),
    "unknown synset": (
        _meta(_META_OK.replace("2 6 03797390", "2 6 01234567")),
        "line 2",
        "unknown synset",
    ),
    "mask ids without meta": (
        lambda f: (_rm("label")(f), _meta("1 1 02876657 bottle_model_a\n")(f)),
        "0003_mask.png",
        r"mask ids \[2, 3\] have no line in .*0003_meta.txt",
    ),
    "label instance not in meta": (
        _meta("1 1 02876657 bottle_model_a\n2 6 03797390 mug_model_b\n"),
        "0003_label.json and .*0003_meta.txt",
        r"label only \[3\]",
    ),
    "label model mismatch": (
        _edit_label(lambda d: d["instances"][0].update(model_id="other")),
        "0003_label.json instance 1",
        "model_id 'other' differs from .*0003_meta.txt",
    ),
    "label bad rotation": (
        _edit_label(lambda d: d["instances"][0].update(rotation=[[1, 0, 0], [0, 1, 0]])),
        "0003_label.json instance 1",
        "rotation must have shape",
    ),
    "label not orthonormal": (
        _edit_label(lambda d: d["instances"][0].update(rotation=[[2, 0, 0], [0, 1, 0], [0, 0, 1]])),
        "0003_label.json instance 1",
        "orthonormal",
    ),
    "label version": (
        _edit_label(lambda d: d.update(format_version=2)),
        "0003_label.json",
        "format_version",
    ),
    "label not json": (lambda f: f["label"].write_text("{"), "0003_label.json", "not valid JSON"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input_raises_naming_the_file(small_frame: NocsFrame, prefix: Path, case: str) -> None:
    mutate, filename, problem = BAD_CASES[case]
    write_frame(small_frame, prefix)
    mutate(frame_files(prefix))
    with pytest.raises(NocsFormatError, match=f"{filename}.*{problem}"):
        read_frame(prefix, intrinsics=np.eye(3))


def test_read_meta_direct(tmp_path: Path) -> None:
    path = tmp_path / "0000_meta.txt"
    path.write_text("\n1 1 bottle_blue_norm\n\n2 4 can_red_norm\n")
    insts = read_meta(path)
    assert [(i.inst_id, i.class_id, i.model_id, i.synset) for i in insts] == [
        (1, 1, "bottle_blue_norm", None),
        (2, 4, "can_red_norm", None),
    ]
    path.write_text("")
    assert read_meta(path) == []
