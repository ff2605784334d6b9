"""Reading an offline W&B run's records and history without the W&B service (for tests and checks)."""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "read_wandb_history",
    "wandb_records",
]


_FULL, _FIRST, _MIDDLE, _LAST = 1, 2, 3, 4  # a record chunk's type
_BLOCK = 32768

_HEADER = 7  # both the file header (":W&B", magic, version) and each record's (crc, len, type)


def wandb_records(path: str | Path) -> Iterator[Any]:
    """The protobuf ``Record`` messages of a ``.wandb`` file, in order.

    The file is a LevelDB-style log: a 7-byte header (``:W&B``, magic, version), then 32 KiB
    blocks of chunks, each with a 7-byte header (CRC32C, length, type FULL/FIRST/MIDDLE/LAST);
    a record is one FULL chunk or FIRST, MIDDLE..., LAST. CRCs are not checked; a last chunk
    cut short (a log still being written) ends the records.

    Raises:
        ValueError: not a ``.wandb`` file.
    """
    from wandb.proto import wandb_internal_pb2

    data = Path(path).read_bytes()
    if data[:4] != b":W&B":
        raise ValueError(f"{path} is not a W&B transaction log (no ':W&B' header)")
    pos, pending = _HEADER, b""
    while pos + _HEADER <= len(data):
        left = _BLOCK - pos % _BLOCK
        if left < _HEADER:  # the block's tail is padding
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + _HEADER])
        if length == 0 and kind == 0:
            pos += left
            continue
        chunk = data[pos + _HEADER : pos + _HEADER + length]
        if len(chunk) < length:  # a record still being written: the log ends before it
            return
        pos += _HEADER + length
        if kind == _FIRST:
            pending = chunk
            continue
        if kind == _MIDDLE:
            pending += chunk
            continue
        payload = chunk if kind == _FULL else pending + chunk
        pending = b""
        record = wandb_internal_pb2.Record()  # type: ignore[attr-defined]
        record.ParseFromString(payload)
        yield record


def read_wandb_history(run_path: str | Path) -> dict[str, Any]:
    """History rows, config keys and exit code of an offline run (its folder or ``.wandb`` file).

    Returns:
        ``{"history": [{key: value, ...}, ...], "config_keys": [...], "files": [...],
        "summary": {key: value}, "run_id": str | None, "exit_code": int | None}``; values are
        decoded from JSON, nested keys joined by ``/``; ``summary`` holds the explicit summary
        updates (``run.summary.update``), the last value of each key.
    """
    path = Path(run_path)
    if path.is_dir():
        found = sorted(path.glob("*.wandb"))
        if not found:
            raise FileNotFoundError(f"no .wandb file in {path}")
        path = found[0]
    history: list[dict[str, Any]] = []
    config_keys: list[str] = []
    files: list[str] = []
    summary: dict[str, Any] = {}
    run_id: str | None = None
    exit_code: int | None = None
    for record in wandb_records(path):
        kind = record.WhichOneof("record_type")
        if kind == "run":
            run_id = record.run.run_id or run_id
        elif kind == "summary":
            summary.update({(i.key or "/".join(i.nested_key)): json.loads(i.value_json)
                            for i in record.summary.update})  # fmt: skip
        elif kind == "history":
            history.append(
                {(i.key or "/".join(i.nested_key)): json.loads(i.value_json)
                 for i in record.history.item}
            )  # fmt: skip
        elif kind == "config":
            config_keys += [i.key or "/".join(i.nested_key) for i in record.config.update]
        elif kind == "files":
            files += [f.path for f in record.files.files]
        elif kind == "exit":
            exit_code = int(record.exit.exit_code)
    return {"history": history, "config_keys": config_keys, "files": files, "summary": summary,
            "run_id": run_id, "exit_code": exit_code}  # fmt: skip
