"""Read and write one frame's files in the NOCS layout (CAMERA, REAL and our scenes).

A frame is the set of files ``<prefix>_*`` where ``prefix`` is ``<split dir>/<scene>/<idx>``
(e.g. ``CAMERA/train/00012/0003``, ``Real/test/scene_1/0042``, ``train/00012/0003``):

``<prefix>_color.png``
    8-bit, 3 channels, **BGR** on disk (RGB in memory). A grey or BGRA file is accepted.
``<prefix>_depth.png``
    z-depth in **millimetres**, one of two encodings:

    * ``"uint16"``: one 16-bit channel, ``0`` = no reading (REAL, ours);
    * ``"bgr8"``: 3 channels, 8 bit, ``depth = G * 256 + R`` in OpenCV's BGR channel order
      (``img[..., 1] * 256 + img[..., 2]``; B unused), with :data:`BGR8_NO_READING` (32001)
      or ``0`` meaning no reading (NOCS CAMERA).

    In memory: float32 metres, 0 = no reading. A depth with no reading at all (every pixel 0 or
    "no reading") is refused, as is one whose readings are all below :data:`METRES_SUSPECT_MM`
    (metres written into a millimetre file).
``<prefix>_mask.png``
    8-bit instance ids, :data:`~scenegrasp.nocs.frame.BACKGROUND_ID` (255) = background. A
    3-channel file is accepted (channel 2, as NOCS reads it).
``<prefix>_coord.png`` (optional)
    NOCS map, 8-bit BGR. Read: BGR -> RGB, ``/ 255``, ``z = 1 - z``, ``- 0.5`` (canonical coords
    in ``[-0.5, 0.5]^3``). Pixels that are background in the mask, or pure black (0, 0, 0) in the
    file (the NOCS background colour; only the box corner (-0.5, -0.5, 0.5) maps there), read as
    NaN. Written as the exact inverse, rounded to 8 bit, background pixels 0.
``<prefix>_meta.txt``
    one line per instance, whitespace separated, blank lines ignored:

    * CAMERA: ``inst_id cls_id synset model_id`` (4 fields);
    * REAL: ``inst_id cls_id model_name`` (3 fields; the model is
      ``obj_models/real_*/<model_name>.obj``).

    ``cls_id`` is the NOCS class id 1..6 or 0 for a distractor; for classes 1..6 the CAMERA synset
    must be the class's synset. All lines of one file have the same number of fields.
``<prefix>_label.json`` (ours only)
    ``{"format_version": 1, "intrinsics": 3x3, "depth_unit": "mm", "instances": [{"inst_id",
    "class_id", "model_id", "synset", "rotation" (3x3 or null), "translation" (3 or null),
    "scale" (m or null), "size" (3 or null), "handle_visible" (bool or null), "extra" {}}],
    "frame": {}}``; ``frame`` is the frame's ``extra`` (ours: the table plane and camera pose).
    Its instances are those of the meta file (matched by ``inst_id``; both must list the same
    ids, with the same class and model). Pose convention: ``p_cam = t + R @ (scale * p_can)``.
``<prefix>_depth_clean.png`` (ours only, optional)
    noiseless depth, uint16 millimetres.

Intrinsics (the label's, or those given to :func:`read_frame`) must be a finite 3x3 pinhole K
with ``fx, fy > 0``, last row ``[0, 0, 1]`` and the principal point inside the image
(``-0.5 <= cx <= W - 0.5``, the same for ``cy``; pixel centres are integer coordinates):
:func:`intrinsics_problem`.

Every file is written atomically (temp file in the same folder + ``os.replace``). Every problem
with a file raises :class:`NocsFormatError` naming the file and the problem.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from scenegrasp.config import ScenegraspError
from scenegrasp.nocs.frame import BACKGROUND_ID, NocsFrame, NocsInstance
from scenegrasp.objects.categories import ID_TO_CATEGORY, SYNSET_TO_CATEGORY
from scenegrasp.utils.io import read_json, to_jsonable, write_bytes_atomic, write_json_atomic

__all__ = [
    "BGR8_NO_READING",
    "DEPTH_ENCODINGS",
    "FRAME_SUFFIXES",
    "LABEL_FORMAT_VERSION",
    "META_FORMATS",
    "METRES_SUSPECT_MM",
    "NocsFormatError",
    "frame_files",
    "intrinsics_problem",
    "read_depth",
    "read_frame",
    "read_meta",
    "write_frame",
]

#: Value of a "no reading" pixel in NOCS CAMERA's 3-channel depth.
BGR8_NO_READING = 32001
#: A millimetre depth whose non-zero readings are all below this looks like metres.
METRES_SUSPECT_MM = 20
LABEL_FORMAT_VERSION = 1
DEPTH_ENCODINGS = ("uint16", "bgr8")
META_FORMATS = ("camera", "real")
#: File name suffixes of a frame (after ``<prefix>``).
FRAME_SUFFIXES = {
    "color": "_color.png",
    "depth": "_depth.png",
    "mask": "_mask.png",
    "coord": "_coord.png",
    "meta": "_meta.txt",
    "label": "_label.json",
    "depth_clean": "_depth_clean.png",
}
_META_FIELDS = {"camera": 4, "real": 3}
_META_HELP = {
    "camera": "inst_id cls_id synset model_id",
    "real": "inst_id cls_id model_name",
}


class NocsFormatError(ScenegraspError, ValueError):
    """A NOCS-layout file that is missing, unreadable or inconsistent (the message names it)."""


def frame_files(prefix: str | os.PathLike[str]) -> dict[str, Path]:
    """The paths of a frame's files by kind (see :data:`FRAME_SUFFIXES`)."""
    prefix = Path(prefix)
    return {k: prefix.with_name(prefix.name + s) for k, s in FRAME_SUFFIXES.items()}


