"""Worker processes end when their parent is killed (``utils/worker_lifetime.py``).

A parent is started as a subprocess, its workers are found through ``/proc`` (their parent id),
the parent gets ``SIGKILL`` and the workers must be gone (or zombies: nobody may reap orphans
in a container) within :data:`GONE_WITHIN_S`. First the helper on its own (each mechanism
alone, a pool, and an unwatched child that survives: the control), then the two commands that
use pools: ``scenegrasp generate objects`` and ``generate scenes`` with ``workers=2``, on
configs slow enough that their workers are still busy when the parent dies.
"""

from __future__ import annotations

import os
import re
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from scenegrasp.utils.worker_lifetime import end_with_parent, parent_watch

pytestmark = pytest.mark.skipif(
    not Path("/proc/self/stat").is_file(), reason="finds processes through Linux's /proc"
)

GONE_WITHIN_S = 5.0

SCRIPT = """
import os, sys, time
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from scenegrasp.utils.worker_lifetime import end_with_parent, parent_watch, with_parent_watch

def ready(tag):
    print(f"ready {tag} {os.getpid()}", flush=True)

def child(watch, mode):
    pid, _ = watch
    if mode == "pdeathsig":
        end_with_parent(pid, True, poll_s=None)
    elif mode == "poll":
        end_with_parent(pid, False, poll_s=0.1)
    ready(mode)
    time.sleep(300)

if __name__ == "__main__":
    ctx = mp.get_context("spawn")
    watch = parent_watch()
    for mode in ("pdeathsig", "poll", "none"):
        ctx.Process(target=child, args=(watch, mode)).start()
    init, args = with_parent_watch(ready, ("pool",))
    pool = ProcessPoolExecutor(2, mp_context=ctx, initializer=init, initargs=args)
    futures = [pool.submit(time.sleep, 300) for _ in range(2)]
    time.sleep(300)
"""


def _stat(pid: int) -> tuple[str, int] | None:
    """``(state, parent pid)`` of ``pid`` from ``/proc``; ``None`` when there is no such pid."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return fields[0], int(fields[1])


def _alive(pid: int) -> bool:
    stat = _stat(pid)
    return stat is not None and stat[0] not in ("Z", "X")


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _children(pid: int) -> Iterator[int]:
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            stat = _stat(int(entry.name))
            if stat is not None and stat[1] == pid and stat[0] not in ("Z", "X"):
                yield int(entry.name)


def _pool_workers(pid: int) -> list[int]:
    """The spawned multiprocessing workers of ``pid`` (not its resource tracker)."""
    return sorted(
        c
        for c in _children(pid)
        if "spawn_main" in (cmd := _cmdline(c)) and "resource_tracker" not in cmd
    )


def _wait_gone(pids: list[int], timeout: float = GONE_WITHIN_S) -> list[int]:
    """Wait up to ``timeout`` for ``pids`` to end; the ones still alive."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        left = [p for p in pids if _alive(p)]
        if not left:
            return []
        time.sleep(0.05)
    return [p for p in pids if _alive(p)]


