"""The stage-1 embeddings of a scene root's objects: ``<root>/embeddings.npz``, written and read with checks."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from scenegrasp.utils.versioned_npz import read_versioned_npz, write_versioned_npz

__all__ = ["load_embeddings", "load_embeddings_meta", "save_embeddings"]

_EMBEDDINGS_HINT = "write it with save_embeddings (the stage-1 encoder over the object set)"


def _check_embeddings(mapping: Mapping[str, Any], where: str) -> dict[str, np.ndarray]:
    if not mapping:
        raise ValueError(f"{where}: no embeddings")
    out: dict[str, np.ndarray] = {}
    dims: set[tuple[int, ...]] = set()
    for model_id, vector in mapping.items():
        if not isinstance(model_id, str) or not model_id:
            raise ValueError(f"{where}: model ids must be non-empty strings, got {model_id!r}")
        array = np.asarray(vector, dtype=np.float32)
        if array.ndim != 1 or array.size == 0:
            raise ValueError(
                f"{where}: embedding of {model_id!r} has shape {array.shape}, not (E,)"
            )
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{where}: embedding of {model_id!r} is not finite")
        dims.add(array.shape)
        out[model_id] = array
    if len(dims) > 1:
        raise ValueError(f"{where}: embeddings of different lengths {sorted(d[0] for d in dims)}")
    return out


def save_embeddings(
    path: str | os.PathLike[str],
    mapping: Mapping[str, np.ndarray],
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``model_id -> (E,) embedding`` to an ``.npz`` atomically; returns ``path``.

    The file holds ``model_ids`` (N,) str, ``embeddings`` (N, E) float32 (sorted by model id)
    and ``meta``, a JSON string (e.g. the encoder checkpoint the vectors come from).

    Raises:
        ValueError: empty mapping, vectors of different lengths or non-finite values, a meta
            that is not JSON-serialisable (nothing is written then).
    """
    path = Path(path)
    checked = _check_embeddings(mapping, f"embeddings for {path}")
    ids = sorted(checked)
    arrays = {"model_ids": np.array(ids, dtype=np.str_),
              "embeddings": np.stack([checked[i] for i in ids])}  # fmt: skip
    write_versioned_npz(path, arrays, dict(meta or {}), compress=False)
    return path


def _read(
    path: Path, required: tuple[str, ...] = ()
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    return read_versioned_npz(path, "embeddings file", required, None, _EMBEDDINGS_HINT)


def load_embeddings(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """``model_id -> (E,) float32 embedding`` from a :func:`save_embeddings` file.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not an npz, keys missing, shapes inconsistent, duplicate or empty model ids,
            non-finite values (the message names the file).
    """
    path = Path(path)
    data, _ = _read(path, ("model_ids", "embeddings"))
    ids, vectors = data["model_ids"], data["embeddings"]
    if ids.ndim != 1 or vectors.ndim != 2 or len(ids) != len(vectors):
        raise ValueError(
            f"embeddings file {path}: model_ids {ids.shape} and embeddings {vectors.shape} do "
            "not match (want (N,) and (N, E))"
        )
    names = [str(i) for i in ids]
    if len(set(names)) != len(names):
        dupes = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"embeddings file {path}: duplicate model ids {dupes[:5]}")
    return _check_embeddings(dict(zip(names, vectors)), f"embeddings file {path}")


def load_embeddings_meta(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``meta`` dict stored by :func:`save_embeddings` (empty when the file has none)."""
    path = Path(path)
    return _read(path)[1]
