"""Fixtures shared by the whole test suite."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest


@pytest.fixture
def restore_logging() -> Iterator[None]:
    """Undo the root-logger set-up (handlers, level) that a CLI run through Hydra leaves behind."""
    root = logging.getLogger()
    saved = (list(root.handlers), root.level)
    yield
    for handler in root.handlers:
        if handler not in saved[0]:
            handler.close()
    root.handlers[:] = saved[0]
    root.setLevel(saved[1])


@pytest.fixture
def clean_run_env(monkeypatch, restore_logging) -> Iterator[None]:
    """No stray environment for CLI/training runs (W&B mode and folder, the root dir), and the
    logging set-up of Hydra runs undone afterwards."""
    for var in ("SCENEGRASP_ROOT", "WANDB_MODE", "WANDB_DIR"):
        monkeypatch.delenv(var, raising=False)
    yield


def _point_wandb_offline_at(monkeypatch: pytest.MonkeyPatch, home: Path) -> None:
    """W&B's own folders into ``home``, quiet, offline (no WANDB_MODE from outside)."""
    for var in ("WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR"):
        monkeypatch.setenv(var, str(home))
    for var in ("WANDB_MODE", "WANDB_DIR", "SCENEGRASP_ROOT"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("WANDB_SILENT", "true")


@pytest.fixture(scope="session")
def wandb_offline_env() -> Callable[[pytest.MonkeyPatch, Path], None]:
    """``(monkeypatch, home)``: point W&B's folders at ``home``, quiet and offline (a function,
    so that module-scoped fixtures can use it with their own ``MonkeyPatch.context()``)."""
    return _point_wandb_offline_at