_K_ENTRIES = {(0, 0): "fx", (1, 1): "fy", (0, 2): "cx", (1, 2): "cy"}


def intrinsics_problem(
    K: Any, shape: tuple[int, int] | None = None, key: str = "intrinsics"
) -> str | None:
    """What is wrong with a pinhole K (for an ``(H, W)`` image when ``shape`` is given), or
    ``None``. The text names ``key`` and the entry (``key[0][0]`` ...): callers prefix the file
    or argument. O(1)."""
    try:
        arr = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError):
        return f"{key} is not numeric: {K!r}"
    if arr.shape != (3, 3):
        return f"{key} must have shape (3, 3), got {arr.shape}"
    bad = np.argwhere(~np.isfinite(arr))
    if len(bad):
        i, j = (int(x) for x in bad[0])
        name = _K_ENTRIES.get((i, j))
        what = f"{key}[{i}][{j}]" + (f" ({name})" if name else "")
        return f"{key} has NaN or inf values: {what} is {arr[i, j]}"
    fx, fy = float(arr[0, 0]), float(arr[1, 1])
    if not (fx > 0 and fy > 0):
        return (
            f"{key} must have positive focal lengths, got fx={fx:g} ({key}[0][0]), "
            f"fy={fy:g} ({key}[1][1]) (pixels)"
        )
    if not np.array_equal(arr[2], [0.0, 0.0, 1.0]):
        return f"{key} must have the last row [0, 0, 1] (a pinhole K), got {arr[2].tolist()}"
    if shape is not None:
        h, w = int(shape[0]), int(shape[1])
        cx, cy = float(arr[0, 2]), float(arr[1, 2])
        if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
            return (
                f"{key} principal point (cx, cy) = ({cx:g}, {cy:g}) ({key}[0][2], {key}[1][2]) "
                f"lies outside the {w}x{h} image (width x height; cx must be in "
                f"[-0.5, {w - 0.5:g}], cy in [-0.5, {h - 0.5:g}]): these intrinsics do not "
                "belong to this image"
            )
    return None


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


# zlib level 1 with the SUB row filter: a little faster than OpenCV's default and ~6% smaller
# files on rendered frames (measured against the default, the RLE/Huffman/fixed strategies,
# levels 0-3 and the other filters). The pixels are the same whatever the settings.
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]


def _encode_png(path: Path, image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image, _PNG_PARAMS)
    if not ok:
        raise NocsFormatError(f"{path}: could not encode a {image.shape} {image.dtype} PNG")
    return buf.tobytes()


