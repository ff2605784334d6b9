"""Atomic file writes, stable content hashes and the resolved-config writer.

Every writer here writes a temp file in the target's folder (so the rename stays on one file
system), flushes and fsyncs it, then ``os.replace``-s it over the target: a reader, or a rerun
after a kill, sees either the old file or the complete new one, never a partial file. Temp files
are hidden (``.<name>.<random>.tmp``) so that a crash leaves nothing that looks like an output.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf, open_dict

TEMP_SUFFIX = ".tmp"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temp path next to ``path``; on success rename it to ``path``, on error delete it.

    For writers that want a file name (``np.save``, ``trimesh.export``, ``fig.savefig``)::

        with atomic_path(out / "preview.png") as tmp:
            fig.savefig(tmp, format="png")

    The temp name keeps ``path``'s suffix so that writers which dispatch on it still work.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.stem}.", suffix=f"{TEMP_SUFFIX}{path.suffix}"
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual mode
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``path``."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
    return path


def write_text_atomic(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns ``path``."""
    return write_bytes_atomic(path, text.encode(encoding))


def to_jsonable(value: Any, *, nonfinite_to_text: bool = False) -> Any:
    """Numpy arrays and scalars, also nested in dicts, lists and tuples, as plain Python for JSON.

    With ``nonfinite_to_text`` a NaN becomes ``None`` and an infinity the string ``"inf"`` or
    ``"-inf"`` (JSON has neither); otherwise they stay floats, which :func:`write_json_atomic`
    refuses.
    """
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, dict):
        return {
            str(k): to_jsonable(v, nonfinite_to_text=nonfinite_to_text) for k, v in value.items()
        }
    if isinstance(value, list | tuple):
        return [to_jsonable(v, nonfinite_to_text=nonfinite_to_text) for v in value]
    if nonfinite_to_text and isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else str(value)
    return value


def write_json_atomic(
    path: str | os.PathLike[str], obj: Any, *, indent: int | None = 2, sort_keys: bool = False
) -> Path:
    """Write ``obj`` as JSON (UTF-8, trailing newline) to ``path`` atomically; returns ``path``.

    Raises:
        TypeError: ``obj`` is not JSON-serialisable (nothing is written then). NaN and infinity
            are refused too (``allow_nan=False``): they are not JSON.
    """
    text = json.dumps(obj, indent=indent, sort_keys=sort_keys, allow_nan=False, ensure_ascii=False)
    return write_text_atomic(path, text + "\n")


def read_json(path: str | os.PathLike[str]) -> Any:
    """Read a JSON file, with an error that names the file when it is not valid JSON."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON: {exc}") from exc


def stable_hash(obj: Any, length: int = 16) -> str:
    """Hex SHA-256 prefix of ``obj``'s canonical JSON (sorted keys, no whitespace).

    The same data gives the same hash on every machine and Python version (unlike ``hash()``);
    ``1`` and ``1.0`` hash differently, as JSON writes them differently.
    """
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:length]


def resolved_container(cfg: DictConfig, *, drop_hydra: bool = True) -> dict[str, Any]:
    """``cfg`` as plain, fully resolved Python containers (the ``hydra`` node dropped by default).

    Raises:
        omegaconf.errors.InterpolationResolutionError: an interpolation cannot be resolved (e.g.
            ``${hydra:runtime.output_dir}`` outside a Hydra run; see
            :func:`scenegrasp.config.compose_config`).
    """
    cfg = cfg.copy()
    if drop_hydra and "hydra" in cfg:
        with open_dict(cfg):
            del cfg["hydra"]
    container = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)
    assert isinstance(container, dict)
    return container  # type: ignore[return-value]


def write_resolved_config(cfg: DictConfig, path: str | os.PathLike[str]) -> Path:
    """Write ``cfg`` fully resolved as YAML to ``path`` atomically (the ``hydra`` node dropped).

    This is the only form in which configs are saved (no pickles): it can be passed back with
    ``--config-path``/``--config-name`` or read with ``OmegaConf.load``.
    """
    text = OmegaConf.to_yaml(OmegaConf.create(resolved_container(cfg)))
    return write_text_atomic(path, text)
