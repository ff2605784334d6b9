"""Plumbing shared by the batch jobs (object sets, scenes): out-dir locks, worker counts, threads."""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Iterator
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from scenegrasp.config import ConfigError
from scenegrasp.utils.io import read_json

LOCK_NAME = ".lock"


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def out_dir_lock(out_dir: Path) -> Iterator[None]:
    """Refuse to run two jobs on one out_dir at once (a stale lock of a dead process is taken)."""
    lock = out_dir / LOCK_NAME
    host = socket.gethostname()
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                owner = read_json(lock)
            except (OSError, ValueError):
                owner = {}
            pid, owner_host = owner.get("pid"), owner.get("host")
            if owner_host == host and isinstance(pid, int) and not pid_alive(pid):
                lock.unlink(missing_ok=True)  # stale: its process is gone
                continue
            raise ConfigError(
                f"{out_dir} is in use by another scenegrasp job (pid {pid} on {owner_host}); "
                f"if that job is no longer running, delete {lock}"
            ) from None
        with os.fdopen(fd, "w") as fh:
            fh.write(f'{{"pid": {os.getpid()}, "host": "{host}", "started": "{utc_now()}"}}\n')
        break
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)


_THREAD_ENV_VARS = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)


@contextlib.contextmanager
def thread_limits(threads: int | None) -> Iterator[None]:
    """Set the BLAS/OpenMP thread variables while worker processes are started (they inherit)."""
    if not threads:
        yield
        return
    saved = {k: os.environ.get(k) for k in _THREAD_ENV_VARS}
    os.environ.update({k: str(threads) for k in _THREAD_ENV_VARS})
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def worker_count(value: Any) -> int:
    if value is None:
        try:
            return len(os.sched_getaffinity(0))
        except AttributeError:
            return os.cpu_count() or 1
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ConfigError(
            f"workers must be null (all CPUs), 0 (in-process) or positive, got {value!r}"
        )
    return value