def _depth_to_mm(depth: np.ndarray, path: Path) -> np.ndarray:
    """(H, W) float metres -> (H, W) uint16 millimetres, rounded; 0 stays 0."""
    depth = np.asarray(depth)
    if not np.all(np.isfinite(depth)):
        raise NocsFormatError(f"{path}: depth has NaN/inf values (use 0 for no reading)")
    if depth.min(initial=0.0) < 0:
        raise NocsFormatError(f"{path}: depth has negative values (min {depth.min():g} m)")
    mm = depth.astype(np.float64)
    mm *= 1000.0
    np.rint(mm, out=mm)
    if mm.max(initial=0) > 65535:
        raise NocsFormatError(
            f"{path}: depth {depth.max():g} m does not fit a uint16 millimetre PNG (max 65.535 m)"
        )
    return mm.astype(np.uint16)


def _encode_depth(mm: np.ndarray, encoding: str) -> np.ndarray:
    if encoding == "uint16":
        return mm
    out = np.zeros((*mm.shape, 3), np.uint8)  # BGR: B unused, G high byte, R low byte
    out[..., 1] = mm // 256
    out[..., 2] = mm % 256
    return out


def _coord_to_bgr(coord: np.ndarray, background: np.ndarray) -> np.ndarray:
    """(H, W, 3) canonical coords (NaN off instances) -> (H, W, 3) uint8 BGR NOCS image.

    Only the pixels off ``background`` (H, W) bool with finite coordinates are converted (the
    others are 0), one channel at a time: 1-D float64 arithmetic, the reader's exact inverse,
    ~10x faster than on the whole (H, W, 3) image.
    """
    background = np.asarray(background)
    h, w = background.shape
    out = np.zeros((h * w, 3), dtype=np.uint8)
    flat = np.asarray(coord).reshape(-1, 3)
    idx = np.flatnonzero(~background.reshape(-1))
    idx = idx[np.isfinite(flat.take(idx, axis=0)).all(axis=1)]
    for channel in range(3):
        x = flat[:, channel].take(idx).astype(np.float64)
        x += 0.5
        if channel == 2:  # the NOCS z axis is stored flipped
            np.subtract(1.0, x, out=x)
        x *= 255.0
        np.rint(x, out=x)
        np.clip(x, 0.0, 255.0, out=x)
        out[idx, 2 - channel] = x.astype(np.uint8)  # RGB -> BGR
    return out.reshape(h, w, 3)


def _check_token(value: str | None, what: str, path: Path) -> str:
    if value is None or not str(value) or any(c.isspace() for c in str(value)):
        raise NocsFormatError(f"{path}: {what} {value!r} must be a non-empty word without spaces")
    return str(value)


def _meta_text(instances: Sequence[NocsInstance], meta_format: str, path: Path) -> str:
    lines = []
    for inst in instances:
        model = _check_token(inst.model_id, f"instance {inst.inst_id}: model_id", path)
        if meta_format == "camera":
            synset = _check_token(inst.synset, f"instance {inst.inst_id}: synset", path)
            lines.append(f"{inst.inst_id} {inst.class_id} {synset} {model}")
        else:
            lines.append(f"{inst.inst_id} {inst.class_id} {model}")
    return "".join(line + "\n" for line in lines)


def _label_dict(frame: NocsFrame) -> dict[str, Any]:
    instances = []
    for inst in frame.instances:
        instances.append(
            {
                "inst_id": inst.inst_id,
                "class_id": inst.class_id,
                "model_id": inst.model_id,
                "synset": inst.synset,
                "rotation": to_jsonable(inst.rotation),
                "translation": to_jsonable(inst.translation),
                "scale": inst.scale,
                "size": to_jsonable(inst.size),
                "handle_visible": inst.handle_visible,
                "extra": to_jsonable(inst.extra),
            }
        )
    return {
        "format_version": LABEL_FORMAT_VERSION,
        "intrinsics": frame.intrinsics.tolist(),
        "depth_unit": "mm",
        "instances": instances,
        "frame": to_jsonable(frame.extra),
    }