def _kill_all(pids: list[int]) -> None:
    for pid in pids:
        if _alive(pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _kill_parent(proc: subprocess.Popen) -> None:
    proc.kill()  # SIGKILL: no clean-up in the parent at all
    proc.wait(timeout=30)


def test_end_with_parent_is_a_no_op_in_the_parent_itself():
    end_with_parent(os.getpid())  # a serial run calls the worker initializer in-process
    assert "scenegrasp-parent-watch" not in {t.name for t in threading.enumerate()}


def test_parent_watch_uses_the_death_signal_from_the_main_thread_only():
    assert parent_watch() == (os.getpid(), True)
    seen: list[tuple[int, bool]] = []
    thread = threading.Thread(target=lambda: seen.append(parent_watch()))
    thread.start()
    thread.join()
    assert seen == [(os.getpid(), False)]  # that thread may end before its workers do


def test_watched_children_and_pool_workers_end_with_a_killed_parent(tmp_path):
    """``pdeathsig`` (prctl only, no polling), ``poll`` (the fallback only) and the two workers
    of a ``ProcessPoolExecutor`` started through ``with_parent_watch`` end within seconds;
    ``none`` (no watch: what the pools did before) is still running afterwards."""
    script = tmp_path / "parent.py"
    script.write_text(SCRIPT)
    err = (tmp_path / "stderr.txt").open("wb")  # its resource tracker warns there after the kill
    proc = subprocess.Popen(
        [sys.executable, str(script)], stdout=subprocess.PIPE, stderr=err, cwd=tmp_path
    )
    assert proc.stdout is not None
    ready: dict[int, str] = {}
    try:
        deadline = time.monotonic() + 120
        output = ""
        while len(ready) < 5 and time.monotonic() < deadline:
            if select.select([proc.stdout], [], [], 1.0)[0]:
                chunk = os.read(proc.stdout.fileno(), 4096)
                assert chunk, f"the parent ended early (exit {proc.poll()}): {output}"
                output += chunk.decode()
                ready = {int(pid): tag for tag, pid in re.findall(r"ready (\w+) (\d+)", output)}
        assert sorted(ready.values()) == ["none", "pdeathsig", "poll", "pool", "pool"], ready
        assert all(_stat(p) is not None and _stat(p)[1] == proc.pid for p in ready)  # type: ignore[index]
        _kill_parent(proc)
        watched = [p for p, tag in ready.items() if tag != "none"]
        left = _wait_gone(watched)
        assert not left, f"still running after the parent's kill: {[ready[p] for p in left]}"
        control = [p for p, tag in ready.items() if tag == "none"]
        assert all(_alive(p) for p in control), "the unwatched child should have survived"
    finally:
        strays = list(_children(proc.pid)) if proc.poll() is None else []
        if proc.poll() is None:
            _kill_parent(proc)
        _kill_all([*ready, *strays])
        proc.stdout.close()
        err.close()


def _run_until_workers(args: list[str], cwd: Path) -> tuple[subprocess.Popen, list[int]]:
    """Start ``scenegrasp <args>`` and wait for its two pool workers to be busy."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "scenegrasp.cli", *args],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={k: v for k, v in os.environ.items() if k != "SCENEGRASP_ROOT"},
    )
    deadline = time.monotonic() + 120
    workers: list[int] = []
    while time.monotonic() < deadline and proc.poll() is None:
        workers = _pool_workers(proc.pid)
        if len(workers) == 2:
            break
        time.sleep(0.1)
    if len(workers) != 2:
        strays = list(_children(proc.pid)) if proc.poll() is None else []
        _kill_parent(proc)
        _kill_all([*workers, *strays])
        err = proc.stderr.read().decode() if proc.stderr else ""
        pytest.fail(f"no two workers appeared (exit {proc.returncode}):\n{err[-3000:]}")
    time.sleep(1.5)  # past their initializer: busy with a task
    return proc, workers


def _assert_workers_end_with_the_parent(proc: subprocess.Popen, workers: list[int]) -> None:
    try:
        assert all(_alive(w) for w in workers), "the workers ended before the parent was killed"
        _kill_parent(proc)
        left = _wait_gone(workers)
        assert not left, f"workers {left} outlived their killed parent {proc.pid}"
    finally:
        if proc.poll() is None:
            _kill_parent(proc)
        _kill_all(workers)
        if proc.stderr:
            proc.stderr.close()


@pytest.mark.slow  # a CLI start-up and two spawned workers: 10-15 s on two cores
def test_generate_objects_workers_end_with_a_killed_parent(tmp_path):
    """The default labeller (dense points, a fine SDF) keeps each worker busy for seconds."""
    proc, workers = _run_until_workers(
        ["generate", "objects", "objects=tiny", "workers=2", "preview.enabled=false",
         f"out_dir={tmp_path / 'objects'}", f"hydra.run.dir={tmp_path / 'run'}"],
        tmp_path,
    )  # fmt: skip
    _assert_workers_end_with_the_parent(proc, workers)


@pytest.mark.slow  # as above
def test_generate_scenes_workers_end_with_a_killed_parent(tmp_path, tiny_object_set):
    """Many tiny scenes: the workers are still rendering when the parent dies."""
    proc, workers = _run_until_workers(
        ["generate", "scenes", "scenes=tiny", f"objects_root={tiny_object_set}", "workers=2",
         "scenes.splits.train=500", "contact_sheet.enabled=false",
         f"out_dir={tmp_path / 'scenes'}", f"hydra.run.dir={tmp_path / 'run'}"],
        tmp_path,
    )  # fmt: skip
    _assert_workers_end_with_the_parent(proc, workers)
