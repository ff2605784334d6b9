"""Plumbing shared by the batch jobs (object sets, scenes): output-folder checks, out-dir locks,
worker counts, threads."""

from __future__ import annotations

import contextlib
import errno
import os
import socket
import tempfile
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


def _nearest_existing(path: Path) -> Path:
    """``path`` or its closest ancestor that exists (``lstat`` does, dangling links included)."""
    for candidate in (path, *path.parents):
        try:
            candidate.lstat()
        except FileNotFoundError:
            continue
        except NotADirectoryError:  # an ancestor is a file: keep climbing to find it
            continue
        return candidate
    return Path(path.anchor or "/")


def check_out_dir(
    path: str | os.PathLike[str], key: str = "out_dir", *, what: str | None = None
) -> Path:
    """Refuse an output folder that cannot be used, before any work: a :class:`ConfigError`
    naming ``key``, the path and why when ``path`` is a file, sits under a file, or cannot be
    created or written (tried: the missing folders are made, a probe file is written and
    removed, and the folders made here are removed again). Returns the absolute path.
    ``what`` replaces ``key=path`` at the start of the message.

    Trying is the only sure test: as root ``os.access`` says yes to a read-only folder, and
    ``/proc`` refuses new entries whatever the mode bits say.
    """
    given = str(path)
    target = Path(os.path.abspath(Path(given).expanduser()))
    where = what or f"{key}={given}"
    existing = _nearest_existing(target)
    if existing == target and not target.is_dir():
        if target.is_symlink() and not target.exists():
            found = "a link to nothing"
        else:
            found = "a file" if target.is_file() else "not a folder"
        raise ConfigError(f"{where} is {found}: give a folder path (a new or an existing folder)")
    if existing != target and not existing.is_dir():
        raise ConfigError(
            f"{where} sits under {existing}, which is a file, not a folder: give a folder path "
            "that is not inside a file"
        )
    made: list[Path] = []
    step = f"creating it in {existing}"
    try:
        missing = [p for p in (target, *target.parents) if existing in p.parents]
        for folder in reversed(missing):  # outermost first
            folder.mkdir()
            made.append(folder)
        step = "writing a file in it"
        fd, probe = tempfile.mkstemp(dir=target, prefix=".scenegrasp-write-check.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        reason = exc.strerror or str(exc)
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            reason = f"{reason}: no write permission"
        raise ConfigError(
            f"{where} cannot be written ({step} failed: {reason}): give a folder you can write to"
        ) from None
    finally:
        for folder in reversed(made):
            with contextlib.suppress(OSError):
                folder.rmdir()
    return target


@contextlib.contextmanager
def out_dir_lock(out_dir: Path) -> Iterator[None]:
    """Refuse to run two jobs on one out_dir at once (a stale lock of a dead process is taken).

    An out_dir that is a file, sits under one or cannot be written is a :class:`ConfigError`
    (:func:`check_out_dir`).
    """
    check_out_dir(out_dir)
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


def changed_keys(old: Any, new: Any, prefix: str = "") -> list[str]:
    """The dotted keys where two (nested) configs differ, sorted; a key on one side only counts
    as changed. What a job names when it refuses to resume into a folder of another config."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new), key=str):
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in old or key not in new:
                out.append(name)
            else:
                out += changed_keys(old[key], new[key], name)
        return out
    return [] if old == new else [prefix or "(root)"]