def _check_mask_ids(
    mask: np.ndarray, instances: Sequence[NocsInstance], mask_path: Path, meta_path: Path
) -> None:
    mask = np.asarray(mask)
    # bincount is ~10x faster than unique on a uint8 mask
    present = np.flatnonzero(np.bincount(mask.reshape(-1))) if mask.dtype == np.uint8 else mask
    pixel_ids = {int(i) for i in np.unique(present)} - {BACKGROUND_ID}
    unknown = sorted(pixel_ids - {inst.inst_id for inst in instances})
    if unknown:
        raise NocsFormatError(
            f"{mask_path}: mask ids {unknown} have no line in {meta_path} "
            f"(meta ids: {sorted(inst.inst_id for inst in instances)})"
        )


def write_frame(
    frame: NocsFrame,
    prefix: str | os.PathLike[str],
    *,
    depth_encoding: str = "uint16",
    meta_format: str = "camera",
    write_label: bool = True,
    allow_empty: bool = False,
) -> list[Path]:
    """Write one frame's files (see the module docstring), each atomically.

    Args:
        frame: the frame; ``coord`` ``None`` writes no ``_coord.png``.
        prefix: ``<dir>/<idx>``, e.g. ``out/train/00012/0003`` (folders are created).
        depth_encoding: ``"uint16"`` or ``"bgr8"`` (NOCS CAMERA's 3-channel encoding).
        meta_format: ``"camera"`` (4 fields; every instance needs a synset) or ``"real"``.
        write_label: also write ``_label.json`` (poses, intrinsics; ours).
        allow_empty: allow a frame without instances and without mask ids.

    Returns:
        the written paths, in writing order.

    Raises:
        NocsFormatError: depth not finite, negative or above 65.535 m; mask ids without an
            instance; an empty frame (unless ``allow_empty``); a model id or synset that cannot
            be written on a meta line. Nothing is written in these cases.
        ValueError: unknown ``depth_encoding`` or ``meta_format``.
    """
    if depth_encoding not in DEPTH_ENCODINGS:
        raise ValueError(f"depth_encoding must be one of {DEPTH_ENCODINGS}, got {depth_encoding!r}")
    if meta_format not in META_FORMATS:
        raise ValueError(f"meta_format must be one of {META_FORMATS}, got {meta_format!r}")
    files = frame_files(prefix)
    # Everything is encoded first so that a bad frame writes no file at all.
    _check_mask_ids(frame.mask, frame.instances, files["mask"], files["meta"])
    if not allow_empty and not frame.instances:
        raise NocsFormatError(f"{files['meta']}: empty scene (no instances), not written")
    payload: list[tuple[Path, bytes]] = [
        (files["color"], _encode_png(files["color"], cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR))),
        (
            files["depth"],
            _encode_png(
                files["depth"],
                _encode_depth(_depth_to_mm(frame.depth, files["depth"]), depth_encoding),
            ),
        ),
        (files["mask"], _encode_png(files["mask"], np.asarray(frame.mask, dtype=np.uint8))),
    ]
    if frame.coord is not None:
        coord_img = _coord_to_bgr(frame.coord, frame.mask == BACKGROUND_ID)
        payload.append((files["coord"], _encode_png(files["coord"], coord_img)))
    if frame.depth_clean is not None:
        clean = _depth_to_mm(frame.depth_clean, files["depth_clean"])
        payload.append((files["depth_clean"], _encode_png(files["depth_clean"], clean)))
    meta = _meta_text(frame.instances, meta_format, files["meta"]).encode("utf-8")
    label = _label_dict(frame) if write_label else None
    written = []
    for path, data in payload:
        written.append(write_bytes_atomic(path, data))
    written.append(write_bytes_atomic(files["meta"], meta))
    if label is not None:
        written.append(write_json_atomic(files["label"], label))
    return written


# --------------------------------------------------------------------------------------------
# Reading images
# --------------------------------------------------------------------------------------------


def _read_image(path: Path, what: str) -> np.ndarray:
    """cv2-decode a file (any depth, channels as stored), with errors naming it."""
    if not path.is_file():
        raise NocsFormatError(f"{path}: {what} file is missing")
    data = np.fromfile(str(path), dtype=np.uint8)
    if data.size == 0:
        raise NocsFormatError(f"{path}: {what} file is empty")
    try:
        image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise NocsFormatError(f"{path}: {what} image could not be decoded ({exc})") from exc
    if image is None:
        raise NocsFormatError(f"{path}: {what} image is corrupt, truncated or not an image")
    return image


