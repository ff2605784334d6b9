"""Worker processes that end when the process that started them dies.

A process pool's workers outlive a parent killed with ``kill -9`` (or by the OOM killer): a
busy worker finishes its task, an idle one waits forever on the task queue (it holds that
pipe's write end itself, so it never sees EOF). :func:`end_with_parent`, run first thing in a
worker, makes it end with its parent:

* Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``: the kernel kills the worker when the *thread*
  that started it ends. That is used only when the pool is started from the parent's main
  thread (:func:`parent_watch` records it), which ends only with the process; the pools here
  start their workers from the thread that calls ``submit`` (``ProcessPoolExecutor`` without
  ``max_tasks_per_child``) or that creates the pool.
* everywhere: a daemon thread polls ``os.getppid()`` (every ``poll_s``) and kills the worker
  when it changes: an orphan is re-parented (to init or a subreaper), so its parent id changes
  exactly when the parent is gone. A worker whose parent id is not the pool owner's from the
  start (a ``forkserver`` child; or orphaned before its initializer ran) watches the owner's
  pid instead (gone, or a zombie).

Usage, in the parent: ``initializer, initargs = with_parent_watch(init, init_args)`` for a pool
(``ProcessPoolExecutor(..., initializer=initializer, initargs=initargs)``), or as a
``Process`` target. Both are picklable (spawn / forkserver start methods).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

__all__ = ["ParentWatch", "end_with_parent", "parent_watch", "run_with_parent_watch",
           "with_parent_watch"]  # fmt: skip

#: ``(parent pid, use PR_SET_PDEATHSIG)``: what a worker needs to know to end with its parent.
ParentWatch = tuple[int, bool]

_PR_SET_PDEATHSIG = 1
_POLL_S = 0.5
_watching = False


def parent_watch() -> ParentWatch:
    """In the parent, where the pool is started: its pid, and whether this is its main thread
    (``PR_SET_PDEATHSIG`` fires when the starting thread ends: safe only for the main one)."""
    return os.getpid(), threading.current_thread() is threading.main_thread()


def _set_pdeathsig(sig: int) -> bool:
    """``prctl(PR_SET_PDEATHSIG, sig)`` on Linux; ``False`` where it is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        return int(libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _die() -> None:
    """End this process now, as the parent-death signal would (no clean-up, no flushing)."""
    if hasattr(signal, "SIGKILL"):
        os.kill(os.getpid(), signal.SIGKILL)
    os._exit(1)


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, killed but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # someone else's process: it exists
        pass
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except (OSError, IndexError):
        return True


def _parent_gone(parent_pid: int, start_ppid: int) -> bool:
    """Re-parented, or (not the parent's own child: a forkserver's, or orphaned before the
    initializer ran) the parent itself is gone."""
    if os.getppid() != start_ppid:
        return True
    return start_ppid != parent_pid and not _alive(parent_pid)


def _poll(parent_pid: int, start_ppid: int, poll_s: float) -> None:
    while not _parent_gone(parent_pid, start_ppid):
        time.sleep(poll_s)
    _die()


def end_with_parent(
    parent_pid: int, pdeathsig: bool = True, *, poll_s: float | None = _POLL_S
) -> None:
    """In a worker: end this process (``SIGKILL``) when its parent dies.

    Args:
        parent_pid: the parent's pid (:func:`parent_watch`); called in that process itself
            (a serial run), this does nothing.
        pdeathsig: also ask Linux for ``SIGKILL`` on the parent's death (see the module
            docstring: only when the parent started the pool from its main thread).
        poll_s: the poll interval of the portable fallback; ``None``: no polling thread.
    """
    global _watching
    if os.getpid() == parent_pid or _watching:
        return
    start_ppid = os.getppid()
    if pdeathsig and hasattr(signal, "SIGKILL"):
        _set_pdeathsig(signal.SIGKILL)
    if _parent_gone(parent_pid, start_ppid):  # it died before the death signal was asked for
        _die()
    if poll_s is not None:
        threading.Thread(target=_poll, args=(parent_pid, start_ppid, float(poll_s)),
                         daemon=True, name="scenegrasp-parent-watch").start()  # fmt: skip
    _watching = True


def run_with_parent_watch(
    watch: ParentWatch, fn: Callable[..., Any], args: tuple[Any, ...] = ()
) -> Any:
    """:func:`end_with_parent` with ``watch``, then ``fn(*args)``: a pool initializer or a
    ``Process`` target (module level, so it pickles)."""
    end_with_parent(*watch)
    return fn(*args)


def with_parent_watch(
    fn: Callable[..., Any], args: tuple[Any, ...] = ()
) -> tuple[Callable[..., Any], tuple[Any, ...]]:
    """``(initializer, initargs)`` that run ``fn(*args)`` in a worker ending with this process
    (call it in the parent, in the thread that starts the pool)."""
    return run_with_parent_watch, (parent_watch(), fn, tuple(args))
