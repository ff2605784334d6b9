"""Reading a frame's meta lines and our label file."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from scenegrasp.nocs.frame import NocsInstance
from scenegrasp.nocs.io.layout import (
    _META_FIELDS,
    _META_HELP,
    LABEL_FORMAT_VERSION,
    META_FORMATS,
    NocsFormatError,
)
from scenegrasp.objects.categories import ID_TO_CATEGORY, SYNSET_TO_CATEGORY
from scenegrasp.utils.io import read_json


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