def _check_shape(image: np.ndarray, path: Path, shape: tuple[int, int], ref: Path) -> None:
    if image.shape[:2] != shape:
        raise NocsFormatError(
            f"{path}: image size {image.shape[1]}x{image.shape[0]} differs from "
            f"{ref.name}'s {shape[1]}x{shape[0]} (width x height)"
        )


def _read_color(path: Path) -> np.ndarray:
    img = _read_image(path, "color")
    if img.dtype != np.uint8:
        raise NocsFormatError(f"{path}: color image must be 8-bit, got {img.dtype}")
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise NocsFormatError(f"{path}: color image must have 3 channels, got shape {img.shape}")
    return np.ascontiguousarray(img[..., 2::-1])  # BGR(A) -> RGB


def _metres_hint(mm: np.ndarray) -> str:
    """Why ``mm`` looks like metres written as millimetres, or ``""``."""
    readings = mm[mm > 0]
    if readings.size and readings.max() < METRES_SUSPECT_MM:
        return (
            f"all non-zero readings are < {METRES_SUSPECT_MM} (max {readings.max()}): "
            "it looks like metres, expected millimetres"
        )
    return ""


def read_depth(path: str | os.PathLike[str], encoding: str = "auto") -> np.ndarray:
    """Read a NOCS depth PNG (see the module docstring) into (H, W) float32 metres, 0 = none.

    Args:
        path: the ``_depth.png`` (or ``_depth_clean.png``).
        encoding: ``"auto"`` (from the file: one 16-bit channel -> uint16, 3 or 4 8-bit
            channels -> bgr8), ``"uint16"`` or ``"bgr8"``.

    Raises:
        NocsFormatError: missing/corrupt file, a float or single-channel 8-bit image, an
            encoding other than the requested one, no reading at all (all zero), or readings
            that look like metres.
    """
    path = Path(path)
    if encoding not in ("auto", *DEPTH_ENCODINGS):
        raise ValueError(f"depth encoding must be auto, uint16 or bgr8, got {encoding!r}")
    img = _read_image(path, "depth")
    if img.dtype.kind == "f":
        raise NocsFormatError(
            f"{path}: depth is a float image ({img.dtype}); expected uint16 millimetres or "
            "3-channel 8-bit encoded millimetres"
        )
    if img.ndim == 2 and img.dtype == np.uint16:
        found = "uint16"
        mm = img
    elif img.ndim == 3 and img.shape[2] in (3, 4) and img.dtype == np.uint8:
        found = "bgr8"
        mm = img[..., 1].astype(np.uint16) * 256 + img[..., 2].astype(np.uint16)
        mm[mm == BGR8_NO_READING] = 0
    else:
        hint = _metres_hint(img) if img.ndim == 2 else ""
        raise NocsFormatError(
            f"{path}: depth image has an unsupported format ({img.dtype}, shape {img.shape}); "
            f"expected one uint16 channel or three 8-bit channels (millimetres)"
            + (f"; {hint}" if hint else "")
        )
    if encoding != "auto" and found != encoding:
        raise NocsFormatError(f"{path}: depth is {found}-encoded, expected {encoding}")
    if not mm.any():
        raise NocsFormatError(
            f"{path}: depth is all zero (no reading in any pixel): check the units (millimetres "
            "expected; metres would round to 0) and the file"
        )
    hint = _metres_hint(mm)
    if hint:
        raise NocsFormatError(f"{path}: depth: {hint} (write metres x 1000)")
    return (mm.astype(np.float32) / np.float32(1000.0)).astype(np.float32)


def _read_mask(path: Path) -> np.ndarray:
    img = _read_image(path, "mask")
    if img.dtype != np.uint8:
        raise NocsFormatError(f"{path}: mask must be 8-bit instance ids, got {img.dtype}")
    if img.ndim == 3:
        img = img[..., 2] if img.shape[2] >= 3 else img[..., 0]
    return np.ascontiguousarray(img)


