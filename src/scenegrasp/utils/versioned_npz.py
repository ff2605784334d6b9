"""One way to write and read the project's own ``.npz`` records: arrays plus a JSON ``meta``
string that carries the format version, written atomically and read without pickles."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from scenegrasp.utils.io import atomic_path
from scenegrasp.utils.safe_npz import read_npz

__all__ = ["META_KEY", "read_versioned_npz", "write_versioned_npz"]

#: The archive member holding the JSON metadata (a 0-d string array).
META_KEY = "meta"


def write_versioned_npz(
    path: str | os.PathLike[str],
    arrays: Mapping[str, Any],
    meta: Mapping[str, Any],
    *,
    compress: bool = True,
) -> Path:
    """Write ``arrays`` (name -> array or scalar) and ``meta`` (JSON, under :data:`META_KEY`) to ``path`` atomically.

    Raises:
        ValueError: ``meta`` is not JSON-serialisable or an array is named ``meta`` (nothing is
            written then).
    """
    path = Path(path)
    if META_KEY in arrays:
        raise ValueError(f"{path}: {META_KEY!r} is reserved for the metadata, not an array name")
    try:
        meta_json = json.dumps(dict(meta), sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{path}: meta is not JSON-serialisable: {err}") from err
    members = {**{k: np.asarray(v) for k, v in arrays.items()}, META_KEY: np.array(meta_json)}
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        if compress:
            np.savez_compressed(fh, **members)  # type: ignore[arg-type]
        else:
            np.savez(fh, **members)  # type: ignore[arg-type]
    return path


def read_versioned_npz(
    path: str | os.PathLike[str],
    what: str,
    required: Iterable[str],
    version: int | None,
    hint: str = "",
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """``(arrays, meta)`` of a file written by :func:`write_versioned_npz`.

    Args:
        what: the kind of file, for messages (``"grasp label file"``).
        required: the arrays that must be there.
        version: the ``meta["format_version"]`` this code reads (``None``: not checked).
        hint: appended to every message (how to make a good file).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a readable ``.npz``, arrays or meta missing, another format version.
    """
    path = Path(path)
    tail = f"; {hint}" if hint else ""
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}{tail}")

    def unreadable(msg: str) -> ValueError:
        detail = msg.removeprefix(f"{path}: ")
        return ValueError(
            f"{what} {path} is not a readable .npz (corrupt or not one): {detail}{tail}"
        )

    data = read_npz(path, error=unreadable)
    missing = sorted(set(required) - set(data))
    if missing:
        raise ValueError(f"{what} {path} lacks {missing}{tail}")
    meta: dict[str, Any] = {}
    if META_KEY in data:
        try:
            meta = json.loads(str(data.pop(META_KEY)))
        except json.JSONDecodeError as err:
            raise ValueError(f"{what} {path}: its meta is not JSON ({err}){tail}") from err
        if not isinstance(meta, dict):
            raise ValueError(f"{what} {path}: its meta is not a JSON object{tail}")
    if version is not None and meta.get("format_version") != version:
        raise ValueError(
            f"{what} {path} has format version {meta.get('format_version')!r}; this scenegrasp "
            f"reads version {version}{tail}"
        )
    return data, meta