def _read_coord(path: Path, background: np.ndarray, ref: Path) -> np.ndarray:
    img = _read_image(path, "coord")
    _check_shape(img, path, background.shape, ref)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (3, 4):
        raise NocsFormatError(
            f"{path}: NOCS map must be an 8-bit 3-channel image, got {img.dtype} {img.shape}"
        )
    bgr = img[..., :3]
    black = ~np.any(bgr, axis=2)
    coord = bgr[..., ::-1].astype(np.float32) / np.float32(255.0)
    coord[..., 2] = 1.0 - coord[..., 2]
    coord -= np.float32(0.5)
    coord[background | black] = np.nan
    return coord


# --------------------------------------------------------------------------------------------
# Reading meta and label files
# --------------------------------------------------------------------------------------------


def _parse_int(token: str, what: str, where: str) -> int:
    try:
        return int(token)
    except ValueError:
        raise NocsFormatError(f"{where}: {what} {token!r} is not an integer") from None


def _meta_instance(fields: list[str], fmt: str, where: str) -> NocsInstance:
    inst_id = _parse_int(fields[0], "inst_id", where)
    cls_id = _parse_int(fields[1], "cls_id", where)
    if cls_id not in ID_TO_CATEGORY:
        raise NocsFormatError(
            f"{where}: unknown class id {cls_id} (valid: {sorted(ID_TO_CATEGORY)}, 0 = distractor)"
        )
    synset = fields[2] if fmt == "camera" else None
    if synset is not None and cls_id != 0:
        expected = ID_TO_CATEGORY[cls_id]
        found = SYNSET_TO_CATEGORY.get(synset)
        if synset != expected.synset:
            found_txt = f"the synset of {found.name}" if found is not None else "an unknown synset"
            raise NocsFormatError(
                f"{where}: class id {cls_id} ({expected.name}) does not match synset {synset} "
                f"({found_txt}; {expected.name} is {expected.synset})"
            )
    try:
        return NocsInstance(inst_id=inst_id, class_id=cls_id, model_id=fields[-1], synset=synset)
    except ValueError as exc:
        raise NocsFormatError(f"{where}: {exc}") from exc


def read_meta(path: str | os.PathLike[str], meta_format: str = "auto") -> list[NocsInstance]:
    """Parse a ``_meta.txt`` (see the module docstring) into pose-less instances, file order.

    Args:
        meta_format: ``"auto"`` (4 fields -> camera, 3 -> real, from the first line),
            ``"camera"`` or ``"real"``.

    Raises:
        NocsFormatError: missing/undecodable file, a line with the wrong number of fields, a
            non-integer or unknown id, a class/synset mismatch, or a duplicate instance id.
    """
    path = Path(path)
    if meta_format not in ("auto", *META_FORMATS):
        raise ValueError(f"meta_format must be auto, camera or real, got {meta_format!r}")
    if not path.is_file():
        raise NocsFormatError(f"{path}: meta file is missing")
    try:
        text = path.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError) as exc:
        raise NocsFormatError(f"{path}: meta file could not be read ({exc})") from exc
    instances: list[NocsInstance] = []
    fmt = None if meta_format == "auto" else meta_format
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        where = f"{path} line {number}"
        if fmt is None:
            fmt = {4: "camera", 3: "real"}.get(len(fields))
            if fmt is None:
                raise NocsFormatError(
                    f"{where}: {len(fields)} fields {line.strip()!r}; expected 4 "
                    f"({_META_HELP['camera']}) or 3 ({_META_HELP['real']})"
                )
        if len(fields) != _META_FIELDS[fmt]:
            raise NocsFormatError(
                f"{where}: {len(fields)} fields {line.strip()!r}; expected "
                f"{_META_FIELDS[fmt]} ({fmt.upper()} format: {_META_HELP[fmt]})"
            )
        inst = _meta_instance(fields, fmt, where)
        if any(other.inst_id == inst.inst_id for other in instances):
            raise NocsFormatError(f"{where}: duplicate instance id {inst.inst_id}")
        instances.append(inst)
    return instances


def _optional_array(value: Any, shape: tuple[int, ...], key: str, where: str) -> Any:
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise NocsFormatError(f"{where}: {key} is not numeric: {value!r}") from None
    if arr.shape != shape:
        raise NocsFormatError(f"{where}: {key} must have shape {shape}, got {arr.shape}")
    return arr


def _read_label(path: Path) -> dict[str, Any]:
    try:
        data = read_json(path)
    except (ValueError, OSError) as exc:
        raise NocsFormatError(f"{path}: label file could not be read ({exc})") from exc
    if not isinstance(data, dict):
        raise NocsFormatError(f"{path}: label file must hold a JSON object")
    version = data.get("format_version")
    if version != LABEL_FORMAT_VERSION:
        raise NocsFormatError(
            f"{path}: unsupported format_version {version!r} (this reader reads "
            f"{LABEL_FORMAT_VERSION})"
        )
    if data.get("depth_unit", "mm") != "mm":
        raise NocsFormatError(f"{path}: depth_unit must be 'mm', got {data.get('depth_unit')!r}")
    if not isinstance(data.get("instances"), list):
        raise NocsFormatError(f"{path}: 'instances' must be a list")
    return data


def _merge_label(
    meta: list[NocsInstance], label: dict[str, Any], label_path: Path, meta_path: Path
) -> list[NocsInstance]:
    """Poses from the label onto the meta instances (matched by inst_id)."""
    by_id: dict[int, dict[str, Any]] = {}
    for k, entry in enumerate(label["instances"]):
        if not isinstance(entry, dict) or not isinstance(entry.get("inst_id"), int):
            raise NocsFormatError(f"{label_path}: instances[{k}] has no integer inst_id")
        by_id[entry["inst_id"]] = entry
    meta_ids = {inst.inst_id for inst in meta}
    if set(by_id) != meta_ids:
        raise NocsFormatError(
            f"{label_path} and {meta_path} list different instances: label only "
            f"{sorted(set(by_id) - meta_ids)}, meta only {sorted(meta_ids - set(by_id))}"
        )
    out = []
    for inst in meta:
        entry = by_id[inst.inst_id]
        where = f"{label_path} instance {inst.inst_id}"
        for key, mine in (("class_id", inst.class_id), ("model_id", inst.model_id)):
            if entry.get(key) != mine:
                raise NocsFormatError(
                    f"{where}: {key} {entry.get(key)!r} differs from {meta_path}'s {mine!r}"
                )
        synset = entry.get("synset")
        if inst.synset is not None and synset is not None and synset != inst.synset:
            raise NocsFormatError(
                f"{where}: synset {synset!r} differs from {meta_path}'s {inst.synset!r}"
            )
        extra = entry.get("extra") or {}
        handle = entry.get("handle_visible")
        if not isinstance(extra, dict) or handle not in (None, True, False):
            raise NocsFormatError(f"{where}: extra must be an object, handle_visible a bool/null")
        try:
            out.append(
                NocsInstance(
                    inst_id=inst.inst_id,
                    class_id=inst.class_id,
                    model_id=inst.model_id,
                    synset=inst.synset if inst.synset is not None else synset,
                    rotation=_optional_array(entry.get("rotation"), (3, 3), "rotation", where),
                    translation=_optional_array(
                        entry.get("translation"), (3,), "translation", where
                    ),
                    scale=None if entry.get("scale") is None else float(entry["scale"]),
                    size=_optional_array(entry.get("size"), (3,), "size", where),
                    handle_visible=handle,
                    extra=extra,
                )
            )
        except (TypeError, ValueError) as exc:
            raise NocsFormatError(f"{where}: {exc}") from exc
    return out


def _frame_id(prefix: Path) -> str:
    parts = [p for p in (prefix.parent.parent.name, prefix.parent.name) if p and p != "."]
    return "/".join([*parts, prefix.name])


# --------------------------------------------------------------------------------------------
# Reading a frame
# --------------------------------------------------------------------------------------------


def read_frame(
    prefix: str | os.PathLike[str],
    *,
    intrinsics: np.ndarray | None = None,
    depth_encoding: str = "auto",
    meta_format: str = "auto",
    allow_empty: bool = False,
    frame_id: str | None = None,
    image_size: tuple[int, int] | None = None,
    image_size_source: str = "the camera's image size",
) -> NocsFrame:
    """Read one frame's files (see the module docstring) into a :class:`NocsFrame`.

    Args:
        prefix: ``<dir>/<idx>``; the files are ``<prefix>_color.png`` etc.
        intrinsics: (3, 3) K used when there is no ``_label.json`` (the label's K wins).
        depth_encoding: ``"auto"``, ``"uint16"`` or ``"bgr8"``.
        meta_format: ``"auto"``, ``"camera"`` or ``"real"``.
        allow_empty: accept a frame with no meta instance and no mask id.
        frame_id: id to give the frame; default ``<split>/<scene>/<idx>`` from the path.
        image_size: (H, W) the images must have (the camera's), or ``None``;
            ``image_size_source`` says where it comes from, for the message.

    Returns:
        the frame; instances in meta order, posed when the label file has poses, with
        ``handle_visible`` from the label (else ``None``); ``coord`` is ``None`` without a
        ``_coord.png``.

    Raises:
        NocsFormatError: a missing or unreadable file, images of different sizes, a depth that
            is all zero, looks like metres or is float, a bad meta line, mask ids without a meta
            line, label and meta disagreeing, no intrinsics or unusable ones
            (:func:`intrinsics_problem`: the message names the label file and key), or an empty
            scene (unless ``allow_empty``).
    """
    files = frame_files(prefix)
    label = _read_label(files["label"]) if files["label"].is_file() else None
    instances = read_meta(files["meta"], meta_format)
    frame_extra: dict[str, Any] = {}
    if label is not None:
        frame_extra = label.get("frame") or {}
        if not isinstance(frame_extra, dict):
            raise NocsFormatError(f"{files['label']}: 'frame' must be an object")
        instances = _merge_label(instances, label, files["label"], files["meta"])
        K = _optional_array(label.get("intrinsics"), (3, 3), "intrinsics", str(files["label"]))
        if K is None:
            raise NocsFormatError(f"{files['label']}: has no intrinsics")
        k_where, k_key = f"{files['label']}", "intrinsics"
    elif intrinsics is not None:
        K = np.asarray(intrinsics, dtype=np.float64)
        k_where = f"{files['color']} (no {files['label'].name})"
        k_key = "the given intrinsics"
    else:
        raise NocsFormatError(
            f"{files['meta']}: no intrinsics: the frame has no {files['label'].name} and none "
            "were given (pass intrinsics=, e.g. the CAMERA or REAL defaults)"
        )

    color = _read_color(files["color"])
    shape = color.shape[:2]
    if image_size is not None and shape != tuple(image_size):
        raise NocsFormatError(
            f"{files['color']}: image size {shape[1]}x{shape[0]} differs from "
            f"{image_size[1]}x{image_size[0]} (width x height), {image_size_source}"
        )
    problem = intrinsics_problem(K, shape, k_key)
    if problem is not None:
        raise NocsFormatError(f"{k_where}: {problem}")
    depth = read_depth(files["depth"], depth_encoding)
    _check_shape(depth, files["depth"], shape, files["color"])
    mask = _read_mask(files["mask"])
    _check_shape(mask, files["mask"], shape, files["color"])
    _check_mask_ids(mask, instances, files["mask"], files["meta"])
    if not instances and not allow_empty:
        raise NocsFormatError(
            f"{files['meta']}: empty scene (no instances in the meta file and no ids in "
            f"{files['mask'].name}); pass allow_empty=True to accept it"
        )
    coord = None
    if files["coord"].is_file():
        coord = _read_coord(files["coord"], mask == BACKGROUND_ID, files["color"])
    depth_clean = None
    if files["depth_clean"].is_file():
        depth_clean = read_depth(files["depth_clean"], "auto")
        _check_shape(depth_clean, files["depth_clean"], shape, files["color"])
    try:
        return NocsFrame(
            color=color,
            depth=depth,
            mask=mask,
            coord=coord,
            intrinsics=K,
            instances=instances,
            depth_clean=depth_clean,
            frame_id=frame_id if frame_id is not None else _frame_id(Path(prefix)),
            extra=frame_extra,
        )
    except ValueError as exc:
        raise NocsFormatError(f"{Path(prefix)}: {exc}") from exc
